//! The DTW baselines of the paper's comparison (section IV, Table I): every demonstration is
//! aligned to the reference by dynamic time warping ([`crate::dtw`]) *before* encoding, instead of
//! inside the EM.
//!
//! - [`dtw_gmr`] — Calinon, Guenter & Billard 2007 ("On learning, representing, and generalizing a
//!   task in a humanoid robot"): positions DTW-aligned to the reference, the reference's phase
//!   attached, a GMM over `[x, s]`, and GMR `x(s)` for reproduction (rhythmic: the phase wrapped
//!   around each component mean). The skill is a *trajectory skill*
//!   ([`crate::Reproduction::PositionGmr`]): the stepper tracks `x(s)` with `s` advancing at the
//!   reference's rate.
//! - [`dtw_dmp`] — Alizadeh 2014 (PhD thesis, IIT): forcing terms computed per demonstration,
//!   DTW-aligned to the reference's forcing terms, a GMM over `[F, s]`, reproduced through the DMP
//!   ([`crate::Reproduction::Dmp`], start phase by least acceleration since the model has no
//!   position).
//!
//! Both share everything else with the proposed method ([`crate::learn()`]): the one preparation
//! of [`crate::prepare`] (time base, Savitzky–Golay smoothing and differentiation, DMP gains, `τ`,
//! goal or anchor and amplitude from the reference, skill assembly), the same choice of the
//! number of components ([`crate::ComponentChoice`]: fixed, or the BIC minimiser over the same
//! candidates), the same covariance floor — so that only the alignment and encoding differ. Their GMMs are
//! initialised over `K` equal bins of the reference's time (pbdlib's `init_GMM_timeBased`), the
//! start that serves a time-indexed model best, then refined by EM.
//!
//! # Alignment (both baselines)
//! For take `j` (the DTW query, consumed whole) against the reference (closed begin and end, the
//! classic DTW the baselines' papers use), the warping path `P_j = {(i, r)}` gives
//!
//! ```text
//! y_j(r) = mean { y_j,i : (i, r) ∈ P_j }          the take on the reference's time axis
//! u_j(i) = mean { r : (i, r) ∈ P_j } / (n_ref − 1)  the reference progress attached to sample i
//! ```
//!
//! The GMM is fitted to the rows `[y_j(r), s(r)]` of every take, `s(r)` the reference's phase at
//! index `r` (`2π r/(n_ref − 1)` rhythmic, `exp(−α_s r/(n_ref − 1))` discrete); `u_j` is the
//! per-sample phase estimate reported in [`crate::TakeReport`].

pub mod dtw_dmp;
pub mod dtw_gmr;

use crate::canonical::CanonicalSystem;
use crate::demo::Demonstration;
use crate::dtw::{DtwOptions, DtwWorkspace, Series};
use crate::error::{LearnError, Result};
use crate::gmm::{bic, fit_from, Em, Gmm};
use crate::options::LearnOptions;
use crate::phase_em::{ComponentChoice, EmProgress, IterationStat, PhaseSpan, Stage};
use crate::phase_path::phase_of_progress;
use crate::prepare::{LearnReport, Learned, Prepared, TakeReport};
use crate::skill::{LearnSummary, ModelGroup, Reproduction, SkillModel};

/// EM iterations of a baseline's final GMM fit (from the time-bin start).
const FIT_ITERATIONS: usize = 100;

/// One take aligned to the reference by DTW (module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct AlignedTake {
    /// The take's values on the reference's time axis, `n_ref × dim` row-major.
    pub on_reference: Vec<f64>,
    /// Reference progress attached to each of the take's samples, `[0, 1]`.
    pub progress: Vec<f64>,
    /// DTW distance (sum of squared distances along the path).
    pub distance: f64,
}

/// Aligns every take of `series` (row-major, dimension `dim`) to `series[reference]` by DTW
/// (closed begin and end, no band).
pub fn align_to_reference(
    series: &[Vec<f64>],
    dim: usize,
    reference: usize,
) -> Result<Vec<AlignedTake>> {
    let refs = series.get(reference).ok_or_else(|| {
        LearnError::Usage(format!("reference {reference} of {} takes", series.len()))
    })?;
    let dtw_err = |e: crate::dtw::DtwError| LearnError::Numerical(format!("DTW: {e}"));
    let rs = Series::new(refs, dim).map_err(dtw_err)?;
    let n_ref = rs.len();
    let mut ws = DtwWorkspace::new();
    let opts = DtwOptions::default();
    series
        .iter()
        .map(|q| {
            let qs = Series::new(q, dim).map_err(dtw_err)?;
            let n = qs.len();
            let al = ws.align(qs, rs, &opts).map_err(dtw_err)?;
            let mut sum = vec![0.0; n_ref * dim];
            let mut count = vec![0usize; n_ref];
            let mut idx_sum = vec![0.0; n];
            let mut idx_count = vec![0usize; n];
            for &(i, r) in al.path {
                if i >= n || r >= n_ref {
                    return Err(LearnError::Numerical(format!(
                        "DTW path cell ({i}, {r}) out of range"
                    )));
                }
                for c in 0..dim {
                    sum[r * dim + c] += q[i * dim + c];
                }
                count[r] += 1;
                idx_sum[i] += r as f64;
                idx_count[i] += 1;
            }
            if count.contains(&0) || idx_count.contains(&0) {
                return Err(LearnError::Numerical(
                    "DTW path does not cover both series".into(),
                ));
            }
            for (r, &c) in count.iter().enumerate() {
                for v in &mut sum[r * dim..(r + 1) * dim] {
                    *v /= c as f64;
                }
            }
            let denom = (n_ref.max(2) - 1) as f64;
            Ok(AlignedTake {
                on_reference: sum,
                progress: idx_sum
                    .iter()
                    .zip(&idx_count)
                    .map(|(s, &c)| s / c as f64 / denom)
                    .collect(),
                distance: al.distance,
            })
        })
        .collect()
}

/// Rows `[y, s(r)]` of every aligned take (module docs), and the reference progress of each row.
pub(crate) fn assemble_rows(
    aligned: &[AlignedTake],
    dim: usize,
    n_ref: usize,
    canonical: CanonicalSystem,
) -> (Vec<f64>, Vec<f64>) {
    let denom = (n_ref.max(2) - 1) as f64;
    let mut rows = Vec::with_capacity(aligned.len() * n_ref * (dim + 1));
    let mut prog = Vec::with_capacity(aligned.len() * n_ref);
    for a in aligned {
        for (r, y) in a.on_reference.chunks_exact(dim).enumerate() {
            let u = r as f64 / denom;
            rows.extend_from_slice(y);
            rows.push(phase_of_progress(canonical, u));
            prog.push(u);
        }
    }
    (rows, prog)
}

/// The initial model of pbdlib's `init_GMM_timeBased`: `K` equal bins of the reference's progress
/// (`[0, 1)`), each bin's weight, mean (circular mean on the phase) and covariance (with the
/// covariance floor of `reg_relative`).
pub fn time_bin_init(
    data: &[f64],
    d: usize,
    circular: &[bool],
    k: usize,
    progress: &[f64],
    reg_relative: f64,
) -> Result<Gmm> {
    let n = data.len().checked_div(d).unwrap_or(0);
    if n == 0 || progress.len() != n || circular.len() != d {
        return Err(LearnError::Usage(format!(
            "time-bin initialisation of {} values in {d} dims with {} progress values",
            data.len(),
            progress.len()
        )));
    }
    let k = k.clamp(1, n);
    let fo = crate::gmm::FitOptions {
        reg_relative,
        ..crate::gmm::FitOptions::default()
    };
    let mut em = Em::new(data, d, circular, k, &fo)?;
    em.hard_assign(
        progress
            .iter()
            .map(|&u| ((u.clamp(0.0, 1.0) * k as f64).floor() as usize).min(k - 1)),
    );
    em.m_step();
    Gmm::new(d, em.weights, em.means, em.covs, em.circular)
}

/// A fitted baseline GMM, its log-likelihood and the `(K, BIC)` candidates.
pub(crate) type TimeBasedFit = (Gmm, f64, Vec<(usize, f64)>);

/// Fits the baseline's GMM to `rows` (`[y, s]`, phase last): `K` fixed or the BIC minimiser over
/// the candidates of `opts.em.components`, each from [`time_bin_init`] then EM. Returns the model,
/// its log-likelihood and the `(K, BIC)` table.
pub(crate) fn fit_time_based(
    rows: &[f64],
    d: usize,
    canonical: CanonicalSystem,
    progress: &[f64],
    opts: &LearnOptions,
) -> Result<TimeBasedFit> {
    let mut circular = vec![false; d];
    if let Some(c) = circular.last_mut() {
        *c = canonical.is_circular();
    }
    let fo = opts.em.fit_options(FIT_ITERATIONS);
    let fit_k = |k: usize| -> Result<(Gmm, f64)> {
        let init = time_bin_init(rows, d, &circular, k, progress, opts.em.reg_relative)?;
        let (g, rep) = fit_from(&init, rows, &fo)?;
        Ok((g, rep.log_likelihood))
    };
    match opts.em.components {
        ComponentChoice::Fixed(k) => {
            let (g, ll) = fit_k(k.max(1))?;
            Ok((g, ll, Vec::new()))
        }
        ComponentChoice::Bic { min, max, step } => {
            let n = rows.len() / d.max(1);
            let mut table = Vec::new();
            let mut best: Option<(f64, Gmm, f64)> = None;
            let mut k = min.max(1);
            while k <= max.max(min.max(1)) {
                let (g, ll) = fit_k(k)?;
                let b = bic(ll, g.k(), d, n);
                table.push((k, b));
                if best.as_ref().map(|(bb, _, _)| b < *bb).unwrap_or(true) {
                    best = Some((b, g, ll));
                }
                k += step.max(1);
            }
            let (_, g, ll) =
                best.ok_or_else(|| LearnError::InvalidOption("no component candidates".into()))?;
            Ok((g, ll, table))
        }
    }
}

/// Assembles the [`Learned`] of a baseline from its model group and alignments.
#[allow(clippy::too_many_arguments)]
pub(crate) fn finish(
    demos: &[Demonstration],
    opts: &LearnOptions,
    prep: &Prepared,
    group: ModelGroup,
    reproduction: Reproduction,
    aligned: &[AlignedTake],
    log_likelihood: f64,
    bic_table: Vec<(usize, f64)>,
) -> Result<Learned> {
    let k = group.gmm.k();
    let spans: Vec<PhaseSpan> = aligned
        .iter()
        .map(|a| {
            let first = a.progress.first().copied().unwrap_or(0.0);
            let last = a.progress.last().copied().unwrap_or(0.0);
            PhaseSpan {
                start: if prep.canonical.is_circular() {
                    first.rem_euclid(1.0)
                } else {
                    first
                },
                span: last - first,
            }
        })
        .collect();
    let takes: Vec<TakeReport> = demos
        .iter()
        .zip(aligned)
        .zip(&spans)
        .enumerate()
        .map(|(j, ((d, a), s))| TakeReport {
            name: d.name.clone(),
            t_s: prep.real_times(j),
            progress: vec![a.progress.clone()],
            spans: vec![*s],
        })
        .collect();
    let stat = IterationStat {
        iteration: 1,
        components: k,
        log_likelihood,
        mean_phase_change: 0.0,
    };
    let report = LearnReport {
        iterations: vec![vec![stat]],
        bic: vec![bic_table],
        components: vec![k],
        converged: vec![true],
        takes,
    };
    let summary = LearnSummary {
        components: vec![k],
        iterations: vec![1],
        log_likelihood: vec![log_likelihood],
        spans,
    };
    let model = SkillModel {
        reproduction,
        groups: vec![group],
    };
    let skill = prep.skill(demos, opts, model, summary)?;
    Ok(Learned { skill, report })
}

/// Reports a baseline's single stage to the progress callback.
pub(crate) fn report_stage(progress: &mut dyn FnMut(&EmProgress), stage: Stage) {
    progress(&EmProgress {
        group: 0,
        groups: 1,
        stage,
        stat: None,
        max_iterations: 1,
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::canonical::SkillKind;
    use crate::options::Method;
    use crate::synth::{draw_takes, sample_takes, SynthOptions};
    use crate::RolloutLength;

    #[test]
    fn aligning_a_take_to_itself_attaches_the_identity_phase() {
        let x: Vec<f64> = (0..50)
            .flat_map(|i| [(i as f64 * 0.1).sin(), (i as f64 * 0.07).cos()])
            .collect();
        let al = align_to_reference(&[x.clone(), x.clone()], 2, 0).unwrap();
        for a in &al {
            assert_eq!(a.distance, 0.0);
            assert_eq!(a.on_reference, x);
            for (i, u) in a.progress.iter().enumerate() {
                assert!((u - i as f64 / 49.0).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn a_take_at_half_speed_is_mapped_back_onto_the_reference_time_axis() {
        // The query holds every reference sample twice: on the reference axis it is the reference.
        let r: Vec<f64> = (0..40)
            .map(|i| (i as f64 * 0.2).sin() + i as f64 * 0.01)
            .collect();
        let q: Vec<f64> = r.iter().flat_map(|v| [*v, *v]).collect();
        let al = align_to_reference(&[r.clone(), q], 1, 0).unwrap();
        for (a, b) in al[1].on_reference.iter().zip(&r) {
            assert!((a - b).abs() < 1e-12);
        }
        assert!((al[1].progress[0]).abs() < 1e-12 && (al[1].progress[79] - 1.0).abs() < 1e-12);
    }

    #[test]
    fn time_bins_put_one_component_per_equal_slice_of_the_reference_time() {
        // Data on a line x = u; K = 4 bins → means at the bin centres.
        let n = 400;
        let prog: Vec<f64> = (0..n).map(|i| i as f64 / n as f64).collect();
        let data: Vec<f64> = prog.iter().flat_map(|&u| [u, u * 2.0]).collect();
        let g = time_bin_init(&data, 2, &[false, false], 4, &prog, 1e-4).unwrap();
        for c in 0..4 {
            let centre = (c as f64 + 0.5) / 4.0;
            assert!(
                (g.mean(c)[0] - centre).abs() < 1e-2,
                "component {c}: {}",
                g.mean(c)[0]
            );
            assert!((g.weights()[c] - 0.25).abs() < 1e-12);
        }
    }

    #[test]
    fn both_baselines_learn_skills_that_roll_out_on_synthetic_takes() {
        let takes = draw_takes(&SynthOptions::default(), 3);
        let demos = sample_takes(&takes, 100.0, 3).unwrap();
        for method in [Method::DtwGmr, Method::DtwDmp] {
            let mut opts = LearnOptions::for_method(method, SkillKind::Rhythmic);
            opts.em.components = ComponentChoice::Fixed(20);
            let learned = crate::learn(&demos, &opts, &mut |_| {}).unwrap();
            assert_eq!(learned.skill.method, method);
            assert_eq!(learned.report.takes.len(), demos.len());
            let traj = learned
                .skill
                .rollout(None, RolloutLength::Cycles(1.0), 100.0)
                .unwrap();
            assert!(traj.x.iter().flatten().all(|v| v.is_finite()), "{method:?}");
        }
    }
}
