//! [`Primitive`] for a skill learned by `reprise-learn`: its allocation-free [`SkillStepper`].
//!
//! - `reset`: the start phase for the measured `(x, ẋ)` by the skill's own start-phase method
//!   ([`StartPhaseMethod`]: the paper's least summed |DMP acceleration|, or the highest posterior
//!   `p(s | x)`; docs/method.md, "Reproduction"), then the stepper restarts there from that state.
//! - `step`: one open-loop step of the DMP (canonical system, GMR of the forcing term at the
//!   phase, transformation system): the setpoint integrates its own state, and the impedance
//!   closes the loop on the slave.
//! - `cycles_completed`: the phase travelled since the reset over 2π for a rhythmic skill
//!   (fractional, for the status); the stepper's 0/1 for a discrete one.

use super::primitive::{Primitive, PrimitiveSample};
use reprise_hal::Vec3;
use reprise_learn::{Skill, SkillKind, SkillStepper, StartPhaseMethod};
use std::f64::consts::TAU;

/// A learned skill could not be made into a primitive.
#[derive(Debug, thiserror::Error)]
pub enum LearnedSkillError {
    /// The skill does not have the three Cartesian DOF of the slave.
    #[error("the skill has {dof} DOF ({names}); the slave needs 3 (x, y, z)")]
    Dof {
        /// DOF count.
        dof: usize,
        /// Their names.
        names: String,
    },
    /// The stepper refused the skill.
    #[error("the skill cannot be stepped: {0}")]
    Stepper(#[from] reprise_learn::LearnError),
}

/// A learned skill as a [`Primitive`].
pub struct LearnedSkill {
    stepper: SkillStepper,
    kind: SkillKind,
    method: StartPhaseMethod,
    travelled_rad: f64,
    last_phase: f64,
}

impl std::fmt::Debug for LearnedSkill {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LearnedSkill")
            .field("kind", &self.kind)
            .field("method", &self.method)
            .field("travelled_rad", &self.travelled_rad)
            .finish_non_exhaustive()
    }
}

impl LearnedSkill {
    /// Prepare `skill` for the loop (allocates; call outside it), inferring start phases with the
    /// skill's own method.
    pub fn new(skill: &Skill) -> Result<Self, LearnedSkillError> {
        if skill.dof() != 3 {
            return Err(LearnedSkillError::Dof {
                dof: skill.dof(),
                names: skill.dof_names.join(", "),
            });
        }
        Ok(Self {
            stepper: SkillStepper::new(skill)?,
            kind: skill.kind,
            method: skill.start_phase_method,
            travelled_rad: 0.0,
            last_phase: 0.0,
        })
    }

    /// Use `method` to infer start phases instead of the skill's default.
    pub fn with_start_phase_method(mut self, method: StartPhaseMethod) -> Self {
        self.method = method;
        self
    }
}

impl Primitive for LearnedSkill {
    fn reset(&mut self, position_m: &Vec3, velocity_mps: &Vec3) -> f64 {
        let x = [position_m.x, position_m.y, position_m.z];
        let v = [velocity_mps.x, velocity_mps.y, velocity_mps.z];
        let phase = self.stepper.infer_start_phase(&x, Some(&v), self.method);
        // A non-finite state is refused by the stepper: it keeps its previous state, and the
        // safety layer trips on the measurement anyway.
        let _ = self.stepper.reset(phase, &x, &v);
        self.travelled_rad = 0.0;
        self.last_phase = self.stepper.phase();
        self.last_phase
    }

    fn step(&mut self, dt_s: f64) -> PrimitiveSample {
        let out = self.stepper.step(dt_s, None);
        let v3 = |s: &[f64]| {
            Vec3::new(
                s.first().copied().unwrap_or(f64::NAN),
                s.get(1).copied().unwrap_or(f64::NAN),
                s.get(2).copied().unwrap_or(f64::NAN),
            )
        };
        let sample = PrimitiveSample {
            position_m: v3(out.x),
            velocity_mps: v3(out.xdot),
            acceleration_mps2: v3(out.xddot),
        };
        let phase = out.phase;
        if self.kind == SkillKind::Rhythmic {
            // Both phases are in [0, 2π), so the difference is in (−2π, 2π): this is
            // `rem_euclid(2π)` without the floating-point remainder.
            let d = phase - self.last_phase;
            self.travelled_rad += if d < 0.0 { d + TAU } else { d };
        }
        self.last_phase = phase;
        sample
    }

    fn cycles_completed(&self) -> f64 {
        match self.kind {
            SkillKind::Rhythmic => self.travelled_rad / TAU,
            SkillKind::Discrete => self.stepper.cycles_completed() as f64,
        }
    }

    fn phase(&self) -> f64 {
        self.stepper.phase()
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use reprise_learn::synth::{draw_takes, sample_takes, SynthOptions};
    use reprise_learn::{learn, LearnOptions};

    #[test]
    fn a_learned_rhythmic_skill_steps_from_the_measured_state_and_counts_its_cycles() {
        let takes = draw_takes(&SynthOptions::default(), 7);
        let demos = sample_takes(&takes, 100.0, 7).unwrap();
        let learned = learn(&demos, &LearnOptions::new(SkillKind::Rhythmic), &mut |_| {}).unwrap();
        let skill = &learned.skill;
        let mut p = LearnedSkill::new(skill).unwrap();
        let x0 = Vec3::new(
            skill.reference_start[0],
            skill.reference_start[1],
            skill.reference_start[2],
        );
        p.reset(&x0, &Vec3::zeros());
        let period = skill.reference_period_s;
        let ticks = (period * 1000.0 * 1.5) as usize;
        let mut first = None;
        for _ in 0..ticks {
            let s = p.step(1e-3);
            assert!(s.position_m.iter().all(|v| v.is_finite()));
            first.get_or_insert(s.position_m);
        }
        // Seeded from the measured state: the first setpoint is within one tick of it.
        assert!((first.unwrap() - x0).norm() < 1e-3);
        // One and a half periods of the reference.
        assert!(
            (p.cycles_completed() - 1.5).abs() < 0.05,
            "{}",
            p.cycles_completed()
        );
    }
}
