//! Offline execution of a skill: a pure DMP rollout, no devices ([`Skill::rollout`],
//! [`Skill::rollout_from`]), through the same [`SkillStepper`] the 1 kHz loop uses.

use crate::canonical::SkillKind;
use crate::error::{LearnError, Result};
pub use crate::skill::RolloutLength;
use crate::skill::Skill;
use crate::stepper::SkillStepper;
use serde::{Deserialize, Serialize};

/// Which phase a rollout from a given start state begins at.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub enum StartPhase {
    #[default]
    /// Discrete: the start of the movement (`s = 1`), as a DMP starts from any state.
    /// Rhythmic: inferred from the start state with the skill's start-phase method (the
    /// reference's own phase when no start state is given).
    Auto,
    /// Inferred from the start state with the skill's start-phase method, for either kind.
    Infer,
    /// This phase (rhythmic: rad, wrapped; discrete: in `(0, 1]`).
    At(f64),
}

/// Where a rollout starts and where it goes.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RolloutStart<'a> {
    /// Start position per DOF, at rest; `None`: where and how the reference started (for a
    /// rhythmic skill with a moved centre, translated with it).
    pub x: Option<&'a [f64]>,
    /// Goal (discrete) or centre of the cycle (rhythmic) per DOF; `None`: the learned one.
    pub goal: Option<&'a [f64]>,
    /// Start phase.
    pub phase: StartPhase,
}

/// A rolled-out trajectory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trajectory {
    /// DOF names.
    pub dof_names: Vec<String>,
    /// Time from the start, s.
    pub t_s: Vec<f64>,
    /// `x[i][d]`: position of DOF `d` at sample `i`.
    pub x: Vec<Vec<f64>>,
    /// Velocity, same layout.
    pub xdot: Vec<Vec<f64>>,
    /// Phase at each sample (wrapped for rhythmic).
    pub phase: Vec<f64>,
}

impl Trajectory {
    /// CSV `t,<dof names>` (positions only), full precision.
    pub fn to_csv(&self) -> String {
        let mut s = String::from("t");
        for n in &self.dof_names {
            s.push(',');
            s.push_str(n);
        }
        s.push('\n');
        for (t, x) in self.t_s.iter().zip(&self.x) {
            s.push_str(&format!("{t}"));
            for v in x {
                s.push_str(&format!(",{v}"));
            }
            s.push('\n');
        }
        s
    }
}

/// Integration rate used inside a rollout regardless of the output rate, Hz.
pub const ROLLOUT_INTERNAL_RATE_HZ: f64 = 1000.0;
/// Most samples a rollout returns.
pub const MAX_ROLLOUT_SAMPLES: usize = 50_000_000;

impl Skill {
    /// Pure DMP rollout, no devices. From `start` (positions; velocity zero; rhythmic: phase
    /// inferred with the skill's start-phase method; discrete: the movement's start, `s = 1`) or,
    /// with `None`, from where and how the reference started. [`Skill::rollout_from`] also
    /// moves the goal and chooses the start phase.
    pub fn rollout(
        &self,
        start: Option<&[f64]>,
        length: RolloutLength,
        rate_hz: f64,
    ) -> Result<Trajectory> {
        self.rollout_from(
            &RolloutStart {
                x: start,
                ..RolloutStart::default()
            },
            length,
            rate_hz,
        )
    }

    /// Pure DMP rollout from `start` ([`RolloutStart`]): integrates at
    /// [`ROLLOUT_INTERNAL_RATE_HZ`] (or faster) and samples at `rate_hz`. Fails rather than
    /// return a non-finite sample.
    pub fn rollout_from(
        &self,
        start: &RolloutStart<'_>,
        length: RolloutLength,
        rate_hz: f64,
    ) -> Result<Trajectory> {
        if !(rate_hz > 0.0 && rate_hz.is_finite() && rate_hz <= 1e6) {
            return Err(LearnError::Usage(format!(
                "rollout rate {rate_hz} Hz must be in (0, 1e6]"
            )));
        }
        let d = self.dof();
        let mut stepper = SkillStepper::new(self)?;
        let check = |what: &str, v: &[f64]| {
            if v.len() != d || v.iter().any(|x| !x.is_finite()) {
                Err(LearnError::Usage(format!(
                    "{what} has {} finite values; the skill has {d} DOF ({})",
                    v.len(),
                    self.dof_names.join(",")
                )))
            } else {
                Ok(())
            }
        };
        if let Some(g) = start.goal {
            check("goal", g)?;
        }
        if let Some(x0) = start.x {
            check("start", x0)?;
        }
        if let Some(g) = start.goal {
            stepper.set_goal(g, start.x)?;
        }
        let zeros = vec![0.0; d];
        let (x0, v0) = match start.x {
            Some(x0) => (x0.to_vec(), zeros),
            // The reference's start, moved with the centre of a rhythmic cycle.
            None => (
                match (self.kind, start.goal) {
                    (SkillKind::Rhythmic, Some(g)) => self
                        .reference_start
                        .iter()
                        .zip(g.iter().zip(&self.dmp.goal))
                        .map(|(x, (g, g0))| x + (g - g0))
                        .collect(),
                    _ => self.reference_start.clone(),
                },
                self.reference_start_velocity.clone(),
            ),
        };
        let s0 = match (start.phase, start.x, self.kind) {
            (StartPhase::At(s), _, _) => s,
            (StartPhase::Auto, None, _) => self.reference_start_phase,
            (StartPhase::Auto, Some(_), SkillKind::Discrete) => self.dmp.canonical.initial_phase(),
            (StartPhase::Auto, Some(_), SkillKind::Rhythmic) | (StartPhase::Infer, _, _) => {
                stepper.infer_start_phase(&x0, Some(&v0), self.start_phase_method)
            }
        };
        stepper.reset(s0, &x0, &v0)?;
        let duration_s = match length {
            RolloutLength::Duration(s) if s > 0.0 && s.is_finite() => s,
            RolloutLength::Cycles(c) if c > 0.0 && c.is_finite() => match self.kind {
                SkillKind::Rhythmic => {
                    // Exactly c cycles of phase: the clock is linear.
                    c * std::f64::consts::TAU / self.dmp.canonical.rate(0.0, self.dmp.tau)
                }
                SkillKind::Discrete => {
                    // The first cycle finishes the movement from the start phase (progress u0 to
                    // 1); each further one is one more reference duration at the goal.
                    let u0 = self.dmp.canonical.progress(stepper.phase().max(1e-300));
                    ((1.0 - u0).max(0.0) + (c - 1.0).max(0.0)) * self.reference_period_s
                }
            },
            other => {
                return Err(LearnError::Usage(format!(
                    "rollout length {other:?} must be positive and finite"
                )))
            }
        };
        let duration_s = duration_s.max(0.0);
        let n_out = duration_s * rate_hz + 1.0;
        if !(n_out <= MAX_ROLLOUT_SAMPLES as f64) {
            return Err(LearnError::Usage(format!(
                "a rollout of {n_out:.0} samples is too long (at most {MAX_ROLLOUT_SAMPLES})"
            )));
        }
        let n_out = (duration_s * rate_hz).round() as usize + 1;
        let out_dt = 1.0 / rate_hz;
        let sub = (ROLLOUT_INTERNAL_RATE_HZ / rate_hz).ceil().max(1.0) as usize;
        let dt = out_dt / sub as f64;
        let mut traj = Trajectory {
            dof_names: self.dof_names.clone(),
            t_s: Vec::with_capacity(n_out),
            x: Vec::with_capacity(n_out),
            xdot: Vec::with_capacity(n_out),
            phase: Vec::with_capacity(n_out),
        };
        for i in 0..n_out {
            traj.t_s.push(i as f64 * out_dt);
            traj.x.push(stepper.position().to_vec());
            traj.xdot.push(stepper.velocity().to_vec());
            traj.phase.push(stepper.phase());
            if i + 1 < n_out {
                for _ in 0..sub {
                    stepper.step(dt, None);
                }
                if stepper.is_faulted() {
                    return Err(LearnError::Numerical(format!(
                        "the rollout became non-finite at {:.3} s: the skill's model is unusable",
                        (i + 1) as f64 * out_dt
                    )));
                }
            }
        }
        Ok(traj)
    }
}
