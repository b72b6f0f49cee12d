//! Learning a skill from demonstrations: preprocessing, forcing terms, phase-EM, and the
//! [`Skill`] that results.
//!
//! ```no_run
//! use reprise_learn::{learn, read_demonstrations, LearnOptions, SkillKind};
//! let demos = read_demonstrations(&["take1.csv", "take2.csv"])?;
//! let opts = LearnOptions::new(SkillKind::Rhythmic);
//! let learned = learn(&demos, &opts, &mut |_p| {})?;
//! println!("K = {:?}", learned.skill.summary.components);
//! # Ok::<(), reprise_learn::LearnError>(())
//! ```

use crate::canonical::{CanonicalSystem, SkillKind};
use crate::demo::{check_consistent, Demonstration};
use crate::error::{LearnError, Result};
use crate::gmm::fit_from;
use crate::phase_em::{
    assemble, phase_em, EmProgress, IterationStat, ModelForm, PhaseEmOptions, PhaseSpan,
};
use crate::preprocess::{preprocess, Processed, SavitzkyGolay, SmoothOptions, TimeBase};
use crate::skill::{
    DmpParams, LearnSummary, ModelGroup, Provenance, Reproduction, Skill, SkillModel,
};
use crate::stepper::StartPhaseMethod;
use crate::transform::{forcing_target, Gains};
use serde::{Deserialize, Serialize};

/// The learning method.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Method {
    /// DMP + GMM with phase-EM alignment, our defaults (docs/method.md).
    EmDmp,
    /// DMP + GMM with phase-EM, the paper's form as written ([`LearnOptions::paper`]).
    EmDmpPaper,
    /// Baseline: DTW alignment + GMM/GMR over `[s, x]` (Calinon 2007), in `baselines.rs`.
    DtwGmr,
    /// Baseline: DTW alignment of forcing terms + GMM over `[s, F]` (Alizadeh 2014), in
    /// `baselines.rs`.
    DtwDmp,
}

impl Method {
    /// The command-line name.
    pub fn as_str(self) -> &'static str {
        match self {
            Method::EmDmp => "em-dmp",
            Method::EmDmpPaper => "em-dmp-paper",
            Method::DtwGmr => "dtw-gmr",
            Method::DtwDmp => "dtw-dmp",
        }
    }
}

impl std::str::FromStr for Method {
    type Err = LearnError;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "em-dmp" => Ok(Method::EmDmp),
            "em-dmp-paper" => Ok(Method::EmDmpPaper),
            "dtw-gmr" => Ok(Method::DtwGmr),
            "dtw-dmp" => Ok(Method::DtwDmp),
            other => Err(LearnError::InvalidOption(format!(
                "unknown method `{other}` (em-dmp, em-dmp-paper, dtw-gmr, dtw-dmp)"
            ))),
        }
    }
}

/// The amplitude term `a` of the transformation system.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Amplitude {
    /// `a = 1` (the paper's peg-in-hole setting).
    One,
    /// `a = g − x₀` of the reference (1 where that is ~0).
    GoalMinusStart,
    /// `One` for rhythmic, `GoalMinusStart` for discrete.
    Auto,
}

/// Everything that configures learning.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LearnOptions {
    /// Discrete or rhythmic.
    pub kind: SkillKind,
    /// Method (recorded in the skill).
    pub method: Method,
    /// Index of the reference ("complete") demonstration.
    pub reference: usize,
    /// Common time base.
    pub time_base: TimeBase,
    /// Smoothing before differentiation.
    pub smooth: SmoothOptions,
    /// DMP gains.
    pub gains: Gains,
    /// Amplitude term.
    pub amplitude: Amplitude,
    /// Discrete phase at the end of the reference (`α_s = ln(1/s_end)`).
    pub discrete_s_end: f64,
    /// Phase-EM.
    pub em: PhaseEmOptions,
    /// Unit of every DOF, recorded in the skill.
    pub units: String,
    /// Start-phase inference recorded as the skill's default.
    pub start_phase: StartPhaseMethod,
    /// After phase-EM, re-time every take's forcing terms to the reference's phase rate and refit
    /// (ours; the paper keeps each take's own timing).
    pub retime_forcing: bool,
}

impl Default for LearnOptions {
    /// Our defaults, rhythmic.
    fn default() -> Self {
        Self::new(SkillKind::Rhythmic)
    }
}

impl LearnOptions {
    /// Our defaults for `kind` (docs/method.md).
    pub fn new(kind: SkillKind) -> Self {
        Self {
            kind,
            method: Method::EmDmp,
            reference: 0,
            time_base: TimeBase::CommonRate { rate_hz: 50.0 },
            smooth: SmoothOptions::default(),
            gains: Gains::default(),
            amplitude: Amplitude::Auto,
            discrete_s_end: 0.01,
            em: PhaseEmOptions::default(),
            units: "m".into(),
            start_phase: StartPhaseMethod::Posterior,
            retime_forcing: false,
        }
    }

    /// The paper's form (rhythmic): per-DOF GMMs with `K = 20`, per-sample phase update, no
    /// global alignment, every take resampled to `n = 500` samples, `a = 1`, least-acceleration
    /// start phase, the conventional `α_x = 25` (the paper gives no gains).
    pub fn paper() -> Self {
        Self::paper_for(SkillKind::Rhythmic)
    }

    /// The paper's form for `kind`.
    pub fn paper_for(kind: SkillKind) -> Self {
        Self {
            method: Method::EmDmpPaper,
            time_base: TimeBase::FixedSamples { n: 500 },
            amplitude: Amplitude::One,
            em: PhaseEmOptions::paper(),
            start_phase: StartPhaseMethod::LeastAcceleration,
            retime_forcing: false,
            gains: Gains::critically_damped(25.0),
            ..Self::new(kind)
        }
    }
}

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

/// A skill and how it was learned.
#[derive(Debug, Clone, PartialEq)]
pub struct Learned {
    /// The skill.
    pub skill: Skill,
    /// The report.
    pub report: LearnReport,
}

/// Window of the Savitzky–Golay derivative of a take's estimated progress in
/// [`retimed_rows`], as a fraction of the reference period: short enough to follow segments
/// timed independently (a descent lasts about 5 % of a cycle), long enough to smooth the
/// path's grid steps.
const RETIME_WINDOW: f64 = 0.03;

/// Rows `[F_dofs.., x_dofs..]` of one take with its derivatives re-expressed at the reference's
/// phase rate. With `U(t)` the take's estimated progress in seconds of reference time and
/// `σ = dU/dt` its speed relative to the reference, the path `X(U)` has
/// `X' = ẋ/σ` and `X'' = (ẍ − X' σ̇)/σ²`; the forcing target is computed from `(X, X', X'')`.
/// `σ` comes from a Savitzky–Golay derivative of `U` over [`RETIME_WINDOW`] of the period and is clamped
/// to `[1/3, 3]`.
#[allow(clippy::too_many_arguments)]
fn retimed_rows(
    p: &Processed,
    progress: &[f64],
    period: f64,
    dofs: &[usize],
    gains: Gains,
    tau: f64,
    goal: &[f64],
    amplitude: &[f64],
) -> Result<Vec<f64>> {
    let n = p.len().min(progress.len());
    let dt = if n > 1 { p.t_s[1] - p.t_s[0] } else { 1.0 };
    let u: Vec<f64> = progress[..n].iter().map(|v| v * period).collect();
    let mut m = ((RETIME_WINDOW * period / dt) / 2.0).round().max(2.0) as usize;
    if 2 * m + 1 > n {
        m = n.saturating_sub(1) / 2;
    }
    let (sigma, sigma_dot) = if m >= 1 {
        let sg = SavitzkyGolay::new(m, 2.min(2 * m))?;
        (sg.apply(&u, 1, dt), sg.apply(&u, 2, dt))
    } else {
        (vec![1.0; n], vec![0.0; n])
    };
    let mut rows = Vec::with_capacity(n * 2 * dofs.len());
    for i in 0..n {
        let (mut sg, mut sgd) = (sigma[i], sigma_dot[i]);
        if !sg.is_finite() || !sgd.is_finite() || !(1.0 / 3.0..=3.0).contains(&sg) {
            sg = if sg.is_finite() {
                sg.clamp(1.0 / 3.0, 3.0)
            } else {
                1.0
            };
            sgd = 0.0;
        }
        for &d in dofs {
            let xp = p.xd[d][i] / sg;
            let xpp = (p.xdd[d][i] - xp * sgd) / (sg * sg);
            rows.push(forcing_target(
                gains,
                tau,
                goal[d],
                amplitude[d],
                p.x[d][i],
                xp,
                xpp,
            ));
        }
        for &d in dofs {
            rows.push(p.x[d][i]);
        }
    }
    Ok(rows)
}

/// Learns a skill from `demos` with `opts`. `progress` is called at each phase-EM stage and
/// iteration.
pub fn learn(
    demos: &[Demonstration],
    opts: &LearnOptions,
    progress: &mut dyn FnMut(&EmProgress),
) -> Result<Learned> {
    match opts.method {
        Method::EmDmp | Method::EmDmpPaper => {}
        Method::DtwGmr | Method::DtwDmp => {
            return crate::baselines::learn_baseline(demos, opts, progress)
        }
    }
    check_consistent(demos)?;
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
    let pref = &processed[r];
    let period = pref.t_s.last().copied().unwrap_or(0.0);
    if !(period > 0.0) {
        return Err(LearnError::Inconsistent(format!(
            "{}: reference too short",
            reference.name
        )));
    }
    let tau = 1.0 / period;
    let canonical = match opts.kind {
        SkillKind::Rhythmic => CanonicalSystem::rhythmic(),
        SkillKind::Discrete => CanonicalSystem::discrete(opts.discrete_s_end),
    };
    let n_ref = pref.len();
    let goal: Vec<f64> = (0..dof)
        .map(|d| match opts.kind {
            SkillKind::Rhythmic => pref.x[d].iter().sum::<f64>() / n_ref as f64,
            SkillKind::Discrete => pref.x[d].last().copied().unwrap_or(0.0),
        })
        .collect();
    let amplitude: Vec<f64> = (0..dof)
        .map(|d| {
            let mode = match (opts.amplitude, opts.kind) {
                (Amplitude::Auto, SkillKind::Rhythmic) => Amplitude::One,
                (Amplitude::Auto, SkillKind::Discrete) => Amplitude::GoalMinusStart,
                (m, _) => m,
            };
            match mode {
                Amplitude::GoalMinusStart => {
                    let a = goal[d] - pref.x[d].first().copied().unwrap_or(0.0);
                    let scale = pref.x[d]
                        .iter()
                        .fold(0.0f64, |m, v| m.max(v.abs()))
                        .max(1e-12);
                    if a.abs() > 1e-6 * scale {
                        a
                    } else {
                        1.0
                    }
                }
                _ => 1.0,
            }
        })
        .collect();
    // Features [F_1..F_D, x_1..x_D] per take, row-major.
    let features: Vec<Vec<f64>> = processed
        .iter()
        .map(|p| {
            let mut rows = Vec::with_capacity(p.len() * 2 * dof);
            for i in 0..p.len() {
                for d in 0..dof {
                    rows.push(forcing_target(
                        opts.gains,
                        tau,
                        goal[d],
                        amplitude[d],
                        p.x[d][i],
                        p.xd[d][i],
                        p.xdd[d][i],
                    ));
                }
                for d in 0..dof {
                    rows.push(p.x[d][i]);
                }
            }
            rows
        })
        .collect();
    if features.iter().flatten().any(|v| !v.is_finite()) {
        return Err(LearnError::Numerical("forcing terms are not finite".into()));
    }
    // Model groups: which feature columns each uses.
    let group_cols: Vec<(Vec<usize>, Vec<usize>)> = match opts.em.model {
        ModelForm::Joint => vec![((0..dof).collect(), (0..2 * dof).collect())],
        ModelForm::PerDof => (0..dof).map(|d| (vec![d], vec![d, dof + d])).collect(),
    };
    let n_groups = group_cols.len();
    let mut groups = Vec::with_capacity(n_groups);
    let mut results = Vec::with_capacity(n_groups);
    for (gi, (dofs, cols)) in group_cols.iter().enumerate() {
        let takes: Vec<Vec<f64>> = features
            .iter()
            .map(|f| {
                f.chunks_exact(2 * dof)
                    .flat_map(|row| cols.iter().map(move |&c| row[c]))
                    .collect()
            })
            .collect();
        let nd = dofs.len();
        let positions: Vec<usize> = (nd..2 * nd).collect();
        let mut res = phase_em(
            &takes,
            cols.len(),
            &positions,
            r,
            canonical,
            &opts.em,
            (gi, n_groups),
            progress,
        )?;
        if opts.retime_forcing && demos.len() > 1 {
            // Forcing terms of every take re-timed to the reference's phase rate, then a final
            // M-step on them (docs/method.md, "Re-timed forcing terms").
            let retimed: Vec<Vec<f64>> = processed
                .iter()
                .enumerate()
                .map(|(j, p)| {
                    if j == r {
                        Ok(takes[j].clone())
                    } else {
                        retimed_rows(
                            p,
                            &res.progress[j],
                            period,
                            dofs,
                            opts.gains,
                            tau,
                            &goal,
                            &amplitude,
                        )
                    }
                })
                .collect::<Result<_>>()?;
            let data = assemble(&retimed, cols.len(), &res.progress, canonical);
            res.gmm = fit_from(
                &res.gmm,
                &data,
                &opts.em.fit_options(opts.em.inner_iterations.max(20)),
            )?
            .0;
        }
        groups.push(ModelGroup {
            gmm: res.gmm.clone(),
            phase_dim: cols.len(),
            dofs: dofs.clone(),
            forcing_dims: Some((0..nd).collect()),
            position_dims: Some((nd..2 * nd).collect()),
        });
        results.push(res);
    }
    let takes: Vec<TakeReport> = demos
        .iter()
        .enumerate()
        .map(|(j, d)| TakeReport {
            name: d.name.clone(),
            t_s: processed[j]
                .t_s
                .iter()
                .map(|t| t / processed[j].time_scale)
                .collect(),
            progress: results.iter().map(|res| res.progress[j].clone()).collect(),
            spans: results.iter().map(|res| res.spans[j]).collect(),
        })
        .collect();
    let report = LearnReport {
        iterations: results.iter().map(|r| r.iterations.clone()).collect(),
        bic: results.iter().map(|r| r.bic.clone()).collect(),
        components: results.iter().map(|r| r.gmm.k()).collect(),
        converged: results.iter().map(|r| r.converged).collect(),
        takes,
    };
    let summary = LearnSummary {
        components: report.components.clone(),
        iterations: report.iterations.iter().map(Vec::len).collect(),
        log_likelihood: report
            .iterations
            .iter()
            .map(|it| it.last().map(|s| s.log_likelihood).unwrap_or(f64::NAN))
            .collect(),
        spans: results
            .first()
            .map(|res| res.spans.clone())
            .unwrap_or_default(),
    };
    let skill = Skill {
        kind: opts.kind,
        method: opts.method,
        dof_names: reference.dof_names.clone(),
        units: vec![opts.units.clone(); dof],
        dmp: DmpParams {
            canonical,
            gains: opts.gains,
            tau,
            goal,
            amplitude,
        },
        model: SkillModel {
            reproduction: Reproduction::Dmp,
            groups,
        },
        reference_period_s: period,
        reference_start: (0..dof).map(|d| pref.x[d][0]).collect(),
        reference_start_velocity: (0..dof).map(|d| pref.xd[d][0]).collect(),
        reference_start_phase: canonical.initial_phase(),
        start_phase_method: opts.start_phase,
        options: opts.clone(),
        provenance: Provenance::of(demos, r),
        summary,
    };
    skill.validate()?;
    Ok(Learned { skill, report })
}
