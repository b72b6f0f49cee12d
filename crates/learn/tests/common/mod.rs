//! Helpers shared by the integration tests (included with `mod common;`).
#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use reprise_learn::skill::{InputRecord, LearnSummary, ModelGroup, Provenance};
use reprise_learn::{
    Amplitude, CanonicalSystem, DmpParams, ForcingGate, Gains, Gmm, Reproduction, Skill, SkillKind,
    SkillModel, StartPhaseMethod,
};

/// A one-DOF skill whose GMM is a single Gaussian over `[F, x, s]` with mean `[f0, x0, s0]` and
/// no correlation, so that GMR gives `F ≡ f0`.
pub fn constant_forcing_skill(kind: SkillKind, goal: f64, f0: f64) -> Skill {
    let canonical = match kind {
        SkillKind::Rhythmic => CanonicalSystem::rhythmic(),
        SkillKind::Discrete => CanonicalSystem::discrete(0.01),
    };
    let gmm = Gmm::new(
        3,
        vec![1.0],
        vec![f0, goal, 1.0],
        vec![1.0, 0.0, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 1.0],
        vec![false, false, kind == SkillKind::Rhythmic],
    )
    .unwrap();
    Skill {
        kind,
        method: reprise_learn::Method::EmDmp,
        dof_names: vec!["x".into()],
        units: vec!["m".into()],
        dmp: DmpParams {
            canonical,
            gains: Gains::default(),
            tau: 0.5,
            goal: vec![goal],
            amplitude: vec![1.0],
            scaling: Amplitude::One,
            gate: match kind {
                SkillKind::Discrete => ForcingGate::AfterEnd,
                SkillKind::Rhythmic => ForcingGate::None,
            },
        },
        model: SkillModel {
            reproduction: Reproduction::Dmp,
            groups: vec![ModelGroup {
                gmm,
                phase_dim: 2,
                dofs: vec![0],
                forcing_dims: Some(vec![0]),
                position_dims: Some(vec![1]),
            }],
        },
        reference_period_s: 2.0,
        reference_start: vec![goal + 0.1],
        reference_start_velocity: vec![0.0],
        reference_start_phase: canonical.initial_phase(),
        start_phase_method: StartPhaseMethod::Posterior,
        learn_settings: String::new(),
        provenance: Provenance {
            software_version: "test".into(),
            inputs: vec![InputRecord {
                name: "none".into(),
                blake3: String::new(),
                samples: 0,
                duration_s: 0.0,
            }],
            reference: 0,
        },
        summary: LearnSummary {
            components: vec![1],
            iterations: vec![0],
            log_likelihood: vec![0.0],
            spans: vec![],
        },
    }
}
