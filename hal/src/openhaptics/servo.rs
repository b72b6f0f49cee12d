//! The servo callback: what runs inside the HD scheduler at the device's servo rate, and the
//! state it shares with the application.
//!
//! Each tick: make the device current, apply a pending force on/off or calibration request, begin
//! a frame, read position, velocity, transform, buttons / inkwell (master) or joint angles
//! (slave), convert to HAL units ([`DeviceFrame`]), take the freshest command from the hand-off,
//! compute the force — for the slave the impedance law `F = K (x_d − x) + D (v_d − v) + F_ff` with
//! the state just read — limit it ([`ThermalBudget`], the one thermal model of the HAL, with the
//! motors' reported `HD_MOTOR_TEMPERATURE` as a floor under its heat), render it, end the frame,
//! collect HD errors (a fault latches and cuts the motors; `HD_WARM_MOTORS` also fills the
//! budget, so the force comes back at the continuous limit and ramps up only as the motors cool),
//! publish the state, beat the heartbeat.
//!
//! Calibration requests are answered here with `hdCheckCalibration` (and `hdUpdateCalibration`
//! for the inkwell and auto styles); the Premium's encoder reset is not: it runs in `open`,
//! before the callback is scheduled, as the SDK's calibration example does.
//!
//! The callback never blocks, locks or allocates: the application and the callback meet only in
//! atomics ([`SeqLock`]s for the state and the command, flags and words for the rest).

use super::convert::DeviceFrame;
use super::errors::{encode_fault, kind_of};
use super::ffi::*;
use super::handoff::{SeqLock, Unpack, Words};
use crate::thermal::ThermalBudget;
use crate::time::SharedTime;
use crate::types::Vec3;
use std::ffi::c_void;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};

/// Words of the published state: seq, time, position 3, velocity 3, quaternion 4, buttons,
/// inkwell, applied force 3, joints 3, joint velocities 3, saturated, motor temperature, budget
/// used.
pub(crate) const STATE_WORDS: usize = 26;
/// Words of a command: active flag, `x_d` 3, `v_d` 3, `K` 3, `D` 3, `F_ff` 3.
pub(crate) const CMD_WORDS: usize = 16;

/// Which kind of device the callback serves.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Role {
    Master,
    Slave,
}

/// Calibration mailbox operations.
pub(crate) const CALIB_CHECK: u32 = 0;
pub(crate) const CALIB_UPDATE: u32 = 1;

/// The fixed part of a servo, set before the callback is scheduled.
#[derive(Debug, Clone, Copy)]
pub(crate) struct ServoConfig {
    pub handle: Hhd,
    pub role: Role,
    pub frame: DeviceFrame,
    /// The limits, with the heat to start from.
    pub thermal: ThermalBudget,
    pub servo_period_s: f64,
    /// Read the inkwell switch as "≠ 0 is in the inkwell" (the default is the public drivers'
    /// "0 is in the inkwell").
    pub inkwell_inverted: bool,
    /// How many motor temperatures `HD_MOTOR_TEMPERATURE` reports (0: the device does not).
    pub motors: usize,
}

/// A decoded state sample, HAL units.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(crate) struct Sample {
    pub seq: u64,
    pub time_ns: u64,
    pub position_m: [f64; 3],
    pub velocity_mps: [f64; 3],
    /// `(i, j, k, w)`.
    pub quaternion: [f64; 4],
    pub buttons: u8,
    pub in_inkwell: bool,
    pub force_n: [f64; 3],
    pub joint_rad: [f64; 3],
    pub joint_velocity_radps: [f64; 3],
    pub saturated: bool,
    /// The hottest motor's reported temperature, 0 (ambient) to 1 (overheated); NaN unknown.
    pub motor_temperature: f64,
    /// The fraction of the thermal budget used, 0 (cold) to 1 (derated to continuous).
    pub thermal_used: f64,
}

impl Sample {
    pub(crate) fn encode(&self) -> [u64; STATE_WORDS] {
        let mut out = [0u64; STATE_WORDS];
        let mut w = Words::new(&mut out);
        w.put(self.seq);
        w.put(self.time_ns);
        w.put_f64s(&self.position_m);
        w.put_f64s(&self.velocity_mps);
        w.put_f64s(&self.quaternion);
        w.put(u64::from(self.buttons));
        w.put(u64::from(self.in_inkwell));
        w.put_f64s(&self.force_n);
        w.put_f64s(&self.joint_rad);
        w.put_f64s(&self.joint_velocity_radps);
        w.put(u64::from(self.saturated));
        w.put(self.motor_temperature.to_bits());
        w.put(self.thermal_used.to_bits());
        out
    }

    pub(crate) fn decode(words: &[u64; STATE_WORDS]) -> Self {
        let mut u = Unpack::new(words);
        Self {
            seq: u.get(),
            time_ns: u.get(),
            position_m: u.get_f64s(),
            velocity_mps: u.get_f64s(),
            quaternion: u.get_f64s(),
            buttons: (u.get() & 0xFF) as u8,
            in_inkwell: u.get() != 0,
            force_n: u.get_f64s(),
            joint_rad: u.get_f64s(),
            joint_velocity_radps: u.get_f64s(),
            saturated: u.get() != 0,
            motor_temperature: f64::from_bits(u.get()),
            thermal_used: f64::from_bits(u.get()),
        }
    }
}

/// A decoded command, HAL units. `active == false` is no force.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(crate) struct Command {
    pub active: bool,
    pub position_m: [f64; 3],
    pub velocity_mps: [f64; 3],
    pub stiffness_n_per_m: [f64; 3],
    pub damping_ns_per_m: [f64; 3],
    pub feedforward_n: [f64; 3],
}

impl Command {
    pub(crate) fn encode(&self) -> [u64; CMD_WORDS] {
        let mut out = [0u64; CMD_WORDS];
        let mut w = Words::new(&mut out);
        w.put(u64::from(self.active));
        w.put_f64s(&self.position_m);
        w.put_f64s(&self.velocity_mps);
        w.put_f64s(&self.stiffness_n_per_m);
        w.put_f64s(&self.damping_ns_per_m);
        w.put_f64s(&self.feedforward_n);
        out
    }

    pub(crate) fn decode(words: &[u64; CMD_WORDS]) -> Self {
        let mut u = Unpack::new(words);
        Self {
            active: u.get() != 0,
            position_m: u.get_f64s(),
            velocity_mps: u.get_f64s(),
            stiffness_n_per_m: u.get_f64s(),
            damping_ns_per_m: u.get_f64s(),
            feedforward_n: u.get_f64s(),
        }
    }

    /// `F = K (x_d − x) + D (v_d − v) + F_ff` (the HAL's impedance law), or zero if inactive.
    pub(crate) fn force_at(&self, x: &Vec3, v: &Vec3) -> Vec3 {
        if !self.active {
            return Vec3::zeros();
        }
        let k = Vec3::from(self.stiffness_n_per_m);
        let d = Vec3::from(self.damping_ns_per_m);
        k.component_mul(&(Vec3::from(self.position_m) - x))
            + d.component_mul(&(Vec3::from(self.velocity_mps) - v))
            + Vec3::from(self.feedforward_n)
    }
}

/// Words only the callback touches (kept in atomics so that the servo stays `Sync` without
/// `unsafe`; every access is `Relaxed` and uncontended).
#[derive(Debug, Default)]
struct CallbackLocal {
    heat_n2s: AtomicU64,
    prev_time_ns: AtomicU64,
    prev_joints: [AtomicU64; 3],
    last_cmd: [AtomicU64; CMD_WORDS],
    started: AtomicBool,
}

/// A device's servo: configuration, hand-off and flags, shared by the application and the
/// callback.
pub(crate) struct Servo {
    api: HdApi,
    pub cfg: ServoConfig,
    time: SharedTime,
    pub state: SeqLock<STATE_WORDS>,
    pub command: SeqLock<CMD_WORDS>,
    /// Latched fault word ([`encode_fault`]); 0 = none.
    pub fault: AtomicU64,
    pub want_forces: AtomicBool,
    pub forces_on: AtomicBool,
    pub stop: AtomicBool,
    pub exited: AtomicBool,
    pub ticks: AtomicU64,
    /// Watchdog grace: the application ignores staleness before this time (scheduler pauses).
    pub grace_until_ns: AtomicU64,
    calib_req: AtomicU32,
    calib_op: AtomicU32,
    calib_style: AtomicU32,
    calib_done: AtomicU32,
    calib_result: AtomicU32,
    local: CallbackLocal,
}

impl std::fmt::Debug for Servo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Servo")
            .field("cfg", &self.cfg)
            .field("ticks", &self.ticks.load(Ordering::Relaxed))
            .field("fault", &self.fault.load(Ordering::Relaxed))
            .field("forces_on", &self.forces_on.load(Ordering::Relaxed))
            .finish_non_exhaustive()
    }
}

impl Servo {
    pub(super) fn new(api: HdApi, cfg: ServoConfig, time: SharedTime) -> Self {
        let local = CallbackLocal::default();
        local
            .heat_n2s
            .store(cfg.thermal.heat_n2s().to_bits(), Ordering::Relaxed);
        Self {
            api,
            cfg,
            time,
            state: SeqLock::default(),
            command: SeqLock::default(),
            fault: AtomicU64::new(0),
            want_forces: AtomicBool::new(false),
            forces_on: AtomicBool::new(false),
            stop: AtomicBool::new(false),
            exited: AtomicBool::new(false),
            ticks: AtomicU64::new(0),
            grace_until_ns: AtomicU64::new(0),
            calib_req: AtomicU32::new(0),
            calib_op: AtomicU32::new(0),
            calib_style: AtomicU32::new(0),
            calib_done: AtomicU32::new(0),
            calib_result: AtomicU32::new(0),
            local,
        }
    }

    /// The thermal budget's heat now, N²·s (to carry over to the next open).
    pub(crate) fn heat_n2s(&self) -> f64 {
        f64::from_bits(self.local.heat_n2s.load(Ordering::Relaxed))
    }

    /// The time source shared with the application.
    pub(crate) fn now_ns(&self) -> u64 {
        self.time.now_ns()
    }

    /// Post a calibration request; the callback answers with `hdCheckCalibration`'s result.
    /// Returns the request number to wait for.
    pub(crate) fn post_calibration(&self, op: u32, style: HdEnum) -> u32 {
        self.calib_op.store(op, Ordering::Relaxed);
        self.calib_style.store(style, Ordering::Relaxed);
        let req = self.calib_req.load(Ordering::Relaxed).wrapping_add(1);
        self.calib_req.store(req, Ordering::Release);
        req
    }

    /// The answer to request `req`, once the callback has handled it.
    pub(crate) fn calibration_answer(&self, req: u32) -> Option<HdEnum> {
        (self.calib_done.load(Ordering::Acquire) == req)
            .then(|| self.calib_result.load(Ordering::Relaxed))
    }

    /// One servo tick (see the module docs).
    pub(crate) fn tick(&self) -> HdCallbackCode {
        let api = &self.api;
        let h = self.cfg.handle;
        let now = self.time.now_ns();
        api.make_current_device(h);

        if self.stop.load(Ordering::Acquire) {
            api.begin_frame(h);
            api.set_force(&[0.0; 3]);
            api.end_frame(h);
            api.disable(HD_FORCE_OUTPUT);
            let _ = api.drain_errors();
            self.forces_on.store(false, Ordering::Release);
            self.exited.store(true, Ordering::Release);
            return HD_CALLBACK_DONE;
        }

        // Motors on or off as asked, never while a fault is latched.
        let fault = self.fault.load(Ordering::Acquire);
        let want = self.want_forces.load(Ordering::Acquire) && fault == 0;
        if want != self.forces_on.load(Ordering::Relaxed) {
            if want {
                api.enable(HD_FORCE_OUTPUT);
            } else {
                api.disable(HD_FORCE_OUTPUT);
            }
            self.forces_on.store(want, Ordering::Release);
        }

        api.begin_frame(h);

        let req = self.calib_req.load(Ordering::Acquire);
        if req != self.calib_done.load(Ordering::Relaxed) {
            let style = self.calib_style.load(Ordering::Relaxed);
            let before = api.check_calibration();
            // Never the encoder reset here: it needs the arm held at its reset pose and runs in
            // `open`, before the servo loop does.
            if self.calib_op.load(Ordering::Relaxed) == CALIB_UPDATE
                && style != HD_CALIBRATION_ENCODER_RESET
                && before == HD_CALIBRATION_NEEDS_UPDATE
            {
                api.update_calibration(style);
            }
            self.calib_result
                .store(api.check_calibration(), Ordering::Relaxed);
            self.calib_done.store(req, Ordering::Release);
        }

        let p_mm = api.get_doubles(CURRENT_POSITION);
        let v_mm_s = api.get_doubles(CURRENT_VELOCITY);
        let frame = &self.cfg.frame;
        let x = frame.position_m(&p_mm);
        let v = frame.velocity_mps(&v_mm_s);
        let mut sample = Sample {
            seq: self.ticks.load(Ordering::Relaxed).wrapping_add(1),
            time_ns: now,
            position_m: [x.x, x.y, x.z],
            velocity_mps: [v.x, v.y, v.z],
            quaternion: [0.0, 0.0, 0.0, 1.0],
            ..Sample::default()
        };

        // Period since the last tick, bounded so that a stall does not look like a long push.
        let prev = self.local.prev_time_ns.swap(now, Ordering::Relaxed);
        let started = self.local.started.swap(true, Ordering::Relaxed);
        let period = self.cfg.servo_period_s;
        let dt_s = if started {
            (now.saturating_sub(prev) as f64 * 1e-9).clamp(0.0, 10.0 * period)
        } else {
            period
        };

        match self.cfg.role {
            Role::Master => {
                let q = frame.orientation(&api.get_doubles(CURRENT_TRANSFORM));
                sample.quaternion = [q.i, q.j, q.k, q.w];
                let b = api.get_integer(HD_CURRENT_BUTTONS);
                let mut buttons = 0u8;
                if b & HD_DEVICE_BUTTON_1 != 0 {
                    buttons |= crate::types::Buttons::PRIMARY;
                }
                if b & HD_DEVICE_BUTTON_2 != 0 {
                    buttons |= crate::types::Buttons::SECONDARY;
                }
                sample.buttons = buttons;
                // Public drivers: the switch reads 0 with the stylus in the inkwell.
                sample.in_inkwell =
                    api.get_boolean(HD_CURRENT_INKWELL_SWITCH) == self.cfg.inkwell_inverted;
            }
            Role::Slave => {
                let j = api.get_doubles(CURRENT_JOINT_ANGLES);
                for ((out_v, prev_j), now_j) in sample
                    .joint_velocity_radps
                    .iter_mut()
                    .zip(&self.local.prev_joints)
                    .zip(j)
                {
                    let before = f64::from_bits(prev_j.swap(now_j.to_bits(), Ordering::Relaxed));
                    *out_v = if started && dt_s > 0.0 {
                        (now_j - before) / dt_s
                    } else {
                        0.0
                    };
                }
                sample.joint_rad = j;
            }
        }

        // The freshest command; if the application is mid-write, the previous one.
        let cmd_words = match self.command.read(4) {
            Some((w, _)) => {
                for (slot, word) in self.local.last_cmd.iter().zip(w) {
                    slot.store(word, Ordering::Relaxed);
                }
                w
            }
            None => std::array::from_fn(|i| {
                self.local
                    .last_cmd
                    .get(i)
                    .map_or(0, |a| a.load(Ordering::Relaxed))
            }),
        };
        let cmd = Command::decode(&cmd_words);
        let requested = if want {
            cmd.force_at(&x, &v)
        } else {
            Vec3::zeros()
        };
        let mut budget = self.cfg.thermal;
        budget.set_heat_n2s(self.heat_n2s());
        sample.motor_temperature = f64::NAN;
        if self.cfg.motors > 0 {
            let t = api.get_doubles(MOTOR_TEMPERATURE);
            let hottest = t
                .iter()
                .take(self.cfg.motors)
                .fold(f64::NEG_INFINITY, |a, &b| a.max(b));
            sample.motor_temperature = hottest;
            budget.warm_to(hottest);
        }
        let (applied, saturated) = if requested.iter().all(|c| c.is_finite()) {
            budget.apply(requested, dt_s)
        } else {
            budget.heat(0.0, dt_s);
            (Vec3::zeros(), true)
        };
        api.set_force(&frame.force_to_device(&applied));
        api.end_frame(h);

        if let Some(e) = api.drain_errors() {
            if e.error_code == HD_WARM_MOTORS {
                // The device's own protection cut in: the model must not think the motors cool.
                budget.set_heat_n2s(budget.capacity_n2s());
            }
            let word = encode_fault(kind_of(e.error_code), e.error_code);
            let _ = self
                .fault
                .compare_exchange(0, word, Ordering::AcqRel, Ordering::Acquire);
        }
        self.local
            .heat_n2s
            .store(budget.heat_n2s().to_bits(), Ordering::Relaxed);

        sample.force_n = [applied.x, applied.y, applied.z];
        sample.saturated = saturated && requested.norm() > 0.0;
        sample.thermal_used = budget.used_fraction();
        self.state.write(&sample.encode());
        self.ticks.fetch_add(1, Ordering::Release);
        HD_CALLBACK_CONTINUE
    }
}

/// The entry point handed to `hdScheduleAsynchronous`.
///
/// # Safety
/// `user` must be null or point to a live [`Servo`] for the whole call.
pub(crate) unsafe extern "system" fn servo_callback(user: *mut c_void) -> HdCallbackCode {
    if user.is_null() {
        return HD_CALLBACK_DONE;
    }
    // SAFETY: the scheduler passes back the pointer given to hdScheduleAsynchronous: an
    // `Arc<Servo>`'s pointee, kept alive by the context's registry entry until the scheduler has
    // been stopped or the callback has returned HD_CALLBACK_DONE (see `context.rs`).
    let servo = unsafe { &*user.cast::<Servo>() };
    servo.tick()
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn samples_and_commands_survive_their_word_encoding() {
        let s = Sample {
            seq: 42,
            time_ns: 7,
            position_m: [0.1, -0.2, 0.3],
            velocity_mps: [1.0, 2.0, 3.0],
            quaternion: [0.0, 0.0, 0.0, 1.0],
            buttons: 3,
            in_inkwell: true,
            force_n: [0.5, 0.0, -0.5],
            joint_rad: [0.1, 0.2, 0.3],
            joint_velocity_radps: [-1.0, 0.0, 1.0],
            saturated: true,
            motor_temperature: 0.25,
            thermal_used: 0.5,
        };
        assert_eq!(Sample::decode(&s.encode()), s);
        let c = Command {
            active: true,
            position_m: [0.01, 0.0, 0.0],
            velocity_mps: [0.0; 3],
            stiffness_n_per_m: [200.0; 3],
            damping_ns_per_m: [2.0; 3],
            feedforward_n: [0.0, 0.5, 0.0],
        };
        assert_eq!(Command::decode(&c.encode()), c);
    }

    #[test]
    fn the_callback_law_is_the_hal_impedance_law() {
        let c = Command {
            active: true,
            position_m: [0.01, 0.0, 0.0],
            velocity_mps: [0.0; 3],
            stiffness_n_per_m: [200.0; 3],
            damping_ns_per_m: [2.0; 3],
            feedforward_n: [0.0, 0.5, 0.0],
        };
        let hal = crate::types::ImpedanceCommand {
            position_m: Vec3::from(c.position_m),
            velocity_mps: Vec3::from(c.velocity_mps),
            stiffness_n_per_m: Vec3::from(c.stiffness_n_per_m),
            damping_ns_per_m: Vec3::from(c.damping_ns_per_m),
            feedforward_n: Vec3::from(c.feedforward_n),
        };
        let (x, v) = (Vec3::new(0.002, -0.001, 0.0), Vec3::new(0.0, 0.0, 0.1));
        assert!((c.force_at(&x, &v) - hal.force_at(&x, &v)).norm() < 1e-15);
        assert_eq!(Command::default().force_at(&x, &v), Vec3::zeros());
    }
}
