//! Bringing real devices up: what `reprise devices` reports, and what the operator must do before
//! a device whose encoders are reset is opened.
//!
//! [`survey`] opens each OpenHaptics device of the cell (or the names asked for) with its motors
//! off, watches its servo loop, closes it and reports ([`reprise_hal::openhaptics::probe`]):
//! model, serial, DOF, calibration style and state, peak and continuous force, workspace,
//! stiffness and damping limits, motor temperatures, the measured servo rate and any HD error.
//! A device that cannot be opened is reported with the reason, and the survey goes on.

use crate::config::{Config, DeviceConfig, OpenHapticsDeviceConfig};
use reprise_hal::openhaptics::{probe, OhConfig, Probe};
use reprise_hal::{DeviceInfo, DeviceRole};
use serde::Serialize;

/// The OpenHaptics devices of `cfg`, with the section that configures each.
pub fn openhaptics_devices(cfg: &Config) -> Vec<(&'static str, &OpenHapticsDeviceConfig)> {
    [("master", &cfg.master), ("slave", &cfg.slave)]
        .into_iter()
        .filter_map(|(role, d)| match d {
            DeviceConfig::Openhaptics(o) => Some((role, o)),
            _ => None,
        })
        .collect()
}

/// One line per OpenHaptics device of `cfg` whose encoders are reset when it is opened
/// (`encoder_reset = true` on a device calibrated that way): the operator must hold that arm
/// at its reset pose before the command goes on. Empty when there is none.
pub fn encoder_reset_prompts(cfg: &Config) -> Vec<String> {
    openhaptics_devices(cfg)
        .into_iter()
        .filter(|(_, o)| o.hd.encoder_reset)
        .map(|(role, o)| {
            let name = if o.name.is_empty() {
                "the default device".to_owned()
            } else {
                format!("{:?}", o.name)
            };
            format!(
                "[{role}] {name}: its encoders are reset when it is opened. Hold the arm still at its \
                 reset pose (docs/openhaptics.md, \"Calibrating the Premium\"); an arm elsewhere makes \
                 every position wrong by its offset"
            )
        })
        .collect()
}

/// What the survey found under one name.
#[derive(Debug, Clone, Serialize)]
pub struct Found {
    /// The role the cell gives the device (`None`: asked for by name only).
    pub role: Option<&'static str>,
    /// The device name (empty: the default device).
    pub name: String,
    /// What the probe reported.
    pub probe: Option<Probe>,
    /// Why the device could not be probed.
    pub error: Option<String>,
}

impl Found {
    /// Whether the device was found and its check passed.
    pub fn ok(&self) -> bool {
        self.probe.as_ref().is_some_and(Probe::ok)
    }
}

/// Probe the OpenHaptics devices: those named in `names` (each with the settings of the cell's
/// device of that name, else of its first OpenHaptics device, else the defaults), or, when
/// `names` is empty, the cell's OpenHaptics devices, or the default device when it has none.
/// Each is watched for `check_s` seconds with its motors off.
pub fn survey(cfg: &Config, names: &[String], check_s: f64) -> Vec<Found> {
    let devices = openhaptics_devices(cfg);
    let targets: Vec<(Option<&'static str>, String, OhConfig)> = if names.is_empty() {
        if devices.is_empty() {
            vec![(None, String::new(), OhConfig::default())]
        } else {
            devices
                .iter()
                .map(|(role, o)| (Some(*role), o.name.clone(), o.hd.clone()))
                .collect()
        }
    } else {
        names
            .iter()
            .map(|n| {
                let own = devices.iter().find(|(_, o)| &o.name == n);
                let mut hd = own
                    .or(devices.first())
                    .map_or_else(OhConfig::default, |(_, o)| o.hd.clone());
                if own.is_none() {
                    // Another device's settings (its library, its timeouts), never its encoder
                    // reset: nobody was asked to hold this arm at its reset pose.
                    hd.encoder_reset = false;
                }
                (own.map(|(r, _)| *r), n.clone(), hd)
            })
            .collect()
    };
    targets
        .into_iter()
        .map(|(role, name, hd)| {
            // A device asked for by name alone is probed as a slave: it reads the joint angles
            // every PHANToM reports, and no switch a slave may lack.
            let as_role = if role == Some("master") {
                DeviceRole::Master
            } else {
                DeviceRole::Slave
            };
            (role, name, hd, as_role)
        })
        .map(
            |(role, name, hd, as_role)| match probe(&name, as_role, &hd, check_s) {
                Ok(p) => Found {
                    role,
                    name,
                    probe: Some(p),
                    error: None,
                },
                Err(e) => Found {
                    role,
                    name,
                    probe: None,
                    error: Some(e.to_string()),
                },
            },
        )
        .collect()
}

/// The simulated devices (`reprise devices --backend sim`): what the simulator stands in
/// for, with the figures it uses.
pub fn simulated_devices() -> Vec<DeviceInfo> {
    vec![
        reprise_sim::SimMasterConfig::default().info,
        reprise_sim::SimSlaveConfig::default().info,
    ]
}
