//! A learned skill: everything needed to execute it, and nothing about how it was found beyond
//! a summary, the settings used (as text) and provenance.
//!
//! Learned state ([`SkillModel`], [`DmpParams`]) is kept apart from configuration
//! ([`crate::LearnOptions`], recorded as JSON text in [`Skill::learn_settings`]). Files:
//! [`crate::skill_file`] (format: docs/skill-format.md). Execution: [`crate::SkillStepper`] and
//! [`Skill::rollout`].

use crate::canonical::{CanonicalSystem, SkillKind};
use crate::error::{LearnError, Result};
use crate::gmm::Gmm;
use crate::options::{Amplitude, LearnOptions, Method, StartPhaseMethod};
use crate::phase_em::PhaseSpan;
use crate::transform::Gains;
use serde::{Deserialize, Serialize};
use std::f64::consts::TAU;

/// How the forcing term is gated by the phase.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ForcingGate {
    /// `γ(s) = 1`: the forcing term is never switched off (rhythmic skills; discrete skills of
    /// format version 1, executed as they were learned).
    None,
    /// Discrete: `γ(s) = min(1, s/s_end)²`, `s_end` the phase at the end of the reference. It is 1
    /// over every demonstrated phase (so the targets learned are the ones executed) and falls
    /// to 0 after the reference's duration, so the DMP converges to its goal whatever the GMR
    /// extrapolates (docs/method.md, "Discrete skills").
    AfterEnd,
}

impl ForcingGate {
    /// `γ(s)` for a clock whose movement ends at `s_end`.
    #[inline]
    pub fn at(self, s: f64, s_end: f64) -> f64 {
        match self {
            ForcingGate::None => 1.0,
            ForcingGate::AfterEnd => {
                if s >= s_end {
                    1.0
                } else {
                    let r = (s / s_end).max(0.0);
                    r * r
                }
            }
        }
    }
}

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
    /// Amplitude term `a` per DOF that the forcing-term targets were divided by (the diagonal of
    /// the reference's scaling matrix; 1 unless [`Amplitude::GoalMinusStart`]).
    pub amplitude: Vec<f64>,
    /// How the forcing term follows a new start and goal (never [`Amplitude::Auto`]).
    pub scaling: Amplitude,
    /// Phase gate of the forcing term.
    pub gate: ForcingGate,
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
#[derive(Debug, Clone, PartialEq, Serialize)]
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
#[derive(Debug, Clone, PartialEq, Serialize)]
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
#[derive(Debug, Clone, PartialEq, Serialize)]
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
    /// The learning options, as JSON text (a record for people and tools; execution never
    /// reads it).
    pub learn_settings: String,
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

/// Largest magnitude accepted for a position, velocity, goal or amplitude, in the skill's units
/// (1 km for metres: far beyond any workspace, far below where `f64` arithmetic degrades).
pub const MAX_POSITION: f64 = 1e3;
/// Largest magnitude accepted for a GMM mean or covariance entry (forcing terms are large
/// numbers: `α_x β_x (g − x)` with `α_x β_x` up to 1e8).
pub const MAX_MODEL_VALUE: f64 = 1e12;
/// Range of the reference period, s.
pub const PERIOD_RANGE_S: (f64, f64) = (1e-2, 1e5);
/// Largest `α_x` or `β_x` accepted.
pub const MAX_GAIN: f64 = 1e4;

fn field(name: &str, what: String) -> LearnError {
    LearnError::Usage(format!("invalid skill: `{name}` {what}"))
}

fn check_values(name: &str, v: &[f64], len: usize, max_abs: f64) -> Result<()> {
    if v.len() != len {
        return Err(field(
            name,
            format!("has {} values, expected {len}", v.len()),
        ));
    }
    if let Some((i, x)) = v
        .iter()
        .enumerate()
        .find(|(_, x)| !(x.is_finite() && x.abs() <= max_abs))
    {
        return Err(field(
            name,
            format!("[{i}] = {x} is not finite or beyond ±{max_abs:e}"),
        ));
    }
    Ok(())
}

impl Skill {
    /// Number of DOF.
    pub fn dof(&self) -> usize {
        self.dof_names.len()
    }

    /// The options the skill was learned with, read back from [`Skill::learn_settings`] (to
    /// learn again the same way). Fails if this version cannot read them.
    pub fn learn_options(&self) -> Result<LearnOptions> {
        serde_json::from_str(&self.learn_settings).map_err(|e| {
            LearnError::Usage(format!(
                "the skill's learning settings cannot be read by this version: {}",
                crate::demo::truncated_to(&e.to_string(), 200)
            ))
        })
    }

    /// Checks every field: finite and in range, consistent shapes and indices, positive-definite
    /// covariances. Errors name the field. Run on every skill learned and every file loaded.
    pub fn validate(&self) -> Result<()> {
        let d = self.dof();
        if d == 0 {
            return Err(field("dof_names", "is empty".into()));
        }
        for (i, n) in self.dof_names.iter().enumerate() {
            if n.is_empty() || n.len() > 64 || n.chars().any(char::is_control) {
                return Err(field(
                    "dof_names",
                    format!("[{i}] must be 1–64 printable characters"),
                ));
            }
            if self.dof_names[..i].contains(n) {
                return Err(field("dof_names", format!("[{i}] `{n}` appears twice")));
            }
        }
        if self.units.len() != d || self.units.iter().any(|u| u.len() > 32) {
            return Err(field(
                "units",
                format!("needs {d} entries of at most 32 bytes"),
            ));
        }
        let p = self.reference_period_s;
        if !(p >= PERIOD_RANGE_S.0 && p <= PERIOD_RANGE_S.1) {
            return Err(field(
                "reference_period_s",
                format!(
                    "{p} is outside [{}, {}] s",
                    PERIOD_RANGE_S.0, PERIOD_RANGE_S.1
                ),
            ));
        }
        let tau = self.dmp.tau;
        if !(tau.is_finite() && tau > 0.0 && (tau * p - 1.0).abs() <= 1e-6) {
            return Err(field(
                "dmp.tau",
                format!("{tau} 1/s is not 1/reference_period_s ({})", 1.0 / p),
            ));
        }
        match self.dmp.canonical {
            CanonicalSystem::Rhythmic { omega } => {
                if !(omega > 0.0 && omega <= 1e3) {
                    return Err(field(
                        "dmp.canonical.omega",
                        format!("{omega} is not in (0, 1e3]"),
                    ));
                }
            }
            CanonicalSystem::Discrete { alpha_s } => {
                if !(alpha_s > 0.0 && alpha_s <= 30.0) {
                    return Err(field(
                        "dmp.canonical.alpha_s",
                        format!("{alpha_s} is not in (0, 30]"),
                    ));
                }
            }
        }
        if self.kind != self.dmp.canonical.kind() {
            return Err(field(
                "dmp.canonical",
                format!(
                    "is {} for a {} skill",
                    self.dmp.canonical.kind().as_str(),
                    self.kind.as_str()
                ),
            ));
        }
        let g = self.dmp.gains;
        for (name, v) in [
            ("dmp.gains.alpha_x", g.alpha_x),
            ("dmp.gains.beta_x", g.beta_x),
        ] {
            if !(v > 0.0 && v <= MAX_GAIN) {
                return Err(field(name, format!("{v} is not in (0, {MAX_GAIN:e}]")));
            }
        }
        check_values("dmp.goal", &self.dmp.goal, d, MAX_POSITION)?;
        check_values("dmp.amplitude", &self.dmp.amplitude, d, MAX_POSITION)?;
        if let Some(i) = self.dmp.amplitude.iter().position(|a| *a == 0.0) {
            return Err(field("dmp.amplitude", format!("[{i}] is 0")));
        }
        if self.dmp.scaling == Amplitude::Auto {
            return Err(field("dmp.scaling", "must be resolved (not Auto)".into()));
        }
        if self.kind == SkillKind::Rhythmic && self.dmp.gate != ForcingGate::None {
            return Err(field(
                "dmp.gate",
                "must be None for a rhythmic skill".into(),
            ));
        }
        check_values("reference_start", &self.reference_start, d, MAX_POSITION)?;
        check_values(
            "reference_start_velocity",
            &self.reference_start_velocity,
            d,
            MAX_POSITION,
        )?;
        let s0 = self.reference_start_phase;
        let s0_ok = match self.kind {
            SkillKind::Rhythmic => (0.0..TAU).contains(&s0),
            SkillKind::Discrete => s0 > 0.0 && s0 <= 1.0,
        };
        if !s0_ok {
            return Err(field(
                "reference_start_phase",
                format!("{s0} is outside the {} phase range", self.kind.as_str()),
            ));
        }
        if self.model.groups.is_empty() {
            return Err(field("model.groups", "is empty".into()));
        }
        let mut covered = vec![0usize; d];
        for (gi, g) in self.model.groups.iter().enumerate() {
            let at = |f: &str| format!("model.groups[{gi}].{f}");
            g.gmm
                .validate()
                .map_err(|e| field(&at("gmm"), e.to_string()))?;
            let dim = g.gmm.dim();
            for c in 0..g.gmm.k() {
                if g.gmm
                    .mean(c)
                    .iter()
                    .chain(g.gmm.cov(c))
                    .any(|v| v.abs() > MAX_MODEL_VALUE)
                {
                    return Err(field(
                        &at("gmm"),
                        format!("component {c} has a value beyond ±{MAX_MODEL_VALUE:e}"),
                    ));
                }
            }
            if g.phase_dim >= dim {
                return Err(field(
                    &at("phase_dim"),
                    format!("{} ≥ dim {dim}", g.phase_dim),
                ));
            }
            for (i, &c) in g.gmm.circular().iter().enumerate() {
                let want = i == g.phase_dim && self.dmp.canonical.is_circular();
                if c != want {
                    return Err(field(
                        &at("gmm.circular"),
                        format!("[{i}] is {c}; only a rhythmic phase is circular"),
                    ));
                }
            }
            if g.dofs.is_empty() {
                return Err(field(&at("dofs"), "is empty".into()));
            }
            let mut used = vec![false; dim];
            used[g.phase_dim] = true;
            for (name, dims) in [
                ("forcing_dims", &g.forcing_dims),
                ("position_dims", &g.position_dims),
            ] {
                let Some(v) = dims else { continue };
                if v.len() != g.dofs.len() {
                    return Err(field(
                        &at(name),
                        format!("has {} entries for {} DOF", v.len(), g.dofs.len()),
                    ));
                }
                for &i in v {
                    if i >= dim || used[i] {
                        return Err(field(
                            &at(name),
                            format!("dimension {i} is out of range or used twice"),
                        ));
                    }
                    used[i] = true;
                }
            }
            let needed = match self.model.reproduction {
                Reproduction::Dmp => g.forcing_dims.is_some(),
                Reproduction::PositionGmr => g.position_dims.is_some(),
            };
            if !needed {
                return Err(field(
                    &at("forcing_dims"),
                    "is missing: the reproduction needs it".into(),
                ));
            }
            for &dof in &g.dofs {
                if dof >= d {
                    return Err(field(&at("dofs"), format!("DOF {dof} ≥ {d}")));
                }
                covered[dof] += 1;
            }
        }
        if let Some(i) = covered.iter().position(|&c| c != 1) {
            return Err(field(
                "model.groups",
                format!(
                    "cover DOF {i} {} times; every DOF needs exactly one",
                    covered[i]
                ),
            ));
        }
        Ok(())
    }
}
