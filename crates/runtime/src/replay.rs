//! Replay: play a recorded take's slave trajectory back on the slave, as a [`Controller`] the
//! supervisor runs (so every command passes the same safety layer as teleoperation).
//!
//! 1. **Approach** (from the measured position at engage to the take's first point): a
//!    minimum-jerk move `x(τ) = x₀ + (x₁ − x₀)(10τ³ − 15τ⁴ + 6τ⁵)`, `τ = t/T` (Flash & Hogan
//!    1985), whose peak speed `1.875·|x₁ − x₀|/T` is held to `approach_speed_mps` by choosing
//!    `T = max(min_approach_s, 1.875·|x₁ − x₀| / approach_speed_mps)`. Velocity setpoint
//!    `ẋ = (x₁ − x₀)(30τ² − 60τ³ + 30τ⁴)/T`.
//! 2. **Play**: the take at `speed` × real time: at playback time `s = speed·(t − t_play)`, the
//!    setpoint is the linear interpolation of the recorded positions and the velocity setpoint the
//!    segment's slope times `speed`.
//! 3. **Done**: hold the last point and report `finished`.
//!
//! Commands are impedance setpoints with the configured gains, capped at the slave's stable
//! range from its [`DeviceInfo`]. Ticking allocates nothing: the trajectory is loaded up front and
//! a cursor walks it forwards.

use crate::controller::{Controller, ControllerOutput};
use crate::log::Frame;
pub use crate::profile::minimum_jerk;
use crate::tick::{Events, TickInput};
use reprise_hal::{DeviceInfo, ImpedanceCommand, SlaveCommand, Vec3};
use serde::{Deserialize, Serialize};

/// Replay settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReplayConfig {
    /// Playback speed factor (1 = as recorded; 0.5 = half speed).
    pub speed: f64,
    /// Peak speed of the approach to the first point, m/s.
    pub approach_speed_mps: f64,
    /// Shortest approach, s.
    pub min_approach_s: f64,
    /// Stiffness per axis, N/m (capped at the device's maximum).
    pub stiffness_n_per_m: f64,
    /// Damping per axis, N·s/m (capped at the device's maximum).
    pub damping_ns_per_m: f64,
}

impl Default for ReplayConfig {
    fn default() -> Self {
        Self {
            speed: 1.0,
            approach_speed_mps: 0.05,
            min_approach_s: 0.5,
            stiffness_n_per_m: 800.0,
            damping_ns_per_m: 8.0,
        }
    }
}

/// A replay could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReplayError {
    /// Fewer than two samples.
    #[error("a replay needs at least two samples, the take has {0}")]
    TooShort(usize),
    /// Times and positions differ in length.
    #[error("{0} times for {1} positions")]
    Mismatch(usize, usize),
    /// Times do not increase, or a value is not finite.
    #[error("sample {0}: times must increase and values be finite")]
    BadSample(usize),
    /// A setting is out of range.
    #[error("replay setting `{0}` must be positive and finite")]
    BadConfig(&'static str),
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    Idle,
    Approach {
        from_m: Vec3,
        t0_s: f64,
        duration_s: f64,
    },
    Play {
        t0_s: f64,
    },
    Done,
}

/// Plays a trajectory back on the slave.
#[derive(Debug, Clone)]
pub struct Replay {
    t_s: Vec<f64>,
    p_m: Vec<Vec3>,
    cfg: ReplayConfig,
    k: Vec3,
    d: Vec3,
    phase: Phase,
    cursor: usize,
}

impl Replay {
    /// A replay of `positions_m` at `times_s` (strictly increasing, any origin) on `slave`.
    pub fn new(
        times_s: Vec<f64>,
        positions_m: Vec<Vec3>,
        cfg: ReplayConfig,
        slave: &DeviceInfo,
    ) -> Result<Self, ReplayError> {
        if times_s.len() != positions_m.len() {
            return Err(ReplayError::Mismatch(times_s.len(), positions_m.len()));
        }
        if times_s.len() < 2 {
            return Err(ReplayError::TooShort(times_s.len()));
        }
        for (i, (t, p)) in times_s.iter().zip(&positions_m).enumerate() {
            let prev_ok = i == 0 || times_s.get(i - 1).is_some_and(|q| q < t);
            if !t.is_finite() || !p.iter().all(|x| x.is_finite()) || !prev_ok {
                return Err(ReplayError::BadSample(i));
            }
        }
        for (name, v) in [
            ("speed", cfg.speed),
            ("approach_speed_mps", cfg.approach_speed_mps),
            ("stiffness_n_per_m", cfg.stiffness_n_per_m),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(ReplayError::BadConfig(name));
            }
        }
        if !(cfg.min_approach_s.is_finite() && cfg.min_approach_s >= 0.0) {
            return Err(ReplayError::BadConfig("min_approach_s"));
        }
        if !(cfg.damping_ns_per_m.is_finite() && cfg.damping_ns_per_m >= 0.0) {
            return Err(ReplayError::BadConfig("damping_ns_per_m"));
        }
        let t0 = times_s.first().copied().unwrap_or(0.0);
        Ok(Self {
            t_s: times_s.iter().map(|t| t - t0).collect(),
            p_m: positions_m,
            k: Vec3::repeat(cfg.stiffness_n_per_m.min(slave.max_stiffness_n_per_m)),
            d: Vec3::repeat(cfg.damping_ns_per_m.min(slave.max_damping_ns_per_m)),
            cfg,
            phase: Phase::Idle,
            cursor: 0,
        })
    }

    /// A replay of the slave positions of a take's frames.
    pub fn from_frames(
        frames: &[Frame],
        cfg: ReplayConfig,
        slave: &DeviceInfo,
    ) -> Result<Self, ReplayError> {
        let t = frames.iter().map(|f| f.time_s()).collect();
        let p = frames.iter().map(|f| f.slave.position_m).collect();
        Self::new(t, p, cfg, slave)
    }

    /// The take's duration at the playback speed, s.
    pub fn play_duration_s(&self) -> f64 {
        self.t_s.last().copied().unwrap_or(0.0) / self.cfg.speed
    }

    /// The approach duration from `from_m`, s.
    pub fn approach_duration_s(&self, from_m: &Vec3) -> f64 {
        let to = self.p_m.first().copied().unwrap_or(*from_m);
        let dist = (to - from_m).norm();
        (1.875 * dist / self.cfg.approach_speed_mps).max(self.cfg.min_approach_s)
    }

    /// The first point of the take.
    pub fn first_point_m(&self) -> Vec3 {
        self.p_m.first().copied().unwrap_or_else(Vec3::zeros)
    }

    /// Whether the replay has played the whole take.
    pub fn finished(&self) -> bool {
        self.phase == Phase::Done
    }

    fn command(&self, p: Vec3, v: Vec3) -> SlaveCommand {
        SlaveCommand::Impedance(ImpedanceCommand {
            position_m: p,
            velocity_mps: v,
            stiffness_n_per_m: self.k,
            damping_ns_per_m: self.d,
            feedforward_n: Vec3::zeros(),
        })
    }

    /// Setpoint at playback time `s` (walking the cursor forwards).
    fn sample(&mut self, s: f64) -> Option<(Vec3, Vec3)> {
        while self.t_s.get(self.cursor + 1).is_some_and(|t| *t <= s) {
            self.cursor += 1;
        }
        let (t0, t1) = (*self.t_s.get(self.cursor)?, *self.t_s.get(self.cursor + 1)?);
        let (p0, p1) = (*self.p_m.get(self.cursor)?, *self.p_m.get(self.cursor + 1)?);
        let a = ((s - t0) / (t1 - t0)).clamp(0.0, 1.0);
        Some((p0 + (p1 - p0) * a, (p1 - p0) / (t1 - t0) * self.cfg.speed))
    }
}

impl Controller for Replay {
    fn engage(&mut self, input: &TickInput) {
        let from_m = input.slave.position_m;
        self.cursor = 0;
        self.phase = Phase::Approach {
            from_m,
            t0_s: input.t_s,
            duration_s: self.approach_duration_s(&from_m),
        };
    }

    fn tick(&mut self, input: &TickInput, _events: &mut Events) -> ControllerOutput {
        let last = self.p_m.last().copied().unwrap_or(input.slave.position_m);
        if let Phase::Approach {
            from_m,
            t0_s,
            duration_s,
        } = self.phase
        {
            let tau = if duration_s > 0.0 {
                (input.t_s - t0_s) / duration_s
            } else {
                1.0
            };
            if tau < 1.0 {
                let to = self.first_point_m();
                let (s, ds) = minimum_jerk(tau);
                let v = if duration_s > 0.0 {
                    (to - from_m) * (ds / duration_s)
                } else {
                    Vec3::zeros()
                };
                return ControllerOutput::slave_only(self.command(from_m + (to - from_m) * s, v));
            }
            self.phase = Phase::Play { t0_s: input.t_s };
        }
        match self.phase {
            Phase::Play { t0_s } => {
                let s = (input.t_s - t0_s) * self.cfg.speed;
                if s < self.t_s.last().copied().unwrap_or(0.0) {
                    if let Some((p, v)) = self.sample(s) {
                        return ControllerOutput::slave_only(self.command(p, v));
                    }
                }
                self.phase = Phase::Done;
            }
            Phase::Idle => {
                return ControllerOutput::slave_only(
                    self.command(input.slave.position_m, Vec3::zeros()),
                )
            }
            Phase::Approach { .. } | Phase::Done => {}
        }
        let mut out = ControllerOutput::slave_only(self.command(last, Vec3::zeros()));
        out.finished = true;
        out
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use reprise_hal::{MasterState, SlaveState};

    fn input(t_s: f64, p: Vec3) -> TickInput {
        TickInput {
            tick: 0,
            t_s,
            dt_s: 0.001,
            master: MasterState::default(),
            slave: SlaveState {
                position_m: p,
                ..SlaveState::default()
            },
            master_fresh: true,
            slave_fresh: true,
        }
    }

    fn setpoint(o: &ControllerOutput) -> (Vec3, Vec3) {
        match o.slave {
            SlaveCommand::Impedance(c) => (c.position_m, c.velocity_mps),
            SlaveCommand::Idle => panic!("idle"),
        }
    }

    #[test]
    fn minimum_jerk_starts_and_ends_at_rest_with_peak_speed_1_875_at_midpoint() {
        assert_eq!(minimum_jerk(0.0), (0.0, 0.0));
        let (s1, v1) = minimum_jerk(1.0);
        assert!((s1 - 1.0).abs() < 1e-12 && v1.abs() < 1e-12);
        let (s, v) = minimum_jerk(0.5);
        assert!((s - 0.5).abs() < 1e-12 && (v - 1.875).abs() < 1e-12);
    }

    #[test]
    fn the_approach_never_exceeds_its_speed_and_play_follows_the_take_at_double_speed() {
        let info = DeviceInfo::phantom_premium_15a("s", "test");
        let t: Vec<f64> = (0..=100).map(|i| 10.0 + i as f64 * 0.01).collect();
        let p: Vec<Vec3> = (0..=100)
            .map(|i| Vec3::new(i as f64 * 1e-4, 0.0, 0.0))
            .collect();
        let cfg = ReplayConfig {
            speed: 2.0,
            approach_speed_mps: 0.05,
            min_approach_s: 0.1,
            ..ReplayConfig::default()
        };
        let mut r = Replay::new(t, p, cfg, &info).unwrap();
        let start = Vec3::new(0.0, 0.05, 0.0);
        let mut ev = Events::default();
        r.engage(&input(0.0, start));
        let approach = r.approach_duration_s(&start);
        assert!((approach - 1.875 * 0.05 / 0.05).abs() < 1e-12);
        let mut k = 0;
        let mut t_s = 0.0;
        while t_s < approach - 1e-9 {
            let (_, v) = setpoint(&r.tick(&input(t_s, start), &mut ev));
            assert!(
                v.norm() <= 0.05 * (1.0 + 1e-9),
                "approach speed {}",
                v.norm()
            );
            k += 1;
            t_s = k as f64 * 0.001;
        }
        // Play begins at the first point; 0.25 s later at speed 2 we are 0.5 s into the take.
        let t_play = t_s;
        let (p0, _) = setpoint(&r.tick(&input(t_play, start), &mut ev));
        assert!((p0 - Vec3::zeros()).norm() < 1e-12);
        let (p, v) = setpoint(&r.tick(&input(t_play + 0.25, start), &mut ev));
        assert!((p.x - 50.0 * 1e-4).abs() < 1e-9, "{}", p.x);
        assert!((v.x - 2.0 * 0.01).abs() < 1e-9, "{}", v.x);
        let out = r.tick(&input(t_play + 0.6, start), &mut ev);
        assert!(out.finished && r.finished());
        assert!((setpoint(&out).0.x - 0.01).abs() < 1e-12);
    }

    #[test]
    fn too_short_or_non_monotone_takes_are_refused() {
        let info = DeviceInfo::phantom_premium_15a("s", "test");
        let cfg = ReplayConfig::default();
        assert!(Replay::new(vec![0.0], vec![Vec3::zeros()], cfg, &info).is_err());
        assert!(Replay::new(vec![0.0, 0.0], vec![Vec3::zeros(); 2], cfg, &info).is_err());
        let bad = ReplayConfig { speed: 0.0, ..cfg };
        assert!(Replay::new(vec![0.0, 1.0], vec![Vec3::zeros(); 2], bad, &info).is_err());
    }
}
