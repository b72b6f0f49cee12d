//! # reprise-learn
//!
//! The learning core of Reprise: Dynamic Movement Primitives whose forcing terms are encoded by a
//! Gaussian mixture, fitted with an EM that treats the phase of every demonstration but one as
//! missing, so that demonstrations differing in speed, start point and completeness are aligned
//! and encoded at once ("Novel Learning From Demonstration Approach for Repetitive Teleoperation
//! Tasks", section III; our defaults and every deviation are in `docs/method.md`).
//!
//! ```no_run
//! use reprise_learn::{learn, read_demonstrations, skill_file, LearnOptions, RolloutLength, SkillKind, SkillStepper};
//! let demos = read_demonstrations(&["examples/demos/take1.csv", "examples/demos/take2.csv"])?;
//! let learned = learn(&demos, &LearnOptions::new(SkillKind::Rhythmic), &mut |_| {})?;
//! learned.skill.save("peg.skill", skill_file::Format::Binary)?;
//! // Offline: a pure rollout of one cycle at 100 Hz.
//! let traj = learned.skill.rollout(None, RolloutLength::Cycles(1.0), 100.0)?;
//! // Online, at 1 kHz: build once, step every tick (no allocation).
//! let mut stepper = SkillStepper::new(&learned.skill)?;
//! let x0 = traj.x[0].clone();
//! let s0 = stepper.infer_start_phase(&x0, None, learned.skill.start_phase_method);
//! stepper.reset(s0, &x0, &[0.0, 0.0, 0.0])?;
//! let out = stepper.step(0.001, None);
//! println!("command {:?}", out.x);
//! # Ok::<(), reprise_learn::LearnError>(())
//! ```
//!
//! Modules, one concept each: [`demo`] (CSV), [`preprocess`] (resampling, Savitzky–Golay),
//! [`canonical`] and [`transform`] (the DMP), [`kmeans`], [`gmm`], [`gmr`], [`circular`],
//! [`phase_path`] and [`phase_em`] (alignment), `mean_path` and `realign` (the takes' mean path
//! and the realignment on it, internal), [`options`] (every setting, a leaf module),
//! [`prepare`] (the preparation every method shares), [`learn`] (the entry point and phase-EM
//! encoding), [`baselines`] (DTW alignment and encoding), [`skill`], [`skill_file`],
//! [`stepper`] (the 1 kHz executor and start-phase inference), [`rollout`] (offline execution),
//! [`adapt`] (re-registering a skill onto an operator's correction).

#![cfg_attr(test, allow(clippy::unwrap_used, clippy::expect_used))]
// `!(x > 0.0)` is how numerical code here rejects NaN along with non-positive values, and index
// loops mirror the equations they implement.
#![allow(clippy::neg_cmp_op_on_partial_ord, clippy::needless_range_loop)]

pub mod adapt;
pub mod baselines;
pub mod canonical;
pub mod cholesky;
pub mod circular;
pub mod demo;
pub mod dtw;
pub mod error;
pub mod gmm;
pub mod gmr;
pub mod kmeans;
pub mod learn;
pub(crate) mod mean_path;
pub mod options;
pub mod phase_em;
pub mod phase_path;
pub mod prepare;
pub mod preprocess;
mod realign;
mod regression_fit;
pub mod rollout;
pub mod simd;
pub mod skill;
pub mod skill_file;
pub mod stepper;
pub mod synth;
pub mod transform;

pub use canonical::{CanonicalSystem, SkillKind};
pub use demo::{check_consistent, read_demonstrations, Demonstration};
pub use error::{LearnError, Location, Result};
pub use gmm::{fit, fit_from, fit_from_weighted, fit_weighted, FitOptions, FitReport, Gmm};
pub use gmr::GmrQuery;
pub use learn::learn;
pub use options::{Amplitude, ForcingTargets, LearnOptions, Method, StartPhaseMethod};
pub use phase_em::{
    AlignOn, ComponentChoice, EmProgress, GlobalAlignment, GmmInit, IterationStat, ModelForm,
    PhaseEmOptions, PhaseSpan, PhaseUpdate, Stage,
};
pub use prepare::{LearnReport, Learned, TakeReport};
pub use preprocess::{SmoothOptions, TimeBase};
pub use rollout::{RolloutLength, RolloutStart, StartPhase, Trajectory};
pub use skill::{DmpParams, ForcingGate, Reproduction, Skill, SkillModel};
pub use skill_file::Format;
pub use stepper::{SkillStepper, StepOutput};
pub use transform::Gains;
