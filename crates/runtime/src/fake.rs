//! Tiny deterministic stand-in devices for tests, doc examples and benchmarks of the loop: not a
//! simulator (that is `reprise-sim`) and not the HAL conformance suite.
//!
//! - [`FakeMaster`]: the stylus tip moves on a circle of radius 2 cm at 0.5 Hz in the `x`–`y`
//!   plane, as a function of the time source; no button is pressed.
//! - [`FakeSlave`]: every read is a new sample (`seq` + 1); the tip moves a fixed fraction
//!   (20 %) of the way to the last impedance setpoint per read, and stays put when idle.
//! - Both can fail every n-th read or command with a chosen [`ErrorKind`], to exercise the loop's
//!   error accounting. Neither allocates after construction.

use reprise_hal::lifecycle::Lifecycle;
use reprise_hal::{
    Device, DeviceError, DeviceInfo, DeviceStatus, ErrorKind, Master, MasterCommand, MasterState,
    SharedTime, Slave, SlaveCommand, SlaveState, Stamp, Vec3, VirtualTime,
};

/// Failure injection: every `every`-th call fails (0 = never).
#[derive(Debug, Clone, Copy, Default)]
pub struct FailEvery {
    /// Period of failures in calls (0: never fail).
    pub every: u64,
    /// The kind of the injected error.
    pub kind: Option<ErrorKind>,
    calls: u64,
}

impl FailEvery {
    /// Fail every `every`-th call with `kind`.
    pub fn new(every: u64, kind: ErrorKind) -> Self {
        Self {
            every,
            kind: Some(kind),
            calls: 0,
        }
    }
    fn check(&mut self) -> Result<(), DeviceError> {
        self.calls += 1;
        match self.kind {
            Some(kind) if self.every > 0 && self.calls.is_multiple_of(self.every) => {
                Err(DeviceError::new(kind, "injected failure"))
            }
            _ => Ok(()),
        }
    }
}

/// A master moving on a circle.
pub struct FakeMaster {
    info: DeviceInfo,
    life: Lifecycle,
    time: SharedTime,
    seq: u64,
    /// Injected read failures.
    pub fail_read: FailEvery,
    /// Injected command failures.
    pub fail_command: FailEvery,
    last_force_n: Vec3,
}

impl FakeMaster {
    /// A fake Omni stamped with `time`.
    pub fn new(time: SharedTime) -> Self {
        Self {
            info: DeviceInfo::phantom_omni("fake-master", "fake"),
            life: Lifecycle::new(),
            time,
            seq: 0,
            fail_read: FailEvery::default(),
            fail_command: FailEvery::default(),
            last_force_n: Vec3::zeros(),
        }
    }
}

/// A slave that creeps towards its setpoint.
pub struct FakeSlave {
    info: DeviceInfo,
    life: Lifecycle,
    time: SharedTime,
    seq: u64,
    position_m: Vec3,
    velocity_mps: Vec3,
    setpoint_m: Option<Vec3>,
    frozen: Option<SlaveState>,
    /// Injected read failures.
    pub fail_read: FailEvery,
    /// Injected command failures.
    pub fail_command: FailEvery,
}

impl FakeSlave {
    /// A fake Premium 1.5A stamped with `time`, at the origin.
    pub fn new(time: SharedTime) -> Self {
        Self {
            info: DeviceInfo::phantom_premium_15a("fake-slave", "fake"),
            life: Lifecycle::new(),
            time,
            seq: 0,
            position_m: Vec3::zeros(),
            velocity_mps: Vec3::zeros(),
            setpoint_m: None,
            frozen: None,
            fail_read: FailEvery::default(),
            fail_command: FailEvery::default(),
        }
    }
    /// Freeze (`true`): every read succeeds with the same sample — stamp, position — as the
    /// last one, as a hung device or server would; `false` thaws it.
    pub fn set_frozen(&mut self, frozen: bool) {
        self.frozen = frozen.then(|| {
            self.frozen.unwrap_or(SlaveState {
                stamp: Stamp {
                    device_time_ns: self.time.now_ns(),
                    seq: self.seq,
                },
                position_m: self.position_m,
                ..SlaveState::default()
            })
        });
    }
    /// Put the tip at `p` (test set-up).
    pub fn set_position(&mut self, p: Vec3) {
        self.position_m = p;
    }
    /// Force the lifecycle status, e.g. a fault (test set-up).
    pub fn set_status(&mut self, status: DeviceStatus) {
        self.life.force(status);
    }
}

/// A started fake master and slave sharing a fresh [`VirtualTime`] (which nothing advances
/// unless a [`crate::clock::VirtualClock`] is built on it; see [`fake_pair_on`]).
pub fn fake_pair() -> (FakeMaster, FakeSlave) {
    fake_pair_on(&VirtualTime::new())
}

/// A started fake master and slave stamped with `time`.
pub fn fake_pair_on(time: &VirtualTime) -> (FakeMaster, FakeSlave) {
    let mut m = FakeMaster::new(time.shared());
    let mut s = FakeSlave::new(time.shared());
    m.life.force(DeviceStatus::Enabled);
    s.life.force(DeviceStatus::Enabled);
    (m, s)
}

macro_rules! lifecycle {
    () => {
        fn info(&self) -> &DeviceInfo {
            &self.info
        }
        fn status(&self) -> DeviceStatus {
            self.life.status()
        }
        fn open(&mut self) -> Result<(), DeviceError> {
            self.life.open()
        }
        fn calibrate(&mut self) -> Result<(), DeviceError> {
            self.life.calibrate()
        }
        fn enable(&mut self) -> Result<(), DeviceError> {
            self.life.enable()
        }
        fn disable(&mut self) -> Result<(), DeviceError> {
            self.life.disable();
            Ok(())
        }
        fn close(&mut self) -> Result<(), DeviceError> {
            self.life.close();
            Ok(())
        }
    };
}

impl Device for FakeMaster {
    type Error = DeviceError;
    lifecycle!();
}

impl Device for FakeSlave {
    type Error = DeviceError;
    lifecycle!();
}

impl Master for FakeMaster {
    fn read(&mut self) -> Result<MasterState, DeviceError> {
        self.fail_read.check()?;
        if let Some(e) = self.life.read_refusal() {
            return Err(e);
        }
        self.seq += 1;
        let t_ns = self.time.now_ns();
        let w = std::f64::consts::PI; // 0.5 Hz
        let t = t_ns as f64 * 1e-9;
        let r = 0.02;
        Ok(MasterState {
            stamp: Stamp {
                device_time_ns: t_ns,
                seq: self.seq,
            },
            position_m: Vec3::new(r * (w * t).cos(), r * (w * t).sin(), 0.0),
            velocity_mps: Vec3::new(-r * w * (w * t).sin(), r * w * (w * t).cos(), 0.0),
            force_n: self.last_force_n,
            ..MasterState::default()
        })
    }

    fn command(&mut self, cmd: &MasterCommand) -> Result<(), DeviceError> {
        self.fail_command.check()?;
        if let Some(e) = self.life.command_refusal() {
            return Err(e);
        }
        cmd.validate(&self.info)?;
        self.last_force_n = cmd.force_n;
        Ok(())
    }
}

impl Slave for FakeSlave {
    fn read(&mut self) -> Result<SlaveState, DeviceError> {
        self.fail_read.check()?;
        if let Some(e) = self.life.read_refusal() {
            return Err(e);
        }
        if let Some(f) = self.frozen {
            return Ok(f);
        }
        self.seq += 1;
        if let Some(sp) = self.setpoint_m {
            let step = (sp - self.position_m) * 0.2;
            self.velocity_mps = step * self.info.servo_rate_hz;
            self.position_m += step;
        } else {
            self.velocity_mps = Vec3::zeros();
        }
        Ok(SlaveState {
            stamp: Stamp {
                device_time_ns: self.time.now_ns(),
                seq: self.seq,
            },
            position_m: self.position_m,
            velocity_mps: self.velocity_mps,
            ..SlaveState::default()
        })
    }

    fn command(&mut self, cmd: &SlaveCommand) -> Result<(), DeviceError> {
        self.fail_command.check()?;
        if let Some(e) = self.life.command_refusal() {
            return Err(e);
        }
        cmd.validate(&self.info)?;
        self.setpoint_m = match cmd {
            SlaveCommand::Idle => None,
            SlaveCommand::Impedance(c) if c.stiffness_n_per_m.max() > 0.0 => Some(c.position_m),
            SlaveCommand::Impedance(_) => None,
        };
        Ok(())
    }
}
