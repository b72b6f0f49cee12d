//! Learning a skill from demonstrations: the entry point [`learn()`], which dispatches on the
//! [`Method`], and the phase-EM alignment and encoding of the EM methods. Every method shares
//! the preparation of [`crate::prepare`] (preprocessing, `τ`, goal, amplitude, skill assembly);
//! the DTW baselines' alignment and encoding are in [`crate::baselines`].
//!
//! ```no_run
//! use reprise_learn::{learn, read_demonstrations, LearnOptions, SkillKind};
//! let demos = read_demonstrations(&["take1.csv", "take2.csv"])?;
//! let opts = LearnOptions::new(SkillKind::Rhythmic);
//! let learned = learn(&demos, &opts, &mut |_p| {})?;
//! println!("K = {:?}", learned.skill.summary.components);
//! # Ok::<(), reprise_learn::LearnError>(())
//! ```

use crate::baselines;
use crate::canonical::SkillKind;
use crate::demo::Demonstration;
use crate::error::{LearnError, Result};
use crate::gmm::fit_from_weighted;
use crate::mean_path::{even_phases, take_rows, MeanPath, PathFit, TakeSamples};
use crate::options::{ForcingTargets, LearnOptions, Method};
use crate::phase_em::{
    assemble, fit_fresh, phase_em_weighted, spans_of, AlignOn, ComponentChoice, EmProgress,
    ModelForm, PhaseUpdate,
};
use crate::phase_path::{phase_of_progress, PathSettings};
use crate::prepare::Prepared;
pub use crate::prepare::{LearnReport, Learned, TakeReport};
use crate::preprocess::{Processed, SavitzkyGolay};
use crate::realign::{realign, Template};
use crate::regression_fit::{fit_regression, RIDGE};
use crate::skill::{LearnSummary, ModelGroup, Reproduction, SkillModel};
use crate::transform::{forcing_target, Gains};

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

/// Encoding rows `[F_dofs.., x_dofs..]` of every take, with the forcing term of the takes' mean
/// path ([`crate::mean_path`]) and the take's own position, their progress, and a weight per
/// row (empty: every row weighs its take's weight). `even_phase_rows`: at
/// [`crate::mean_path::take_rows`]'s even phases (as many per cycle as the reference has
/// samples), the position the take's own local polynomial, every phase weighing the same; else
/// at every sample's estimated progress, with the sample's own position.
/// `least_squares_forcing`: also the mean path's forcing term at those even phases, the targets
/// of [`fit_regression`]. `bandwidth` is the kernel's standard deviation in cycles.
fn mean_path_rows(
    prep: &Prepared,
    opts: &LearnOptions,
    dofs: &[usize],
    progress: &[Vec<f64>],
    bandwidth: f64,
    even_phase_rows: bool,
    least_squares_forcing: bool,
) -> Result<EncodingRows> {
    let nd = dofs.len();
    let positions = take_positions(prep, dofs);
    let takes = take_samples(opts, &positions, progress, nd, None);
    let how = path_fit(opts, bandwidth);
    let path = MeanPath::fit(&takes, nd, &how)?;
    let tau = prep.tau;
    // The mean path's forcing term at progress `u`, appended to `out`.
    let push_forcing = |out: &mut Vec<f64>, u: f64| {
        for (c, &d) in dofs.iter().enumerate() {
            let (m, m1, m2) = path.at(u, c);
            out.push(forcing_target(
                opts.gains,
                tau,
                prep.goal[d],
                prep.amplitude[d],
                m,
                m1 * tau,
                m2 * tau * tau,
            ));
        }
    };
    let row = |rows: &mut Vec<f64>, x: &[f64], u: f64| {
        push_forcing(rows, u);
        rows.extend_from_slice(x);
    };
    let periodic = opts.kind == SkillKind::Rhythmic;
    let per_cycle = prep
        .processed
        .get(prep.reference)
        .map_or(2, |p| p.len())
        .max(2);
    // The mean path's forcing term at even phases, for the least-squares regression.
    let targets = least_squares_forcing.then(|| {
        let u = even_phases(per_cycle, periodic);
        let mut f = Vec::with_capacity(per_cycle * nd);
        for &ug in &u {
            push_forcing(&mut f, ug);
        }
        (u, f)
    });
    if !even_phase_rows {
        let rows = positions
            .iter()
            .zip(progress)
            .map(|(x, u)| {
                let mut rows = Vec::with_capacity(x.len() * 2);
                for (xi, &ui) in x.chunks_exact(nd).zip(u) {
                    row(&mut rows, xi, ui);
                }
                rows
            })
            .collect();
        return Ok(EncodingRows {
            targets,
            ..EncodingRows::at_samples(rows, progress)
        });
    }
    let even = take_rows(&takes, nd, &how, per_cycle);
    let mut out = EncodingRows {
        rows: Vec::with_capacity(even.len()),
        progress: Vec::with_capacity(even.len()),
        weights: Vec::new(),
        targets,
    };
    for t in even {
        let mut rows = Vec::with_capacity(t.x.len() * 2);
        for (xi, &ui) in t.x.chunks_exact(nd.max(1)).zip(&t.u) {
            row(&mut rows, xi, ui);
        }
        out.weights.extend_from_slice(&t.weight);
        out.rows.push(rows);
        out.progress.push(t.u);
    }
    Ok(out)
}

/// What the encoding is fitted to ([`mean_path_rows`]).
struct EncodingRows {
    /// Per take, rows `[F_dofs.., x_dofs..]`, row-major.
    rows: Vec<Vec<f64>>,
    /// Per take, each row's progress.
    progress: Vec<Vec<f64>>,
    /// One weight per row over all takes; empty: each row weighs its take's weight.
    weights: Vec<f64>,
    /// The forcing term to fit the model's regression to by least squares: progress and the
    /// values there (row-major), or `None`.
    targets: Option<(Vec<f64>, Vec<f64>)>,
}

impl EncodingRows {
    /// Rows at the takes' samples, each weighing its take's weight.
    fn at_samples(rows: Vec<Vec<f64>>, progress: &[Vec<f64>]) -> Self {
        Self {
            rows,
            progress: progress.to_vec(),
            weights: Vec::new(),
            targets: None,
        }
    }
}

/// Every take's positions over `dofs`, row-major.
fn take_positions(prep: &Prepared, dofs: &[usize]) -> Vec<Vec<f64>> {
    prep.processed
        .iter()
        .map(|p| {
            (0..p.len())
                .flat_map(|i| dofs.iter().map(move |&d| p.x[d][i]))
                .collect()
        })
        .collect()
}

/// The mean path's view of every take: its progress, positions (`nd` per row) and weight
/// (take `favour`, if given, weighted [`FIRST_PASS_REFERENCE_WEIGHT`] times its own weight).
fn take_samples<'a>(
    opts: &LearnOptions,
    positions: &'a [Vec<f64>],
    progress: &'a [Vec<f64>],
    nd: usize,
    favour: Option<usize>,
) -> Vec<TakeSamples<'a>> {
    positions
        .iter()
        .zip(progress)
        .enumerate()
        .map(|(j, (x, u))| TakeSamples {
            u: &u[..u.len().min(x.len() / nd.max(1))],
            x,
            w: opts.take_weights.get(j).copied().unwrap_or(1.0)
                * match favour {
                    Some(r) if r == j => FIRST_PASS_REFERENCE_WEIGHT,
                    _ => 1.0,
                },
        })
        .collect()
}

/// How `opts` fits the mean path, with a kernel of `bandwidth` cycles (the robust average only
/// for takes of equal weight, [`PathFit::robust`]; docs/method.md, "A robust average of the
/// takes").
fn path_fit(opts: &LearnOptions, bandwidth: f64) -> PathFit {
    let (quadratic, robust) = match opts.forcing {
        ForcingTargets::MeanPath {
            local_quadratic,
            robust_scale,
            ..
        } => (local_quadratic, robust_scale),
        ForcingTargets::EachTake => (false, None),
    };
    PathFit {
        bandwidth,
        periodic: opts.kind == SkillKind::Rhythmic,
        quadratic,
        robust,
    }
}

/// Weight of the reference, in takes, in the mean path the first realignment pass aligns on.
/// The reference alone (an infinite weight) aligns short movements best on the synthetic takes
/// but brings its own quirks into every take (with it, experiment 4 seed 35 of the simulator's
/// Table I missed a hole); three takes' worth keeps most of the gain.
const FIRST_PASS_REFERENCE_WEIGHT: f64 = 3.0;

/// Phase grid of the realignment, points per cycle: finer than the mean path's kernel (30 ms of
/// the reference's time is 0.002 cycle for a 15-s cycle), so the found progress is not a
/// staircase at the kernel's scale.
const REALIGN_GRID: usize = 1024;

/// [`crate::realign`]: `opts.realign_passes` rounds of realigning every take but the reference
/// against the mean path of the current alignment, the first with the reference weighted
/// [`FIRST_PASS_REFERENCE_WEIGHT`] times (rhythmic skills). `features[j]`: take `j`'s
/// [`Prepared::direction_features`] over `dofs`.
fn realign_on_mean_path(
    prep: &Prepared,
    opts: &LearnOptions,
    dofs: &[usize],
    features: &[Vec<f64>],
    progress: &mut [Vec<f64>],
    bandwidth: f64,
) -> Result<()> {
    let PhaseUpdate::MonotonePath {
        clip_nats,
        max_speed,
        ..
    } = opts.em.update
    else {
        return Ok(());
    };
    let grid = REALIGN_GRID;
    let slices: Vec<&[f64]> = features.iter().map(Vec::as_slice).collect();
    let v0 = prep.direction_knee_speed(dofs);
    let n_ref = prep
        .processed
        .get(prep.reference)
        .map_or(2, |p| p.len())
        .max(2);
    let nominal = grid as f64 / (n_ref - 1) as f64;
    let settings = PathSettings {
        grid,
        max_step: PathSettings::max_step_for(opts.realign_max_speed.unwrap_or(max_speed), nominal),
        clip_nats,
        max_cycles: 8,
        smooth_half: opts.em.path_smooth,
    };
    let positions = take_positions(prep, dofs);
    for pass in 0..opts.realign_passes {
        // The first pass aligns on a mean path that favours the reference: phase-EM's
        // alignment can squeeze every other take's short movement onto a fraction of the
        // reference's span of it, and a mean path of squeezed takes would keep them squeezed.
        let favour = (pass == 0).then_some(prep.reference);
        let takes = take_samples(opts, &positions, progress, dofs.len(), favour);
        // The template is the takes' mean even where the skill's path is their robust
        // average: aligned on a robust template, more takes' dips strayed from the
        // reference's (docs/method.md, "A robust average of the takes").
        let how = PathFit {
            robust: None,
            ..path_fit(opts, bandwidth)
        };
        let path = MeanPath::fit(&takes, dofs.len(), &how)?;
        let template = Template::new(&path, dofs.len(), grid, prep.period_s, v0);
        let next = realign(&template, &slices, progress, prep.reference, &settings);
        for (p, q) in progress.iter_mut().zip(next) {
            *p = q;
        }
    }
    Ok(())
}

/// Learns a skill from `demos` with `opts`: the alignment and encoding of `opts.method` after
/// the shared preparation. `progress` is called at each alignment stage and iteration. Refuses
/// options the method does not allow ([`LearnOptions::validate`]).
pub fn learn(
    demos: &[Demonstration],
    opts: &LearnOptions,
    progress: &mut dyn FnMut(&EmProgress),
) -> Result<Learned> {
    let prep = Prepared::new(demos, opts)?;
    match opts.method {
        Method::EmDmp | Method::EmDmpPaper => em_dmp(demos, opts, &prep, progress),
        Method::DtwGmr => baselines::dtw_gmr::learn(demos, opts, &prep, progress),
        Method::DtwDmp => baselines::dtw_dmp::learn(demos, opts, &prep, progress),
    }
}

/// Phase-EM over `[F, x, s]` (joint) or `[F_d, x_d, s]` per DOF (docs/method.md).
fn em_dmp(
    demos: &[Demonstration],
    opts: &LearnOptions,
    prep: &Prepared,
    progress: &mut dyn FnMut(&EmProgress),
) -> Result<Learned> {
    let r = prep.reference;
    let dof = prep.dof;
    let (period, tau, canonical) = (prep.period_s, prep.tau, prep.canonical);
    let (goal, amplitude) = (&prep.goal, &prep.amplitude);
    let processed = &prep.processed;
    // Features [F_1..F_D, x_1..x_D] per take, row-major.
    let features: Vec<Vec<f64>> = (0..demos.len()).map(|j| prep.features(j, opts)).collect();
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
        // With directions, phase-EM sees `[x, d]` only; the encoding of `[F, x]` is fitted
        // afterwards on the phases it found.
        let with_direction = opts.em.align_on == AlignOn::PositionsAndDirection;
        let realign_bandwidth = match opts.forcing {
            ForcingTargets::MeanPath { bandwidth_s, .. }
                if opts.realign_passes > 0
                    && demos.len() > 1
                    && opts.kind == SkillKind::Rhythmic =>
            {
                Some(bandwidth_s / period)
            }
            _ => None,
        };
        // Position and soft direction per take: phase-EM's and the realignment's features.
        let direction: Vec<Vec<f64>> = if with_direction || realign_bandwidth.is_some() {
            (0..demos.len())
                .map(|j| prep.direction_features(j, dofs))
                .collect()
        } else {
            Vec::new()
        };
        let (em_takes, em_dims, positions) = if with_direction {
            (&direction, 2 * nd, (0..nd).collect::<Vec<usize>>())
        } else {
            (&takes, cols.len(), (nd..2 * nd).collect())
        };
        let mut res = phase_em_weighted(
            em_takes,
            &opts.take_weights,
            em_dims,
            &positions,
            r,
            canonical,
            &opts.em,
            (gi, n_groups),
            progress,
        )?;
        if let Some(bandwidth) = realign_bandwidth {
            realign_on_mean_path(prep, opts, dofs, &direction, &mut res.progress, bandwidth)?;
            res.spans = spans_of(&res.progress, true);
        }
        let refit: Option<EncodingRows> = match opts.forcing {
            ForcingTargets::MeanPath {
                bandwidth_s,
                even_phase_rows,
                least_squares_forcing,
                ..
            } => Some(mean_path_rows(
                prep,
                opts,
                dofs,
                &res.progress,
                bandwidth_s / period,
                even_phase_rows,
                least_squares_forcing,
            )?),
            ForcingTargets::EachTake if opts.retime_forcing && demos.len() > 1 => {
                // Forcing terms of every take re-timed to the reference's phase rate, then a
                // final M-step on them (docs/method.md, "Re-timed forcing terms").
                Some(EncodingRows::at_samples(
                    processed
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
                                    goal,
                                    amplitude,
                                )
                            }
                        })
                        .collect::<Result<_>>()?,
                    &res.progress,
                ))
            }
            ForcingTargets::EachTake if with_direction => {
                Some(EncodingRows::at_samples(takes.clone(), &res.progress))
            }
            ForcingTargets::EachTake => None,
        };
        if let Some(enc) = refit {
            let data = assemble(&enc.rows, cols.len(), &enc.progress, canonical);
            let row_w: Vec<f64> = if !enc.weights.is_empty() || opts.take_weights.is_empty() {
                enc.weights
            } else {
                enc.rows
                    .iter()
                    .zip(&opts.take_weights)
                    .flat_map(|(t, &w)| std::iter::repeat_n(w, t.len() / cols.len()))
                    .collect()
            };
            // The mean path's forcing term gets a model of its own size (one component per
            // `component_spacing_s` of the cycle), unless K is fixed.
            let k_enc = match opts.em.components {
                ComponentChoice::Fixed(_) => None,
                ComponentChoice::Bic { .. } => opts.forcing.encoding_components(period),
            };
            // A model over other dimensions than the encoding's cannot warm-start it.
            let k_enc = if with_direction {
                k_enc.or(Some(res.gmm.k()))
            } else {
                k_enc
            };
            res.gmm = match k_enc {
                Some(k) if k != res.gmm.k() || with_direction => fit_fresh(
                    &data,
                    cols.len() + 1,
                    canonical.is_circular(),
                    k,
                    &opts.em,
                    &enc.progress,
                    50,
                    &row_w,
                )?,
                _ => {
                    fit_from_weighted(
                        &res.gmm,
                        &data,
                        &row_w,
                        &opts.em.fit_options(opts.em.inner_iterations.max(20)),
                    )?
                    .0
                }
            };
            if let Some((u, f)) = &enc.targets {
                let phases: Vec<f64> = u.iter().map(|&u| phase_of_progress(canonical, u)).collect();
                let outputs: Vec<usize> = (0..nd).collect();
                res.gmm = fit_regression(&res.gmm, cols.len(), &outputs, &phases, f, RIDGE)?;
            }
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
            t_s: prep.real_times(j),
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
    let model = SkillModel {
        reproduction: Reproduction::Dmp,
        groups,
    };
    let skill = prep.skill(demos, opts, model, summary)?;
    Ok(Learned { skill, report })
}
