//! The two devices: [`OpenHapticsMaster`] (PHANToM Omni) and [`OpenHapticsSlave`] (PHANToM
//! Premium 1.5A), on one shared core that owns the lifecycle.

use super::context::{context, HdContext};
use super::convert::{AxisMap, DeviceFrame};
use super::errors::{decode_fault, encode_fault, OhError};
use super::ffi::*;
use super::servo::{
    Command, Role, Sample, Servo, ServoConfig, CALIB_CHECK, CALIB_UPDATE, STATE_WORDS,
};
use super::thermal::ThermalBudget;
use crate::device::{Device, Master, Slave};
use crate::error::{DeviceError, ErrorKind};
use crate::lifecycle::Lifecycle;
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
/// the struct reads from a configuration file section (`serde`, missing fields default).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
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
    /// How long the device may render its peak force from cold before the thermal budget cuts it
    /// to the continuous force, s.
    pub peak_duration_s: f64,
    /// How long to wait for the servo callback to answer a request (first tick, force on/off,
    /// calibration step), s.
    pub handshake_timeout_s: f64,
    /// How long `calibrate` waits for the operator (stylus into the inkwell, arm moved through the
    /// workspace), s; 0 checks once.
    pub calibration_timeout_s: f64,
    /// For devices calibrated by encoder reset (Premium 1.5A): reset the encoders in `calibrate`.
    /// Only set this when the arm is held at its reset position while calibrating.
    pub encoder_reset: bool,
    /// Read the inkwell switch inverted (some units report 0 with the stylus in the inkwell).
    pub inkwell_inverted: bool,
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

/// What `hdInitDevice` and the identification queries told.
#[derive(Debug, Clone)]
struct Identity {
    model: String,
    serial: String,
    peak_n: f64,
    continuous_n: f64,
    rate_hz: f64,
    calibration_styles: HdEnum,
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
        let frame = DeviceFrame::new(config.axes, Vec3::from(config.origin_offset_m)).ok_or_else(|| {
            OhError::Config(format!(
                "axes {:?} are not a rotation: use each device axis once, keeping a right-handed frame",
                config.axes
            ))
        })?;
        for (what, v) in [
            ("watchdog_s", config.watchdog_s),
            ("peak_duration_s", config.peak_duration_s),
            ("handshake_timeout_s", config.handshake_timeout_s),
            ("calibration_timeout_s", config.calibration_timeout_s),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(OhError::Config(format!(
                    "{what} must be a finite, non-negative number of seconds, is {v}"
                )));
            }
        }
        if config.watchdog_s <= 0.0 {
            return Err(OhError::Config("watchdog_s must be positive".to_owned()));
        }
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
        })
    }

    fn identify(api: &HdApi, name: &str) -> Result<(Hhd, Identity), OhError> {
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
        let id = Identity {
            model: api.get_string(HD_DEVICE_MODEL_TYPE),
            serial: api.get_string(HD_DEVICE_SERIAL_NUMBER),
            peak_n: api.get_doubles(NOMINAL_MAX_FORCE)[0],
            continuous_n: api.get_doubles(NOMINAL_MAX_CONTINUOUS_FORCE)[0],
            rate_hz: f64::from(api.get_integer(HD_UPDATE_RATE)),
            calibration_styles: api.get_integer(HD_CALIBRATION_STYLE) as HdEnum,
        };
        if let Some(e) = api.drain_errors() {
            api.disable_device(h);
            return Err(OhError::Hd {
                call: "hdGetDoublev (device limits)",
                device: name.to_owned(),
                code: e.error_code,
                internal: e.internal_error_code,
            });
        }
        Ok((h, id))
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
        info.serial = id.serial.clone();
        if id.peak_n.is_finite() && id.peak_n > 0.0 {
            info.peak_force_n = id.peak_n;
        }
        if id.continuous_n.is_finite() && id.continuous_n > 0.0 {
            info.continuous_force_n = id.continuous_n;
        }
        info.continuous_force_n = info.continuous_force_n.min(info.peak_force_n);
        if id.rate_hz.is_finite() && id.rate_hz > 0.0 {
            info.servo_rate_hz = id.rate_hz;
        }
        // The workspace box moves with the configured frame.
        let (a, b) = (
            self.frame.rotation * info.workspace_min_m,
            self.frame.rotation * info.workspace_max_m,
        );
        info.workspace_min_m = a.inf(&b) + self.frame.origin_m;
        info.workspace_max_m = a.sup(&b) + self.frame.origin_m;
        info
    }

    fn open(&mut self) -> Result<(), OhError> {
        if self.live.is_some() {
            return Ok(());
        }
        let name = self.name.clone();
        let (role, frame, time) = (self.role, self.frame, self.time.clone());
        let peak_duration_s = self.config.peak_duration_s;
        let inkwell_inverted = self.config.inkwell_inverted;
        let ctx = self.ctx.clone();
        let mut info = None;
        let opened = ctx.add_device(
            &name,
            |api| Self::identify(api, &name),
            |h, id| {
                let i = self.describe(id);
                let cfg = ServoConfig {
                    handle: h,
                    role,
                    frame,
                    thermal: ThermalBudget::new(
                        i.peak_force_n,
                        i.continuous_force_n,
                        peak_duration_s,
                    ),
                    servo_period_s: i.servo_period_s(),
                    inkwell_inverted,
                };
                info = Some(i);
                Servo::new(ctx.api().clone(), cfg, time)
            },
            duration(self.config.handshake_timeout_s),
        )?;
        if let Some(i) = info {
            self.info = i;
        }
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
        // The order of the OpenHaptics calibration example: auto beats inkwell beats encoder reset.
        let style = [
            HD_CALIBRATION_AUTO,
            HD_CALIBRATION_INKWELL,
            HD_CALIBRATION_ENCODER_RESET,
        ]
        .into_iter()
        .find(|s| styles & s != 0)
        .unwrap_or(0);
        let op = if (style == HD_CALIBRATION_ENCODER_RESET && !self.config.encoder_reset)
            || style == 0
        {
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
                        "hold the arm at its reset position and calibrate with `encoder_reset` set (docs/openhaptics.md)"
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
/// `contact_force_n` is always zero; joint velocities are differences of `HD_CURRENT_JOINT_ANGLES`
/// over the servo period.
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
            contact_force_n: Vec3::zeros(),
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
