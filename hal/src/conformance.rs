//! The conformance suite every backend must pass (simulated, network, OpenHaptics).
//!
//! The suite is written against the traits only. It checks the contract in the crate docs:
//!
//! 1. **Info**: finite, positive limits (`peak ≥ continuous > 0`, resolution, servo rate, maximum
//!    stiffness and damping), a workspace box with `min < max` on every axis, the right role.
//! 2. **Lifecycle**: a new device is `Closed`; `calibrate`/`enable` before `open` are refused with
//!    `InvalidState`; `read` before `open` is refused with `InvalidState`; `enable` before
//!    `calibrate` is refused with `InvalidState`; commands before `enable` are refused
//!    with `NotEnabled` (`InvalidState` also accepted while closed); every step called twice is not
//!    an error; `status` follows each step; `disable` stops commands; `close` disables (after a
//!    re-open, commands are refused until enabled again).
//! 3. **Reads**: after enable, when time advances reads bring samples with increasing `seq` and
//!    non-decreasing device time, finite values; reading again without advancing never goes back.
//! 4. **Commands**: a valid command is accepted; non-finite commands are refused with
//!    `InvalidCommand` and oversized ones with `LimitExceeded`; a refused command changes nothing
//!    (the device stays enabled and the force it applies stays the last accepted one, zero here).
//!
//! ## Running it
//! `make` builds a fresh, unopened device (the suite makes several). `advance(ns)` moves the
//! device's time forward by `ns` nanoseconds: on [`VirtualTime`](crate::VirtualTime) call
//! `advance_by`, on wall-clock time sleep. A backend whose state arrives asynchronously (network)
//! may need several advances before a fresh sample shows: the suite retries up to
//! [`SuiteConfig::max_retries`] times.
//!
//! ```
//! # use reprise_hal::conformance::{master_suite, SuiteConfig};
//! # fn run<M: reprise_hal::Master>(mut make: impl FnMut() -> M, vt: reprise_hal::VirtualTime) {
//! let report = master_suite(&mut make, &mut |ns| vt.advance_by(ns), &SuiteConfig::default());
//! assert!(report.is_ok(), "{report:?}");
//! # }
//! ```

use crate::device::{Device, Master, Slave};
use crate::error::{Error, ErrorKind};
use crate::types::{
    DeviceInfo, DeviceRole, DeviceStatus, ImpedanceCommand, MasterCommand, SlaveCommand, Stamp,
    Vec3,
};

/// Why a backend failed the suite: which check, and what was seen.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("conformance check `{check}` failed: {detail}")]
pub struct ConformanceFailure {
    /// The check's name.
    pub check: &'static str,
    /// What was expected and what happened.
    pub detail: String,
}

/// What a passing run did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ConformanceReport {
    /// Number of individual checks that passed.
    pub checks: u32,
    /// Number of advances the read checks needed in all.
    pub advances: u32,
}

/// Knobs of the suite.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SuiteConfig {
    /// How far one `advance` moves time, ns (default: 1 ms, one servo period at 1 kHz).
    pub advance_ns: u64,
    /// How many advances a read may need before a fresh sample is expected (default 50).
    pub max_retries: u32,
    /// How many fresh samples the read check collects (default 20).
    pub samples: u32,
    /// Largest force norm a device may still apply after a refused command while its last accepted
    /// command asked for none, N (default 1e-9).
    pub zero_force_tolerance_n: f64,
}

impl Default for SuiteConfig {
    fn default() -> Self {
        Self {
            advance_ns: 1_000_000,
            max_retries: 50,
            samples: 20,
            zero_force_tolerance_n: 1e-9,
        }
    }
}

/// Run the whole suite against a master backend.
pub fn master_suite<M: Master>(
    make: &mut dyn FnMut() -> M,
    advance: &mut dyn FnMut(u64),
    cfg: &SuiteConfig,
) -> Result<ConformanceReport, ConformanceFailure> {
    run_suite(&mut || AsMaster(make()), advance, cfg, DeviceRole::Master)
}

/// Run the whole suite against a slave backend.
pub fn slave_suite<S: Slave>(
    make: &mut dyn FnMut() -> S,
    advance: &mut dyn FnMut(u64),
    cfg: &SuiteConfig,
) -> Result<ConformanceReport, ConformanceFailure> {
    run_suite(&mut || AsSlave(make()), advance, cfg, DeviceRole::Slave)
}

/// Check a device description on its own (part of both suites).
pub fn check_info(info: &DeviceInfo, role: DeviceRole) -> Result<(), ConformanceFailure> {
    let positive = [
        ("peak_force_n", info.peak_force_n),
        ("continuous_force_n", info.continuous_force_n),
        ("position_resolution_m", info.position_resolution_m),
        ("servo_rate_hz", info.servo_rate_hz),
        ("max_stiffness_n_per_m", info.max_stiffness_n_per_m),
        ("max_damping_ns_per_m", info.max_damping_ns_per_m),
    ];
    for (name, v) in positive {
        if !(v.is_finite() && v > 0.0) {
            return fail(
                "info",
                format!("{name} must be finite and positive, is {v}"),
            );
        }
    }
    if info.continuous_force_n > info.peak_force_n {
        return fail(
            "info",
            format!(
                "continuous force {} N above peak force {} N",
                info.continuous_force_n, info.peak_force_n
            ),
        );
    }
    for i in 0..3 {
        let (lo, hi) = (info.workspace_min_m[i], info.workspace_max_m[i]);
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return fail(
                "info",
                format!("workspace axis {i}: min {lo} m must be below max {hi} m"),
            );
        }
    }
    if info.position_resolution_m > (info.workspace_max_m - info.workspace_min_m).min() {
        return fail(
            "info",
            "position resolution coarser than the workspace".to_owned(),
        );
    }
    if info.role != role {
        return fail(
            "info",
            format!("role is {:?}, expected {:?}", info.role, role),
        );
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------

/// A refused-command probe: its name, the error kind it must get, and what the device answered.
type BadProbe<E> = Option<(&'static str, ErrorKind, Result<(), E>)>;

/// What the suite needs from a master or a slave, so one body of checks serves both.
trait Subject: Device {
    /// Read and return the stamp, after checking the state is finite.
    fn read_stamp(&mut self) -> Result<Result<Stamp, String>, Self::Error>;
    /// The norm of the force the device applies now (rendered / motor force), N.
    fn applied_force_n(&mut self) -> Result<f64, Self::Error>;
    /// A command that asks for no force.
    fn send_zero(&mut self) -> Result<(), Self::Error>;
    /// A valid command that asks for some force.
    fn send_valid(&mut self) -> Result<(), Self::Error>;
    /// Invalid commands: name, expected error kind, and the result of sending it.
    fn send_bad(&mut self, which: usize) -> BadProbe<Self::Error>;
}

struct AsMaster<M>(M);
struct AsSlave<S>(S);

macro_rules! forward {
    () => {
        type Error = T::Error;
        fn info(&self) -> &DeviceInfo {
            self.0.info()
        }
        fn status(&self) -> DeviceStatus {
            self.0.status()
        }
        fn open(&mut self) -> Result<(), Self::Error> {
            self.0.open()
        }
        fn calibrate(&mut self) -> Result<(), Self::Error> {
            self.0.calibrate()
        }
        fn enable(&mut self) -> Result<(), Self::Error> {
            self.0.enable()
        }
        fn disable(&mut self) -> Result<(), Self::Error> {
            self.0.disable()
        }
        fn close(&mut self) -> Result<(), Self::Error> {
            self.0.close()
        }
    };
}

impl<T: Master> Device for AsMaster<T> {
    forward!();
}
impl<T: Slave> Device for AsSlave<T> {
    forward!();
}

fn finite(v: &Vec3) -> bool {
    v.iter().all(|x| x.is_finite())
}

impl<T: Master> Subject for AsMaster<T> {
    fn read_stamp(&mut self) -> Result<Result<Stamp, String>, T::Error> {
        let s = self.0.read()?;
        let ok = finite(&s.position_m)
            && finite(&s.velocity_mps)
            && finite(&s.force_n)
            && s.orientation.coords.iter().all(|x| x.is_finite());
        Ok(if ok {
            Ok(s.stamp)
        } else {
            Err(format!("non-finite master state {s:?}"))
        })
    }
    fn applied_force_n(&mut self) -> Result<f64, T::Error> {
        Ok(self.0.read()?.force_n.norm())
    }
    fn send_zero(&mut self) -> Result<(), T::Error> {
        self.0.command(&MasterCommand::zero())
    }
    fn send_valid(&mut self) -> Result<(), T::Error> {
        let f = 0.25 * self.0.info().continuous_force_n;
        self.0.command(&MasterCommand {
            force_n: Vec3::new(0.0, f, 0.0),
        })
    }
    fn send_bad(&mut self, which: usize) -> BadProbe<T::Error> {
        let peak = self.0.info().peak_force_n;
        let (name, kind, force_n) = match which {
            0 => (
                "NaN force",
                ErrorKind::InvalidCommand,
                Vec3::new(f64::NAN, 0.0, 0.0),
            ),
            1 => (
                "infinite force",
                ErrorKind::InvalidCommand,
                Vec3::new(0.0, f64::INFINITY, 0.0),
            ),
            2 => (
                "force above peak",
                ErrorKind::LimitExceeded,
                Vec3::new(0.0, 0.0, 1.5 * peak),
            ),
            _ => return None,
        };
        Some((name, kind, self.0.command(&MasterCommand { force_n })))
    }
}

impl<T: Slave> Subject for AsSlave<T> {
    fn read_stamp(&mut self) -> Result<Result<Stamp, String>, T::Error> {
        let s = self.0.read()?;
        let ok = finite(&s.position_m)
            && finite(&s.velocity_mps)
            && finite(&s.contact_force_n)
            && finite(&s.applied_force_n)
            && s.joint_rad
                .iter()
                .chain(s.joint_velocity_radps.iter())
                .all(|x| x.is_finite());
        Ok(if ok {
            Ok(s.stamp)
        } else {
            Err(format!("non-finite slave state {s:?}"))
        })
    }
    fn applied_force_n(&mut self) -> Result<f64, T::Error> {
        Ok(self.0.read()?.applied_force_n.norm())
    }
    fn send_zero(&mut self) -> Result<(), T::Error> {
        self.0.command(&SlaveCommand::Idle)
    }
    fn send_valid(&mut self) -> Result<(), T::Error> {
        let info = self.0.info();
        let centre = (info.workspace_min_m + info.workspace_max_m) / 2.0;
        let k = Vec3::repeat(0.1 * info.max_stiffness_n_per_m);
        let d = Vec3::repeat(0.1 * info.max_damping_ns_per_m);
        self.0
            .command(&SlaveCommand::Impedance(ImpedanceCommand::hold(
                centre, k, d,
            )))
    }
    fn send_bad(&mut self, which: usize) -> BadProbe<T::Error> {
        let info = self.0.info();
        let centre = (info.workspace_min_m + info.workspace_max_m) / 2.0;
        let k = Vec3::repeat(0.1 * info.max_stiffness_n_per_m);
        let d = Vec3::repeat(0.1 * info.max_damping_ns_per_m);
        let ok = ImpedanceCommand::hold(centre, k, d);
        let (name, kind, cmd) = match which {
            0 => {
                let mut c = ok;
                c.position_m.x = f64::NAN;
                ("NaN setpoint", ErrorKind::InvalidCommand, c)
            }
            1 => {
                let mut c = ok;
                c.feedforward_n.y = f64::INFINITY;
                ("infinite feed-forward", ErrorKind::InvalidCommand, c)
            }
            2 => {
                let mut c = ok;
                c.stiffness_n_per_m.z = -1.0;
                ("negative stiffness", ErrorKind::InvalidCommand, c)
            }
            3 => (
                "feed-forward above peak",
                ErrorKind::LimitExceeded,
                ImpedanceCommand::force(Vec3::new(0.0, 1.5 * info.peak_force_n, 0.0)),
            ),
            4 => {
                let mut c = ok;
                c.stiffness_n_per_m.x = 2.0 * info.max_stiffness_n_per_m;
                ("stiffness above maximum", ErrorKind::LimitExceeded, c)
            }
            5 => {
                let mut c = ok;
                c.damping_ns_per_m.y = 2.0 * info.max_damping_ns_per_m;
                ("damping above maximum", ErrorKind::LimitExceeded, c)
            }
            6 => {
                let mut c = ok;
                c.position_m = info.workspace_max_m + Vec3::repeat(0.1);
                (
                    "setpoint outside the workspace",
                    ErrorKind::LimitExceeded,
                    c,
                )
            }
            _ => return None,
        };
        Some((name, kind, self.0.command(&SlaveCommand::Impedance(cmd))))
    }
}

// ---------------------------------------------------------------------------------------------

fn fail<T>(check: &'static str, detail: String) -> Result<T, ConformanceFailure> {
    Err(ConformanceFailure { check, detail })
}

/// Bookkeeping for one run.
struct Run<'a> {
    advance: &'a mut dyn FnMut(u64),
    cfg: SuiteConfig,
    report: ConformanceReport,
}

impl Run<'_> {
    fn pass(&mut self) {
        self.report.checks += 1;
    }

    fn ok<E: Error>(
        &mut self,
        check: &'static str,
        r: Result<(), E>,
    ) -> Result<(), ConformanceFailure> {
        match r {
            Ok(()) => {
                self.pass();
                Ok(())
            }
            Err(e) => fail(
                check,
                format!("expected success, got error {e} ({})", e.kind()),
            ),
        }
    }

    fn refused<E: Error>(
        &mut self,
        check: &'static str,
        r: Result<(), E>,
        kinds: &[ErrorKind],
    ) -> Result<(), ConformanceFailure> {
        match r {
            Ok(()) => fail(
                check,
                format!("expected an error of kind {kinds:?}, got success"),
            ),
            Err(e) if kinds.contains(&e.kind()) => {
                self.pass();
                Ok(())
            }
            Err(e) => fail(
                check,
                format!(
                    "expected an error of kind {kinds:?}, got {e} ({})",
                    e.kind()
                ),
            ),
        }
    }

    fn status<D: Device>(
        &mut self,
        check: &'static str,
        d: &D,
        expected: &[DeviceStatus],
    ) -> Result<(), ConformanceFailure> {
        let s = d.status();
        if expected.contains(&s) {
            self.pass();
            Ok(())
        } else {
            fail(
                check,
                format!("status is {s:?}, expected one of {expected:?}"),
            )
        }
    }

    /// Advance until a read brings a sample newer than `after`.
    fn fresh<D: Subject>(&mut self, d: &mut D, after: Stamp) -> Result<Stamp, ConformanceFailure> {
        for _ in 0..=self.cfg.max_retries {
            (self.advance)(self.cfg.advance_ns);
            self.report.advances += 1;
            let stamp = match d.read_stamp() {
                Ok(Ok(s)) => s,
                Ok(Err(detail)) => return fail("reads are finite", detail),
                Err(e) => {
                    return fail(
                        "read after enable",
                        format!("read failed: {e} ({})", e.kind()),
                    )
                }
            };
            if stamp.device_time_ns < after.device_time_ns {
                return fail(
                    "device time never goes back",
                    format!(
                        "{} ns after {} ns",
                        stamp.device_time_ns, after.device_time_ns
                    ),
                );
            }
            if stamp.seq < after.seq {
                return fail(
                    "seq never goes back",
                    format!("{} after {}", stamp.seq, after.seq),
                );
            }
            if stamp.seq > after.seq {
                return Ok(stamp);
            }
        }
        fail(
            "fresh samples when time advances",
            format!(
                "no new sample after {} advances of {} ns (last seq {})",
                self.cfg.max_retries, self.cfg.advance_ns, after.seq
            ),
        )
    }
}

fn run_suite<D: Subject>(
    make: &mut dyn FnMut() -> D,
    advance: &mut dyn FnMut(u64),
    cfg: &SuiteConfig,
    role: DeviceRole,
) -> Result<ConformanceReport, ConformanceFailure> {
    use DeviceStatus::{Calibrated, Closed, Enabled, Opened};
    use ErrorKind::{InvalidState, NotEnabled};
    let mut run = Run {
        advance,
        cfg: *cfg,
        report: ConformanceReport::default(),
    };

    // --- Info and lifecycle order on a fresh device.
    let mut d = make();
    check_info(d.info(), role)?;
    run.pass();
    run.status("a new device is closed", &d, &[Closed])?;
    let r = d.calibrate();
    run.refused("calibrate before open", r, &[InvalidState])?;
    let r = d.enable();
    run.refused("enable before open", r, &[InvalidState])?;
    let r = d.read_stamp().map(|_| ());
    run.refused("read before open", r, &[InvalidState])?;
    let r = d.send_zero();
    run.refused("command before open", r, &[NotEnabled, InvalidState])?;
    run.status("refused steps leave a closed device closed", &d, &[Closed])?;

    let r = d.open();
    run.ok("open", r)?;
    run.status("open gives Opened", &d, &[Opened])?;
    let r = d.open();
    run.ok("open twice is not an error", r)?;
    run.status("open twice keeps Opened", &d, &[Opened])?;
    let r = d.send_zero();
    run.refused("command before calibrate", r, &[NotEnabled])?;
    let r = d.enable();
    run.refused("enable before calibrate", r, &[InvalidState])?;
    run.status("refused enable keeps Opened", &d, &[Opened])?;

    let r = d.calibrate();
    run.ok("calibrate", r)?;
    run.status("calibrate gives Calibrated", &d, &[Calibrated])?;
    let r = d.calibrate();
    run.ok("calibrate twice is not an error", r)?;
    let r = d.send_zero();
    run.refused("command before enable", r, &[NotEnabled])?;
    let r = d.read_stamp().map(|_| ());
    run.ok("read while calibrated", r)?;

    let r = d.enable();
    run.ok("enable", r)?;
    run.status("enable gives Enabled", &d, &[Enabled])?;
    let r = d.enable();
    run.ok("enable twice is not an error", r)?;
    run.status("enable twice keeps Enabled", &d, &[Enabled])?;

    // --- Reads: fresh samples with increasing seq and non-decreasing time.
    let mut last = match d.read_stamp() {
        Ok(Ok(s)) => s,
        Ok(Err(detail)) => return fail("reads are finite", detail),
        Err(e) => return fail("read after enable", format!("{e} ({})", e.kind())),
    };
    for _ in 0..cfg.samples {
        let s = run.fresh(&mut d, last)?;
        if s.device_time_ns == last.device_time_ns && s.seq > last.seq + 1 {
            return fail(
                "device time moves with samples",
                format!("seq {} → {} at the same time", last.seq, s.seq),
            );
        }
        last = s;
    }
    run.pass();
    match d.read_stamp() {
        Ok(Ok(s)) if s.seq >= last.seq && s.device_time_ns >= last.device_time_ns => run.pass(),
        Ok(Ok(s)) => {
            return fail(
                "a read without advancing never goes back",
                format!("{s:?} after {last:?}"),
            )
        }
        Ok(Err(detail)) => return fail("reads are finite", detail),
        Err(e) => return fail("read without advancing", format!("{e} ({})", e.kind())),
    }

    // --- Commands: valid accepted, bad refused with the right kind and never applied.
    let r = d.send_valid();
    run.ok("a valid command is accepted", r)?;
    let r = d.send_zero();
    run.ok("a zero command is accepted", r)?;
    let mut which = 0;
    while let Some((name, kind, r)) = d.send_bad(which) {
        which += 1;
        if let Err(f) = run.refused("bad command refused with the right kind", r, &[kind]) {
            return fail(f.check, format!("{name}: {}", f.detail));
        }
    }
    run.status("refused commands leave the device enabled", &d, &[Enabled])?;
    let _ = run.fresh(&mut d, last)?;
    match d.applied_force_n() {
        Ok(f) if f <= cfg.zero_force_tolerance_n => run.pass(),
        Ok(f) => {
            return fail(
                "refused commands never reach the motors",
                format!("{f} N applied after a zero command followed by refused ones"),
            )
        }
        Err(e) => return fail("read after refused commands", format!("{e} ({})", e.kind())),
    }

    // --- Disable and re-enable.
    let r = d.disable();
    run.ok("disable", r)?;
    run.status("disable gives Calibrated", &d, &[Calibrated])?;
    let r = d.disable();
    run.ok("disable twice is not an error", r)?;
    let r = d.send_zero();
    run.refused("command after disable", r, &[NotEnabled])?;
    let r = d.read_stamp().map(|_| ());
    run.ok("read after disable", r)?;
    let r = d.enable();
    run.ok("enable again after disable", r)?;
    let r = d.send_zero();
    run.ok("command after re-enable", r)?;

    // --- Close disables.
    let r = d.close();
    run.ok("close while enabled", r)?;
    run.status("close gives Closed", &d, &[Closed])?;
    let r = d.close();
    run.ok("close twice is not an error", r)?;
    let r = d.send_zero();
    run.refused("command after close", r, &[NotEnabled, InvalidState])?;
    let r = d.read_stamp().map(|_| ());
    run.refused("read after close", r, &[InvalidState])?;
    let r = d.open();
    run.ok("open after close", r)?;
    run.status(
        "a re-opened device is not enabled",
        &d,
        &[Opened, Calibrated],
    )?;
    let r = d.send_zero();
    run.refused("close disabled: command after re-open", r, &[NotEnabled])?;
    let r = d.close();
    run.ok("close", r)?;

    // --- `start` from a fresh device, disable from any state is safe.
    let mut d = make();
    let r = d.disable();
    run.ok("disable on a closed device is safe", r)?;
    let r = d.start();
    run.ok("start (open, calibrate, enable)", r)?;
    run.status("start gives Enabled", &d, &[Enabled])?;
    let r = d.send_valid();
    run.ok("a valid command after start", r)?;
    let r = d.close();
    run.ok("close after start", r)?;

    Ok(run.report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::types::{DeviceInfo, SlaveState};
    use crate::{DeviceError, TimeSource, VirtualTime};

    /// The smallest slave that honours the contract: one sample per servo period of its clock.
    struct Toy {
        info: DeviceInfo,
        life: crate::lifecycle::Lifecycle,
        time: VirtualTime,
        force: Vec3,
        broken: bool,
    }

    impl Device for Toy {
        type Error = DeviceError;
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
            self.force = Vec3::zeros();
            self.life.disable();
            Ok(())
        }
        fn close(&mut self) -> Result<(), DeviceError> {
            self.force = Vec3::zeros();
            self.life.close();
            Ok(())
        }
    }

    impl Slave for Toy {
        fn read(&mut self) -> Result<SlaveState, DeviceError> {
            if let Some(e) = self.life.read_refusal() {
                return Err(e);
            }
            let t = self.time.now_ns();
            Ok(SlaveState {
                stamp: Stamp {
                    device_time_ns: t,
                    seq: t / 1_000_000,
                },
                applied_force_n: self.force,
                ..SlaveState::default()
            })
        }
        fn command(&mut self, cmd: &SlaveCommand) -> Result<(), DeviceError> {
            if let Some(e) = self.life.command_refusal() {
                return Err(e);
            }
            if !self.broken {
                cmd.validate(&self.info)?;
            }
            self.force = match cmd {
                SlaveCommand::Idle => Vec3::zeros(),
                SlaveCommand::Impedance(c) => c.feedforward_n,
            };
            Ok(())
        }
    }

    fn toy(vt: &VirtualTime, broken: bool) -> Toy {
        Toy {
            info: DeviceInfo::phantom_premium_15a("toy", "test"),
            life: crate::lifecycle::Lifecycle::new(),
            time: vt.clone(),
            force: Vec3::zeros(),
            broken,
        }
    }

    #[test]
    fn a_device_that_honours_the_contract_passes() {
        let vt = VirtualTime::new();
        let r = slave_suite(
            &mut || toy(&vt, false),
            &mut |ns| vt.advance_by(ns),
            &SuiteConfig::default(),
        );
        assert!(r.is_ok(), "{r:?}");
        assert!(r.map(|r| r.checks).unwrap_or(0) > 40);
    }

    #[test]
    fn a_device_that_skips_validation_fails_on_the_bad_command_check() {
        let vt = VirtualTime::new();
        let r = slave_suite(
            &mut || toy(&vt, true),
            &mut |ns| vt.advance_by(ns),
            &SuiteConfig::default(),
        );
        assert_eq!(
            r.map_err(|f| f.check),
            Err("bad command refused with the right kind")
        );
    }

    #[test]
    fn a_device_whose_time_stands_still_fails_the_fresh_sample_check() {
        let vt = VirtualTime::new();
        let r = slave_suite(
            &mut || toy(&vt, false),
            &mut |_| {},
            &SuiteConfig::default(),
        );
        assert_eq!(
            r.map_err(|f| f.check),
            Err("fresh samples when time advances")
        );
    }

    #[test]
    fn info_with_inverted_workspace_is_rejected() {
        let mut info = DeviceInfo::phantom_omni("m", "test");
        info.workspace_min_m.y = 1.0;
        assert!(check_info(&info, DeviceRole::Master).is_err());
        assert!(check_info(&DeviceInfo::phantom_omni("m", "test"), DeviceRole::Slave).is_err());
        assert!(check_info(&DeviceInfo::phantom_omni("m", "test"), DeviceRole::Master).is_ok());
    }
}
