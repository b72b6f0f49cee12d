//! Format version 1, frozen: the layout `reprise-learn` 0.1 wrote (the in-memory skill and its
//! learning options serialised as they were then). Read only; converted to a [`Skill`] that
//! executes exactly as it did (no forcing gate, the amplitude as learned). Do not change these
//! types: bincode reads them by position.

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
pub(super) enum KindV1 {
    Discrete,
    Rhythmic,
}

#[derive(Serialize, Deserialize)]
pub(super) enum MethodV1 {
    EmDmp,
    EmDmpPaper,
    DtwGmr,
    DtwDmp,
}

#[derive(Serialize, Deserialize)]
pub(super) enum CanonicalV1 {
    Discrete { alpha_s: f64 },
    Rhythmic { omega: f64 },
}

#[derive(Serialize, Deserialize)]
pub(super) struct GainsV1 {
    alpha_x: f64,
    beta_x: f64,
}

#[derive(Serialize, Deserialize)]
pub(super) struct DmpV1 {
    canonical: CanonicalV1,
    gains: GainsV1,
    tau: f64,
    goal: Vec<f64>,
    amplitude: Vec<f64>,
}

#[derive(Serialize, Deserialize)]
pub(super) enum ReproductionV1 {
    Dmp,
    PositionGmr,
}

#[derive(Serialize, Deserialize)]
pub(super) struct GmmV1 {
    dim: usize,
    weights: Vec<f64>,
    means: Vec<f64>,
    covs: Vec<f64>,
    circular: Vec<bool>,
}

#[derive(Serialize, Deserialize)]
pub(super) struct GroupV1 {
    gmm: GmmV1,
    phase_dim: usize,
    dofs: Vec<usize>,
    forcing_dims: Option<Vec<usize>>,
    position_dims: Option<Vec<usize>>,
}

#[derive(Serialize, Deserialize)]
pub(super) struct ModelV1 {
    reproduction: ReproductionV1,
    groups: Vec<GroupV1>,
}

#[derive(Serialize, Deserialize)]
pub(super) enum StartPhaseV1 {
    LeastAcceleration,
    Posterior,
}

#[derive(Serialize, Deserialize)]
pub(super) enum TimeBaseV1 {
    CommonRate { rate_hz: f64 },
    FixedSamples { n: usize },
}

#[derive(Serialize, Deserialize)]
pub(super) struct SmoothV1 {
    window_s: f64,
    order: usize,
}

#[derive(Serialize, Deserialize, PartialEq, Eq, Clone, Copy)]
pub(super) enum AmplitudeV1 {
    One,
    GoalMinusStart,
    Auto,
}

#[derive(Serialize, Deserialize)]
pub(super) enum ModelFormV1 {
    Joint,
    PerDof,
}

#[derive(Serialize, Deserialize)]
pub(super) enum AlignmentV1 {
    None,
    ReferenceModel,
}

#[derive(Serialize, Deserialize)]
pub(super) enum UpdateV1 {
    MonotonePath {
        clip_nats: f64,
        grid: usize,
        max_speed: f64,
    },
    Expectation {
        monotone_projection: bool,
    },
}

#[derive(Serialize, Deserialize)]
pub(super) enum ComponentsV1 {
    Fixed(usize),
    Bic { min: usize, max: usize, step: usize },
}

#[derive(Serialize, Deserialize)]
pub(super) enum InitV1 {
    PhaseBins,
    KMeansPlusPlus,
}

#[derive(Serialize, Deserialize)]
pub(super) struct EmV1 {
    model: ModelFormV1,
    alignment: AlignmentV1,
    update: UpdateV1,
    components: ComponentsV1,
    init: InitV1,
    max_iterations: usize,
    tolerance: f64,
    phase_tolerance: f64,
    inner_iterations: usize,
    reg_relative: f64,
    seed: u64,
}

#[derive(Serialize, Deserialize)]
pub(super) struct OptionsV1 {
    kind: KindV1,
    method: MethodV1,
    reference: usize,
    time_base: TimeBaseV1,
    smooth: SmoothV1,
    gains: GainsV1,
    amplitude: AmplitudeV1,
    discrete_s_end: f64,
    em: EmV1,
    units: String,
    start_phase: StartPhaseV1,
    retime_forcing: bool,
}

#[derive(Serialize, Deserialize)]
pub(super) struct InputV1 {
    name: String,
    blake3: String,
    samples: usize,
    duration_s: f64,
}

#[derive(Serialize, Deserialize)]
pub(super) struct ProvenanceV1 {
    software_version: String,
    inputs: Vec<InputV1>,
    reference: usize,
}

#[derive(Serialize, Deserialize)]
pub(super) struct SpanV1 {
    start: f64,
    span: f64,
}

#[derive(Serialize, Deserialize)]
pub(super) struct SummaryV1 {
    components: Vec<usize>,
    iterations: Vec<usize>,
    log_likelihood: Vec<f64>,
    spans: Vec<SpanV1>,
}

/// The version-1 skill.
#[derive(Serialize, Deserialize)]
pub(super) struct SkillV1 {
    kind: KindV1,
    method: MethodV1,
    dof_names: Vec<String>,
    units: Vec<String>,
    dmp: DmpV1,
    model: ModelV1,
    reference_period_s: f64,
    reference_start: Vec<f64>,
    reference_start_velocity: Vec<f64>,
    reference_start_phase: f64,
    start_phase_method: StartPhaseV1,
    options: OptionsV1,
    provenance: ProvenanceV1,
    summary: SummaryV1,
}

impl SkillV1 {
    /// The skill, executing as version 1 did. Shapes are checked here (a GMM is rebuilt through
    /// its checked constructor); ranges by [`Skill::validate`] afterwards.
    pub(super) fn into_skill(self) -> Result<Skill> {
        let kind = match self.kind {
            KindV1::Discrete => SkillKind::Discrete,
            KindV1::Rhythmic => SkillKind::Rhythmic,
        };
        let method = match self.method {
            MethodV1::EmDmp => Method::EmDmp,
            MethodV1::EmDmpPaper => Method::EmDmpPaper,
            MethodV1::DtwGmr => Method::DtwGmr,
            MethodV1::DtwDmp => Method::DtwDmp,
        };
        // Version 1 resolved `Auto` to `a = g − x₀` for discrete skills.
        let scaling = match (self.options.amplitude, kind) {
            (AmplitudeV1::One, _) => Amplitude::One,
            (AmplitudeV1::GoalMinusStart, _) => Amplitude::GoalMinusStart,
            (AmplitudeV1::Auto, SkillKind::Discrete) => Amplitude::GoalMinusStart,
            (AmplitudeV1::Auto, SkillKind::Rhythmic) => Amplitude::One,
        };
        let learn_settings = serde_json::to_string(&self.options)
            .map_err(|e| field_err("options", e.to_string()))?;
        let groups = self
            .model
            .groups
            .into_iter()
            .enumerate()
            .map(|(i, g)| {
                Ok(ModelGroup {
                    gmm: gmm_from(
                        i,
                        g.gmm.dim,
                        g.gmm.weights,
                        g.gmm.means,
                        g.gmm.covs,
                        g.gmm.circular,
                    )?,
                    phase_dim: g.phase_dim,
                    dofs: g.dofs,
                    forcing_dims: g.forcing_dims,
                    position_dims: g.position_dims,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Skill {
            kind,
            method,
            dof_names: self.dof_names,
            units: self.units,
            dmp: DmpParams {
                canonical: match self.dmp.canonical {
                    CanonicalV1::Discrete { alpha_s } => CanonicalSystem::Discrete { alpha_s },
                    CanonicalV1::Rhythmic { omega } => CanonicalSystem::Rhythmic { omega },
                },
                gains: Gains {
                    alpha_x: self.dmp.gains.alpha_x,
                    beta_x: self.dmp.gains.beta_x,
                },
                tau: self.dmp.tau,
                goal: self.dmp.goal,
                amplitude: self.dmp.amplitude,
                scaling,
                gate: ForcingGate::None,
            },
            model: SkillModel {
                reproduction: match self.model.reproduction {
                    ReproductionV1::Dmp => Reproduction::Dmp,
                    ReproductionV1::PositionGmr => Reproduction::PositionGmr,
                },
                groups,
            },
            reference_period_s: self.reference_period_s,
            reference_start: self.reference_start,
            reference_start_velocity: self.reference_start_velocity,
            reference_start_phase: self.reference_start_phase,
            start_phase_method: match self.start_phase_method {
                StartPhaseV1::LeastAcceleration => StartPhaseMethod::LeastAcceleration,
                StartPhaseV1::Posterior => StartPhaseMethod::Posterior,
            },
            learn_settings,
            provenance: Provenance {
                software_version: self.provenance.software_version,
                inputs: self
                    .provenance
                    .inputs
                    .into_iter()
                    .map(|r| InputRecord {
                        name: r.name,
                        blake3: r.blake3,
                        samples: r.samples,
                        duration_s: r.duration_s,
                    })
                    .collect(),
                reference: self.provenance.reference,
            },
            summary: LearnSummary {
                components: self.summary.components,
                iterations: self.summary.iterations,
                log_likelihood: self.summary.log_likelihood,
                spans: self
                    .summary
                    .spans
                    .into_iter()
                    .map(|s| PhaseSpan {
                        start: s.start,
                        span: s.span,
                    })
                    .collect(),
            },
        })
    }
}
