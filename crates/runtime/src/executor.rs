//! The skill executor: runs a learned skill on the slave from its measured state.
//!
//! On engage the primitive is seeded with the measured slave position and velocity and infers
//! its start phase (docs/method.md, "Reproduction"). Every tick it steps the DMP once — canonical
//! system, GMR of the forcing term at the current phase, transformation system — and commands
//! the result as an impedance setpoint (slave base frame):
//!
//! ```text
//! x_d = x_dmp,   v_d = v_dmp,   F_ff = m_ff a_dmp       (m_ff = 0 by default: no feed-forward)
//! ```
//!
//! Phases: **Starting** for `start_time_s` (the supervisor's transfer blend fades the previous
//! command into the skill's flow), **Running** until the primitive has completed the cycles
//! asked for (or a stop), then **Finishing**: a quintic from the current desired state to the
//! rest point at rest ([`Approach`]) — by default the point where the skill started, which is the
//! hover point above the hole the operator handed over at (a rhythmic skill that completed whole
//! cycles is back there already). When the rest point is reached the executor reports
//! `finished` and keeps holding it.
//!
//! **Haptic guidance** (optional, on by default): the master is pulled softly towards the
//! master position that maps to the measured slave, with velocity feed-forward,
//!
//! ```text
//! f_m = k_g (Rᵀ (x_s − o)/s − x_m) + d_g (Rᵀ v_s / s − v_m)
//! ```
//!
//! so the operator's hand is where the slave is when they take over; pushing against this
//! spring is what the supervisor's takeover detector sees.

mod approach;
mod circle;
mod learned;
mod primitive;

pub use approach::Approach;
pub use circle::Circle;
pub use learned::{LearnedSkill, LearnedSkillError};
pub use primitive::{Primitive, PrimitiveSample};

use crate::controller::{Controller, ControllerOutput};
use crate::supervisor::SkillSlot;
use crate::tick::{Events, TickInput};
use reprise_hal::{DeviceInfo, ImpedanceCommand, MasterCommand, MasterToSlave, SlaveCommand, Vec3};
use serde::{Deserialize, Serialize};

/// `[supervisor.executor]`: how a skill is executed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ExecutorConfig {
    /// Slave stiffness per axis, N/m (default 1200).
    pub stiffness_n_per_m: [f64; 3],
    /// Slave damping per axis, N·s/m (default 16).
    pub damping_ns_per_m: [f64; 3],
    /// Feed-forward mass `m_ff`: `F_ff = m_ff a_dmp`, kg (default 0: off).
    pub feedforward_mass_kg: f64,
    /// Duration of the Starting phase, s (default 0.15, the transfer blend).
    pub start_time_s: f64,
    /// Shortest approach to the rest point, s (default 0.8).
    pub finish_time_s: f64,
    /// Highest speed of the approach to the rest point, m/s (default 0.05).
    pub finish_speed_mps: f64,
    /// Rest point, slave frame, m; default none = where the skill started.
    pub rest_m: Option<[f64; 3]>,
    /// Haptic guidance of the master along with the slave (default true).
    pub guidance: bool,
    /// Guidance stiffness `k_g`, N/m (default 60).
    pub guidance_stiffness_n_per_m: f64,
    /// Guidance damping `d_g`, N·s/m (default 0.8).
    pub guidance_damping_ns_per_m: f64,
}

impl Default for ExecutorConfig {
    fn default() -> Self {
        Self {
            stiffness_n_per_m: [1200.0; 3],
            damping_ns_per_m: [16.0; 3],
            feedforward_mass_kg: 0.0,
            start_time_s: 0.15,
            finish_time_s: 0.8,
            finish_speed_mps: 0.05,
            rest_m: None,
            guidance: true,
            guidance_stiffness_n_per_m: 60.0,
            guidance_damping_ns_per_m: 0.8,
        }
    }
}

/// An executor configuration that cannot work with the devices.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ExecutorError {
    /// A gain or time is negative, non-finite or above the device's limit.
    #[error(
        "supervisor.executor.{field} = {value} must be finite, non-negative and at most {max}"
    )]
    Value {
        /// Which key.
        field: &'static str,
        /// Its value.
        value: f64,
        /// The limit.
        max: f64,
    },
    /// The rest point is not finite.
    #[error("supervisor.executor.rest_m is not finite")]
    Rest,
}

fn check(field: &'static str, value: f64, max: f64) -> Result<(), ExecutorError> {
    if value.is_finite() && (0.0..=max).contains(&value) {
        Ok(())
    } else {
        Err(ExecutorError::Value { field, value, max })
    }
}

impl ExecutorConfig {
    /// Check against the slave's and master's limits.
    pub fn validate(&self, slave: &DeviceInfo, master: &DeviceInfo) -> Result<(), ExecutorError> {
        for &k in &self.stiffness_n_per_m {
            check("stiffness_n_per_m", k, slave.max_stiffness_n_per_m)?;
        }
        for &d in &self.damping_ns_per_m {
            check("damping_ns_per_m", d, slave.max_damping_ns_per_m)?;
        }
        check("feedforward_mass_kg", self.feedforward_mass_kg, 10.0)?;
        check("start_time_s", self.start_time_s, 60.0)?;
        check("finish_time_s", self.finish_time_s, 600.0)?;
        check("finish_speed_mps", self.finish_speed_mps, 10.0)?;
        check(
            "guidance_stiffness_n_per_m",
            self.guidance_stiffness_n_per_m,
            master.max_stiffness_n_per_m,
        )?;
        check(
            "guidance_damping_ns_per_m",
            self.guidance_damping_ns_per_m,
            master.max_damping_ns_per_m,
        )?;
        if let Some(r) = self.rest_m {
            if !r.iter().all(|v| v.is_finite()) {
                return Err(ExecutorError::Rest);
            }
        }
        Ok(())
    }
}

/// Where the executor is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum ExecutorPhase {
    /// Blending onto the skill's flow.
    Starting,
    /// Stepping the skill.
    Running,
    /// Approaching the rest point.
    Finishing,
    /// At the rest point; `finished` reported.
    Done,
}

/// The inverse of a [`MasterToSlave`] map as one matrix: `x_m = A (x_s − o)`, `v_m = A v_s`
/// with `A = Rᵀ / s` — the same map as [`MasterToSlave::inverse_position`] and
/// [`MasterToSlave::inverse_velocity`] (to rounding) without a quaternion rotation and a division
/// per vector every tick.
#[derive(Debug, Clone, Copy, PartialEq)]
struct InverseMap {
    a: nalgebra::Matrix3<f64>,
    offset_m: Vec3,
}

impl InverseMap {
    fn new(map: &MasterToSlave) -> Self {
        Self {
            a: map.rotation.to_rotation_matrix().matrix().transpose() / map.scale,
            offset_m: map.offset_m,
        }
    }

    fn position(&self, slave_p_m: &Vec3) -> Vec3 {
        self.a * (slave_p_m - self.offset_m)
    }

    fn velocity(&self, slave_v_mps: &Vec3) -> Vec3 {
        self.a * slave_v_mps
    }
}

/// The skill executor controller.
pub struct SkillExecutor {
    cfg: ExecutorConfig,
    primitive: Box<dyn Primitive + Send>,
    stiffness_n_per_m: Vec3,
    damping_ns_per_m: Vec3,
    map: MasterToSlave,
    /// `map`'s inverse as one matrix, for the per-tick guidance force.
    inverse: InverseMap,
    phase: ExecutorPhase,
    elapsed_s: f64,
    finish_start_s: f64,
    cycles_target: Option<u32>,
    start_phase: f64,
    start_position_m: Vec3,
    last: PrimitiveSample,
    approach: Option<Approach>,
    /// Cycles completed in this run by skill versions swapped out since the engage.
    cycles_before: f64,
}

impl std::fmt::Debug for SkillExecutor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SkillExecutor")
            .field("phase", &self.phase)
            .field("elapsed_s", &self.elapsed_s)
            .field("cycles_target", &self.cycles_target)
            .field("start_phase", &self.start_phase)
            .finish_non_exhaustive()
    }
}

impl SkillExecutor {
    /// An executor of `primitive` with `cfg` (checked against the devices).
    pub fn new(
        cfg: &ExecutorConfig,
        primitive: Box<dyn Primitive + Send>,
        slave: &DeviceInfo,
        master: &DeviceInfo,
    ) -> Result<Self, ExecutorError> {
        cfg.validate(slave, master)?;
        Ok(Self {
            cfg: cfg.clone(),
            primitive,
            stiffness_n_per_m: Vec3::from(cfg.stiffness_n_per_m),
            damping_ns_per_m: Vec3::from(cfg.damping_ns_per_m),
            map: MasterToSlave::default(),
            inverse: InverseMap::new(&MasterToSlave::default()),
            phase: ExecutorPhase::Done,
            elapsed_s: 0.0,
            finish_start_s: 0.0,
            cycles_target: None,
            start_phase: 0.0,
            start_position_m: Vec3::zeros(),
            last: PrimitiveSample {
                position_m: Vec3::zeros(),
                velocity_mps: Vec3::zeros(),
                acceleration_mps2: Vec3::zeros(),
            },
            approach: None,
            cycles_before: 0.0,
        })
    }

    /// Run for `cycles` cycles (`None`: until stopped) from the next engage.
    pub fn set_cycles(&mut self, cycles: Option<u32>) {
        self.cycles_target = cycles;
    }

    /// The cycles asked for.
    pub fn cycles_target(&self) -> Option<u32> {
        self.cycles_target
    }

    /// The master → slave map used for guidance (the teleop coupling's current one).
    pub fn set_map(&mut self, map: MasterToSlave) {
        self.map = map;
        self.inverse = InverseMap::new(&map);
    }

    /// Whether haptic guidance is on.
    pub fn guidance(&self) -> bool {
        self.cfg.guidance
    }

    /// The phase.
    pub fn phase(&self) -> ExecutorPhase {
        self.phase
    }

    /// Cycles completed in this run (by every skill version that ran in it).
    pub fn cycles_completed(&self) -> f64 {
        self.cycles_before + self.primitive.cycles_completed()
    }

    /// Take the skill version waiting in `slot`, if any and the slot is free right now
    /// ([`SkillSlot::try_swap`]), `version` being the one running. While a run is in progress
    /// the new primitive is seeded from the measured state (as at an engage) and the run goes
    /// on: cycles already completed still count. Never waits, allocates or frees.
    pub fn swap_skill(
        &mut self,
        slot: &SkillSlot,
        version: &mut (u32, crate::tick::SkillMethod),
        input: &TickInput,
    ) -> bool {
        let done = self.primitive.cycles_completed();
        if !slot.try_swap(&mut self.primitive, version) {
            return false;
        }
        if matches!(self.phase, ExecutorPhase::Starting | ExecutorPhase::Running) {
            self.cycles_before += done;
            let x = input.slave.position_m;
            let v = input.slave.velocity_mps;
            self.primitive.reset(&x, &v);
            self.last = PrimitiveSample {
                position_m: x,
                velocity_mps: v,
                acceleration_mps2: Vec3::zeros(),
            };
        }
        true
    }

    /// The start phase inferred at the last engage.
    pub fn start_phase(&self) -> f64 {
        self.start_phase
    }

    /// The master position that maps to the measured slave (the guidance target and takeover
    /// reference), master frame, m.
    pub fn master_reference_m(&self, input: &TickInput) -> Vec3 {
        self.map.inverse_position(&input.slave.position_m)
    }

    /// Finish now: approach the rest point from the current desired state.
    pub fn stop(&mut self) {
        if matches!(self.phase, ExecutorPhase::Starting | ExecutorPhase::Running) {
            self.begin_finishing();
        }
    }

    fn rest_point_m(&self) -> Vec3 {
        self.cfg.rest_m.map_or(self.start_position_m, Vec3::from)
    }

    fn begin_finishing(&mut self) {
        self.approach = Some(Approach::new(
            self.last.position_m,
            self.last.velocity_mps,
            self.rest_point_m(),
            self.cfg.finish_time_s,
            self.cfg.finish_speed_mps,
        ));
        self.finish_start_s = self.elapsed_s;
        self.phase = ExecutorPhase::Finishing;
    }

    fn guidance_force_n(&self, input: &TickInput) -> Vec3 {
        if !self.cfg.guidance {
            return Vec3::zeros();
        }
        let m = &input.master;
        let p_ref = self.inverse.position(&input.slave.position_m);
        let v_ref = self.inverse.velocity(&input.slave.velocity_mps);
        (p_ref - m.position_m) * self.cfg.guidance_stiffness_n_per_m
            + (v_ref - m.velocity_mps) * self.cfg.guidance_damping_ns_per_m
    }
}

impl Controller for SkillExecutor {
    fn engage(&mut self, input: &TickInput) {
        let x = input.slave.position_m;
        let v = input.slave.velocity_mps;
        self.start_position_m = x;
        self.start_phase = self.primitive.reset(&x, &v);
        self.last = PrimitiveSample {
            position_m: x,
            velocity_mps: v,
            acceleration_mps2: Vec3::zeros(),
        };
        self.approach = None;
        self.elapsed_s = 0.0;
        self.cycles_before = 0.0;
        self.phase = ExecutorPhase::Starting;
    }

    fn tick(&mut self, input: &TickInput, _events: &mut Events) -> ControllerOutput {
        let dt = input.dt_s;
        self.elapsed_s += dt;
        // The new sample is used from this local rather than read back from `self.last`.
        let last = if matches!(self.phase, ExecutorPhase::Starting | ExecutorPhase::Running) {
            let sample = self.primitive.step(dt);
            self.last = sample;
            if self.phase == ExecutorPhase::Starting && self.elapsed_s >= self.cfg.start_time_s {
                self.phase = ExecutorPhase::Running;
            }
            if let Some(n) = self.cycles_target {
                // A tolerance for the phase's floating-point accumulation over many ticks.
                if self.cycles_completed() >= f64::from(n) - 1e-9 {
                    self.begin_finishing();
                }
            }
            sample
        } else {
            self.last
        };
        let (p, v, a) = match (self.phase, self.approach) {
            (ExecutorPhase::Finishing | ExecutorPhase::Done, Some(ap)) => {
                let t = self.elapsed_s - self.finish_start_s;
                if t >= ap.duration_s() {
                    self.phase = ExecutorPhase::Done;
                }
                ap.at(t)
            }
            _ => (last.position_m, last.velocity_mps, last.acceleration_mps2),
        };
        ControllerOutput {
            slave: SlaveCommand::Impedance(ImpedanceCommand {
                position_m: p,
                velocity_mps: v,
                stiffness_n_per_m: self.stiffness_n_per_m,
                damping_ns_per_m: self.damping_ns_per_m,
                feedforward_n: a * self.cfg.feedforward_mass_kg,
            }),
            master: MasterCommand {
                force_n: self.guidance_force_n(input),
            },
            finished: self.phase == ExecutorPhase::Done,
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use reprise_hal::{MasterState, SlaveState};

    fn input(k: u64, slave: Vec3) -> TickInput {
        TickInput {
            tick: k,
            t_s: k as f64 * 1e-3,
            dt_s: 1e-3,
            master: MasterState::default(),
            slave: SlaveState {
                position_m: slave,
                ..SlaveState::default()
            },
            master_fresh: true,
            slave_fresh: true,
        }
    }

    fn pos(out: &ControllerOutput) -> Vec3 {
        match out.slave {
            SlaveCommand::Impedance(c) => c.position_m,
            SlaveCommand::Idle => panic!("the executor always commands an impedance"),
        }
    }

    #[test]
    fn the_executor_runs_the_cycles_asked_for_then_rests_where_it_started() {
        let circle = Circle::horizontal(Vec3::new(0.0, -0.03, 0.0), 0.03, 1.0);
        let (s, m) = (
            DeviceInfo::phantom_premium_15a("s", "t"),
            DeviceInfo::phantom_omni("m", "t"),
        );
        let mut ex =
            SkillExecutor::new(&ExecutorConfig::default(), Box::new(circle.clone()), &s, &m)
                .unwrap();
        let start = circle.reference(0.5).0;
        ex.set_cycles(Some(2));
        ex.engage(&input(0, start));
        let mut ev = Events::default();
        let mut k = 0;
        let mut prev = start;
        let mut worst_step: f64 = 0.0;
        let mut saw_finishing_at = None;
        loop {
            k += 1;
            let out = ex.tick(&input(k, prev), &mut ev);
            worst_step = worst_step.max((pos(&out) - prev).norm());
            prev = pos(&out);
            if ex.phase() == ExecutorPhase::Finishing && saw_finishing_at.is_none() {
                saw_finishing_at = Some(k);
            }
            if out.finished || k > 10_000 {
                break;
            }
        }
        // Two cycles of a 1 s period: finishing starts after 2000 ticks.
        assert_eq!(saw_finishing_at, Some(2000));
        assert!((prev - start).norm() < 1e-9, "{:?}", prev - start);
        // 30 mm radius at 2π rad/s is 0.19 m/s: 0.19 mm per tick.
        assert!(worst_step < 0.25e-3, "{worst_step}");
    }

    #[test]
    fn guidance_pulls_the_master_towards_the_inverse_mapped_slave() {
        let circle = Circle::horizontal(Vec3::zeros(), 0.03, 1.0);
        let (s, m) = (
            DeviceInfo::phantom_premium_15a("s", "t"),
            DeviceInfo::phantom_omni("m", "t"),
        );
        let mut ex =
            SkillExecutor::new(&ExecutorConfig::default(), Box::new(circle), &s, &m).unwrap();
        ex.set_map(MasterToSlave::default());
        let inp = input(0, Vec3::new(0.015, -0.03, 0.0));
        ex.engage(&inp);
        let mut ev = Events::default();
        let f = ex.tick(&inp, &mut ev).master.force_n;
        // Inverse map of (15, −30, 0) mm with o = (0, −30, 0) mm, s = 1.5: (10, 0, 0) mm; 60 N/m.
        assert!((f - Vec3::new(0.6, 0.0, 0.0)).norm() < 1e-12, "{f:?}");
    }

    #[test]
    fn stop_finishes_at_the_rest_point_from_the_current_state() {
        let circle = Circle::horizontal(Vec3::zeros(), 0.03, 1.0);
        let (s, m) = (
            DeviceInfo::phantom_premium_15a("s", "t"),
            DeviceInfo::phantom_omni("m", "t"),
        );
        let cfg = ExecutorConfig {
            rest_m: Some([0.0, 0.02, 0.0]),
            ..ExecutorConfig::default()
        };
        let mut ex = SkillExecutor::new(&cfg, Box::new(circle), &s, &m).unwrap();
        ex.set_cycles(None);
        ex.engage(&input(0, Vec3::new(0.03, 0.0, 0.0)));
        let mut ev = Events::default();
        for k in 1..300 {
            ex.tick(&input(k, Vec3::zeros()), &mut ev);
        }
        ex.stop();
        assert_eq!(ex.phase(), ExecutorPhase::Finishing);
        let mut last = None;
        for k in 300..5000 {
            let out = ex.tick(&input(k, Vec3::zeros()), &mut ev);
            if out.finished {
                last = Some(pos(&out));
                break;
            }
        }
        assert_eq!(last, Some(Vec3::new(0.0, 0.02, 0.0)));
    }
}
