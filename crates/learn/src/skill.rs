//! A learned skill: everything needed to execute it, and nothing about how it was found beyond
//! a summary and provenance.
//!
//! Learned state ([`SkillModel`], [`DmpParams`]) is kept apart from configuration
//! ([`crate::LearnOptions`], recorded in [`Skill::options`]). Files: [`crate::skill_file`].

use crate::canonical::{CanonicalSystem, SkillKind};
use crate::error::{LearnError, Result};
use crate::gmm::Gmm;
use crate::learn::{LearnOptions, Method};
use crate::phase_em::PhaseSpan;
use crate::stepper::{SkillStepper, StartPhaseMethod};
use crate::transform::Gains;
use serde::{Deserialize, Serialize};

/// DMP parameters shared by every DOF (paper III-A).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DmpParams {
    /// The clock.
    pub canonical: CanonicalSystem,
    /// Spring-damper gains.
    pub gains: Gains,
    /// Temporal scaling `τ`, 1/s: one unit of DMP time is `1/τ` seconds (the reference period).
    pub tau: f64,
    /// Goal (discrete) or anchor (rhythmic) per DOF, in the skill's units.
    pub goal: Vec<f64>,
    /// Amplitude term `a` per DOF.
    pub amplitude: Vec<f64>,
}

/// How the skill is reproduced from its model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Reproduction {
    /// GMR gives the forcing terms from the phase; the DMP integrates (EM-DMP, DTW-DMP).
    Dmp,
    /// GMR gives the position from the phase directly (the DTW + GMM/GMR baseline).
    PositionGmr,
}

/// One GMM and what its dimensions mean.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelGroup {
    /// The mixture.
    pub gmm: Gmm,
    /// Which GMM dimension is the phase.
    pub phase_dim: usize,
    /// The DOF this group covers.
    pub dofs: Vec<usize>,
    /// GMM dimension of the forcing term of each DOF in `dofs`, if the group models it.
    pub forcing_dims: Option<Vec<usize>>,
    /// GMM dimension of the position of each DOF in `dofs`, if the group models it.
    pub position_dims: Option<Vec<usize>>,
}

/// The learned model: one joint group, or one group per DOF.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SkillModel {
    /// How to reproduce.
    pub reproduction: Reproduction,
    /// The groups; every DOF is covered by exactly one.
    pub groups: Vec<ModelGroup>,
}

/// Where the skill came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// `reprise-learn` version that learned it.
    pub software_version: String,
    /// Input demonstrations, in the order given.
    pub inputs: Vec<InputRecord>,
    /// Index of the reference demonstration in `inputs`.
    pub reference: usize,
}

impl Provenance {
    /// The provenance of a skill learned by this crate from `demos`, with `reference` the index
    /// of the reference demonstration.
    pub fn of(demos: &[crate::demo::Demonstration], reference: usize) -> Self {
        Self {
            software_version: env!("CARGO_PKG_VERSION").to_string(),
            inputs: demos
                .iter()
                .map(|d| InputRecord {
                    name: d.name.clone(),
                    blake3: d.content_hash.clone(),
                    samples: d.len(),
                    duration_s: d.duration_s(),
                })
                .collect(),
            reference,
        }
    }
}

/// One input demonstration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InputRecord {
    /// File name as given.
    pub name: String,
    /// blake3 of the file's bytes (hex).
    pub blake3: String,
    /// Rows read.
    pub samples: usize,
    /// Duration, s.
    pub duration_s: f64,
}

/// What learning found, in brief (the full report is [`crate::LearnReport`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LearnSummary {
    /// Components per group.
    pub components: Vec<usize>,
    /// Phase-EM iterations per group.
    pub iterations: Vec<usize>,
    /// Final log-likelihood per group.
    pub log_likelihood: Vec<f64>,
    /// Estimated span of each demonstration (joint model: the one phase; per-DOF: group 0).
    pub spans: Vec<PhaseSpan>,
}

/// A learned skill.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Skill {
    /// Discrete or rhythmic.
    pub kind: SkillKind,
    /// The method that learned it.
    pub method: Method,
    /// DOF names, in order (the CSV header after `t`).
    pub dof_names: Vec<String>,
    /// Unit of each DOF (SI: "m").
    pub units: Vec<String>,
    /// DMP parameters.
    pub dmp: DmpParams,
    /// The learned mixture(s).
    pub model: SkillModel,
    /// Period (rhythmic) or duration (discrete) of the reference demonstration, s.
    pub reference_period_s: f64,
    /// Where the reference started: position per DOF.
    pub reference_start: Vec<f64>,
    /// The reference's velocity at its start, units/s.
    pub reference_start_velocity: Vec<f64>,
    /// Phase at the reference's start (0 for rhythmic, 1 for discrete).
    pub reference_start_phase: f64,
    /// Default start-phase inference for an arbitrary start state.
    pub start_phase_method: StartPhaseMethod,
    /// Options used.
    pub options: LearnOptions,
    /// Provenance.
    pub provenance: Provenance,
    /// Summary of learning.
    pub summary: LearnSummary,
}

/// How long a rollout runs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum RolloutLength {
    /// Full phase cycles from the start phase (rhythmic). Discrete: the first cycle runs the
    /// movement from the start phase to its end (progress 1), each further one adds one reference
    /// duration at the goal.
    Cycles(f64),
    /// Seconds.
    Duration(f64),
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

impl Skill {
    /// Number of DOF.
    pub fn dof(&self) -> usize {
        self.dof_names.len()
    }

    /// Checks internal consistency (used after loading a file).
    pub fn validate(&self) -> Result<()> {
        let d = self.dof();
        let bad = |m: String| Err(LearnError::Usage(format!("inconsistent skill: {m}")));
        if d == 0 {
            return bad("no DOF".into());
        }
        if self.dmp.goal.len() != d
            || self.dmp.amplitude.len() != d
            || self.reference_start.len() != d
            || self.reference_start_velocity.len() != d
            || self.units.len() != d
        {
            return bad("per-DOF arrays of the wrong length".into());
        }
        if !self.dmp.tau.is_finite() || self.dmp.tau <= 0.0 || !(self.reference_period_s > 0.0) {
            return bad(format!(
                "tau {} / period {}",
                self.dmp.tau, self.reference_period_s
            ));
        }
        let finite = self
            .dmp
            .goal
            .iter()
            .chain(&self.dmp.amplitude)
            .chain(&self.reference_start)
            .chain(&self.reference_start_velocity)
            .all(|v| v.is_finite());
        if !finite {
            return bad("non-finite DMP parameter".into());
        }
        let mut covered = vec![0usize; d];
        for (gi, g) in self.model.groups.iter().enumerate() {
            g.gmm.validate()?;
            let dim = g.gmm.dim();
            let dims_ok = |v: &Option<Vec<usize>>| {
                v.as_ref()
                    .map(|v| {
                        v.len() == g.dofs.len() && v.iter().all(|&i| i < dim && i != g.phase_dim)
                    })
                    .unwrap_or(true)
            };
            if g.phase_dim >= dim || !dims_ok(&g.forcing_dims) || !dims_ok(&g.position_dims) {
                return bad(format!("group {gi}: dimension indices out of range"));
            }
            let needed = match self.model.reproduction {
                Reproduction::Dmp => g.forcing_dims.is_some(),
                Reproduction::PositionGmr => g.position_dims.is_some(),
            };
            if !needed {
                return bad(format!(
                    "group {gi} lacks the outputs its reproduction needs"
                ));
            }
            for &dof in &g.dofs {
                if dof >= d {
                    return bad(format!("group {gi}: DOF {dof} out of range"));
                }
                covered[dof] += 1;
            }
        }
        if covered.iter().any(|&c| c != 1) {
            return bad("every DOF must be covered by exactly one model group".into());
        }
        Ok(())
    }

    /// Pure DMP rollout, no devices. From `start` (positions; velocity zero, phase inferred with
    /// the skill's start-phase method) or, with `None`, from where and how the reference started.
    /// Integrates at [`ROLLOUT_INTERNAL_RATE_HZ`] (or faster) and samples at `rate_hz`.
    pub fn rollout(
        &self,
        start: Option<&[f64]>,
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
        let zeros = vec![0.0; d];
        match start {
            Some(x0) => {
                if x0.len() != d || x0.iter().any(|v| !v.is_finite()) {
                    return Err(LearnError::Usage(format!(
                        "start has {} finite values; the skill has {d} DOF ({})",
                        x0.len(),
                        self.dof_names.join(",")
                    )));
                }
                let s0 = stepper.infer_start_phase(x0, None, self.start_phase_method);
                stepper.reset(s0, x0, &zeros)?;
            }
            None => stepper.reset(
                self.reference_start_phase,
                &self.reference_start,
                &self.reference_start_velocity,
            )?,
        }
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
        let n_out = (duration_s * rate_hz).round() as usize + 1;
        if n_out > 50_000_000 {
            return Err(LearnError::Usage(format!(
                "rollout of {n_out} samples is too long"
            )));
        }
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
            }
        }
        Ok(traj)
    }
}
