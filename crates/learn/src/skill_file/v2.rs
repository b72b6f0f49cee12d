//! Format version 2, the one written: what execution needs, in records of the file's own
//! (enumerations as their documented names, counts as `u64`), independent of the in-memory types
//! and of the learning options, which are kept only as JSON text (`learn_settings`).
//! docs/skill-format.md describes every field.

use super::{field_err, gmm_from};
use crate::canonical::{CanonicalSystem, SkillKind};
use crate::error::Result;
use crate::options::{Amplitude, Method, StartPhaseMethod};
use crate::phase_em::PhaseSpan;
use crate::skill::{
    DmpParams, ForcingGate, InputRecord, LearnSummary, ModelGroup, Provenance, Reproduction, Skill,
    SkillModel,
};
use crate::transform::Gains;
use serde::{Deserialize, Serialize};

#[derive(Serialize, Deserialize)]
pub(super) struct DmpV2 {
    /// `discrete` or `rhythmic`.
    clock: String,
    /// `α_s` (discrete) or `ω` (rhythmic).
    clock_rate: f64,
    alpha_x: f64,
    beta_x: f64,
    tau: f64,
    goal: Vec<f64>,
    amplitude: Vec<f64>,
    /// `one`, `goal-minus-start` or `similarity`.
    scaling: String,
    /// `none` or `after-end`.
    gate: String,
}

#[derive(Serialize, Deserialize)]
pub(super) struct GroupV2 {
    dim: u64,
    weights: Vec<f64>,
    means: Vec<f64>,
    covs: Vec<f64>,
    circular: Vec<bool>,
    phase_dim: u64,
    dofs: Vec<u64>,
    forcing_dims: Option<Vec<u64>>,
    position_dims: Option<Vec<u64>>,
}

#[derive(Serialize, Deserialize)]
pub(super) struct InputV2 {
    name: String,
    blake3: String,
    samples: u64,
    duration_s: f64,
}

#[derive(Serialize, Deserialize)]
pub(super) struct SummaryV2 {
    components: Vec<u64>,
    iterations: Vec<u64>,
    log_likelihood: Vec<f64>,
    /// `(start, span)` per demonstration.
    spans: Vec<(f64, f64)>,
}

/// The version-2 skill.
#[derive(Serialize, Deserialize)]
pub(super) struct SkillV2 {
    /// `discrete` or `rhythmic`.
    kind: String,
    /// `em-dmp`, `em-dmp-paper`, `dtw-gmr` or `dtw-dmp`.
    method: String,
    dof_names: Vec<String>,
    units: Vec<String>,
    dmp: DmpV2,
    /// `dmp` or `position-gmr`.
    reproduction: String,
    groups: Vec<GroupV2>,
    reference_period_s: f64,
    reference_start: Vec<f64>,
    reference_start_velocity: Vec<f64>,
    reference_start_phase: f64,
    /// `least-acceleration` or `posterior`.
    start_phase_method: String,
    learn_settings: String,
    software_version: String,
    inputs: Vec<InputV2>,
    reference_input: u64,
    summary: SummaryV2,
}

fn n64(v: usize) -> u64 {
    v as u64
}

fn us(name: &str, v: u64) -> Result<usize> {
    usize::try_from(v).map_err(|_| field_err(name, format!("{v} is too large")))
}

fn us_vec(name: &str, v: Vec<u64>) -> Result<Vec<usize>> {
    v.into_iter().map(|x| us(name, x)).collect()
}

fn pick<T: Copy>(name: &str, value: &str, table: &[(&str, T)]) -> Result<T> {
    table
        .iter()
        .find(|(n, _)| *n == value)
        .map(|(_, v)| *v)
        .ok_or_else(|| {
            let names: Vec<&str> = table.iter().map(|(n, _)| *n).collect();
            field_err(
                name,
                format!(
                    "`{}` is not one of {}",
                    crate::demo::truncated(value),
                    names.join(", ")
                ),
            )
        })
}

const KINDS: [(&str, SkillKind); 2] = [
    ("discrete", SkillKind::Discrete),
    ("rhythmic", SkillKind::Rhythmic),
];
const SCALINGS: [(&str, Amplitude); 3] = [
    ("one", Amplitude::One),
    ("goal-minus-start", Amplitude::GoalMinusStart),
    ("similarity", Amplitude::Similarity),
];
const GATES: [(&str, ForcingGate); 2] = [
    ("none", ForcingGate::None),
    ("after-end", ForcingGate::AfterEnd),
];
const REPRODUCTIONS: [(&str, Reproduction); 2] = [
    ("dmp", Reproduction::Dmp),
    ("position-gmr", Reproduction::PositionGmr),
];
const START_PHASES: [(&str, StartPhaseMethod); 2] = [
    ("least-acceleration", StartPhaseMethod::LeastAcceleration),
    ("posterior", StartPhaseMethod::Posterior),
];
const METHODS: [(&str, Method); 4] = [
    ("em-dmp", Method::EmDmp),
    ("em-dmp-paper", Method::EmDmpPaper),
    ("dtw-gmr", Method::DtwGmr),
    ("dtw-dmp", Method::DtwDmp),
];

fn name_of<T: PartialEq + Copy>(table: &[(&'static str, T)], v: T) -> &'static str {
    table
        .iter()
        .find(|(_, x)| *x == v)
        .map(|(n, _)| *n)
        .unwrap_or("")
}

impl SkillV2 {
    /// The record of `skill`.
    pub(super) fn of(skill: &Skill) -> Self {
        let (clock, clock_rate) = match skill.dmp.canonical {
            CanonicalSystem::Discrete { alpha_s } => ("discrete", alpha_s),
            CanonicalSystem::Rhythmic { omega } => ("rhythmic", omega),
        };
        Self {
            kind: name_of(&KINDS, skill.kind).into(),
            method: name_of(&METHODS, skill.method).into(),
            dof_names: skill.dof_names.clone(),
            units: skill.units.clone(),
            dmp: DmpV2 {
                clock: clock.into(),
                clock_rate,
                alpha_x: skill.dmp.gains.alpha_x,
                beta_x: skill.dmp.gains.beta_x,
                tau: skill.dmp.tau,
                goal: skill.dmp.goal.clone(),
                amplitude: skill.dmp.amplitude.clone(),
                scaling: name_of(&SCALINGS, skill.dmp.scaling).into(),
                gate: name_of(&GATES, skill.dmp.gate).into(),
            },
            reproduction: name_of(&REPRODUCTIONS, skill.model.reproduction).into(),
            groups: skill
                .model
                .groups
                .iter()
                .map(|g| {
                    let k = g.gmm.k();
                    GroupV2 {
                        dim: n64(g.gmm.dim()),
                        weights: g.gmm.weights().to_vec(),
                        means: (0..k).flat_map(|c| g.gmm.mean(c).to_vec()).collect(),
                        covs: (0..k).flat_map(|c| g.gmm.cov(c).to_vec()).collect(),
                        circular: g.gmm.circular().to_vec(),
                        phase_dim: n64(g.phase_dim),
                        dofs: g.dofs.iter().map(|&v| n64(v)).collect(),
                        forcing_dims: g
                            .forcing_dims
                            .as_ref()
                            .map(|v| v.iter().map(|&x| n64(x)).collect()),
                        position_dims: g
                            .position_dims
                            .as_ref()
                            .map(|v| v.iter().map(|&x| n64(x)).collect()),
                    }
                })
                .collect(),
            reference_period_s: skill.reference_period_s,
            reference_start: skill.reference_start.clone(),
            reference_start_velocity: skill.reference_start_velocity.clone(),
            reference_start_phase: skill.reference_start_phase,
            start_phase_method: name_of(&START_PHASES, skill.start_phase_method).into(),
            learn_settings: skill.learn_settings.clone(),
            software_version: skill.provenance.software_version.clone(),
            inputs: skill
                .provenance
                .inputs
                .iter()
                .map(|r| InputV2 {
                    name: r.name.clone(),
                    blake3: r.blake3.clone(),
                    samples: n64(r.samples),
                    duration_s: r.duration_s,
                })
                .collect(),
            reference_input: n64(skill.provenance.reference),
            summary: SummaryV2 {
                components: skill.summary.components.iter().map(|&v| n64(v)).collect(),
                iterations: skill.summary.iterations.iter().map(|&v| n64(v)).collect(),
                log_likelihood: skill.summary.log_likelihood.clone(),
                spans: skill
                    .summary
                    .spans
                    .iter()
                    .map(|s| (s.start, s.span))
                    .collect(),
            },
        }
    }

    /// The skill. Names and shapes are checked here (each GMM is rebuilt through its checked
    /// constructor); ranges by [`Skill::validate`] afterwards.
    pub(super) fn into_skill(self) -> Result<Skill> {
        let kind = pick("kind", &self.kind, &KINDS)?;
        let canonical = match pick("dmp.clock", &self.dmp.clock, &KINDS)? {
            SkillKind::Discrete => CanonicalSystem::Discrete {
                alpha_s: self.dmp.clock_rate,
            },
            SkillKind::Rhythmic => CanonicalSystem::Rhythmic {
                omega: self.dmp.clock_rate,
            },
        };
        let groups = self
            .groups
            .into_iter()
            .enumerate()
            .map(|(i, g)| {
                let at = |f: &str| format!("groups[{i}].{f}");
                let opt = |f: &str, v: Option<Vec<u64>>| v.map(|v| us_vec(&at(f), v)).transpose();
                Ok(ModelGroup {
                    gmm: gmm_from(
                        i,
                        us(&at("dim"), g.dim)?,
                        g.weights,
                        g.means,
                        g.covs,
                        g.circular,
                    )?,
                    phase_dim: us(&at("phase_dim"), g.phase_dim)?,
                    dofs: us_vec(&at("dofs"), g.dofs)?,
                    forcing_dims: opt("forcing_dims", g.forcing_dims)?,
                    position_dims: opt("position_dims", g.position_dims)?,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Skill {
            kind,
            method: pick("method", &self.method, &METHODS)?,
            dof_names: self.dof_names,
            units: self.units,
            dmp: DmpParams {
                canonical,
                gains: Gains {
                    alpha_x: self.dmp.alpha_x,
                    beta_x: self.dmp.beta_x,
                },
                tau: self.dmp.tau,
                goal: self.dmp.goal,
                amplitude: self.dmp.amplitude,
                scaling: pick("dmp.scaling", &self.dmp.scaling, &SCALINGS)?,
                gate: pick("dmp.gate", &self.dmp.gate, &GATES)?,
            },
            model: SkillModel {
                reproduction: pick("reproduction", &self.reproduction, &REPRODUCTIONS)?,
                groups,
            },
            reference_period_s: self.reference_period_s,
            reference_start: self.reference_start,
            reference_start_velocity: self.reference_start_velocity,
            reference_start_phase: self.reference_start_phase,
            start_phase_method: pick(
                "start_phase_method",
                &self.start_phase_method,
                &START_PHASES,
            )?,
            learn_settings: self.learn_settings,
            provenance: Provenance {
                software_version: self.software_version,
                inputs: self
                    .inputs
                    .into_iter()
                    .map(|r| {
                        Ok(InputRecord {
                            name: r.name,
                            blake3: r.blake3,
                            samples: us("inputs.samples", r.samples)?,
                            duration_s: r.duration_s,
                        })
                    })
                    .collect::<Result<_>>()?,
                reference: us("reference_input", self.reference_input)?,
            },
            summary: LearnSummary {
                components: us_vec("summary.components", self.summary.components)?,
                iterations: us_vec("summary.iterations", self.summary.iterations)?,
                log_likelihood: self.summary.log_likelihood,
                spans: self
                    .summary
                    .spans
                    .into_iter()
                    .map(|(start, span)| PhaseSpan { start, span })
                    .collect(),
            },
        })
    }
}
