//! Phase-EM (paper III-C): fit a GMM over `[o, s]` while estimating the missing phase `s` of
//! every demonstration but the reference.
//!
//! `o` are the observed dimensions of a model group — `[F_1..F_D, x_1..x_D]` for the joint model
//! (default) or `[F_d, x_d]` for one DOF of the paper's per-DOF form. The reference ("complete")
//! take has the known phase (linear `0 → 2π`, or exponential `1 → 0` for discrete); every other
//! take's phase is estimated.
//!
//! One iteration (defaults, docs/method.md):
//! 1. M-step: EM on all samples with their current phases (warm start);
//! 2. phase update: each incomplete take's phase is the best non-decreasing path through the
//!    model's clipped likelihood ([`crate::phase_path`]).
//!
//! The paper's form ([`PhaseEmOptions::paper`]): phases initialised linearly, the paper's E/M
//! step with the conditional expectation of the missing phase and its extra covariance term,
//! then each incomplete sample's phase replaced by `E[s | o]` (circular mean of the
//! per-component predictions, responsibilities from all dimensions), optionally followed by a
//! monotone (isotonic) projection.

use crate::canonical::CanonicalSystem;
use crate::cholesky::{cholesky, solve};
use crate::circular::{circular_mean, unwrap_in_place, wrap_2pi, wrap_pi};
use crate::error::{LearnError, Result};
use crate::gmm::{bic, fit_from_weighted, fit_weighted, Em, FitOptions, Gmm};
use crate::phase_path::{for_each_take, phase_of_progress, PathModel, PathSettings};
use serde::{Deserialize, Serialize};
use std::f64::consts::TAU;

/// One GMM over all DOF, or one per DOF.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ModelForm {
    /// One GMM over `[F_1..F_D, x_1..x_D, s]`: every DOF votes on the one phase (default).
    Joint,
    /// One GMM per DOF over `[F_d, x_d, s]`, each with its own phase estimate (the paper).
    PerDof,
}

/// How the incomplete takes' phases start.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum GlobalAlignment {
    /// Linear `0 → 2π` (or `1 → 0`) over each take (the paper).
    None,
    /// Fit a model to the reference alone and align every take to it with the monotone-path
    /// search, which searches every start phase (default).
    ReferenceModel,
}

/// The phase update inside EM.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum PhaseUpdate {
    /// Best non-decreasing path through the model's clipped likelihood (default).
    MonotonePath {
        /// Each sample's log-likelihood is clipped this far below its best phase, nats.
        clip_nats: f64,
        /// Phase grid points per cycle (or over the discrete movement).
        grid: usize,
        /// Fastest a take may run, relative to the reference.
        max_speed: f64,
    },
    /// The paper's per-sample `E[s | o]`.
    Expectation {
        /// Project each take's phases onto the non-decreasing sequences afterwards.
        monotone_projection: bool,
    },
}

/// Which observed dimensions the phase update's likelihood uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum AlignOn {
    /// Every observed dimension, forcing terms included (the default of [`PhaseEmOptions`] and
    /// of discrete skills).
    Everything,
    /// Only the positions. The forcing term of a take performed `k×` faster is about `k²`
    /// larger, so aligning on it could confuse speed with phase; measured, dropping it loses
    /// more (the forcing term is what tells a descent from an ascent through the same point).
    Positions,
    /// The positions and the direction of motion (docs/method.md, "Aligning on direction"):
    /// the takes given to phase-EM are `[x_1..x_D, d_1..d_D]` with the soft unit direction
    /// `d = ẋ/√(|ẋ|² + v₀²)` (the `positions` argument names the `x` columns, every other
    /// column is a direction). Unlike the forcing term, `d` does not change with the speed of a
    /// movement, and it tells a descent from an ascent. A sample moving slower than
    /// [`STILL_DIRECTION`] (in `|d|`) is aligned on its position alone, so where a take pauses
    /// or stops does not have to match where the reference paused. The default for rhythmic
    /// skills.
    PositionsAndDirection,
}

/// `|d|` below which a sample counts as still for [`AlignOn::PositionsAndDirection`]: its speed
/// is below `v₀/√3`.
pub const STILL_DIRECTION: f64 = 0.5;

fn align_on_before_option() -> AlignOn {
    AlignOn::Everything
}

/// Largest [`PhaseEmOptions::path_smooth`], samples.
pub const MAX_PATH_SMOOTH: usize = 1000;

fn path_smooth_before_option() -> usize {
    2
}

/// How many components.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ComponentChoice {
    /// Exactly this many.
    Fixed(usize),
    /// The BIC minimiser over `min, min+step, …, max` on the aligned data (default 20..=60 by 10).
    Bic {
        /// Smallest candidate.
        min: usize,
        /// Largest candidate.
        max: usize,
        /// Candidate spacing.
        step: usize,
    },
}

/// How a GMM fit over `[o, s]` starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum GmmInit {
    /// `K` equal bins of phase progress, each bin's mean and covariance (deterministic; the data
    /// is a curve parametrised by phase, so this is close to the optimum).
    PhaseBins,
    /// Seeded k-means++ on standardised data.
    KMeansPlusPlus,
}

/// Options of phase-EM.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PhaseEmOptions {
    /// Joint or per-DOF model.
    pub model: ModelForm,
    /// Initial alignment.
    pub alignment: GlobalAlignment,
    /// Phase update.
    pub update: PhaseUpdate,
    /// Dimensions the monotone-path update and the global alignment align on. Settings
    /// recorded before this field existed read back as [`AlignOn::Everything`], what they were
    /// learned with.
    #[serde(default = "align_on_before_option")]
    pub align_on: AlignOn,
    /// Half-width, in samples of the learning grid, of the moving average that turns the
    /// monotone-path update's staircase of grid points into each take's phase (in phase-EM and
    /// in the realignment on the mean path); at most [`MAX_PATH_SMOOTH`]. Settings recorded
    /// before this field existed read back as 2, what they were learned with.
    #[serde(default = "path_smooth_before_option")]
    pub path_smooth: usize,
    /// Number of components.
    pub components: ComponentChoice,
    /// GMM initialisation.
    pub init: GmmInit,
    /// Cap on phase-EM iterations (per stage; a second stage runs if BIC changes `K`).
    pub max_iterations: usize,
    /// Stop when the relative log-likelihood change is below this…
    pub tolerance: f64,
    /// …or the mean phase change is below this (rad for rhythmic, phase units for discrete).
    pub phase_tolerance: f64,
    /// EM iterations of the M-step per phase-EM iteration (warm started).
    pub inner_iterations: usize,
    /// Covariance floor relative to each dimension's variance.
    pub reg_relative: f64,
    /// Seed of k-means++ (when used).
    pub seed: u64,
}

impl Default for PhaseEmOptions {
    fn default() -> Self {
        Self {
            model: ModelForm::Joint,
            alignment: GlobalAlignment::ReferenceModel,
            update: PhaseUpdate::MonotonePath {
                clip_nats: 8.0,
                grid: 256,
                max_speed: 3.0,
            },
            align_on: AlignOn::Everything,
            path_smooth: path_smooth_before_option(),
            components: ComponentChoice::Bic {
                min: 20,
                max: 60,
                step: 10,
            },
            init: GmmInit::PhaseBins,
            max_iterations: 15,
            tolerance: 1e-4,
            phase_tolerance: 2e-3,
            inner_iterations: 10,
            reg_relative: 1e-4,
            seed: 0,
        }
    }
}

impl PhaseEmOptions {
    /// The paper's form: per-DOF, `K = 20`, linear initial phases, per-sample expectation
    /// update without projection, k-means++ initialisation.
    pub fn paper() -> Self {
        Self {
            model: ModelForm::PerDof,
            alignment: GlobalAlignment::None,
            update: PhaseUpdate::Expectation {
                monotone_projection: false,
            },
            components: ComponentChoice::Fixed(20),
            init: GmmInit::KMeansPlusPlus,
            max_iterations: 30,
            ..Self::default()
        }
    }

    pub(crate) fn fit_options(&self, max_iterations: usize) -> FitOptions {
        FitOptions {
            max_iterations,
            tolerance: 1e-4,
            reg_relative: self.reg_relative,
            seed: self.seed,
            ..FitOptions::default()
        }
    }
}

/// Diagnostics of one phase-EM iteration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct IterationStat {
    /// Iteration number from 1.
    pub iteration: usize,
    /// Components in use.
    pub components: usize,
    /// Total log-likelihood of all samples at their current phases, after the M-step.
    pub log_likelihood: f64,
    /// Mean absolute phase change of the incomplete samples in the phase update.
    pub mean_phase_change: f64,
}

/// Estimated extent of a take on the phase axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PhaseSpan {
    /// Progress at the first sample: cycles from phase 0 (rhythmic, in `[0, 1)`) or `[0, 1]`.
    pub start: f64,
    /// Progress covered: cycles (rhythmic; 1.0 = one full cycle) or fraction of the movement.
    pub span: f64,
}

/// What phase-EM produced for one model group.
#[derive(Debug, Clone, PartialEq)]
pub struct PhaseEmResult {
    /// The fitted model over `[o, s]`.
    pub gmm: Gmm,
    /// Unwrapped progress of every sample of every take (cycles or `[0, 1]`).
    pub progress: Vec<Vec<f64>>,
    /// Per take.
    pub spans: Vec<PhaseSpan>,
    /// Per iteration.
    pub iterations: Vec<IterationStat>,
    /// `(K, BIC)` of every candidate when `K` was chosen from the data.
    pub bic: Vec<(usize, f64)>,
    /// Whether the tolerance was met (in the last stage).
    pub converged: bool,
}

/// A progress report during learning.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EmProgress {
    /// Model group (0 for the joint model, DOF index for per-DOF).
    pub group: usize,
    /// Number of groups.
    pub groups: usize,
    /// What is running.
    pub stage: Stage,
    /// The iteration's diagnostics (for [`Stage::Iteration`]).
    pub stat: Option<IterationStat>,
    /// Iteration cap of the stage.
    pub max_iterations: usize,
}

/// Stages of phase-EM, for progress reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// Aligning the takes to the reference model.
    Aligning,
    /// A phase-EM iteration finished.
    Iteration,
    /// Choosing the number of components.
    ChoosingComponents,
    /// Done.
    Done,
}

/// Runs phase-EM for one model group. `takes[j]` is `n_j × d_o` row-major; the reference's
/// phase is known. `positions`: which observed dimensions are positions (for
/// [`AlignOn::Positions`]; empty means every dimension).
#[allow(clippy::too_many_arguments)]
pub fn phase_em(
    takes: &[Vec<f64>],
    d_o: usize,
    positions: &[usize],
    reference: usize,
    canonical: CanonicalSystem,
    opts: &PhaseEmOptions,
    group: (usize, usize),
    progress: &mut dyn FnMut(&EmProgress),
) -> Result<PhaseEmResult> {
    phase_em_weighted(
        takes,
        &[],
        d_o,
        positions,
        reference,
        canonical,
        opts,
        group,
        progress,
    )
}

/// [`phase_em`] with a weight per take: every sample of take `j` weighs `take_weights[j]` in
/// the M-steps (the responsibilities are multiplied by it, [`crate::gmm::fit_weighted`]), so the
/// model follows the heavier takes; the alignment of each take is unchanged. Empty or equal
/// weights give exactly [`phase_em`]'s result. Needs the monotone-path phase update (the paper's
/// expectation update has its own M-step, which is not weighted).
#[allow(clippy::too_many_arguments)]
pub fn phase_em_weighted(
    takes: &[Vec<f64>],
    take_weights: &[f64],
    d_o: usize,
    positions: &[usize],
    reference: usize,
    canonical: CanonicalSystem,
    opts: &PhaseEmOptions,
    group: (usize, usize),
    progress: &mut dyn FnMut(&EmProgress),
) -> Result<PhaseEmResult> {
    if !take_weights.is_empty() {
        crate::gmm::check_weights("take", take_weights, takes.len())?;
        if matches!(opts.update, PhaseUpdate::Expectation { .. }) {
            return Err(LearnError::Usage(
                "take weights need the monotone-path phase update".into(),
            ));
        }
    }
    let report = |p: &mut dyn FnMut(&EmProgress), stage, stat, max| {
        p(&EmProgress {
            group: group.0,
            groups: group.1,
            stage,
            stat,
            max_iterations: max,
        })
    };
    if d_o == 0 || reference >= takes.len() {
        return Err(LearnError::Usage(format!(
            "reference {reference} of {} takes",
            takes.len()
        )));
    }
    let lens: Vec<usize> = takes.iter().map(|t| t.len() / d_o).collect();
    if lens.iter().any(|&n| n < 4) {
        return Err(LearnError::Usage(
            "a take has fewer than 4 samples after preprocessing".into(),
        ));
    }
    // One weight per row of the assembled data (empty: equal weights).
    let row_w: Vec<f64> = if take_weights.iter().all(|w| *w == take_weights[0]) {
        Vec::new()
    } else {
        lens.iter()
            .zip(take_weights)
            .flat_map(|(&n, &w)| std::iter::repeat_n(w, n))
            .collect()
    };
    let n_ref = lens[reference];
    let circular = canonical.is_circular();
    let d = d_o + 1;
    let mut circ = vec![false; d];
    circ[d_o] = circular;
    let ref_progress: Vec<f64> = (0..n_ref).map(|t| t as f64 / (n_ref - 1) as f64).collect();

    let (mut k, mut bic_pending) = match opts.components {
        ComponentChoice::Fixed(k) => (k.max(1), false),
        ComponentChoice::Bic { min, max, step } => {
            let step = step.max(1);
            let mid = (min + max) / 2;
            (min + (mid.saturating_sub(min)) / step * step, min < max)
        }
    };

    // The dimensions the path search aligns on, and every take restricted to them.
    let positions_valid = !positions.is_empty() && positions.iter().all(|&p| p < d_o);
    let align_dims: Vec<usize> = match opts.align_on {
        AlignOn::Positions if positions_valid => positions.to_vec(),
        _ => (0..d_o).collect(),
    };
    // With directions: which samples are still (aligned on their positions alone).
    let still: Option<Still> = match opts.align_on {
        AlignOn::PositionsAndDirection if positions_valid && positions.len() < d_o => {
            let direction: Vec<usize> = (0..d_o).filter(|c| !positions.contains(c)).collect();
            let mut dims = positions.to_vec();
            dims.push(d_o);
            Some(Still::new(takes, d_o, positions, &direction, dims))
        }
        _ => None,
    };
    let mut marginal_dims = align_dims.clone();
    marginal_dims.push(d_o);
    let align_obs: Vec<Vec<f64>> = if align_dims.len() == d_o {
        takes.to_vec()
    } else {
        takes
            .iter()
            .map(|t| {
                t.chunks_exact(d_o)
                    .flat_map(|row| align_dims.iter().map(move |&c| row[c]))
                    .collect()
            })
            .collect()
    };
    let path_model = |g: &Gmm, grid: usize| -> Result<Aligner> {
        let full = if align_dims.len() == d_o {
            PathModel::new(g, canonical, grid)?
        } else {
            PathModel::new(&g.marginal(&marginal_dims)?, canonical, grid)?
        };
        let still_model = match &still {
            Some(st) => Some(PathModel::new(
                &g.marginal(&st.model_dims)?,
                canonical,
                grid,
            )?),
            None => None,
        };
        Ok(Aligner { full, still_model })
    };
    let path_settings = |grid: usize, clip_nats: f64, max_speed: f64| {
        let nominal = grid as f64 / (n_ref - 1) as f64;
        PathSettings {
            grid,
            max_step: PathSettings::max_step_for(max_speed, nominal),
            clip_nats,
            max_cycles: 8,
            smooth_half: opts.path_smooth,
        }
    };

    // Initial phases.
    let mut prog: Vec<Vec<f64>> = lens
        .iter()
        .enumerate()
        .map(|(j, &n)| {
            if j == reference {
                ref_progress.clone()
            } else {
                (0..n).map(|t| t as f64 / (n - 1) as f64).collect()
            }
        })
        .collect();
    if opts.alignment == GlobalAlignment::ReferenceModel && takes.len() > 1 {
        report(progress, Stage::Aligning, None, opts.max_iterations);
        let (grid, clip, speed) = match opts.update {
            PhaseUpdate::MonotonePath {
                grid,
                clip_nats,
                max_speed,
            } => (grid, clip_nats, max_speed),
            PhaseUpdate::Expectation { .. } => (256, 8.0, 3.0),
        };
        let ref_data = assemble(
            &takes[reference..=reference],
            d_o,
            &prog[reference..=reference],
            canonical,
        );
        let k_align = k.min((n_ref / (2 * d)).max(4));
        let gmm = fit_group(
            &ref_data,
            d,
            &circ,
            k_align,
            opts,
            &prog[reference..=reference],
            50,
            &[],
        )?;
        let pm = path_model(&gmm, grid)?;
        let st = path_settings(grid, clip, speed);
        for (j, p) in incomplete_paths(&pm, &align_obs, still.as_ref(), reference, &st) {
            prog[j] = p;
        }
    }

    let mut iterations = Vec::new();
    let mut bic_table = Vec::new();
    let mut gmm: Option<Gmm> = None;
    let mut converged;
    let mut it_total = 0;
    loop {
        let mut prev_ll = f64::NEG_INFINITY;
        converged = false;
        for _ in 0..opts.max_iterations {
            let data = assemble(takes, d_o, &prog, canonical);
            // M-step.
            let (model, ll) = match (&gmm, opts.update) {
                (Some(g), PhaseUpdate::MonotonePath { .. }) => {
                    let (m, r) = fit_from_weighted(
                        g,
                        &data,
                        &row_w,
                        &opts.fit_options(opts.inner_iterations),
                    )?;
                    (m, r.log_likelihood)
                }
                (Some(g), PhaseUpdate::Expectation { .. }) => {
                    let incomplete = incomplete_rows(&lens, reference);
                    let m = paper_em_step(g, &data, &incomplete, opts)?;
                    let ll = m.log_likelihood(&data)?;
                    (m, ll)
                }
                (None, _) => {
                    let m = fit_group(
                        &data,
                        d,
                        &circ,
                        k,
                        opts,
                        &prog,
                        opts.inner_iterations.max(1),
                        &row_w,
                    )?;
                    let ll = m.log_likelihood(&data)?;
                    (m, ll)
                }
            };
            // Phase update.
            let mut change = 0.0;
            let mut count = 0usize;
            let new_prog: Vec<Vec<f64>> = match opts.update {
                PhaseUpdate::MonotonePath {
                    grid,
                    clip_nats,
                    max_speed,
                } => {
                    let pm = path_model(&model, grid)?;
                    let st = path_settings(grid, clip_nats, max_speed);
                    let mut next = prog.clone();
                    for (j, p) in incomplete_paths(&pm, &align_obs, still.as_ref(), reference, &st)
                    {
                        next[j] = p;
                    }
                    next
                }
                PhaseUpdate::Expectation {
                    monotone_projection,
                } => (0..takes.len())
                    .map(|j| {
                        if j == reference {
                            Ok(prog[j].clone())
                        } else {
                            expected_progress(
                                &model,
                                &takes[j],
                                d_o,
                                &prog[j],
                                canonical,
                                monotone_projection,
                            )
                        }
                    })
                    .collect::<Result<_>>()?,
            };
            for j in 0..takes.len() {
                if j == reference {
                    continue;
                }
                for (a, b) in prog[j].iter().zip(&new_prog[j]) {
                    change += phase_distance(canonical, *a, *b);
                    count += 1;
                }
            }
            prog = new_prog;
            let mean_change = if count > 0 {
                change / count as f64
            } else {
                0.0
            };
            it_total += 1;
            let stat = IterationStat {
                iteration: it_total,
                components: model.k(),
                log_likelihood: ll,
                mean_phase_change: mean_change,
            };
            iterations.push(stat);
            report(progress, Stage::Iteration, Some(stat), opts.max_iterations);
            gmm = Some(model);
            let ll_converged = (ll - prev_ll).abs() <= opts.tolerance * ll.abs().max(1.0);
            prev_ll = ll;
            if mean_change < opts.phase_tolerance || ll_converged || takes.len() == 1 {
                converged = true;
                break;
            }
        }
        if !bic_pending {
            break;
        }
        bic_pending = false;
        report(
            progress,
            Stage::ChoosingComponents,
            None,
            opts.max_iterations,
        );
        let ComponentChoice::Bic { min, max, step } = opts.components else {
            break;
        };
        let data = assemble(takes, d_o, &prog, canonical);
        let n = data.len() / d;
        // Candidates are independent: fit them in parallel, then pick in candidate order (the
        // result does not depend on the number of threads).
        let cands: Vec<usize> = (min.max(1)..=max).step_by(step.max(1)).collect();
        let fitted: Vec<Result<(usize, f64, Gmm)>> = std::thread::scope(|scope| {
            let handles: Vec<_> = cands
                .iter()
                .map(|&cand| {
                    let (data, circ, prog, row_w) = (&data, &circ, &prog, &row_w);
                    scope.spawn(move || -> Result<(usize, f64, Gmm)> {
                        let m = fit_group(
                            data,
                            d,
                            circ,
                            cand,
                            opts,
                            prog,
                            opts.inner_iterations.max(1),
                            row_w,
                        )?;
                        let ll = m.log_likelihood(data)?;
                        Ok((cand, bic(ll, m.k(), d, n), m))
                    })
                })
                .collect();
            handles
                .into_iter()
                .map(|h| {
                    h.join().unwrap_or_else(|_| {
                        Err(LearnError::Numerical(
                            "a component-count fit panicked".into(),
                        ))
                    })
                })
                .collect()
        });
        let mut best: Option<(usize, f64, Gmm)> = None;
        for f in fitted {
            let (cand, b, m) = f?;
            bic_table.push((cand, b));
            if best.as_ref().map(|(_, bb, _)| b < *bb).unwrap_or(true) {
                best = Some((cand, b, m));
            }
        }
        match best {
            Some((kb, _, m)) if kb != k => {
                k = kb;
                gmm = Some(m);
            }
            _ => break,
        }
    }
    // Final M-step so that model and phases agree.
    let data = assemble(takes, d_o, &prog, canonical);
    let final_gmm = match gmm {
        Some(g) => match opts.update {
            PhaseUpdate::MonotonePath { .. } => {
                fit_from_weighted(&g, &data, &row_w, &opts.fit_options(opts.inner_iterations))?.0
            }
            PhaseUpdate::Expectation { .. } => g,
        },
        None => fit_group(&data, d, &circ, k, opts, &prog, 50, &row_w)?,
    };
    report(progress, Stage::Done, None, opts.max_iterations);
    let spans = spans_of(&prog, circular);
    Ok(PhaseEmResult {
        gmm: final_gmm,
        progress: prog,
        spans,
        iterations,
        bic: bic_table,
        converged,
    })
}

/// The best path of every take but the reference, as `(take, progress)`.
fn incomplete_paths(
    pm: &Aligner,
    obs: &[Vec<f64>],
    still: Option<&Still>,
    reference: usize,
    settings: &PathSettings,
) -> Vec<(usize, Vec<f64>)> {
    let which: Vec<usize> = (0..obs.len()).filter(|&j| j != reference).collect();
    let paths = for_each_take(which.len(), |i| {
        let j = which[i];
        let mut table = pm.full.loglik_table(&obs[j], settings.clip_nats);
        if let (Some(st), Some(sm)) = (still, &pm.still_model) {
            // The still samples' rows from the model over positions alone.
            let ng = pm.full.n_grid();
            let rows = sm.loglik_table(&st.positions[j], settings.clip_nats);
            for (r, &t) in rows.chunks_exact(ng).zip(&st.rows[j]) {
                table[t * ng..(t + 1) * ng].copy_from_slice(r);
            }
        }
        pm.full.best_path_in(&table, settings)
    });
    which
        .into_iter()
        .zip(paths)
        .map(|(j, p)| (j, p.progress))
        .collect()
}

/// The path search's models: over every aligned dimension, and (with directions) over the
/// positions alone for the still samples.
struct Aligner {
    full: PathModel,
    still_model: Option<PathModel>,
}

/// The still samples of every take, for [`AlignOn::PositionsAndDirection`].
struct Still {
    /// Per take: the indices of its still samples.
    rows: Vec<Vec<usize>>,
    /// Per take: the positions of those samples, row-major.
    positions: Vec<Vec<f64>>,
    /// The model dimensions of positions and phase.
    model_dims: Vec<usize>,
}

impl Still {
    fn new(
        takes: &[Vec<f64>],
        d_o: usize,
        positions: &[usize],
        direction: &[usize],
        model_dims: Vec<usize>,
    ) -> Self {
        let limit = STILL_DIRECTION * STILL_DIRECTION;
        let mut rows = Vec::with_capacity(takes.len());
        let mut pos = Vec::with_capacity(takes.len());
        for take in takes {
            let mut r = Vec::new();
            let mut p = Vec::new();
            for (t, row) in take.chunks_exact(d_o).enumerate() {
                let d2: f64 = direction.iter().map(|&c| row[c] * row[c]).sum();
                if d2 < limit {
                    r.push(t);
                    p.extend(positions.iter().map(|&c| row[c]));
                }
            }
            rows.push(r);
            pos.push(p);
        }
        Self {
            rows,
            positions: pos,
            model_dims,
        }
    }
}

/// Where every take starts (progress at its first sample, in the first cycle for rhythmic) and
/// how much progress it covers.
pub(crate) fn spans_of(progress: &[Vec<f64>], circular: bool) -> Vec<PhaseSpan> {
    progress
        .iter()
        .map(|p| {
            let first = p.first().copied().unwrap_or(0.0);
            let last = p.last().copied().unwrap_or(0.0);
            PhaseSpan {
                start: if circular {
                    first.rem_euclid(1.0)
                } else {
                    first
                },
                span: last - first,
            }
        })
        .collect()
}

/// Distance between two progress values in phase units (rad on the circle for rhythmic).
fn phase_distance(canonical: CanonicalSystem, a: f64, b: f64) -> f64 {
    if canonical.is_circular() {
        wrap_pi(TAU * (a - b)).abs()
    } else {
        (phase_of_progress(canonical, a) - phase_of_progress(canonical, b)).abs()
    }
}

/// Rows `[o, s]` of every take, `s` from the progress.
pub(crate) fn assemble(
    takes: &[Vec<f64>],
    d_o: usize,
    prog: &[Vec<f64>],
    canonical: CanonicalSystem,
) -> Vec<f64> {
    let total: usize = takes.iter().map(|t| t.len() / d_o).sum();
    let mut out = Vec::with_capacity(total * (d_o + 1));
    for (t, p) in takes.iter().zip(prog) {
        for (row, &u) in t.chunks_exact(d_o).zip(p) {
            out.extend_from_slice(row);
            out.push(phase_of_progress(canonical, u));
        }
    }
    out
}

fn incomplete_rows(lens: &[usize], reference: usize) -> Vec<bool> {
    lens.iter()
        .enumerate()
        .flat_map(|(j, &n)| std::iter::repeat_n(j != reference, n))
        .collect()
}

/// Fits a fresh model of `k` components to `[o, s]` data (`d` columns, the phase last, `prog`
/// every take's progress) with the configured initialisation and `max_iterations`; `row_w`: a
/// weight per row, or empty for equal weights.
#[allow(clippy::too_many_arguments)]
pub(crate) fn fit_fresh(
    data: &[f64],
    d: usize,
    circular_phase: bool,
    k: usize,
    opts: &PhaseEmOptions,
    prog: &[Vec<f64>],
    max_iterations: usize,
    row_w: &[f64],
) -> Result<Gmm> {
    let mut circ = vec![false; d];
    if let Some(c) = circ.last_mut() {
        *c = circular_phase;
    }
    fit_group(data, d, &circ, k, opts, prog, max_iterations, row_w)
}

/// Fits a fresh model to `[o, s]` data with the configured initialisation and at most
/// `max_iterations`; `row_w`: a weight per row, or empty for equal weights.
#[allow(clippy::too_many_arguments)]
fn fit_group(
    data: &[f64],
    d: usize,
    circ: &[bool],
    k: usize,
    opts: &PhaseEmOptions,
    prog: &[Vec<f64>],
    max_iterations: usize,
    row_w: &[f64],
) -> Result<Gmm> {
    let fo = opts.fit_options(max_iterations);
    match opts.init {
        GmmInit::KMeansPlusPlus => Ok(fit_weighted(data, d, circ, k, row_w, &fo)?.0),
        GmmInit::PhaseBins => {
            let flat: Vec<f64> = prog.iter().flatten().copied().collect();
            let init = phase_bin_init(data, d, circ, k, &flat, opts.reg_relative)?;
            Ok(fit_from_weighted(&init, data, row_w, &fo)?.0)
        }
    }
}

/// Initial model from `k` equal bins of progress (mod 1 for circular phase).
fn phase_bin_init(
    data: &[f64],
    d: usize,
    circ: &[bool],
    k: usize,
    prog: &[f64],
    reg_relative: f64,
) -> Result<Gmm> {
    let n = data.len() / d;
    let k = k.clamp(1, n.max(1));
    let circular = circ[d - 1];
    let (lo, hi) = if circular {
        (0.0, 1.0)
    } else {
        let lo = prog.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = prog.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        (lo, hi.max(lo + 1e-9))
    };
    let bin_of = |u: f64| {
        let v = if circular {
            u.rem_euclid(1.0)
        } else {
            (u - lo) / (hi - lo)
        };
        ((v * k as f64).floor() as usize).min(k - 1)
    };
    let mut labels = vec![0usize; n];
    for (i, l) in labels.iter_mut().enumerate() {
        *l = bin_of(prog.get(i).copied().unwrap_or(0.0));
    }
    let mut em = Em::new(
        data,
        d,
        circ,
        k,
        &FitOptions {
            reg_relative,
            ..FitOptions::default()
        },
    )?;
    em.hard_assign(labels.iter().copied());
    em.m_step();
    Gmm::new(d, em.weights, em.means, em.covs, em.circular)
}

/// Per-component prediction of the missing phase and its conditional variance:
/// `x̂_m = μ_m^miss + Σ_m^{miss,obs} (Σ_m^obs)⁻¹ (o − μ_m^obs)`,
/// `v_m = Σ_m^miss − Σ_m^{miss,obs} (Σ_m^obs)⁻¹ Σ_m^{obs,miss}` (paper III-C, E-step).
struct MissingPredictor {
    d_o: usize,
    gains: Vec<f64>,
    var: Vec<f64>,
}

impl MissingPredictor {
    fn new(g: &Gmm) -> Result<Self> {
        let d = g.dim();
        let d_o = d - 1;
        let mut gains = Vec::with_capacity(g.k() * d_o);
        let mut var = Vec::with_capacity(g.k());
        let mut soo = vec![0.0; d_o * d_o];
        let mut l = vec![0.0; d_o * d_o];
        for c in 0..g.k() {
            let cov = g.cov(c);
            for a in 0..d_o {
                for b in 0..d_o {
                    soo[a * d_o + b] = cov[a * d + b];
                }
            }
            if !cholesky(&soo, d_o, &mut l) {
                return Err(LearnError::Numerical(format!(
                    "component {c}: observed block not PD"
                )));
            }
            let mut gv: Vec<f64> = (0..d_o).map(|a| cov[a * d + d_o]).collect();
            solve(&l, d_o, &mut gv);
            let v = cov[d_o * d + d_o] - (0..d_o).map(|a| gv[a] * cov[a * d + d_o]).sum::<f64>();
            gains.extend_from_slice(&gv);
            var.push(v.max(0.0));
        }
        Ok(Self { d_o, gains, var })
    }

    /// `x̂_m` for component `c`, relative to the component mean's frame (not wrapped).
    fn predict(&self, g: &Gmm, c: usize, o: &[f64]) -> f64 {
        let mu = g.mean(c);
        let gv = &self.gains[c * self.d_o..(c + 1) * self.d_o];
        mu[self.d_o] + (0..self.d_o).map(|a| gv[a] * (o[a] - mu[a])).sum::<f64>()
    }
}

/// The paper's E- and M-step (III-C): responsibilities from all dimensions at the current
/// phases; for incomplete rows the phase entry is replaced by each component's prediction
/// `x̂_{j,m}` in the mean, and `r_{j,m} v_m` is added to the phase variance (the `a₂₂` term).
/// Rhythmic phase means are circular means of the cos/sin averages.
fn paper_em_step(g: &Gmm, data: &[f64], incomplete: &[bool], opts: &PhaseEmOptions) -> Result<Gmm> {
    let d = g.dim();
    let d_o = d - 1;
    let k = g.k();
    let circular = g.circular()[d_o];
    let mut em = Em::new(data, d, g.circular(), k, &opts.fit_options(1))?;
    em.weights.copy_from_slice(g.weights());
    for c in 0..k {
        em.means[c * d..(c + 1) * d].copy_from_slice(g.mean(c));
        em.covs[c * d * d..(c + 1) * d * d].copy_from_slice(g.cov(c));
    }
    em.e_step();
    let pred = MissingPredictor::new(g)?;
    let n = data.len() / d;
    let mut weights = vec![0.0; k];
    let mut means = vec![0.0; k * d];
    let mut covs = vec![0.0; k * d * d];
    let mut diff = vec![0.0; d];
    for c in 0..k {
        let mut nk = 0.0;
        let mut sums = vec![0.0; d];
        let (mut sn, mut cs) = (0.0, 0.0);
        let miss = |i: usize, row: &[f64]| {
            if incomplete[i] {
                pred.predict(g, c, row)
            } else {
                row[d_o]
            }
        };
        for i in 0..n {
            let r = em.resp(i, c);
            if r < 1e-12 {
                continue;
            }
            let row = &data[i * d..(i + 1) * d];
            nk += r;
            for a in 0..d_o {
                sums[a] += r * row[a];
            }
            let s = miss(i, row);
            if circular {
                sn += r * s.sin();
                cs += r * s.cos();
            } else {
                sums[d_o] += r * s;
            }
        }
        if nk < 1e-9 {
            // Empty: keep the component as it was, with a tiny weight.
            weights[c] = 1e-12;
            means[c * d..(c + 1) * d].copy_from_slice(g.mean(c));
            covs[c * d * d..(c + 1) * d * d].copy_from_slice(g.cov(c));
            continue;
        }
        weights[c] = nk;
        for a in 0..d_o {
            means[c * d + a] = sums[a] / nk;
        }
        means[c * d + d_o] = if circular {
            wrap_2pi(sn.atan2(cs))
        } else {
            sums[d_o] / nk
        };
        let mu: Vec<f64> = means[c * d..(c + 1) * d].to_vec();
        let cov = &mut covs[c * d * d..(c + 1) * d * d];
        for i in 0..n {
            let r = em.resp(i, c);
            if r < 1e-12 {
                continue;
            }
            let row = &data[i * d..(i + 1) * d];
            for a in 0..d_o {
                diff[a] = row[a] - mu[a];
            }
            let s = miss(i, row);
            diff[d_o] = if circular {
                wrap_pi(s - mu[d_o])
            } else {
                s - mu[d_o]
            };
            for a in 0..d {
                for b in 0..d {
                    cov[a * d + b] += r * diff[a] * diff[b];
                }
            }
            if incomplete[i] {
                cov[d_o * d + d_o] += r * pred.var[c];
            }
        }
        for a in 0..d {
            for b in 0..d {
                cov[a * d + b] /= nk;
            }
            cov[a * d + a] += em.floor[a];
        }
    }
    let total: f64 = weights.iter().sum();
    weights.iter_mut().for_each(|w| *w /= total);
    Gmm::new(d, weights, means, covs, g.circular().to_vec())
}

/// The paper's phase update for one take: `E[s | o] = Σ_m r_m x̂_m` with responsibilities from
/// all dimensions at the current phase (circular mean for rhythmic); optionally projected onto
/// non-decreasing progress (isotonic regression, pool-adjacent-violators).
fn expected_progress(
    g: &Gmm,
    take: &[f64],
    d_o: usize,
    current: &[f64],
    canonical: CanonicalSystem,
    monotone_projection: bool,
) -> Result<Vec<f64>> {
    let pred = MissingPredictor::new(g)?;
    let d = d_o + 1;
    let mut row = vec![0.0; d];
    let mut out = Vec::with_capacity(current.len());
    let mut lp = vec![0.0; g.k()];
    let single: Vec<Gmm> = (0..g.k())
        .map(|c| {
            Gmm::new(
                d,
                vec![1.0],
                g.mean(c).to_vec(),
                g.cov(c).to_vec(),
                g.circular().to_vec(),
            )
        })
        .collect::<Result<_>>()?;
    for (o, &u) in take.chunks_exact(d_o).zip(current) {
        row[..d_o].copy_from_slice(o);
        row[d_o] = phase_of_progress(canonical, u);
        for c in 0..g.k() {
            lp[c] = g.weights()[c].max(1e-300).ln() + single[c].log_pdf(&row)?;
        }
        let m = lp.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let w: Vec<f64> = lp.iter().map(|v| (v - m).exp()).collect();
        let s = if canonical.is_circular() {
            circular_mean((0..g.k()).map(|c| (pred.predict(g, c, o), w[c]))).unwrap_or(row[d_o])
        } else {
            let tw: f64 = w.iter().sum();
            (0..g.k())
                .map(|c| w[c] * pred.predict(g, c, o))
                .sum::<f64>()
                / tw
        };
        out.push(match canonical {
            CanonicalSystem::Rhythmic { .. } => s / TAU,
            CanonicalSystem::Discrete { .. } => canonical.progress(s.clamp(1e-12, 1.0)),
        });
    }
    if canonical.is_circular() {
        // Unwrap in cycles.
        let mut rad: Vec<f64> = out.iter().map(|u| u * TAU).collect();
        unwrap_in_place(&mut rad);
        out = rad.iter().map(|r| r / TAU).collect();
    }
    if monotone_projection {
        isotonic_in_place(&mut out);
    }
    Ok(out)
}

/// Least-squares projection onto non-decreasing sequences (pool adjacent violators).
pub fn isotonic_in_place(y: &mut [f64]) {
    let mut blocks: Vec<(f64, usize)> = Vec::with_capacity(y.len());
    for &v in y.iter() {
        blocks.push((v, 1));
        while blocks.len() >= 2 {
            let (m2, n2) = blocks[blocks.len() - 1];
            let (m1, n1) = blocks[blocks.len() - 2];
            if m1 <= m2 {
                break;
            }
            blocks.pop();
            let last = blocks.len() - 1;
            blocks[last] = (
                (m1 * n1 as f64 + m2 * n2 as f64) / (n1 + n2) as f64,
                n1 + n2,
            );
        }
    }
    let mut i = 0;
    for (m, n) in blocks {
        for v in &mut y[i..i + n] {
            *v = m;
        }
        i += n;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn isotonic_projection_pools_violators() {
        let mut y = [1.0, 3.0, 2.0, 4.0, 0.0];
        isotonic_in_place(&mut y);
        // Blocks: [1], [3,2]→2.5, then 4,0 → 2 pooled with 2.5 block... verify monotone and mean kept.
        for w in y.windows(2) {
            assert!(w[0] <= w[1] + 1e-12);
        }
        assert!(
            (y.iter().sum::<f64>() - 10.0).abs() < 1e-12,
            "sum preserved: {y:?}"
        );
        let mut z = [0.0, 1.0, 2.0];
        isotonic_in_place(&mut z);
        assert_eq!(z, [0.0, 1.0, 2.0]);
    }
}
