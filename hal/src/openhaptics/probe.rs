//! The bring-up check a technician runs first (`reprise devices`): open a device with its motors
//! off, let its servo loop run for a while, and report what the device is, what it reports and
//! how its loop ran.
//!
//! Safe by construction: forces are never enabled (the device is opened, not calibrated or
//! enabled) and nothing is written but the zero force of the servo callback. The encoder reset
//! of `encoder_reset` is the one exception the configuration can ask for; the caller prompts for
//! the reset pose first.

use super::device::{DeviceReport, OhConfig, OpenHapticsMaster, OpenHapticsSlave};
use super::errors::{name_of, OhError};
use crate::device::Device;
use crate::types::DeviceRole;
use std::time::{Duration, Instant};

/// What [`probe`] found.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Probe {
    /// What the device reported about itself.
    pub report: DeviceReport,
    /// How long the servo loop was watched, s.
    pub check_s: f64,
    /// Servo ticks in that time.
    pub servo_ticks: u64,
    /// The servo rate measured over that time, Hz.
    pub servo_rate_hz: f64,
    /// The HD error the callback latched during the check (`None`: none), by its header name.
    pub hd_error: Option<String>,
}

impl Probe {
    /// Whether the check passed: no HD error, and a servo rate within 10 % of the rate the
    /// device reports.
    pub fn ok(&self) -> bool {
        let nominal = self.report.info.servo_rate_hz;
        self.hd_error.is_none() && (self.servo_rate_hz - nominal).abs() <= 0.1 * nominal
    }
}

/// Open the device `name` through `config` (motors off) in `role` (the master reads buttons and
/// the inkwell switch too, the slave the joint angles; the role's published figures stand in for
/// parameters the device does not report), watch its servo loop for `check_s` seconds, close it,
/// and report.
pub fn probe(
    name: &str,
    role: DeviceRole,
    config: &OhConfig,
    check_s: f64,
) -> Result<Probe, OhError> {
    if !(check_s.is_finite() && (0.0..=600.0).contains(&check_s)) {
        return Err(OhError::Config(format!(
            "the check time must be in [0, 600] s, is {check_s:e}"
        )));
    }
    macro_rules! watch {
        ($dev:expr) => {{
            let mut dev = $dev;
            dev.open()?;
            let t0 = Instant::now();
            let ticks0 = dev.servo_ticks().unwrap_or(0);
            std::thread::sleep(Duration::try_from_secs_f64(check_s).unwrap_or(Duration::ZERO));
            let elapsed_s = t0.elapsed().as_secs_f64();
            let ticks = dev.servo_ticks().unwrap_or(0).saturating_sub(ticks0);
            let hd_error = dev
                .latched_fault()
                .map(|(kind, code)| format!("{} ({kind:?})", name_of(code)));
            let report = dev.report();
            dev.close()?;
            (report, elapsed_s, ticks, hd_error)
        }};
    }
    let (report, elapsed_s, ticks, hd_error) = match role {
        DeviceRole::Master => watch!(OpenHapticsMaster::new(name, config)?),
        DeviceRole::Slave => watch!(OpenHapticsSlave::new(name, config)?),
    };
    let report = report.ok_or_else(|| OhError::Config(format!("device {name:?} did not open")))?;
    Ok(Probe {
        report,
        check_s: elapsed_s,
        servo_ticks: ticks,
        servo_rate_hz: if elapsed_s > 0.0 {
            ticks as f64 / elapsed_s
        } else {
            0.0
        },
        hd_error,
    })
}
