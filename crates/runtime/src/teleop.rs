//! Teleoperation coupling: position–position master → slave map with force feedback.
//!
//! The slave setpoint follows the master through the map of [`MasterToSlave`] (rotation `R`,
//! scale `s`, offset `o`; docs/architecture.md, "Units and frames"):
//!
//! ```text
//! x_d = o + s R x_m,      v_d = s R v_m                           (slave, impedance K, D)
//! f_m = g_f Rᵀ f_c  +  k_t (Rᵀ (x_s − o)/s − x_m)  −  d_m v_m        (master)
//! ```
//!
//! where `f_c` is the contact force the environment exerts on the slave (the operator feels what
//! the peg touches, scaled by `g_f`) and the second term is a spring of stiffness `k_t` towards
//! the master position that maps to where the slave actually is — the tracking error felt in
//! the hand (it also tells the operator when the slave lags or is blocked). `d_m` is a small
//! damping for the stability of the coupled loop. The master's peak and continuous (thermal)
//! limits are applied by the safety layer, for every controller alike.
//!
//! ## Phases (align, engage, clutch)
//!
//! - **Aligning**: the slave holds where it was measured at engage; the coupling waits until the
//!   master has been still (`|v_m| < align_speed_mps` for `align_time_s`, clutch released), then
//!   captures the offset `o = x_hold − s R x_m` so that engaging does not move the slave (dVRK's
//!   align-then-engage, for position). The configured offset is only the map before the first
//!   engage.
//! - **Engaged**: the slave follows the master.
//! - **Clutched** (secondary stylus button held): the slave holds its last setpoint while the
//!   operator re-positions the master; on release the offset is captured again against that
//!   setpoint (re-indexing), so the slave resumes from where it stopped. The clutch only moves the
//!   offset.

use crate::controller::{Controller, ControllerOutput};
use crate::tick::{Events, TickInput};
use nalgebra::UnitQuaternion;
use reprise_hal::{DeviceInfo, ImpedanceCommand, MasterCommand, MasterToSlave, SlaveCommand, Vec3};
use serde::{Deserialize, Serialize};

/// `[teleop]`: the map and the gains of the coupling.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TeleopConfig {
    /// Rotation `R` of the master base frame in the slave base frame as roll, pitch, yaw about
    /// x, y, z, rad (default 0, 0, 0: the two devices face the same way).
    pub rotation_rpy_rad: [f64; 3],
    /// Scale `s`, slave metres per master metre (default 1.5: the Omni's workspace onto the
    /// plate region of the Premium's; see `reprise_hal::frames`).
    pub scale: f64,
    /// Offset `o` before the first engage, m (default (0, −0.03, 0): 20 mm above the simulator's
    /// plate centre). Engaging captures it afresh.
    pub offset_m: [f64; 3],
    /// Slave stiffness `K` per axis, N/m (default 900).
    pub stiffness_n_per_m: [f64; 3],
    /// Slave damping `D` per axis, N·s/m (default 14).
    pub damping_ns_per_m: [f64; 3],
    /// Contact-force feedback gain `g_f` (master newtons per slave newton; default 0.3).
    pub force_feedback_gain: f64,
    /// Tracking-error spring `k_t` on the master, N/m of master displacement (default 120).
    pub tracking_feedback_n_per_m: f64,
    /// Master damping `d_m`, N·s/m (default 0.4).
    pub master_damping_ns_per_m: f64,
    /// Aligning: the master counts as still below this speed, m/s (default 0.03).
    pub align_speed_mps: f64,
    /// Aligning: how long the master must be still before engaging, s (default 0.1).
    pub align_time_s: f64,
}

impl TeleopConfig {
    /// Check every setting against its documented range, naming the key (the devices' own limits
    /// are checked again when the coupling is built for them, [`TeleopCoupling::new`]):
    /// `rotation_rpy_rad` each in [−2π, 2π], `scale` (0, 100], `offset_m` each in [−2, 2] m,
    /// `stiffness_n_per_m` each in [0, 10⁵], `damping_ns_per_m` each in [0, 10⁴],
    /// `force_feedback_gain` [0, 10], `tracking_feedback_n_per_m` [0, 10⁴],
    /// `master_damping_ns_per_m` [0, 100], `align_speed_mps` (0, 5], `align_time_s` (0, 60].
    pub fn validate(&self) -> Result<(), crate::config::RangeError> {
        use crate::config::check_range as r;
        use std::f64::consts::TAU;
        for v in self.rotation_rpy_rad {
            r(
                "teleop.rotation_rpy_rad",
                v,
                -TAU,
                TAU,
                false,
                "[-2π, 2π] per angle",
            )?;
        }
        r("teleop.scale", self.scale, 0.0, 100.0, true, "(0, 100]")?;
        for v in self.offset_m {
            r(
                "teleop.offset_m",
                v,
                -2.0,
                2.0,
                false,
                "[-2, 2] m per coordinate",
            )?;
        }
        for v in self.stiffness_n_per_m {
            r(
                "teleop.stiffness_n_per_m",
                v,
                0.0,
                1e5,
                false,
                "[0, 1e5] N/m per axis",
            )?;
        }
        for v in self.damping_ns_per_m {
            r(
                "teleop.damping_ns_per_m",
                v,
                0.0,
                1e4,
                false,
                "[0, 1e4] N·s/m per axis",
            )?;
        }
        r(
            "teleop.force_feedback_gain",
            self.force_feedback_gain,
            0.0,
            10.0,
            false,
            "[0, 10]",
        )?;
        r(
            "teleop.tracking_feedback_n_per_m",
            self.tracking_feedback_n_per_m,
            0.0,
            1e4,
            false,
            "[0, 1e4] N/m",
        )?;
        r(
            "teleop.master_damping_ns_per_m",
            self.master_damping_ns_per_m,
            0.0,
            100.0,
            false,
            "[0, 100] N·s/m",
        )?;
        r(
            "teleop.align_speed_mps",
            self.align_speed_mps,
            0.0,
            5.0,
            true,
            "(0, 5] m/s",
        )?;
        r(
            "teleop.align_time_s",
            self.align_time_s,
            0.0,
            60.0,
            true,
            "(0, 60] s",
        )?;
        Ok(())
    }
}

impl Default for TeleopConfig {
    fn default() -> Self {
        let m = MasterToSlave::default();
        Self {
            rotation_rpy_rad: [0.0; 3],
            scale: m.scale,
            offset_m: [m.offset_m.x, m.offset_m.y, m.offset_m.z],
            stiffness_n_per_m: [900.0; 3],
            damping_ns_per_m: [14.0; 3],
            force_feedback_gain: 0.3,
            tracking_feedback_n_per_m: 120.0,
            master_damping_ns_per_m: 0.4,
            align_speed_mps: 0.03,
            align_time_s: 0.1,
        }
    }
}

/// A teleop configuration the coupling cannot work with.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TeleopError {
    /// The map is not valid (non-finite, non-positive scale).
    #[error("teleop map: {0}")]
    Map(reprise_hal::DeviceError),
    /// A gain is negative, non-finite or above what the device renders stably.
    #[error("teleop.{field} = {value} must be finite, non-negative and at most {max} (the {device}'s limit)")]
    Gain {
        /// Which key.
        field: &'static str,
        /// Its value.
        value: f64,
        /// The limit.
        max: f64,
        /// "slave" or "master".
        device: &'static str,
    },
}

fn check_gain(
    field: &'static str,
    value: f64,
    max: f64,
    device: &'static str,
) -> Result<(), TeleopError> {
    if value.is_finite() && value >= 0.0 && value <= max {
        Ok(())
    } else {
        Err(TeleopError::Gain {
            field,
            value,
            max,
            device,
        })
    }
}

impl TeleopConfig {
    /// The configured map `(R, s, o)`.
    pub fn map(&self) -> MasterToSlave {
        let [r, p, y] = self.rotation_rpy_rad;
        MasterToSlave::new(
            UnitQuaternion::from_euler_angles(r, p, y),
            self.scale,
            Vec3::from(self.offset_m),
        )
    }
}

/// Where the coupling is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum TeleopPhase {
    /// Slave held, waiting for a still master to capture the offset.
    Aligning,
    /// Slave follows the master.
    Engaged,
    /// Slave held at its last setpoint while the master is re-positioned.
    Clutched,
}

/// The teleoperation coupling controller.
#[derive(Debug, Clone)]
pub struct TeleopCoupling {
    cfg: TeleopConfig,
    map: MasterToSlave,
    stiffness_n_per_m: Vec3,
    damping_ns_per_m: Vec3,
    phase: TeleopPhase,
    hold_m: Vec3,
    still_for_s: f64,
    /// Master velocity low-passed at [`ALIGN_VELOCITY_CUTOFF_HZ`] for the stillness test.
    still_velocity_mps: Vec3,
    last_setpoint_m: Vec3,
}

/// Cutoff of the low-pass on the master velocity that the aligning phase's stillness test uses,
/// Hz. A device's velocity estimate differentiates a quantised position: on the Omni (0.055 mm
/// counts, velocity filtered at 200 Hz) every count the tremor crosses reads as a ~7 cm/s spike,
/// above `align_speed_mps`, so a hand held still rarely saw `align_time_s` of stillness in a row
/// and engagement came seconds late or not at all. At 10 Hz a count reads as a few mm/s, while a
/// real movement still shows within a few ticks.
pub const ALIGN_VELOCITY_CUTOFF_HZ: f64 = 10.0;

impl TeleopCoupling {
    /// A coupling with `cfg`, checked against the slave's and master's limits.
    pub fn new(
        cfg: &TeleopConfig,
        slave: &DeviceInfo,
        master: &DeviceInfo,
    ) -> Result<Self, TeleopError> {
        let map = cfg.map();
        map.validate().map_err(TeleopError::Map)?;
        for &k in &cfg.stiffness_n_per_m {
            check_gain("stiffness_n_per_m", k, slave.max_stiffness_n_per_m, "slave")?;
        }
        for &d in &cfg.damping_ns_per_m {
            check_gain("damping_ns_per_m", d, slave.max_damping_ns_per_m, "slave")?;
        }
        check_gain(
            "tracking_feedback_n_per_m",
            cfg.tracking_feedback_n_per_m,
            master.max_stiffness_n_per_m,
            "master",
        )?;
        check_gain(
            "master_damping_ns_per_m",
            cfg.master_damping_ns_per_m,
            master.max_damping_ns_per_m,
            "master",
        )?;
        check_gain(
            "force_feedback_gain",
            cfg.force_feedback_gain,
            f64::MAX,
            "master",
        )?;
        check_gain("align_speed_mps", cfg.align_speed_mps, f64::MAX, "master")?;
        check_gain("align_time_s", cfg.align_time_s, f64::MAX, "master")?;
        Ok(Self {
            cfg: cfg.clone(),
            map,
            stiffness_n_per_m: Vec3::from(cfg.stiffness_n_per_m),
            damping_ns_per_m: Vec3::from(cfg.damping_ns_per_m),
            phase: TeleopPhase::Aligning,
            hold_m: Vec3::zeros(),
            still_for_s: 0.0,
            still_velocity_mps: Vec3::zeros(),
            last_setpoint_m: Vec3::zeros(),
        })
    }

    /// The phase.
    pub fn phase(&self) -> TeleopPhase {
        self.phase
    }

    /// The current map (with the offset of the last engage or clutch release).
    pub fn map(&self) -> &MasterToSlave {
        &self.map
    }

    /// Engage already coupled: capture the offset against the measured slave now and follow the
    /// master from this tick (an operator takeover, who is already moving).
    pub fn engage_coupled(&mut self, input: &TickInput) {
        self.engage(input);
        self.capture_offset(&input.master.position_m);
    }

    /// Whether aligning is done: the master has been still long enough and the clutch is
    /// released.
    pub fn alignment_ready(&self) -> bool {
        self.phase == TeleopPhase::Aligning && self.still_for_s >= self.cfg.align_time_s
    }

    /// Aligning → Engaged: capture the offset so that the master maps to the held point.
    pub fn finish_alignment(&mut self, input: &TickInput) {
        if self.phase == TeleopPhase::Aligning {
            self.capture_offset(&input.master.position_m);
        }
    }

    /// Engaged → Clutched: freeze the slave at `last_sent_m`, the setpoint that last went out
    /// after the safety layer (it may differ from this controller's own when a limit clamped);
    /// at this controller's last setpoint when `None`.
    pub fn press_clutch(&mut self, last_sent_m: Option<Vec3>) {
        if self.phase == TeleopPhase::Engaged {
            self.hold_m = last_sent_m
                .filter(|p| p.iter().all(|v| v.is_finite()))
                .unwrap_or(self.last_setpoint_m);
            self.phase = TeleopPhase::Clutched;
        }
    }

    /// Clutched → Engaged: re-index (capture the offset against the frozen setpoint).
    pub fn release_clutch(&mut self, input: &TickInput) {
        if self.phase == TeleopPhase::Clutched {
            self.capture_offset(&input.master.position_m);
        }
    }

    /// `o = x_hold − s R x_m`; a non-finite master position keeps the old offset (the safety
    /// layer trips on it).
    fn capture_offset(&mut self, master_m: &Vec3) {
        if master_m.iter().all(|v| v.is_finite()) {
            self.map = self.map.with_offset_for(master_m, &self.hold_m);
        }
        self.last_setpoint_m = self.hold_m;
        self.phase = TeleopPhase::Engaged;
    }

    fn held(&self) -> ControllerOutput {
        ControllerOutput::slave_only(SlaveCommand::Impedance(ImpedanceCommand::hold(
            self.hold_m,
            self.stiffness_n_per_m,
            self.damping_ns_per_m,
        )))
    }

    /// `f_m = g_f Rᵀ f_c + k_t (Rᵀ (x_s − o)/s − x_m) − d_m v_m`.
    pub fn feedback_force_n(&self, input: &TickInput) -> Vec3 {
        let s = &input.slave;
        let m = &input.master;
        let contact = self.map.force_to_master(&s.contact_force_n) * self.cfg.force_feedback_gain;
        let tracking = (self.map.inverse_position(&s.position_m) - m.position_m)
            * self.cfg.tracking_feedback_n_per_m;
        contact + tracking - m.velocity_mps * self.cfg.master_damping_ns_per_m
    }
}

impl Controller for TeleopCoupling {
    /// Start aligning: hold the measured slave position (the last hold point if the measurement
    /// is not finite).
    fn engage(&mut self, input: &TickInput) {
        let p = input.slave.position_m;
        if p.iter().all(|v| v.is_finite()) {
            self.hold_m = p;
        }
        self.last_setpoint_m = self.hold_m;
        self.still_for_s = 0.0;
        self.still_velocity_mps = Vec3::zeros();
        self.phase = TeleopPhase::Aligning;
    }

    fn tick(&mut self, input: &TickInput, _events: &mut Events) -> ControllerOutput {
        match self.phase {
            TeleopPhase::Aligning => {
                // v_f += a (v − v_f), a = dt / (τ + dt), τ = 1 / (2π f_c): first-order low-pass.
                let tau_s = 1.0 / (std::f64::consts::TAU * ALIGN_VELOCITY_CUTOFF_HZ);
                let a = input.dt_s / (tau_s + input.dt_s);
                if a.is_finite() && input.master.velocity_mps.iter().all(|v| v.is_finite()) {
                    self.still_velocity_mps +=
                        (input.master.velocity_mps - self.still_velocity_mps) * a;
                }
                let still = self.still_velocity_mps.norm() < self.cfg.align_speed_mps
                    && !input.master.buttons.secondary()
                    && input.master_fresh;
                self.still_for_s = if still {
                    self.still_for_s + input.dt_s
                } else {
                    0.0
                };
                self.held()
            }
            TeleopPhase::Clutched => self.held(),
            TeleopPhase::Engaged => {
                let m = &input.master;
                let x_d = self.map.map_position(&m.position_m);
                let v_d = self.map.map_velocity(&m.velocity_mps);
                self.last_setpoint_m = x_d;
                ControllerOutput {
                    slave: SlaveCommand::Impedance(ImpedanceCommand {
                        position_m: x_d,
                        velocity_mps: v_d,
                        stiffness_n_per_m: self.stiffness_n_per_m,
                        damping_ns_per_m: self.damping_ns_per_m,
                        feedforward_n: Vec3::zeros(),
                    }),
                    master: MasterCommand {
                        force_n: self.feedback_force_n(input),
                    },
                    finished: false,
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use reprise_hal::{Buttons, MasterState, SlaveState};

    fn coupling() -> TeleopCoupling {
        TeleopCoupling::new(
            &TeleopConfig::default(),
            &DeviceInfo::phantom_premium_15a("s", "t"),
            &DeviceInfo::phantom_omni("m", "t"),
        )
        .unwrap()
    }

    fn input(k: u64, master: Vec3, slave: Vec3) -> TickInput {
        TickInput {
            tick: k,
            t_s: k as f64 * 1e-3,
            dt_s: 1e-3,
            master: MasterState {
                position_m: master,
                ..MasterState::default()
            },
            slave: SlaveState {
                position_m: slave,
                ..SlaveState::default()
            },
            master_fresh: true,
            slave_fresh: true,
        }
    }

    fn setpoint(out: &ControllerOutput) -> Vec3 {
        match out.slave {
            SlaveCommand::Impedance(c) => c.position_m,
            SlaveCommand::Idle => panic!("teleop always commands an impedance"),
        }
    }

    #[test]
    fn engaging_captures_the_offset_so_the_slave_does_not_move() {
        let mut t = coupling();
        let mut ev = Events::default();
        let slave = Vec3::new(0.03, -0.04, 0.01);
        let master = Vec3::new(-0.02, 0.01, 0.0);
        let inp = input(0, master, slave);
        t.engage(&inp);
        for k in 0..200 {
            let out = t.tick(&input(k, master, slave), &mut ev);
            assert_eq!(setpoint(&out), slave);
            if t.alignment_ready() {
                break;
            }
        }
        assert!(t.alignment_ready());
        t.finish_alignment(&inp);
        assert_eq!(t.phase(), TeleopPhase::Engaged);
        let out = t.tick(&input(300, master, slave), &mut ev);
        assert!((setpoint(&out) - slave).norm() < 1e-15);
        // Then master motion maps through s R: 10 mm on the master is 15 mm on the slave.
        let out = t.tick(
            &input(301, master + Vec3::new(0.01, 0.0, 0.0), slave),
            &mut ev,
        );
        assert!((setpoint(&out) - slave - Vec3::new(0.015, 0.0, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn aligning_waits_for_a_still_master_and_a_released_clutch() {
        let mut t = coupling();
        let mut ev = Events::default();
        let mut inp = input(0, Vec3::zeros(), Vec3::zeros());
        t.engage(&inp);
        inp.master.velocity_mps = Vec3::new(0.1, 0.0, 0.0);
        for _ in 0..500 {
            t.tick(&inp, &mut ev);
        }
        assert!(!t.alignment_ready());
        inp.master.velocity_mps = Vec3::zeros();
        inp.master.buttons = Buttons(Buttons::SECONDARY);
        for _ in 0..500 {
            t.tick(&inp, &mut ev);
        }
        assert!(!t.alignment_ready());
        inp.master.buttons = Buttons(0);
        // align_time_s = 0.1 s at 1 ms per tick: ready after 100 still ticks.
        for k in 0..100 {
            assert!(!t.alignment_ready(), "{k}");
            t.tick(&inp, &mut ev);
        }
        assert!(t.alignment_ready());
    }

    #[test]
    fn the_clutch_freezes_the_slave_and_reindexes_on_release() {
        let mut t = coupling();
        let mut ev = Events::default();
        let m0 = Vec3::zeros();
        t.engage_coupled(&input(0, m0, Vec3::zeros()));
        let m1 = Vec3::new(0.02, 0.0, 0.0);
        let before = setpoint(&t.tick(&input(1, m1, Vec3::zeros()), &mut ev));
        assert!((before.x - 0.03).abs() < 1e-12);
        t.press_clutch(None);
        // The master goes back 40 mm; the slave does not move.
        let m2 = Vec3::new(-0.02, 0.0, 0.0);
        assert_eq!(setpoint(&t.tick(&input(2, m2, before), &mut ev)), before);
        assert_eq!(t.phase(), TeleopPhase::Clutched);
        t.release_clutch(&input(3, m2, before));
        // Re-indexed: no jump at release, and motion resumes from the frozen point.
        assert!((setpoint(&t.tick(&input(3, m2, before), &mut ev)) - before).norm() < 1e-12);
        let after = setpoint(&t.tick(&input(4, m2 + Vec3::new(0.0, 0.01, 0.0), before), &mut ev));
        assert!((after - before - Vec3::new(0.0, 0.015, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn the_operator_feels_the_contact_force_and_the_tracking_error() {
        let mut t = coupling();
        let mut ev = Events::default();
        t.engage_coupled(&input(0, Vec3::zeros(), Vec3::zeros()));
        // The plate pushes the peg up 2 N and holds it 3 mm above the setpoint.
        let mut inp = input(1, Vec3::zeros(), Vec3::new(0.0, 0.003, 0.0));
        inp.slave.contact_force_n = Vec3::new(0.0, 2.0, 0.0);
        let f = t.tick(&inp, &mut ev).master.force_n;
        // g_f · 2 N + k_t · 3 mm / s = 0.6 + 120 · 0.002 = 0.84 N up.
        assert!((f - Vec3::new(0.0, 0.84, 0.0)).norm() < 1e-12, "{f:?}");
    }

    #[test]
    fn gains_above_the_device_limits_are_refused() {
        let cfg = TeleopConfig {
            stiffness_n_per_m: [5000.0; 3],
            ..TeleopConfig::default()
        };
        let r = TeleopCoupling::new(
            &cfg,
            &DeviceInfo::phantom_premium_15a("s", "t"),
            &DeviceInfo::phantom_omni("m", "t"),
        );
        assert!(matches!(
            r,
            Err(TeleopError::Gain {
                field: "stiffness_n_per_m",
                ..
            })
        ));
    }
}
