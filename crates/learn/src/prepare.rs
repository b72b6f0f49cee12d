//! The preparation every method shares: preprocessing, the DMP constants taken from the
//! reference (`τ`, goal or anchor, amplitude), forcing-term targets, and the assembly of the
//! [`Skill`] and [`Learned`] from a method's model. The methods differ only in how they align the
//! takes and what they encode ([`crate::learn()`] for phase-EM, [`crate::baselines`] for DTW), so
//! "only the alignment differs" holds by construction.

use crate::canonical::{CanonicalSystem, SkillKind};
use crate::demo::{check_consistent, Demonstration};
use crate::error::{LearnError, Result};
use crate::options::{Amplitude, LearnOptions};
use crate::phase_em::{IterationStat, PhaseSpan};
use crate::preprocess::{preprocess, Processed};
use crate::skill::{DmpParams, ForcingGate, LearnSummary, Provenance, Skill, SkillModel};
use crate::transform::forcing_target;
use serde::{Deserialize, Serialize};

/// A take whose every DOF spans less than this, in the skill's units (0.1 mm in metres), does
/// not move: learning refuses it rather than fit a model to sensor noise.
pub const MIN_MOTION: f64 = 1e-4;

/// Per-demonstration results.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TakeReport {
    /// Name (file) of the demonstration.
    pub name: String,
    /// Learning-grid times, s from the take's start (real time, before any fixed-n stretching).
    pub t_s: Vec<f64>,
    /// Estimated unwrapped progress per model group and sample (cycles for rhythmic).
    pub progress: Vec<Vec<f64>>,
    /// Estimated span per model group.
    pub spans: Vec<PhaseSpan>,
}

/// Everything learning reports.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LearnReport {
    /// Per model group: diagnostics of every phase-EM iteration.
    pub iterations: Vec<Vec<IterationStat>>,
    /// Per model group: `(K, BIC)` candidates when K was chosen from the data.
    pub bic: Vec<Vec<(usize, f64)>>,
    /// Per model group: components used.
    pub components: Vec<usize>,
    /// Per model group: converged before the cap.
    pub converged: Vec<bool>,
    /// Per demonstration.
    pub takes: Vec<TakeReport>,
}

/// `v₀` of the alignment's soft direction, relative to the reference's RMS speed: faster than
/// `v₀` a sample's direction is nearly a unit vector whatever its speed.
pub const DIRECTION_KNEE: f64 = 0.3;

/// `|ẋ|²` of sample `i` over `dofs`.
fn speed2(p: &Processed, dofs: &[usize], i: usize) -> f64 {
    dofs.iter()
        .filter_map(|&d| p.xd.get(d).and_then(|v| v.get(i)))
        .map(|v| v * v)
        .sum()
}

/// A skill and how it was learned.
#[derive(Debug, Clone, PartialEq)]
pub struct Learned {
    /// The skill.
    pub skill: Skill,
    /// The report.
    pub report: LearnReport,
}

/// The takes after the preprocessing every method shares, and the DMP constants taken from the
/// reference.
pub(crate) struct Prepared {
    pub processed: Vec<Processed>,
    pub reference: usize,
    pub dof: usize,
    pub period_s: f64,
    pub tau: f64,
    pub canonical: CanonicalSystem,
    pub goal: Vec<f64>,
    pub amplitude: Vec<f64>,
}

impl Prepared {
    /// Checks `opts`, preprocesses `demos` (time base, smoothing) and derives `τ = 1/T_ref`, the
    /// goal (discrete: the reference's last position) or anchor (rhythmic: its mean position)
    /// and the amplitude term (per DOF `g − x₀` for [`Amplitude::GoalMinusStart`], else 1).
    pub(crate) fn new(demos: &[Demonstration], opts: &LearnOptions) -> Result<Self> {
        opts.validate()?;
        check_consistent(demos)?;
        for d in demos {
            let span = d
                .columns
                .iter()
                .map(|c| {
                    let (lo, hi) = c
                        .iter()
                        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
                            (lo.min(*v), hi.max(*v))
                        });
                    hi - lo
                })
                .fold(0.0f64, f64::max);
            if !(span >= MIN_MOTION) {
                return Err(LearnError::Inconsistent(format!(
                    "{}: the take does not move (every DOF spans less than {MIN_MOTION}, at most \
                     {span:.1e}): there is nothing to learn; check the recording",
                    d.name
                )));
            }
        }
        let r = opts.reference;
        let reference = demos.get(r).ok_or_else(|| {
            LearnError::InvalidOption(format!(
                "reference {r} but only {} demonstrations",
                demos.len()
            ))
        })?;
        let dof = reference.dof();
        let t_ref = reference.duration_s();
        let processed: Vec<Processed> = demos
            .iter()
            .map(|d| preprocess(d, opts.time_base, opts.smooth, t_ref))
            .collect::<Result<_>>()?;
        let pref = processed.get(r).ok_or_else(|| {
            LearnError::Inconsistent(format!(
                "{}: reference lost in preprocessing",
                reference.name
            ))
        })?;
        if pref.len() < 4 || processed.iter().any(|p| p.len() < 4) {
            return Err(LearnError::Usage(
                "a take has fewer than 4 samples after preprocessing".into(),
            ));
        }
        let period_s = pref.t_s.last().copied().unwrap_or(0.0);
        if !(period_s > 0.0) {
            return Err(LearnError::Inconsistent(format!(
                "{}: reference too short",
                reference.name
            )));
        }
        let canonical = match opts.kind {
            SkillKind::Rhythmic => CanonicalSystem::rhythmic(),
            SkillKind::Discrete => CanonicalSystem::discrete(opts.discrete_s_end),
        };
        let n_ref = pref.len();
        let goal: Vec<f64> = pref
            .x
            .iter()
            .map(|col| match opts.kind {
                SkillKind::Rhythmic => col.iter().sum::<f64>() / n_ref as f64,
                SkillKind::Discrete => col.last().copied().unwrap_or(0.0),
            })
            .collect();
        let mode = opts.amplitude.resolve(opts.kind);
        let amplitude: Vec<f64> = pref
            .x
            .iter()
            .zip(&goal)
            .map(|(col, g)| match mode {
                Amplitude::GoalMinusStart => {
                    let a = g - col.first().copied().unwrap_or(0.0);
                    let scale = col.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-12);
                    if a.abs() > 1e-6 * scale {
                        a
                    } else {
                        1.0
                    }
                }
                _ => 1.0,
            })
            .collect();
        Ok(Self {
            processed,
            reference: r,
            dof,
            period_s,
            tau: 1.0 / period_s,
            canonical,
            goal,
            amplitude,
        })
    }

    /// Samples in the reference after preprocessing.
    pub(crate) fn n_ref(&self) -> usize {
        self.processed
            .get(self.reference)
            .map(Processed::len)
            .unwrap_or(0)
    }

    /// Positions of take `j`, row-major `n × dof`.
    pub(crate) fn positions(&self, j: usize) -> Vec<f64> {
        let Some(p) = self.processed.get(j) else {
            return Vec::new();
        };
        let mut rows = Vec::with_capacity(p.len() * self.dof);
        for i in 0..p.len() {
            rows.extend(p.x.iter().map(|col| col[i]));
        }
        rows
    }

    /// Forcing-term target of DOF `d` of take `j` at sample `i` with the reference's `τ`, goal
    /// and amplitude: `F = ẍ/(τ² a) − α_x(β_x(g − x) − ẋ/τ)/a` (paper III-B). The discrete
    /// gate ([`ForcingGate`]) is 1 over every demonstrated phase, so it does not enter here.
    fn target(&self, opts: &LearnOptions, p: &Processed, d: usize, i: usize) -> f64 {
        forcing_target(
            opts.gains,
            self.tau,
            self.goal[d],
            self.amplitude[d],
            p.x[d][i],
            p.xd[d][i],
            p.xdd[d][i],
        )
    }

    /// Forcing-term targets of take `j`, row-major `n × dof`.
    pub(crate) fn forcing(&self, j: usize, opts: &LearnOptions) -> Vec<f64> {
        let Some(p) = self.processed.get(j) else {
            return Vec::new();
        };
        let mut rows = Vec::with_capacity(p.len() * self.dof);
        for i in 0..p.len() {
            for d in 0..self.dof {
                rows.push(self.target(opts, p, d, i));
            }
        }
        rows
    }

    /// Rows `[F_1..F_D, x_1..x_D]` of take `j`, row-major.
    pub(crate) fn features(&self, j: usize, opts: &LearnOptions) -> Vec<f64> {
        let Some(p) = self.processed.get(j) else {
            return Vec::new();
        };
        let mut rows = Vec::with_capacity(p.len() * 2 * self.dof);
        for i in 0..p.len() {
            for d in 0..self.dof {
                rows.push(self.target(opts, p, d, i));
            }
            for d in 0..self.dof {
                rows.push(p.x[d][i]);
            }
        }
        rows
    }

    /// Alignment features `[x_d.., d_d..]` of take `j` over `dofs`, row-major, with the soft
    /// unit direction `d = ẋ/√(|ẋ|² + v₀²)` and `v₀` = [`DIRECTION_KNEE`] × the reference's RMS
    /// speed over `dofs` ([`crate::AlignOn::PositionsAndDirection`]).
    pub(crate) fn direction_features(&self, j: usize, dofs: &[usize]) -> Vec<f64> {
        let Some(p) = self.processed.get(j) else {
            return Vec::new();
        };
        let v0 = self.direction_knee_speed(dofs);
        let mut rows = Vec::with_capacity(p.len() * 2 * dofs.len());
        for i in 0..p.len() {
            let scale = 1.0 / (speed2(p, dofs, i) + v0 * v0).sqrt();
            rows.extend(dofs.iter().map(|&d| p.x[d][i]));
            rows.extend(dofs.iter().map(|&d| p.xd[d][i] * scale));
        }
        rows
    }

    /// `v₀` of [`Prepared::direction_features`]: [`DIRECTION_KNEE`] × the reference's RMS speed
    /// over `dofs` (positive even for a still reference, which the motion check refuses
    /// earlier anyway).
    pub(crate) fn direction_knee_speed(&self, dofs: &[usize]) -> f64 {
        let Some(r) = self.processed.get(self.reference) else {
            return f64::MIN_POSITIVE;
        };
        let mean2 = (0..r.len()).map(|i| speed2(r, dofs, i)).sum::<f64>() / r.len().max(1) as f64;
        (DIRECTION_KNEE * mean2.sqrt()).max(f64::MIN_POSITIVE)
    }

    /// Learning-grid times of take `j` in real seconds.
    pub(crate) fn real_times(&self, j: usize) -> Vec<f64> {
        self.processed
            .get(j)
            .map(|p| p.t_s.iter().map(|t| t / p.time_scale).collect())
            .unwrap_or_default()
    }

    /// The skill of a method's `model`, with the DMP constants, the reference's start state and
    /// the provenance every method records alike; validated.
    pub(crate) fn skill(
        &self,
        demos: &[Demonstration],
        opts: &LearnOptions,
        model: SkillModel,
        summary: LearnSummary,
    ) -> Result<Skill> {
        let r = self.reference;
        let (reference, pref) = demos
            .get(r)
            .zip(self.processed.get(r))
            .ok_or_else(|| LearnError::Usage(format!("reference {r} missing")))?;
        let first = |cols: &[Vec<f64>]| -> Vec<f64> {
            cols.iter()
                .map(|c| c.first().copied().unwrap_or(0.0))
                .collect()
        };
        let skill = Skill {
            kind: opts.kind,
            method: opts.method,
            dof_names: reference.dof_names.clone(),
            units: vec![opts.units.clone(); self.dof],
            dmp: DmpParams {
                canonical: self.canonical,
                gains: opts.gains,
                tau: self.tau,
                goal: self.goal.clone(),
                amplitude: self.amplitude.clone(),
                scaling: opts.amplitude.resolve(opts.kind),
                gate: match opts.kind {
                    SkillKind::Discrete => ForcingGate::AfterEnd,
                    SkillKind::Rhythmic => ForcingGate::None,
                },
            },
            model,
            reference_period_s: self.period_s,
            reference_start: first(&pref.x),
            reference_start_velocity: first(&pref.xd),
            reference_start_phase: self.canonical.initial_phase(),
            start_phase_method: opts.start_phase,
            learn_settings: serde_json::to_string(opts).unwrap_or_default(),
            provenance: Provenance::of(demos, r),
            summary,
        };
        skill.validate()?;
        Ok(skill)
    }
}
