//! The two devices: [`OpenHapticsMaster`] (PHANToM Omni) and [`OpenHapticsSlave`] (PHANToM
//! Premium 1.5A), on one shared core that owns the lifecycle.

use super::context::{context, HdContext};
use super::convert::{AxisMap, DeviceFrame};
use super::errors::{decode_fault, encode_fault, OhError};
use super::ffi::*;
use super::servo::{
    Command, Role, Sample, Servo, ServoConfig, CALIB_CHECK, CALIB_UPDATE, STATE_WORDS,
};
use crate::device::{Device, Master, Slave};
use crate::error::{DeviceError, ErrorKind};
use crate::lifecycle::Lifecycle;
use crate::thermal::ThermalBudget;
use crate::time::{MonotonicTime, SharedTime};
use crate::types::{
    Buttons, DeviceInfo, DeviceModel, DeviceStatus, MasterCommand, MasterState, SlaveCommand,
    SlaveState, Stamp, Vec3,
};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Configuration of an OpenHaptics device. Every field has a default (`OhConfig::default()`), and
/// the struct reads from a configuration file section (`serde`, missing fields default, unknown
/// keys are errors); [`OhConfig::validate`] checks the values.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OhConfig {
    /// The HD library to load. `None`: the `REPRISE_HD_LIBRARY` environment variable, else
    /// `libHD.so` on the loader's path and the SDK's usual install places.
    pub library_path: Option<PathBuf>,
    /// Which device axis each HAL axis is (identity by default: the HAL uses the OpenHaptics
    /// convention).
    pub axes: AxisMap,
    /// Where the device origin lies in the HAL base frame, m.
    pub origin_offset_m: [f64; 3],
    /// The callback's heartbeat must be younger than this, s; older is a `Timing` fault.
    pub watchdog_s: f64,
    /// How long the device may render its peak force from cold, s: the `t_p` of the thermal
    /// model ([`crate::thermal`]), under which the limit ramps from the peak down to the
    /// continuous force.
    pub peak_duration_s: f64,
    /// How long to wait for the servo callback to answer a request (first tick, force on/off,
    /// calibration step), s.
    pub handshake_timeout_s: f64,
    /// How long `calibrate` waits for the operator (stylus into the inkwell, arm moved through the
    /// workspace), s; 0 checks once.
    pub calibration_timeout_s: f64,
    /// For devices calibrated by encoder reset (Premium 1.5A): reset the encoders when the device
    /// is opened, before its servo loop runs (as the SDK's calibration example does). Only set
    /// this when the arm is held at its reset pose at that moment: Reprise's commands prompt for
    /// it (docs/openhaptics.md).
    pub encoder_reset: bool,
    /// Read the inkwell switch the other way round. Default (false): the public drivers'
    /// reading, `HD_CURRENT_INKWELL_SWITCH` is 0 with the stylus in the inkwell; true: non-zero
    /// is in the inkwell. Set it when a unit's master state says "out" with the stylus in the
    /// inkwell (docs/openhaptics.md).
    pub inkwell_inverted: bool,
}

impl OhConfig {
    /// Check the values; the error names the key.
    pub fn validate(&self) -> Result<(), OhError> {
        DeviceFrame::new(self.axes, Vec3::from(self.origin_offset_m)).ok_or_else(|| {
            OhError::Config(format!(
                "axes {:?} are not a rotation: use each device axis once, keeping a right-handed frame",
                self.axes
            ))
        })?;
        if !self.origin_offset_m.iter().all(|v| v.is_finite()) {
            return Err(OhError::Config(format!(
                "origin_offset_m must be finite metres, is {:?}",
                self.origin_offset_m
            )));
        }
        for (what, v, max) in [
            ("watchdog_s", self.watchdog_s, 10.0),
            ("peak_duration_s", self.peak_duration_s, 600.0),
            ("handshake_timeout_s", self.handshake_timeout_s, 600.0),
            ("calibration_timeout_s", self.calibration_timeout_s, 3600.0),
        ] {
            if !(v.is_finite() && (0.0..=max).contains(&v)) {
                return Err(OhError::Config(format!(
                    "{what} must be a number of seconds in [0, {max}], is {v:e}"
                )));
            }
        }
        if self.watchdog_s <= 0.0 {
            return Err(OhError::Config("watchdog_s must be positive".to_owned()));
        }
        Ok(())
    }
}

impl Default for OhConfig {
    fn default() -> Self {
        Self {
            library_path: None,
            axes: AxisMap::default(),
            origin_offset_m: [0.0; 3],
            watchdog_s: 0.020,
            peak_duration_s: 2.0,
            handshake_timeout_s: 1.0,
            calibration_timeout_s: 0.0,
            encoder_reset: false,
            inkwell_inverted: false,
        }
    }
}

#[derive(Debug)]
struct Live {
    id: u64,
    handle: Hhd,
    servo: Arc<Servo>,
    calibration_styles: HdEnum,
}

/// What `hdInitDevice` and the identification queries told. A parameter the device does not
/// report (an older unit, a driver that lacks it) is `None`, with a warning.
#[derive(Debug, Clone, Default)]
struct Identity {
    model: String,
    serial: Option<String>,
    peak_n: Option<f64>,
    continuous_n: Option<f64>,
    rate_hz: Option<f64>,
    calibration_styles: HdEnum,
    input_dof: Option<u32>,
    output_dof: Option<u32>,
    workspace_mm: Option<[f64; 6]>,
    max_stiffness_n_per_mm: Option<f64>,
    max_damping_ns_per_mm: Option<f64>,
    motor_temperature: Option<Vec<f64>>,
    /// `hdCheckCalibration` right after opening (and the encoder reset, when configured).
    calibration_at_open: HdEnum,
    encoder_reset_done: bool,
    warnings: Vec<String>,
}

/// What an opened OpenHaptics device reported about itself: what `reprise devices` prints.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DeviceReport {
    /// The configured name (empty: the default device).
    pub name: String,
    /// The library it was opened through.
    pub library: PathBuf,
    /// `HD_DEVICE_MODEL_TYPE`.
    pub model: String,
    /// `HD_DEVICE_SERIAL_NUMBER` (empty when the device does not report it).
    pub serial: String,
    /// `HD_INPUT_DOF` (0 when not reported).
    pub input_dof: u32,
    /// `HD_OUTPUT_DOF` (0 when not reported).
    pub output_dof: u32,
    /// The calibration styles `HD_CALIBRATION_STYLE` lists: "encoder-reset", "auto", "inkwell".
    pub calibration_styles: Vec<&'static str>,
    /// `hdCheckCalibration` when opened: "ok", "needs-update", "needs-manual-input".
    pub calibration_state: &'static str,
    /// Whether the encoders were reset when opening (`encoder_reset`).
    pub encoder_reset_done: bool,
    /// What the backend uses (the device's figures where it reports them, the published ones
    /// where it does not), HAL frame and units.
    pub info: DeviceInfo,
    /// `HD_MOTOR_TEMPERATURE` per motor when opened, 0 ambient to 1 overheated (empty: not
    /// reported).
    pub motor_temperature: Vec<f64>,
    /// The fraction of the thermal budget in use when opened (carried over from a previous
    /// session of this process, or the reported temperature).
    pub thermal_used: f64,
    /// Parameters the device did not report, and what was used instead.
    pub warnings: Vec<String>,
}

fn style_names(styles: HdEnum) -> Vec<&'static str> {
    [
        (HD_CALIBRATION_ENCODER_RESET, "encoder-reset"),
        (HD_CALIBRATION_AUTO, "auto"),
        (HD_CALIBRATION_INKWELL, "inkwell"),
    ]
    .into_iter()
    .filter(|(s, _)| styles & s != 0)
    .map(|(_, n)| n)
    .collect()
}

fn calibration_name(c: HdEnum) -> &'static str {
    match c {
        HD_CALIBRATION_OK => "ok",
        HD_CALIBRATION_NEEDS_UPDATE => "needs-update",
        HD_CALIBRATION_NEEDS_MANUAL_INPUT => "needs-manual-input",
        _ => "unknown",
    }
}

/// Read one identification parameter: `None` (and a warning naming what is used instead) when
/// the call raises an HD error or gives a value `valid` refuses.
fn optional<T>(
    api: &HdApi,
    warnings: &mut Vec<String>,
    what: &str,
    instead: &str,
    read: impl FnOnce(&HdApi) -> T,
    valid: impl FnOnce(&T) -> bool,
) -> Option<T> {
    let _ = api.drain_errors();
    let v = read(api);
    match api.drain_errors() {
        Some(e) => {
            warnings.push(format!(
                "{what}: not reported ({}); using {instead}",
                super::errors::name_of(e.error_code)
            ));
            None
        }
        None if !valid(&v) => {
            warnings.push(format!(
                "{what}: reported value is not usable; using {instead}"
            ));
            None
        }
        None => Some(v),
    }
}

struct Core {
    name: String,
    role: Role,
    config: OhConfig,
    frame: DeviceFrame,
    time: SharedTime,
    ctx: Arc<HdContext>,
    info: DeviceInfo,
    /// The lifecycle (the HAL's rules); a fault the callback latches lives in the servo and
    /// overrides it in `status`.
    life: Lifecycle,
    live: Option<Live>,
    last: [u64; STATE_WORDS],
    identity: Option<Identity>,
}

/// The thermal budget's heat of each device when it was last closed in this process, and when:
/// the next open of that device (same library, same name) starts from it, cooled at the
/// continuous rate for the time in between, instead of cold.
static CARRIED_HEAT: std::sync::Mutex<Vec<(PathBuf, String, f64, Instant)>> =
    std::sync::Mutex::new(Vec::new());

fn carried_heat(library: &std::path::Path, name: &str) -> Option<(f64, f64)> {
    let table = CARRIED_HEAT
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    table
        .iter()
        .find(|(l, n, _, _)| l == library && n == name)
        .map(|(_, _, h, at)| (*h, at.elapsed().as_secs_f64()))
}

fn carry_heat(library: &std::path::Path, name: &str, heat_n2s: f64) {
    let mut table = CARRIED_HEAT
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    table.retain(|(l, n, _, _)| !(l == library && n == name));
    table.push((
        library.to_path_buf(),
        name.to_owned(),
        heat_n2s,
        Instant::now(),
    ));
}

const NOT_OPEN: DeviceError = DeviceError::new(ErrorKind::InvalidState, "the device is not open");
const NOT_ENABLED: DeviceError =
    DeviceError::new(ErrorKind::NotEnabled, "the device is not enabled");

fn duration(s: f64) -> Duration {
    Duration::try_from_secs_f64(s.max(0.0)).unwrap_or(Duration::from_secs(1))
}

fn template(role: Role, name: &str) -> DeviceInfo {
    match role {
        Role::Master => DeviceInfo::phantom_omni(name, "openhaptics"),
        Role::Slave => DeviceInfo::phantom_premium_15a(name, "openhaptics"),
    }
}

impl Core {
    fn new(name: &str, role: Role, config: &OhConfig, time: SharedTime) -> Result<Self, OhError> {
        config.validate()?;
        let frame = DeviceFrame::new(config.axes, Vec3::from(config.origin_offset_m))
            .ok_or_else(|| OhError::Config(format!("axes {:?} are not a rotation", config.axes)))?;
        let ctx = context(config.library_path.as_deref())?;
        Ok(Self {
            name: name.to_owned(),
            role,
            config: config.clone(),
            frame,
            time,
            ctx,
            info: template(role, name),
            life: Lifecycle::new(),
            live: None,
            last: [0; STATE_WORDS],
            identity: None,
        })
    }

    fn identify(
        api: &HdApi,
        name: &str,
        role: Role,
        encoder_reset: bool,
    ) -> Result<(Hhd, Identity), OhError> {
        let _ = api.drain_errors();
        let h = api.init_device(name);
        let err = api.drain_errors();
        if h == HD_INVALID_HANDLE || err.is_some() {
            let e = err.unwrap_or(HdErrorInfo {
                error_code: HD_COMM_CONFIG_ERROR,
                internal_error_code: 0,
                hhd: h,
            });
            if h != HD_INVALID_HANDLE {
                api.disable_device(h);
            }
            return Err(OhError::Hd {
                call: "hdInitDevice",
                device: name.to_owned(),
                code: e.error_code,
                internal: e.internal_error_code,
            });
        }
        api.make_current_device(h);
        api.disable(HD_FORCE_OUTPUT);
        let fail = |call: &'static str, e: HdErrorInfo| {
            api.disable_device(h);
            OhError::Hd {
                call,
                device: name.to_owned(),
                code: e.error_code,
                internal: e.internal_error_code,
            }
        };
        if let Some(e) = api.drain_errors() {
            return Err(fail("hdDisable(HD_FORCE_OUTPUT)", e));
        }
        let t = template(role, name);
        let mut w = Vec::new();
        let positive = |v: &f64| v.is_finite() && *v > 0.0;
        let model = optional(
            api,
            &mut w,
            "HD_DEVICE_MODEL_TYPE",
            "the role's model",
            |a| a.get_string(HD_DEVICE_MODEL_TYPE),
            |_| true,
        )
        .unwrap_or_default();
        let serial = optional(
            api,
            &mut w,
            "HD_DEVICE_SERIAL_NUMBER",
            "no serial number",
            |a| a.get_string(HD_DEVICE_SERIAL_NUMBER),
            |_| true,
        );
        let peak_n = optional(
            api,
            &mut w,
            "HD_NOMINAL_MAX_FORCE",
            &format!("the published {} N", t.peak_force_n),
            |a| a.get_doubles(NOMINAL_MAX_FORCE)[0],
            positive,
        );
        let continuous_n = optional(
            api,
            &mut w,
            "HD_NOMINAL_MAX_CONTINUOUS_FORCE",
            &format!("the published {} N", t.continuous_force_n),
            |a| a.get_doubles(NOMINAL_MAX_CONTINUOUS_FORCE)[0],
            positive,
        );
        let rate_hz = optional(
            api,
            &mut w,
            "HD_UPDATE_RATE",
            &format!("{} Hz", t.servo_rate_hz),
            |a| f64::from(a.get_integer(HD_UPDATE_RATE)),
            positive,
        );
        let input_dof = optional(
            api,
            &mut w,
            "HD_INPUT_DOF",
            "the role's figure",
            |a| a.get_integer(HD_INPUT_DOF),
            |d| (3..=7).contains(d),
        )
        .map(|d| d.unsigned_abs());
        let output_dof = optional(
            api,
            &mut w,
            "HD_OUTPUT_DOF",
            "3",
            |a| a.get_integer(HD_OUTPUT_DOF),
            |d| (3..=6).contains(d),
        )
        .map(|d| d.unsigned_abs());
        let workspace_mm = optional(
            api,
            &mut w,
            "HD_USABLE_WORKSPACE_DIMENSIONS",
            "the published workspace",
            |a| a.get_doubles(USABLE_WORKSPACE_DIMENSIONS),
            |b| (0..3).all(|i| b[i].is_finite() && b[i + 3].is_finite() && b[i] < b[i + 3]),
        );
        let max_stiffness_n_per_mm = optional(
            api,
            &mut w,
            "HD_NOMINAL_MAX_STIFFNESS",
            &format!("the published {} N/m", t.max_stiffness_n_per_m),
            |a| a.get_doubles(NOMINAL_MAX_STIFFNESS)[0],
            positive,
        );
        let max_damping_ns_per_mm = optional(
            api,
            &mut w,
            "HD_NOMINAL_MAX_DAMPING",
            &format!("the published {} N·s/m", t.max_damping_ns_per_m),
            |a| a.get_doubles(NOMINAL_MAX_DAMPING)[0],
            positive,
        );
        let motors = output_dof.unwrap_or(3) as usize;
        let motor_temperature = optional(
            api,
            &mut w,
            "HD_MOTOR_TEMPERATURE",
            "the thermal model alone",
            |a| a.get_doubles(MOTOR_TEMPERATURE),
            |v| v.iter().take(motors).all(|t| t.is_finite()),
        )
        .map(|v| v.iter().take(motors).copied().collect::<Vec<_>>());
        let calibration_styles = optional(
            api,
            &mut w,
            "HD_CALIBRATION_STYLE",
            "no calibration",
            |a| a.get_integer(HD_CALIBRATION_STYLE),
            |_| true,
        )
        .map_or(0, |s| s as HdEnum);
        // The encoder reset: before the servo loop runs, with the arm at its reset pose (the
        // caller has prompted for it), as the SDK's calibration example does.
        let mut encoder_reset_done = false;
        if encoder_reset && calibration_styles & HD_CALIBRATION_ENCODER_RESET != 0 {
            let _ = api.drain_errors();
            api.update_calibration(HD_CALIBRATION_ENCODER_RESET);
            if let Some(e) = api.drain_errors() {
                return Err(fail("hdUpdateCalibration(HD_CALIBRATION_ENCODER_RESET)", e));
            }
            encoder_reset_done = true;
        }
        let _ = api.drain_errors();
        let calibration_at_open = api.check_calibration();
        if let Some(e) = api.drain_errors() {
            return Err(fail("hdCheckCalibration", e));
        }
        Ok((
            h,
            Identity {
                model,
                serial,
                peak_n,
                continuous_n,
                rate_hz,
                calibration_styles,
                input_dof,
                output_dof,
                workspace_mm,
                max_stiffness_n_per_mm,
                max_damping_ns_per_mm,
                motor_temperature,
                calibration_at_open,
                encoder_reset_done,
                warnings: w,
            },
        ))
    }

    /// The HAL description from the template of the role and what the device reports.
    fn describe(&self, id: &Identity) -> DeviceInfo {
        let mut info = template(self.role, &self.name);
        let m = id.model.to_ascii_lowercase();
        info.model = if m.contains("omni") || m.contains("touch") {
            DeviceModel::PhantomOmni
        } else if m.contains("premium") {
            DeviceModel::PhantomPremium15A
        } else if m.is_empty() {
            info.model
        } else {
            DeviceModel::Other
        };
        info.serial = id.serial.clone().unwrap_or_default();
        if let Some(p) = id.peak_n {
            info.peak_force_n = p;
        }
        if let Some(c) = id.continuous_n {
            info.continuous_force_n = c;
        }
        info.continuous_force_n = info.continuous_force_n.min(info.peak_force_n);
        if let Some(r) = id.rate_hz {
            info.servo_rate_hz = r;
        }
        // N/mm and N·s/mm to N/m and N·s/m.
        if let Some(k) = id.max_stiffness_n_per_mm {
            info.max_stiffness_n_per_m = k * 1e3;
        }
        if let Some(d) = id.max_damping_ns_per_mm {
            info.max_damping_ns_per_m = d * 1e3;
        }
        if let Some(dof) = id.input_dof {
            // The 6-DOF variants sense the gimbal's orientation too.
            info.has_gimbal = dof >= 6;
        }
        // The workspace box, in the configured frame.
        let (a, b) = match id.workspace_mm {
            Some(w) => (
                self.frame.position_m(&[w[0], w[1], w[2]]),
                self.frame.position_m(&[w[3], w[4], w[5]]),
            ),
            None => (
                self.frame.rotation * info.workspace_min_m + self.frame.origin_m,
                self.frame.rotation * info.workspace_max_m + self.frame.origin_m,
            ),
        };
        info.workspace_min_m = a.inf(&b);
        info.workspace_max_m = a.sup(&b);
        info
    }

    /// What the device reported when it was opened (`None` before the first open).
    fn report(&self) -> Option<DeviceReport> {
        let id = self.identity.as_ref()?;
        Some(DeviceReport {
            name: self.name.clone(),
            library: self.ctx.path().to_path_buf(),
            model: id.model.clone(),
            serial: id.serial.clone().unwrap_or_default(),
            input_dof: id.input_dof.unwrap_or(0),
            output_dof: id.output_dof.unwrap_or(0),
            calibration_styles: style_names(id.calibration_styles),
            calibration_state: calibration_name(id.calibration_at_open),
            encoder_reset_done: id.encoder_reset_done,
            info: self.info.clone(),
            motor_temperature: id.motor_temperature.clone().unwrap_or_default(),
            thermal_used: self.live.as_ref().map_or(0.0, |l| {
                Sample::decode(&l.servo.state.read(64).map_or(self.last, |(w, _)| w)).thermal_used
            }),
            warnings: id.warnings.clone(),
        })
    }

    /// The budget to start from: the limits of `info`, warmed by the heat carried over from the
    /// last close (cooled since at the continuous rate) and by the reported motor temperature.
    fn thermal_start(&self, info: &DeviceInfo, id: &Identity) -> ThermalBudget {
        let mut b = ThermalBudget::new(
            info.peak_force_n,
            info.continuous_force_n,
            self.config.peak_duration_s,
        );
        if let Some((heat, elapsed_s)) = carried_heat(self.ctx.path(), &self.name) {
            b.set_heat_n2s(heat);
            b.heat(0.0, elapsed_s);
        }
        if let Some(t) = &id.motor_temperature {
            b.warm_to(t.iter().fold(0.0, |a: f64, &x| a.max(x)));
        }
        b
    }

    fn open(&mut self) -> Result<(), OhError> {
        if self.live.is_some() {
            return Ok(());
        }
        let name = self.name.clone();
        let (role, frame, time) = (self.role, self.frame, self.time.clone());
        let inkwell_inverted = self.config.inkwell_inverted;
        let encoder_reset = self.config.encoder_reset;
        let ctx = self.ctx.clone();
        let mut info = None;
        let opened = ctx.add_device(
            &name,
            |api| Self::identify(api, &name, role, encoder_reset),
            |h, id| {
                let i = self.describe(id);
                let cfg = ServoConfig {
                    handle: h,
                    role,
                    frame,
                    thermal: self.thermal_start(&i, id),
                    servo_period_s: i.servo_period_s(),
                    inkwell_inverted,
                    motors: id
                        .motor_temperature
                        .as_ref()
                        .map_or(0, |_| id.output_dof.unwrap_or(3) as usize),
                };
                info = Some(i);
                Servo::new(ctx.api().clone(), cfg, time)
            },
            duration(self.config.handshake_timeout_s),
        )?;
        if let Some(i) = info {
            self.info = i;
        }
        self.identity = Some(opened.extra.clone());
        self.live = Some(Live {
            id: opened.id,
            handle: opened.servo.cfg.handle,
            calibration_styles: opened.extra.calibration_styles,
            servo: opened.servo,
        });
        self.life.open()?;
        Ok(())
    }

    fn live(&self) -> Result<&Live, OhError> {
        self.live.as_ref().ok_or(OhError::Device(NOT_OPEN))
    }

    /// The latched fault, or a watchdog trip (which this call latches).
    fn check_fault(&self, live: &Live) -> Result<(), OhError> {
        if let Some((kind, code)) = decode_fault(live.servo.fault.load(Ordering::Acquire)) {
            return Err(OhError::Fault { kind, code });
        }
        let now = live.servo.now_ns();
        let last = Sample::decode(&self.last)
            .time_ns
            .max(live.servo.grace_until_ns.load(Ordering::Acquire));
        let (state_time, _) = live
            .servo
            .state
            .read(64)
            .map_or((0, 0), |(w, v)| (Sample::decode(&w).time_ns, v));
        let freshest = state_time.max(last);
        let watchdog_ns = (self.config.watchdog_s * 1e9) as u64;
        if now > freshest && now - freshest > watchdog_ns {
            let word = encode_fault(ErrorKind::Timing, HD_SUCCESS);
            let _ = live
                .servo
                .fault
                .compare_exchange(0, word, Ordering::AcqRel, Ordering::Acquire);
            let (kind, code) = decode_fault(live.servo.fault.load(Ordering::Acquire))
                .unwrap_or((ErrorKind::Timing, 0));
            return Err(OhError::Fault { kind, code });
        }
        Ok(())
    }

    fn status(&self) -> DeviceStatus {
        let Some(live) = &self.live else {
            return DeviceStatus::Closed;
        };
        if let Err(OhError::Fault { kind, .. }) = self.check_fault(live) {
            return DeviceStatus::Fault(kind);
        }
        self.life.status()
    }

    /// Wait for `done` up to the handshake timeout.
    fn wait(&self, mut done: impl FnMut() -> bool) -> bool {
        let deadline = Instant::now() + duration(self.config.handshake_timeout_s);
        loop {
            if done() {
                return true;
            }
            if Instant::now() > deadline {
                return false;
            }
            std::thread::sleep(Duration::from_micros(500));
        }
    }

    fn calibrate(&mut self) -> Result<(), OhError> {
        let live = self.live()?;
        if self.life.status() != DeviceStatus::Opened {
            return Ok(());
        }
        self.check_fault(live)?;
        let styles = live.calibration_styles;
        // The encoder reset ran in `open` (or was not asked for): only check here.
        // The order of the OpenHaptics calibration example: auto beats inkwell beats encoder reset.
        let style = [
            HD_CALIBRATION_AUTO,
            HD_CALIBRATION_INKWELL,
            HD_CALIBRATION_ENCODER_RESET,
        ]
        .into_iter()
        .find(|s| styles & s != 0)
        .unwrap_or(0);
        let op = if style == HD_CALIBRATION_ENCODER_RESET || style == 0 {
            CALIB_CHECK
        } else {
            CALIB_UPDATE
        };
        let servo = live.servo.clone();
        let deadline = Instant::now() + duration(self.config.calibration_timeout_s);
        loop {
            let req = servo.post_calibration(op, style);
            let mut answer = None;
            if !self.wait(|| {
                answer = servo.calibration_answer(req);
                answer.is_some()
            }) {
                self.check_fault(self.live()?)?;
                return Err(OhError::Fault {
                    kind: ErrorKind::Timing,
                    code: HD_SUCCESS,
                });
            }
            if answer == Some(HD_CALIBRATION_OK) {
                self.life.calibrate()?;
                return Ok(());
            }
            if Instant::now() >= deadline {
                let what = match (style, answer) {
                    (HD_CALIBRATION_INKWELL, _) => "put the stylus in the inkwell and calibrate again",
                    (HD_CALIBRATION_ENCODER_RESET, _) => {
                        "close it, hold the arm at its reset pose and open it again with `encoder_reset = true` (docs/openhaptics.md)"
                    }
                    (HD_CALIBRATION_AUTO, _) => "move the stylus or arm through its whole workspace and calibrate again",
                    _ => "the device reports it needs calibration but supports no calibration style",
                };
                return Err(OhError::NotCalibrated {
                    device: self.name.clone(),
                    what,
                });
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    fn enable(&mut self) -> Result<(), OhError> {
        let live = self.live()?;
        match self.life.status() {
            DeviceStatus::Opened => {
                return Err(OhError::Device(DeviceError::new(
                    ErrorKind::InvalidState,
                    "calibrate the device before enabling it",
                )))
            }
            DeviceStatus::Enabled => return self.check_fault(live),
            _ => {}
        }
        self.check_fault(live)?;
        let servo = live.servo.clone();
        servo.command.write(&Command::default().encode());
        servo.want_forces.store(true, Ordering::Release);
        if !self.wait(|| servo.forces_on.load(Ordering::Acquire)) {
            servo.want_forces.store(false, Ordering::Release);
            self.check_fault(self.live()?)?;
            return Err(OhError::Fault {
                kind: ErrorKind::Timing,
                code: HD_SUCCESS,
            });
        }
        self.life.enable()?;
        Ok(())
    }

    fn disable(&mut self) -> Result<(), OhError> {
        let Some(live) = &self.live else {
            return Ok(());
        };
        let servo = live.servo.clone();
        servo.command.write(&Command::default().encode());
        servo.want_forces.store(false, Ordering::Release);
        // Disabling clears a latched fault; a persisting cause (a stalled callback) trips again.
        let stalled = matches!(
            decode_fault(servo.fault.swap(0, Ordering::AcqRel)),
            Some((ErrorKind::Timing, HD_SUCCESS))
        );
        self.last = [0; STATE_WORDS];
        servo.grace_until_ns.store(
            servo
                .now_ns()
                .saturating_add((self.config.watchdog_s * 1e9) as u64),
            Ordering::Release,
        );
        if !stalled {
            // A live callback turns the motors off within a tick; a stalled one cannot, and its
            // first tick back sees `want_forces` off.
            let _ = self.wait(|| !servo.forces_on.load(Ordering::Acquire));
        }
        self.life.disable();
        Ok(())
    }

    fn close(&mut self) -> Result<(), OhError> {
        self.disable()?;
        if let Some(live) = self.live.take() {
            carry_heat(self.ctx.path(), &self.name, live.servo.heat_n2s());
            self.ctx.remove_device(
                live.id,
                live.handle,
                duration(self.config.handshake_timeout_s),
            );
        }
        self.life.close();
        Ok(())
    }

    /// The freshest state sample (after fault and watchdog checks).
    fn sample(&mut self) -> Result<Sample, OhError> {
        let live = self.live.as_ref().ok_or(OhError::Device(NOT_OPEN))?;
        if let Some((w, _)) = live.servo.state.read(64) {
            self.last = w;
        }
        let live = self.live.as_ref().ok_or(OhError::Device(NOT_OPEN))?;
        self.check_fault(live)?;
        Ok(Sample::decode(&self.last))
    }

    /// Hand a validated command to the callback.
    fn send(&mut self, cmd: &Command) -> Result<(), OhError> {
        let Some(live) = &self.live else {
            return Err(OhError::Device(NOT_ENABLED));
        };
        self.check_fault(live)?;
        if let Some(e) = self.life.command_refusal() {
            return Err(OhError::Device(e));
        }
        live.servo.command.write(&cmd.encode());
        Ok(())
    }
}

impl std::fmt::Debug for Core {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Core")
            .field("name", &self.name)
            .field("role", &self.role)
            .field("life", &self.life)
            .field("live", &self.live)
            .field("library", &self.ctx.path())
            .finish_non_exhaustive()
    }
}

impl Drop for Core {
    fn drop(&mut self) {
        let _ = self.close();
    }
}

macro_rules! device_impl {
    ($t:ty) => {
        impl $t {
            /// The configured device name (as in Touch Setup / PHANToM Configuration; empty for
            /// the default device).
            pub fn name(&self) -> &str {
                &self.core.name
            }

            /// The HD library this device was loaded from.
            pub fn library_path(&self) -> &std::path::Path {
                self.core.ctx.path()
            }

            /// Whether the process's HD scheduler runs now.
            pub fn scheduler_running(&self) -> bool {
                self.core.ctx.scheduler_running()
            }

            /// What the device reported when it was last opened (`None` before): model, serial,
            /// DOF, calibration, limits, temperatures, and the parameters it lacked.
            pub fn report(&self) -> Option<DeviceReport> {
                self.core.report()
            }

            /// Servo ticks run so far and HD errors latched (0: none), for a bring-up check.
            pub fn servo_ticks(&self) -> Option<u64> {
                self.core
                    .live
                    .as_ref()
                    .map(|l| l.servo.ticks.load(Ordering::Acquire))
            }

            /// The latched fault, as the HAL kind and the HD error code, if any.
            pub fn latched_fault(&self) -> Option<(ErrorKind, HdErrorCode)> {
                self.core
                    .live
                    .as_ref()
                    .and_then(|l| decode_fault(l.servo.fault.load(Ordering::Acquire)))
            }
        }

        impl Device for $t {
            type Error = OhError;
            fn info(&self) -> &DeviceInfo {
                &self.core.info
            }
            fn status(&self) -> DeviceStatus {
                self.core.status()
            }
            fn open(&mut self) -> Result<(), OhError> {
                self.core.open()
            }
            fn calibrate(&mut self) -> Result<(), OhError> {
                self.core.calibrate()
            }
            fn enable(&mut self) -> Result<(), OhError> {
                self.core.enable()
            }
            fn disable(&mut self) -> Result<(), OhError> {
                self.core.disable()
            }
            fn close(&mut self) -> Result<(), OhError> {
                self.core.close()
            }
        }
    };
}

/// A PHANToM Omni (or any HD device used as the master), driven through OpenHaptics.
#[derive(Debug)]
pub struct OpenHapticsMaster {
    core: Core,
}

/// A PHANToM Premium 1.5A (or any HD device used as the slave), driven through OpenHaptics. The
/// impedance command is closed inside the servo callback. The Premium has no force sensor:
/// `contact_force_n` is the estimate [`crate::types::contact_estimate_n`] from the force the
/// impedance law rendered in the same tick; joint velocities are differences of
/// `HD_CURRENT_JOINT_ANGLES` over the servo period.
#[derive(Debug)]
pub struct OpenHapticsSlave {
    core: Core,
}

device_impl!(OpenHapticsMaster);
device_impl!(OpenHapticsSlave);

impl OpenHapticsMaster {
    /// The master called `name` (empty: the default device), not opened yet. Loads the HD library
    /// (an [`ErrorKind::Unavailable`] error names the paths tried when it is missing). States are
    /// stamped with a monotonic clock started now.
    pub fn new(name: &str, config: &OhConfig) -> Result<Self, OhError> {
        Self::with_time(name, config, MonotonicTime::new().shared())
    }

    /// As [`OpenHapticsMaster::new`], stamping states with `time`.
    pub fn with_time(name: &str, config: &OhConfig, time: SharedTime) -> Result<Self, OhError> {
        Ok(Self {
            core: Core::new(name, Role::Master, config, time)?,
        })
    }

    /// The master called `name`, opened (connected, scheduler running, forces off): call
    /// `calibrate` and `enable` (or `start`) next.
    pub fn open_named(name: &str, config: &OhConfig) -> Result<Self, OhError> {
        let mut m = Self::new(name, config)?;
        m.open()?;
        Ok(m)
    }
}

impl OpenHapticsSlave {
    /// The slave called `name` (empty: the default device), not opened yet; see
    /// [`OpenHapticsMaster::new`].
    pub fn new(name: &str, config: &OhConfig) -> Result<Self, OhError> {
        Self::with_time(name, config, MonotonicTime::new().shared())
    }

    /// As [`OpenHapticsSlave::new`], stamping states with `time`.
    pub fn with_time(name: &str, config: &OhConfig, time: SharedTime) -> Result<Self, OhError> {
        Ok(Self {
            core: Core::new(name, Role::Slave, config, time)?,
        })
    }

    /// The slave called `name`, opened; see [`OpenHapticsMaster::open_named`].
    pub fn open_named(name: &str, config: &OhConfig) -> Result<Self, OhError> {
        let mut s = Self::new(name, config)?;
        s.open()?;
        Ok(s)
    }
}

fn stamp(s: &Sample) -> Stamp {
    Stamp {
        device_time_ns: s.time_ns,
        seq: s.seq,
    }
}

impl Master for OpenHapticsMaster {
    fn read(&mut self) -> Result<MasterState, OhError> {
        let s = self.core.sample()?;
        let [i, j, k, w] = s.quaternion;
        let q = nalgebra::Quaternion::new(w, i, j, k);
        Ok(MasterState {
            stamp: stamp(&s),
            position_m: Vec3::from(s.position_m),
            velocity_mps: Vec3::from(s.velocity_mps),
            orientation: nalgebra::UnitQuaternion::from_quaternion(q),
            buttons: Buttons(s.buttons),
            in_inkwell: s.in_inkwell,
            force_n: Vec3::from(s.force_n),
        })
    }

    fn command(&mut self, cmd: &MasterCommand) -> Result<(), OhError> {
        if !self.core.life.is_enabled() {
            return self.core.send(&Command::default());
        }
        cmd.validate(&self.core.info)?;
        self.core.send(&Command {
            active: true,
            feedforward_n: [cmd.force_n.x, cmd.force_n.y, cmd.force_n.z],
            ..Command::default()
        })
    }
}

impl Slave for OpenHapticsSlave {
    fn read(&mut self) -> Result<SlaveState, OhError> {
        let s = self.core.sample()?;
        Ok(SlaveState {
            stamp: stamp(&s),
            position_m: Vec3::from(s.position_m),
            velocity_mps: Vec3::from(s.velocity_mps),
            joint_rad: s.joint_rad,
            joint_velocity_radps: s.joint_velocity_radps,
            contact_force_n: crate::types::contact_estimate_n(&Vec3::from(s.force_n)),
            applied_force_n: Vec3::from(s.force_n),
            saturated: s.saturated,
        })
    }

    fn command(&mut self, cmd: &SlaveCommand) -> Result<(), OhError> {
        if !self.core.life.is_enabled() {
            return self.core.send(&Command::default());
        }
        cmd.validate(&self.core.info)?;
        let c = match cmd {
            SlaveCommand::Idle => Command::default(),
            SlaveCommand::Impedance(c) => Command {
                active: true,
                position_m: [c.position_m.x, c.position_m.y, c.position_m.z],
                velocity_mps: [c.velocity_mps.x, c.velocity_mps.y, c.velocity_mps.z],
                stiffness_n_per_m: [
                    c.stiffness_n_per_m.x,
                    c.stiffness_n_per_m.y,
                    c.stiffness_n_per_m.z,
                ],
                damping_ns_per_m: [
                    c.damping_ns_per_m.x,
                    c.damping_ns_per_m.y,
                    c.damping_ns_per_m.z,
                ],
                feedforward_n: [c.feedforward_n.x, c.feedforward_n.y, c.feedforward_n.z],
            },
        };
        self.core.send(&c)
    }
}
