//! Gaussian mixture models with full covariances, fitted by EM (Dempster et al. 1977), with
//! wrapped (circular) dimensions for the rhythmic phase (paper III-C).
//!
//! A model is its data: weights `π_k`, means `μ_k`, covariances `Σ_k`, and which dimensions are
//! angles. On a circular dimension every difference to a mean is wrapped into `[-π, π)` before
//! it enters a density (the paper's mapping into `[μ − π, μ + π)`), the mean is the circular mean
//! `atan2(Σ r sin, Σ r cos)`, and the mean is stored in `[0, 2π)`.
//!
//! Numerics: log-sum-exp responsibilities; Cholesky factors `Σ_k = L_k L_kᵀ` and their
//! triangular inverses `L_k⁻¹` (the Mahalanobis term is `|L_k⁻¹(x − μ_k)|²`, never `Σ_k⁻¹`); a
//! covariance floor `Σ_k + diag(ε_j)` with `ε_j = reg_relative·var_j + reg_absolute`; a component
//! left with fewer than two points' worth of responsibility is re-seeded at the worst-explained
//! point; stop on a relative log-likelihood change below `tolerance` or after `max_iterations`.
//!
//! Speed: EM ([`fit`], [`fit_from`]) and [`Gmm::log_likelihood`] run vectorised kernels
//! (`gmm/kernels.rs`) over the data held transposed, by blocks of 64 points, compiled for the
//! CPU's vector instructions through [`crate::simd`]; a component is skipped on a block when a
//! bound from the block's extent puts it more than 37 nats below every point's best (which
//! changes no result: such responsibilities are below the `e⁻³⁶` cut anyway), and responsibilities
//! are stored only for the blocks where they are nonzero. Results are bit-identical at every
//! instruction-set level.

use crate::cholesky::{cholesky, forward_solve, log_det, LN_2PI};
use crate::circular::{wrap_2pi, wrap_pi};
use crate::error::{LearnError, Result};
use crate::kmeans::kmeans_pp;
use crate::simd::{self, Level};
use kernels::B;
use serde::{Deserialize, Serialize};
use std::f64::consts::{PI, TAU};

mod kernels;

/// Runs `$body` with `$M` the constant circular-layout mode `$mode` (`kernels::MODE_*`).
macro_rules! with_mode {
    ($mode:expr, $M:ident => $body:expr) => {
        match $mode {
            kernels::MODE_NONE => {
                const $M: u8 = kernels::MODE_NONE;
                $body
            }
            kernels::MODE_LAST => {
                const $M: u8 = kernels::MODE_LAST;
                $body
            }
            _ => {
                const $M: u8 = kernels::MODE_ANY;
                $body
            }
        }
    };
}

/// Runs `$body` with `$D` the constant `$d` for `d ≤ 8` and `$M` the constant `$mode`; larger
/// `d` run with `$D = 0` ("known at run time") and `$M = MODE_ANY`.
macro_rules! with_dim_mode {
    ($d:expr, $mode:expr, $D:ident, $M:ident => $body:expr) => {
        match $d {
            1 => {
                const $D: usize = 1;
                with_mode!($mode, $M => $body)
            }
            2 => {
                const $D: usize = 2;
                with_mode!($mode, $M => $body)
            }
            3 => {
                const $D: usize = 3;
                with_mode!($mode, $M => $body)
            }
            4 => {
                const $D: usize = 4;
                with_mode!($mode, $M => $body)
            }
            5 => {
                const $D: usize = 5;
                with_mode!($mode, $M => $body)
            }
            6 => {
                const $D: usize = 6;
                with_mode!($mode, $M => $body)
            }
            7 => {
                const $D: usize = 7;
                with_mode!($mode, $M => $body)
            }
            8 => {
                const $D: usize = 8;
                with_mode!($mode, $M => $body)
            }
            _ => {
                const $D: usize = 0;
                const $M: u8 = kernels::MODE_ANY;
                $body
            }
        }
    };
}

/// A Gaussian mixture over `dim` dimensions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Gmm {
    dim: usize,
    weights: Vec<f64>,
    /// `k × dim`, row-major.
    means: Vec<f64>,
    /// `k × dim × dim`, row-major.
    covs: Vec<f64>,
    circular: Vec<bool>,
}

/// Settings of [`fit`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FitOptions {
    /// Cap on EM iterations.
    pub max_iterations: usize,
    /// Stop when `|ΔL| ≤ tolerance · |L|` (L: total log-likelihood).
    pub tolerance: f64,
    /// Covariance floor relative to each dimension's variance.
    pub reg_relative: f64,
    /// Absolute covariance floor.
    pub reg_absolute: f64,
    /// Seed of the k-means++ initialisation.
    pub seed: u64,
    /// Lloyd iterations after k-means++ seeding.
    pub kmeans_iterations: usize,
}

impl Default for FitOptions {
    fn default() -> Self {
        Self {
            max_iterations: 200,
            tolerance: 1e-6,
            reg_relative: 1e-4,
            reg_absolute: 1e-12,
            seed: 0,
            kmeans_iterations: 10,
        }
    }
}

/// What a fit did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitReport {
    /// EM iterations run.
    pub iterations: usize,
    /// Total log-likelihood of the data under the returned model.
    pub log_likelihood: f64,
    /// Whether the tolerance was met before the cap.
    pub converged: bool,
    /// Components re-seeded because they emptied.
    pub reseeded: usize,
}

impl Gmm {
    /// Builds a model from parts, checking shapes, finiteness, weights and positive definiteness.
    pub fn new(
        dim: usize,
        weights: Vec<f64>,
        means: Vec<f64>,
        covs: Vec<f64>,
        circular: Vec<bool>,
    ) -> Result<Self> {
        let k = weights.len();
        if dim == 0
            || k == 0
            || means.len() != k * dim
            || covs.len() != k * dim * dim
            || circular.len() != dim
        {
            return Err(LearnError::Numerical(format!(
                "GMM shapes inconsistent: dim {dim}, {k} weights, {} mean entries, {} covariance entries, {} circular flags",
                means.len(),
                covs.len(),
                circular.len()
            )));
        }
        let g = Self {
            dim,
            weights,
            means,
            covs,
            circular,
        };
        g.validate()?;
        Ok(g)
    }

    /// Checks that every number is finite, weights are a distribution and covariances are PD.
    pub fn validate(&self) -> Result<()> {
        let d = self.dim;
        if self.weights.iter().any(|w| !(w.is_finite() && *w >= 0.0)) {
            return Err(LearnError::Numerical(
                "GMM weight negative or not finite".into(),
            ));
        }
        let s: f64 = self.weights.iter().sum();
        if (s - 1.0).abs() > 1e-6 {
            return Err(LearnError::Numerical(format!(
                "GMM weights sum to {s}, not 1"
            )));
        }
        if self.means.iter().chain(&self.covs).any(|v| !v.is_finite()) {
            return Err(LearnError::Numerical(
                "GMM mean or covariance not finite".into(),
            ));
        }
        let mut l = vec![0.0; d * d];
        for k in 0..self.k() {
            if !cholesky(self.cov(k), d, &mut l) {
                return Err(LearnError::Numerical(format!(
                    "GMM component {k} covariance is not positive definite"
                )));
            }
        }
        Ok(())
    }

    /// Number of components.
    pub fn k(&self) -> usize {
        self.weights.len()
    }
    /// Number of dimensions.
    pub fn dim(&self) -> usize {
        self.dim
    }
    /// Mixing weights `π_k`.
    pub fn weights(&self) -> &[f64] {
        &self.weights
    }
    /// Mean of component `k`.
    pub fn mean(&self, k: usize) -> &[f64] {
        &self.means[k * self.dim..(k + 1) * self.dim]
    }
    /// Covariance of component `k` (row-major `dim × dim`).
    pub fn cov(&self, k: usize) -> &[f64] {
        let dd = self.dim * self.dim;
        &self.covs[k * dd..(k + 1) * dd]
    }
    /// Which dimensions are angles.
    pub fn circular(&self) -> &[bool] {
        &self.circular
    }

    /// Difference `x − μ` on dimension `j`, wrapped if circular.
    #[inline]
    pub(crate) fn diff(&self, j: usize, x: f64, mu: f64) -> f64 {
        if self.circular[j] {
            wrap_pi(x - mu)
        } else {
            x - mu
        }
    }

    /// Cholesky factors and log normalisers `ln π_k − ½(d ln 2π + ln|Σ_k|)` of every component.
    fn factors(&self) -> Result<(Vec<f64>, Vec<f64>)> {
        let d = self.dim;
        let mut chol = vec![0.0; self.k() * d * d];
        let mut lognorm = vec![0.0; self.k()];
        for k in 0..self.k() {
            let l = &mut chol[k * d * d..(k + 1) * d * d];
            if !cholesky(self.cov(k), d, l) {
                return Err(LearnError::Numerical(format!(
                    "component {k} covariance not PD"
                )));
            }
            lognorm[k] = self.weights[k].ln() - 0.5 * (d as f64 * LN_2PI + log_det(l, d));
        }
        Ok((chol, lognorm))
    }

    /// `ln p(x) = ln Σ_k π_k N(x; μ_k, Σ_k)` (log-sum-exp).
    pub fn log_pdf(&self, x: &[f64]) -> Result<f64> {
        if x.len() != self.dim {
            return Err(LearnError::Usage(format!(
                "point of {} dims for a {}-dim GMM",
                x.len(),
                self.dim
            )));
        }
        let (chol, lognorm) = self.factors()?;
        let mut z = vec![0.0; self.dim];
        let mut lp = vec![0.0; self.k()];
        for (k, l) in lp.iter_mut().enumerate() {
            *l = self.component_log(k, x, &chol, &lognorm, &mut z);
        }
        Ok(log_sum_exp(&lp))
    }

    /// Total log-likelihood of `n × dim` row-major data (a trailing partial row is ignored).
    ///
    /// Through the E-step kernel (vectorised over blocks of 64 points): per point
    /// `m + ln Σ_k e^{ln p_k − m}` with `m` the largest `ln p_k`, terms below `e⁻³⁶` of it left
    /// out (at most `K e⁻³⁶` relative in the sum).
    pub fn log_likelihood(&self, data: &[f64]) -> Result<f64> {
        self.log_likelihood_at(data, simd::level())
    }

    /// [`Gmm::log_likelihood`] with the kernel at `level`.
    fn log_likelihood_at(&self, data: &[f64], level: Level) -> Result<f64> {
        let (chol, lognorm) = self.factors()?;
        let (d, k) = (self.dim, self.k());
        let x = Columns::new(data, d, &self.circular, false, level);
        if x.n == 0 {
            return Ok(0.0);
        }
        let mut f = Factored::new(k, d);
        f.chol = chol;
        f.lognorm = lognorm;
        for c in 0..k {
            f.derive(c, self.cov(c), self.mean(c), &self.circular);
        }
        let mut best = vec![u32::MAX; x.blocks];
        let total = run_e_step::<false>(
            d,
            level,
            &x,
            &f,
            &self.circular,
            &mut EScratch::new(k, d),
            &mut kernels::Resps::default(),
            &mut [],
            &mut best,
        );
        Ok(total)
    }

    #[inline]
    fn component_log(
        &self,
        k: usize,
        x: &[f64],
        chol: &[f64],
        lognorm: &[f64],
        z: &mut [f64],
    ) -> f64 {
        let d = self.dim;
        let mu = self.mean(k);
        for j in 0..d {
            z[j] = self.diff(j, x[j], mu[j]);
        }
        forward_solve(&chol[k * d * d..(k + 1) * d * d], d, z);
        lognorm[k] - 0.5 * z.iter().map(|v| v * v).sum::<f64>()
    }

    /// The marginal over `indices` (in that order): weights kept, means and covariance blocks
    /// selected.
    pub fn marginal(&self, indices: &[usize]) -> Result<Gmm> {
        if indices.is_empty() || indices.iter().any(|&i| i >= self.dim) {
            return Err(LearnError::Usage(format!(
                "marginal indices {indices:?} out of range"
            )));
        }
        let m = indices.len();
        let mut means = Vec::with_capacity(self.k() * m);
        let mut covs = Vec::with_capacity(self.k() * m * m);
        for k in 0..self.k() {
            let mu = self.mean(k);
            let c = self.cov(k);
            means.extend(indices.iter().map(|&i| mu[i]));
            for &a in indices {
                for &b in indices {
                    covs.push(c[a * self.dim + b]);
                }
            }
        }
        Gmm::new(
            m,
            self.weights.clone(),
            means,
            covs,
            indices.iter().map(|&i| self.circular[i]).collect(),
        )
    }
}

/// `ln Σ exp(aᵢ)`, stable; `-∞` for an empty or all-`-∞` slice.
#[inline]
pub fn log_sum_exp(a: &[f64]) -> f64 {
    let m = a.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if !m.is_finite() {
        return m;
    }
    m + a.iter().map(|v| (v - m).exp()).sum::<f64>().ln()
}

fn check_data(data: &[f64], d: usize, circular: &[bool]) -> Result<usize> {
    if d == 0 || circular.len() != d || !data.len().is_multiple_of(d) || data.is_empty() {
        return Err(LearnError::Usage(format!(
            "data of {} values cannot be {d}-dimensional rows (with {} circular flags)",
            data.len(),
            circular.len()
        )));
    }
    if let Some(i) = data.iter().position(|v| !v.is_finite()) {
        return Err(LearnError::Numerical(format!(
            "data value {i} is not finite"
        )));
    }
    Ok(data.len() / d)
}

/// Fits a `k`-component GMM to `n × d` row-major `data` by EM from a seeded k-means++
/// initialisation. `k` is clamped to `1..=n`.
pub fn fit(
    data: &[f64],
    d: usize,
    circular: &[bool],
    k: usize,
    opts: &FitOptions,
) -> Result<(Gmm, FitReport)> {
    fit_at(data, d, circular, k, opts, simd::level())
}

/// [`fit`] with the kernels at `level`.
fn fit_at(
    data: &[f64],
    d: usize,
    circular: &[bool],
    k: usize,
    opts: &FitOptions,
    level: Level,
) -> Result<(Gmm, FitReport)> {
    fit_weighted_at(data, d, circular, k, &[], opts, level)
}

/// [`fit_at`] with point weights already normalised ([`normalised_weights`]; empty: equal).
fn fit_weighted_at(
    data: &[f64],
    d: usize,
    circular: &[bool],
    k: usize,
    weights: &[f64],
    opts: &FitOptions,
    level: Level,
) -> Result<(Gmm, FitReport)> {
    let n = check_data(data, d, circular)?;
    let k = k.clamp(1, n);
    let (centres, labels) = kmeans_pp(data, d, k, circular, opts.seed, opts.kmeans_iterations);
    // Initial model: hard responsibilities from the k-means labels, then one M-step.
    let mut em = Em::new_at(data, d, circular, k, opts, level)?;
    em.point_weights = weights.to_vec();
    em.hard_assign(labels.iter().copied());
    em.means.copy_from_slice(&centres);
    em.m_step();
    em.run()
}

/// Runs EM from a given model (warm start); the model's `k`, `dim` and circular flags are kept.
pub fn fit_from(init: &Gmm, data: &[f64], opts: &FitOptions) -> Result<(Gmm, FitReport)> {
    fit_from_at(init, data, opts, simd::level())
}

/// [`fit`] with a weight per point: the M-step uses `w_i r_ik` in place of `r_ik`, which
/// maximises `Σ_i w_i ln p(x_i)`. Weights are finite, non-negative and not all zero; they are
/// scaled to mean 1 (so only their ratios matter), and equal weights (or none) give exactly
/// [`fit`]'s result.
pub fn fit_weighted(
    data: &[f64],
    d: usize,
    circular: &[bool],
    k: usize,
    weights: &[f64],
    opts: &FitOptions,
) -> Result<(Gmm, FitReport)> {
    let n = check_data(data, d, circular)?;
    let w = normalised_weights(weights, n)?;
    fit_weighted_at(data, d, circular, k, &w, opts, simd::level())
}

/// [`fit_from`] with a weight per point (as [`fit_weighted`]).
pub fn fit_from_weighted(
    init: &Gmm,
    data: &[f64],
    weights: &[f64],
    opts: &FitOptions,
) -> Result<(Gmm, FitReport)> {
    let n = check_data(data, init.dim, &init.circular)?;
    let w = normalised_weights(weights, n)?;
    fit_from_weighted_at(init, data, &w, opts, simd::level())
}

/// Checks `n` weights of `what` (points, takes): finite, non-negative, not all zero.
pub(crate) fn check_weights(what: &str, weights: &[f64], n: usize) -> Result<()> {
    if weights.len() != n {
        return Err(LearnError::Usage(format!(
            "{} {what} weights for {n} {what}s",
            weights.len()
        )));
    }
    if let Some((i, w)) = weights
        .iter()
        .enumerate()
        .find(|(_, w)| !(w.is_finite() && **w >= 0.0))
    {
        return Err(LearnError::Usage(format!(
            "{what} weight [{i}] = {w} is not finite and non-negative"
        )));
    }
    if !weights.iter().any(|w| *w > 0.0) {
        return Err(LearnError::Usage(format!("every {what} weight is 0")));
    }
    Ok(())
}

/// Point weights scaled to mean 1, or empty when they are all equal (or not given).
fn normalised_weights(weights: &[f64], n: usize) -> Result<Vec<f64>> {
    if weights.is_empty() {
        return Ok(Vec::new());
    }
    check_weights("point", weights, n)?;
    let sum: f64 = weights.iter().sum();
    if !(sum > 0.0 && sum.is_finite()) {
        return Err(LearnError::Usage("point weights sum beyond f64".into()));
    }
    if weights.iter().all(|w| *w == weights[0]) {
        return Ok(Vec::new());
    }
    let scale = n as f64 / sum;
    Ok(weights.iter().map(|w| w * scale).collect())
}

/// [`fit_from`] with the kernels at `level`.
fn fit_from_at(
    init: &Gmm,
    data: &[f64],
    opts: &FitOptions,
    level: Level,
) -> Result<(Gmm, FitReport)> {
    fit_from_weighted_at(init, data, &[], opts, level)
}

/// [`fit_from_at`] with point weights already normalised ([`normalised_weights`]; empty: equal).
fn fit_from_weighted_at(
    init: &Gmm,
    data: &[f64],
    weights: &[f64],
    opts: &FitOptions,
    level: Level,
) -> Result<(Gmm, FitReport)> {
    check_data(data, init.dim, &init.circular)?;
    let mut em = Em::new_at(data, init.dim, &init.circular, init.k(), opts, level)?;
    em.point_weights = weights.to_vec();
    em.weights.copy_from_slice(&init.weights);
    em.means.copy_from_slice(&init.means);
    em.covs.copy_from_slice(&init.covs);
    em.run()
}

/// The data held transposed for the kernels: `d` columns of `np` values (the `n` points, then
/// zeros up to a whole number of blocks of `B` = 64), circular columns wrapped to `[0, 2π)`,
/// with each block's extent per dimension and, when asked for, `sin`/`cos` rows of the
/// circular columns.
struct Columns {
    n: usize,
    /// Points plus padding, and the number of blocks.
    np: usize,
    blocks: usize,
    /// `d × np`.
    cols: Vec<f64>,
    /// `blocks × d`: centre and half-width of each block on each dimension (the shorter arc on
    /// a circular one).
    centre: Vec<f64>,
    half: Vec<f64>,
    /// `sin`, `cos` rows of each circular dimension in order (`2 × circular × np`), or empty.
    trig: Vec<f64>,
    /// `d`: wrap thresholds (`±π` circular, `±∞` linear).
    hi: Vec<f64>,
    lo: Vec<f64>,
    /// Which `kernels::MODE_*` the circular flags are.
    mode: u8,
}

impl Columns {
    /// `data`: `n × d` row-major (a trailing partial row is ignored); `circ`: `d` flags.
    fn new(data: &[f64], d: usize, circ: &[bool], with_trig: bool, level: Level) -> Self {
        let n = data.len().checked_div(d).unwrap_or(0);
        let circ_j = |j: usize| circ.get(j).copied().unwrap_or(false);
        let blocks = n.div_ceil(B);
        let np = blocks * B;
        // Transposed block by block (the block's rows stay in L1 while its columns are written).
        let mut cols = vec![0.0; d * np];
        for (b, rows) in data.chunks(B * d).take(blocks).enumerate() {
            for j in 0..d {
                let Some(col) = cols.get_mut(j * np + b * B..j * np + b * B + B) else {
                    continue;
                };
                let wrap = circ_j(j);
                for (o, x) in col.iter_mut().zip(rows.chunks_exact(d)) {
                    let v = x.get(j).copied().unwrap_or(0.0);
                    *o = if wrap && !(0.0..TAU).contains(&v) {
                        wrap_2pi(v)
                    } else {
                        v
                    };
                }
            }
        }
        // Extent of each block on each dimension: [lo, hi] directly, or on a circular one the
        // shorter of that arc and the one across the seam (values below π moved up 2π).
        let mut centre = vec![0.0; blocks * d];
        let mut half = vec![0.0; blocks * d];
        simd::dispatch_at(
            level,
            #[inline(always)]
            || {
                for b in 0..blocks {
                    let (s, e) = (b * B, (b * B + B).min(n));
                    for j in 0..d {
                        let col = &cols[j * np + s..j * np + e];
                        let (lo, hi) = min_max(col, false);
                        let (mut c, mut h) = (0.5 * (lo + hi), 0.5 * (hi - lo));
                        if circ_j(j) {
                            let (lo2, hi2) = min_max(col, true);
                            if hi2 - lo2 < hi - lo {
                                (c, h) = (0.5 * (lo2 + hi2), 0.5 * (hi2 - lo2));
                            }
                        }
                        centre[b * d + j] = c;
                        half[b * d + j] = h;
                    }
                }
            },
        );
        let n_circ = (0..d).filter(|&j| circ_j(j)).count();
        let mut trig = vec![0.0; if with_trig { 2 * n_circ * np } else { 0 }];
        let mut t = 0;
        for j in (0..d).filter(|&j| with_trig && circ_j(j)) {
            let col = &cols[j * np..(j + 1) * np];
            let (sn, cs) = trig[t * np..(t + 2) * np].split_at_mut(np);
            simd::dispatch_at(
                level,
                #[inline(always)]
                || {
                    for ((s, c), &x) in sn.iter_mut().zip(cs.iter_mut()).zip(col) {
                        (*s, *c) = kernels::sin_cos(x);
                    }
                },
            );
            t += 2;
        }
        let mode = if n_circ == 0 {
            kernels::MODE_NONE
        } else if n_circ == 1 && circ_j(d - 1) {
            kernels::MODE_LAST
        } else {
            kernels::MODE_ANY
        };
        let hi = (0..d)
            .map(|j| if circ_j(j) { PI } else { f64::INFINITY })
            .collect();
        let lo = (0..d)
            .map(|j| if circ_j(j) { -PI } else { f64::NEG_INFINITY })
            .collect();
        Self {
            n,
            np,
            blocks,
            cols,
            centre,
            half,
            trig,
            hi,
            lo,
            mode,
        }
    }

    fn data(&self) -> kernels::Data<'_> {
        kernels::Data {
            n: self.n,
            np: self.np,
            cols: &self.cols,
            centre: &self.centre,
            half: &self.half,
        }
    }

    /// Per-dimension variance of the data (circular: about the circular mean, differences
    /// wrapped; the mean 0 when the resultant vanishes), with 1 in place of a zero or
    /// non-finite one (as `kmeans::spreads`). Needs `trig`.
    fn variances(&self, circ: &[bool], level: Level) -> Vec<f64> {
        simd::dispatch_at(
            level,
            #[inline(always)]
            || self.variances_in(circ),
        )
    }

    #[inline(always)]
    fn variances_in(&self, circ: &[bool]) -> Vec<f64> {
        let (n, np) = (self.n, self.np);
        let nf = n as f64;
        let mut t = 0;
        let mut out = Vec::with_capacity(circ.len());
        for (j, &cj) in circ.iter().enumerate() {
            let col = &self.cols[j * np..j * np + n];
            let var = if cj {
                let (s, c) = (
                    fixed_sum(&self.trig[t * np..t * np + n], |v| v),
                    fixed_sum(&self.trig[(t + 1) * np..(t + 1) * np + n], |v| v),
                );
                t += 2;
                let r = (s * s + c * c).sqrt() / nf;
                let m = if s.is_finite() && c.is_finite() && r >= 1e-12 {
                    wrap_2pi(s.atan2(c))
                } else {
                    0.0
                };
                fixed_sum(col, |v| {
                    let d = v - m;
                    let d = if d >= PI { d - TAU } else { d };
                    let d = if d < -PI { d + TAU } else { d };
                    d * d
                }) / nf
            } else {
                let mean = fixed_sum(col, |v| v) / nf;
                fixed_sum(col, |v| (v - mean) * (v - mean)) / nf
            };
            let s = var.sqrt();
            let s = if s.is_finite() && s > 0.0 { s } else { 1.0 };
            out.push(s * s);
        }
        out
    }
}

/// `Σ f(vᵢ)` with eight interleaved partial sums combined in a fixed order.
#[inline(always)]
fn fixed_sum(v: &[f64], f: impl Fn(f64) -> f64) -> f64 {
    let mut acc = [0.0f64; 8];
    let mut it = v.chunks_exact(8);
    for g in &mut it {
        for l in 0..8 {
            acc[l] += f(g[l]);
        }
    }
    for (l, &x) in it.remainder().iter().enumerate() {
        acc[l] += f(x);
    }
    ((acc[0] + acc[1]) + (acc[2] + acc[3])) + ((acc[4] + acc[5]) + (acc[6] + acc[7]))
}

/// What the E-step reads of a model, derived from its Cholesky factors.
struct Factored {
    k: usize,
    d: usize,
    /// `k × d × d`: `L_k`, then `P_k = L_k⁻¹`.
    chol: Vec<f64>,
    prec: Vec<f64>,
    /// `k`: `ln π_k − ½(d ln 2π + ln|Σ_k|)`.
    lognorm: Vec<f64>,
    /// `k × d`: `1/Σ_k,jj` and the means with circular coordinates wrapped to `[0, 2π)`.
    inv_diag: Vec<f64>,
    mu_w: Vec<f64>,
}

impl Factored {
    fn new(k: usize, d: usize) -> Self {
        Self {
            k,
            d,
            chol: vec![0.0; k * d * d],
            prec: vec![0.0; k * d * d],
            lognorm: vec![0.0; k],
            inv_diag: vec![0.0; k * d],
            mu_w: vec![0.0; k * d],
        }
    }

    /// Fills `prec`, `inv_diag` and `mu_w` of component `c` from its factor `chol`, covariance
    /// and mean.
    fn derive(&mut self, c: usize, cov: &[f64], mu: &[f64], circular: &[bool]) {
        let d = self.d;
        let l = &self.chol[c * d * d..(c + 1) * d * d];
        // P = L⁻¹, column by column (forward substitution of the unit vectors).
        let p = &mut self.prec[c * d * d..(c + 1) * d * d];
        p.fill(0.0);
        for j in 0..d {
            p[j * d + j] = 1.0 / l[j * d + j];
            for i in j + 1..d {
                let mut s = 0.0;
                for t in j..i {
                    s -= l[i * d + t] * p[t * d + j];
                }
                p[i * d + j] = s / l[i * d + i];
            }
        }
        for j in 0..d {
            self.inv_diag[c * d + j] = 1.0 / cov[j * d + j];
            self.mu_w[c * d + j] = if circular[j] { wrap_2pi(mu[j]) } else { mu[j] };
        }
    }

    fn model<'a>(&'a self, x: &'a Columns, circular: &'a [bool]) -> kernels::Model<'a> {
        kernels::Model {
            k: self.k,
            mu: &self.mu_w,
            prec: &self.prec,
            inv_diag: &self.inv_diag,
            lognorm: &self.lognorm,
            circular,
            hi: &x.hi,
            lo: &x.lo,
        }
    }
}

/// Scratch of the E-step kernel.
struct EScratch {
    tile: Vec<f64>,
    pruned: Vec<bool>,
    upper: Vec<f64>,
    dyn_rows: Vec<f64>,
}

impl EScratch {
    fn new(k: usize, d: usize) -> Self {
        Self {
            tile: vec![0.0; k * B],
            pruned: vec![false; k],
            upper: vec![0.0; k],
            dyn_rows: vec![0.0; if d > 8 { d * B } else { 0 }],
        }
    }
}

/// Runs the E-step kernel for `d` dimensions at `level`; `STORE = false` computes the
/// log-likelihood only (`resp` and `point_ll` are then left alone; `point_ll` may be empty).
#[allow(clippy::too_many_arguments)]
fn run_e_step<const STORE: bool>(
    d: usize,
    level: Level,
    x: &Columns,
    f: &Factored,
    circular: &[bool],
    s: &mut EScratch,
    resp: &mut kernels::Resps,
    point_ll: &mut [f64],
    best: &mut [u32],
) -> f64 {
    let data = x.data();
    let model = f.model(x, circular);
    let mut out = kernels::EOut {
        resp,
        point_ll,
        best,
        tile: &mut s.tile,
        pruned: &mut s.pruned,
        upper: &mut s.upper,
        dyn_rows: &mut s.dyn_rows,
    };
    with_dim_mode!(d, x.mode, D, M => simd::dispatch_at(
        level,
        #[inline(always)]
        || kernels::e_step::<D, M, STORE>(d, &data, &model, &mut out)
    ))
}

/// EM state and scratch for one data set (reused across iterations: no allocation per
/// iteration).
///
/// Layout: the data is held transposed ([`Columns`]: `d` columns of `np` values, the `n`
/// points then zeros up to a whole number of blocks of 64, circular columns wrapped to
/// `[0, 2π)`), and the responsibilities sparse by blocks of 64 points ([`kernels::Resps`]: a
/// component's values in a block are kept only where one is nonzero). Read them with
/// [`Em::resp`], set hard ones with [`Em::hard_assign`].
pub(crate) struct Em {
    pub d: usize,
    pub k: usize,
    pub n: usize,
    pub circular: Vec<bool>,
    pub weights: Vec<f64>,
    pub means: Vec<f64>,
    pub covs: Vec<f64>,
    pub floor: Vec<f64>,
    global_var: Vec<f64>,
    x: Columns,
    resp: kernels::Resps,
    /// `np`: per-point log-likelihood from the last E-step.
    point_ll: Vec<f64>,
    /// `blocks`: the component the E-step visits first in each block.
    best: Vec<u32>,
    f: Factored,
    es: EScratch,
    nk: Vec<f64>,
    live: Vec<bool>,
    sums: Vec<f64>,
    coss: Vec<f64>,
    acc: Vec<f64>,
    level: Level,
    opts: FitOptions,
    reseeded: usize,
    /// `n` weights of the points, mean 1, applied to the responsibilities before each M-step;
    /// empty: every point weighs 1 (and nothing is multiplied).
    pub point_weights: Vec<f64>,
}

impl Em {
    pub(crate) fn new(
        data: &[f64],
        d: usize,
        circular: &[bool],
        k: usize,
        opts: &FitOptions,
    ) -> Result<Self> {
        Self::new_at(data, d, circular, k, opts, simd::level())
    }

    /// [`Em::new`] with the kernels at `level`.
    fn new_at(
        data: &[f64],
        d: usize,
        circular: &[bool],
        k: usize,
        opts: &FitOptions,
        level: Level,
    ) -> Result<Self> {
        let circ: Vec<bool> = (0..d)
            .map(|j| circular.get(j).copied().unwrap_or(false))
            .collect();
        let x = Columns::new(data, d, &circ, true, level);
        let global_var = x.variances(&circ, level);
        let floor: Vec<f64> = global_var
            .iter()
            .map(|v| opts.reg_relative.max(0.0) * v + opts.reg_absolute.max(1e-300))
            .collect();
        if floor.iter().chain(&global_var).any(|v| !v.is_finite()) {
            return Err(LearnError::Numerical(
                "data spread is not finite (values too large?)".into(),
            ));
        }
        let (n, np, blocks) = (x.n, x.np, x.blocks);
        let tri = d * (d + 1) / 2;
        Ok(Self {
            d,
            k,
            n,
            circular: circ,
            weights: vec![1.0 / k as f64; k],
            means: vec![0.0; k * d],
            covs: vec![0.0; k * d * d],
            floor,
            global_var,
            x,
            // About three stored components per block on ordered data; grows when needed.
            resp: kernels::Resps::with_capacity(blocks, k.min(3)),
            point_ll: vec![0.0; np],
            best: vec![u32::MAX; blocks],
            f: Factored::new(k, d),
            es: EScratch::new(k, d),
            nk: vec![0.0; k],
            live: vec![true; k],
            sums: vec![0.0; d],
            coss: vec![0.0; d],
            acc: vec![0.0; (2 * d + 1).max(tri + d) * B],
            level,
            opts: *opts,
            reseeded: 0,
            point_weights: Vec::new(),
        })
    }

    /// Responsibility of component `c` for point `i` (0 outside the data).
    #[inline]
    pub(crate) fn resp(&self, i: usize, c: usize) -> f64 {
        if i >= self.n || c >= self.k {
            return 0.0;
        }
        self.resp.get(i, c)
    }

    /// Hard responsibilities: point `i` wholly to component `labels[i]` (a label past `k`
    /// leaves its point to no component; labels past the data are ignored).
    pub(crate) fn hard_assign(&mut self, labels: impl IntoIterator<Item = usize>) {
        let mut labels = labels.into_iter();
        self.resp.clear();
        let mut lab = [usize::MAX; B];
        let mut comps: Vec<usize> = Vec::with_capacity(B);
        for b in 0..self.x.blocks {
            let len = B.min(self.n - b * B);
            lab.fill(usize::MAX);
            for l in lab.iter_mut().take(len) {
                *l = labels.next().filter(|&c| c < self.k).unwrap_or(usize::MAX);
            }
            comps.clear();
            comps.extend(lab.iter().copied().filter(|&c| c < self.k));
            comps.sort_unstable();
            comps.dedup();
            for &c in &comps {
                let mut r = [0.0; B];
                for (v, &l) in r.iter_mut().zip(&lab) {
                    *v = if l == c { 1.0 } else { 0.0 };
                }
                self.resp.push(c, b, true, &r);
            }
            self.resp.end_block();
        }
        self.resp.index(self.k);
        if !self.point_weights.is_empty() {
            self.resp.scale_points(&self.point_weights);
        }
    }

    fn into_model(self) -> Result<Gmm> {
        Gmm::new(self.d, self.weights, self.means, self.covs, self.circular)
    }

    /// Factors every covariance; a covariance that fails is given a growing floor, then reset
    /// to the diagonal of the data's variance. Also the inverse factors `L⁻¹`, `1/Σ_jj`, the
    /// log normalisers and the wrapped means the E-step reads.
    fn factor(&mut self) {
        let (d, k) = (self.d, self.k);
        for c in 0..k {
            let cov = &mut self.covs[c * d * d..(c + 1) * d * d];
            let l = &mut self.f.chol[c * d * d..(c + 1) * d * d];
            let mut ok = cholesky(cov, d, l);
            let mut boost = 10.0;
            while !ok && boost < 1e9 {
                for j in 0..d {
                    cov[j * d + j] += boost * self.floor[j];
                }
                ok = cholesky(cov, d, l);
                boost *= 10.0;
            }
            if !ok {
                for v in cov.iter_mut() {
                    *v = 0.0;
                }
                for j in 0..d {
                    cov[j * d + j] = self.global_var[j] + self.floor[j];
                }
                cholesky(cov, d, l);
            }
            let w = self.weights[c].max(1e-300);
            self.f.lognorm[c] = w.ln() - 0.5 * (d as f64 * LN_2PI + log_det(l, d));
            self.f.derive(
                c,
                &self.covs[c * d * d..(c + 1) * d * d],
                &self.means[c * d..(c + 1) * d],
                &self.circular,
            );
        }
    }

    /// E-step: responsibilities; returns the total log-likelihood (with point weights: the
    /// weighted one, and the responsibilities multiplied by the weights).
    ///
    /// `r_ik = π_k N(x_i; μ_k, Σ_k) / Σ_c π_c N(x_i; μ_c, Σ_c)` in log-sum-exp form, with
    /// `ln π_k N = ln π_k − ½(d ln 2π + ln|Σ_k|) − ½|L_k⁻¹(x_i − μ_k)|²` (differences wrapped on
    /// circular dimensions); responsibilities below `e⁻³⁶` of the point's largest are 0.
    /// Vectorised over blocks of 64 points (`kernels::e_step`); a component that a bound from
    /// the block's extent puts more than 37 nats below the block's best at every point is not
    /// evaluated there, which changes only the work, never the result.
    pub(crate) fn e_step(&mut self) -> f64 {
        self.factor();
        let ll = run_e_step::<true>(
            self.d,
            self.level,
            &self.x,
            &self.f,
            &self.circular,
            &mut self.es,
            &mut self.resp,
            &mut self.point_ll,
            &mut self.best,
        );
        self.resp.index(self.k);
        if self.point_weights.is_empty() {
            return ll;
        }
        // Weighted EM: the M-step reads `w_i r_ik`; the objective is `Σ w_i ln p(x_i)`.
        self.resp.scale_points(&self.point_weights);
        self.point_weights
            .iter()
            .zip(&self.point_ll)
            .map(|(w, l)| w * l)
            .sum()
    }

    /// M-step from the current responsibilities, with the covariance floor and re-seeding of
    /// empty components:
    ///
    /// `N_k = Σ_i r_ik`, `μ_k = Σ_i r_ik x_i / N_k` (circular: `atan2(Σ r sin x, Σ r cos x)`),
    /// `Σ_k = Σ_i r_ik (x_i − μ_k)(x_i − μ_k)ᵀ / N_k + diag(ε)`, responsibilities below 1e-12
    /// counted as 0.
    ///
    /// Two vectorised passes per component over its row of responsibilities
    /// (`kernels::first_moments`, then `kernels::second_moments` about the new mean), reading
    /// only the blocks of 64 points where it has a responsibility of at least 1e-12; `sin`/`cos`
    /// of the circular coordinates are computed once per [`Em`]. Empty components are
    /// re-seeded between the passes, in component order.
    pub(crate) fn m_step(&mut self) {
        let (d, k, n, level) = (self.d, self.k, self.n, self.level);
        let np = self.x.np;
        // Pass 1: N_k and first moments, and the new means.
        {
            let data = self.x.data();
            let (resp, circular, trig) = (&self.resp, &self.circular, &self.x.trig);
            let (nk, sums, coss, means, acc) = (
                &mut self.nk,
                &mut self.sums,
                &mut self.coss,
                &mut self.means,
                &mut self.acc,
            );
            simd::dispatch_at(
                level,
                #[inline(always)]
                || {
                    for c in 0..k {
                        let nkc = kernels::first_moments(
                            d,
                            &data,
                            resp.of(c),
                            circular,
                            trig,
                            sums,
                            coss,
                            acc,
                        );
                        nk[c] = nkc;
                        for j in 0..d {
                            let (s, cs) = (sums[j], coss[j]);
                            let m = &mut means[c * d + j];
                            if circular[j] {
                                if s.abs() + cs.abs() > 0.0 {
                                    *m = wrap_2pi(s.atan2(cs));
                                }
                            } else if nkc > 0.0 {
                                *m = s / nkc;
                            }
                        }
                    }
                },
            );
        }
        // Re-seed empty components, in component order.
        for c in 0..k {
            self.live[c] = true;
            if !(self.nk[c] >= 2.0f64.min(n as f64 / k as f64 * 0.5)) {
                // Empty: re-seed at the worst-explained point with a small diagonal covariance.
                let worst = self.worst_point();
                for j in 0..d {
                    self.means[c * d + j] = self.x.cols.get(j * np + worst).copied().unwrap_or(0.0);
                }
                if let Some(p) = self.point_ll.get_mut(worst) {
                    *p = f64::INFINITY; // do not pick the same point twice
                }
                let cov = &mut self.covs[c * d * d..(c + 1) * d * d];
                cov.fill(0.0);
                let shrink = 1.0 / (k as f64 * k as f64);
                for j in 0..d {
                    cov[j * d + j] = self.global_var[j] * shrink + self.floor[j];
                }
                self.nk[c] = 1.0;
                self.reseeded += 1;
                self.live[c] = false;
            }
        }
        // Pass 2: second moments of the live components about their new means.
        for c in 0..k {
            for j in 0..d {
                let mu = self.means[c * d + j];
                self.f.mu_w[c * d + j] = if self.circular[j] { wrap_2pi(mu) } else { mu };
            }
        }
        {
            let data = self.x.data();
            let (resp, live, mu_w, hi, lo) =
                (&self.resp, &self.live, &self.f.mu_w, &self.x.hi, &self.x.lo);
            let (covs, acc) = (&mut self.covs, &mut self.acc);
            with_dim_mode!(d, self.x.mode, D, M => simd::dispatch_at(
                level,
                #[inline(always)]
                || {
                    for c in 0..k {
                        if !live[c] {
                            continue;
                        }
                        kernels::second_moments::<D, M>(
                            d,
                            &data,
                            resp.of(c),
                            &mu_w[c * d..(c + 1) * d],
                            hi,
                            lo,
                            &mut covs[c * d * d..(c + 1) * d * d],
                            acc,
                        );
                    }
                }
            ));
        }
        for c in 0..k {
            if !self.live[c] {
                continue;
            }
            let nk = self.nk[c];
            let cov = &mut self.covs[c * d * d..(c + 1) * d * d];
            for a in 0..d {
                for b in 0..=a {
                    let v = cov[a * d + b] / nk;
                    cov[a * d + b] = v;
                    cov[b * d + a] = v;
                }
                cov[a * d + a] += self.floor[a];
            }
        }
        let total: f64 = self.nk.iter().sum();
        for c in 0..k {
            self.weights[c] = self.nk[c] / total;
        }
    }

    /// The first point of least log-likelihood in the last E-step (0 before any).
    fn worst_point(&self) -> usize {
        let mut worst = (0, f64::INFINITY);
        for (i, &v) in self.point_ll.iter().take(self.n).enumerate() {
            if v.total_cmp(&worst.1).is_lt() {
                worst = (i, v);
            }
        }
        worst.0
    }

    fn run(mut self) -> Result<(Gmm, FitReport)> {
        let mut prev = f64::NEG_INFINITY;
        let mut iterations = 0;
        let mut converged = false;
        let mut ll = self.e_step();
        while iterations < self.opts.max_iterations {
            self.m_step();
            ll = self.e_step();
            iterations += 1;
            if !ll.is_finite() {
                return Err(LearnError::Numerical(
                    "log-likelihood became non-finite".into(),
                ));
            }
            if (ll - prev).abs() <= self.opts.tolerance * ll.abs().max(1.0) {
                converged = true;
                break;
            }
            prev = ll;
        }
        let reseeded = self.reseeded;
        let model = self.into_model()?;
        Ok((
            model,
            FitReport {
                iterations,
                log_likelihood: ll,
                converged,
                reseeded,
            },
        ))
    }
}

/// Smallest and largest of `v` (`(+∞, −∞)` when empty); `shift`: of the values below π moved
/// up by 2π.
#[inline(always)]
fn min_max(v: &[f64], shift: bool) -> (f64, f64) {
    let (mut lo, mut hi) = ([f64::INFINITY; 8], [f64::NEG_INFINITY; 8]);
    let f = |x: f64| if shift && x < PI { x + TAU } else { x };
    let mut it = v.chunks_exact(8);
    for g in &mut it {
        for l in 0..8 {
            let x = f(g[l]);
            lo[l] = if x < lo[l] { x } else { lo[l] };
            hi[l] = if x > hi[l] { x } else { hi[l] };
        }
    }
    for (l, &x) in it.remainder().iter().enumerate() {
        let x = f(x);
        lo[l] = if x < lo[l] { x } else { lo[l] };
        hi[l] = if x > hi[l] { x } else { hi[l] };
    }
    let lo = lo
        .iter()
        .fold(f64::INFINITY, |a, &x| if x < a { x } else { a });
    let hi = hi
        .iter()
        .fold(f64::NEG_INFINITY, |a, &x| if x > a { x } else { a });
    (lo, hi)
}

/// Number of free parameters of a `k`-component full-covariance GMM in `d` dimensions:
/// `(k − 1) + k d + k d(d+1)/2`.
pub fn parameter_count(k: usize, d: usize) -> usize {
    (k - 1) + k * d + k * d * (d + 1) / 2
}

/// Bayesian information criterion `−2 L + p ln n` (lower is better).
pub fn bic(log_likelihood: f64, k: usize, d: usize, n: usize) -> f64 {
    -2.0 * log_likelihood + parameter_count(k, d) as f64 * (n as f64).ln()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, StandardNormal};
    use std::f64::consts::TAU;

    /// Samples from a 2-D, 2-component mixture with known parameters.
    fn sample_known(n: usize, seed: u64) -> Vec<f64> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut out = Vec::with_capacity(2 * n);
        for i in 0..n {
            let z1: f64 = StandardNormal.sample(&mut rng);
            let z2: f64 = StandardNormal.sample(&mut rng);
            if i % 10 < 3 {
                // weight 0.3, mean (0,0), cov [[1, .6],[.6, 1]] → L = [[1,0],[.6,.8]]
                out.push(z1);
                out.push(0.6 * z1 + 0.8 * z2);
            } else {
                // weight 0.7, mean (6,-4), cov diag(0.25, 4)
                out.push(6.0 + 0.5 * z1);
                out.push(-4.0 + 2.0 * z2);
            }
        }
        out
    }

    #[test]
    fn em_recovers_the_parameters_of_a_known_mixture() {
        let data = sample_known(20_000, 1);
        let (g, rep) = fit(&data, 2, &[false, false], 2, &FitOptions::default()).unwrap();
        assert!(rep.converged);
        let a = if g.mean(0)[0] < 3.0 { 0 } else { 1 };
        let b = 1 - a;
        // Standard errors at n = 20 000 are ~0.01; allow 4-5 σ.
        assert!((g.weights()[a] - 0.3).abs() < 0.015);
        assert!(g.mean(a)[0].abs() < 0.05 && g.mean(a)[1].abs() < 0.05);
        assert!((g.cov(a)[1] - 0.6).abs() < 0.05 && (g.cov(a)[0] - 1.0).abs() < 0.06);
        assert!((g.mean(b)[0] - 6.0).abs() < 0.03 && (g.mean(b)[1] + 4.0).abs() < 0.1);
        assert!((g.cov(b)[0] - 0.25).abs() < 0.02 && (g.cov(b)[3] - 4.0).abs() < 0.15);
        assert!(g.cov(b)[1].abs() < 0.05);
    }

    #[test]
    fn integer_weights_act_like_repeated_points() {
        let data = sample_known(600, 4);
        let d = 2;
        let n = data.len() / d;
        let opts = FitOptions {
            reg_relative: 0.0,
            max_iterations: 20,
            tolerance: 0.0,
            ..FitOptions::default()
        };
        let init = fit(&data, d, &[false, false], 3, &opts).unwrap().0;
        // Points of the first half counted twice: by weight, and by repeating them.
        let w: Vec<f64> = (0..n).map(|i| if i < n / 2 { 2.0 } else { 1.0 }).collect();
        let mut repeated = data.clone();
        repeated.extend_from_slice(&data[..n / 2 * d]);
        let a = fit_from_weighted(&init, &data, &w, &opts).unwrap().0;
        let b = fit_from(&init, &repeated, &opts).unwrap().0;
        for (x, y) in a
            .means
            .iter()
            .chain(&a.covs)
            .chain(&a.weights)
            .zip(b.means.iter().chain(&b.covs).chain(&b.weights))
        {
            assert!((x - y).abs() <= 1e-9 * y.abs().max(1e-6), "{x} vs {y}");
        }
        // Equal weights are no weights, to the bit.
        let c = fit_from_weighted(&init, &data, &vec![3.0; n], &opts)
            .unwrap()
            .0;
        assert_eq!(c, fit_from(&init, &data, &opts).unwrap().0);
        assert!(fit_from_weighted(&init, &data, &[1.0], &opts).is_err());
        assert!(fit_from_weighted(&init, &data, &vec![0.0; n], &opts).is_err());
    }

    #[test]
    fn em_is_reproducible_for_a_fixed_seed() {
        let data = sample_known(2_000, 2);
        let o = FitOptions {
            seed: 42,
            ..FitOptions::default()
        };
        let (a, _) = fit(&data, 2, &[false, false], 4, &o).unwrap();
        let (b, _) = fit(&data, 2, &[false, false], 4, &o).unwrap();
        assert_eq!(a, b);
    }

    #[test]
    fn log_likelihood_never_decreases_over_em_iterations() {
        let data = sample_known(1_000, 3);
        let mut last = f64::NEG_INFINITY;
        for it in 1..8 {
            let o = FitOptions {
                max_iterations: it,
                tolerance: 0.0,
                seed: 5,
                ..FitOptions::default()
            };
            let (_, r) = fit(&data, 2, &[false, false], 3, &o).unwrap();
            assert!(
                r.log_likelihood >= last - 1e-6,
                "iteration {it}: {} < {last}",
                r.log_likelihood
            );
            last = r.log_likelihood;
        }
    }

    #[test]
    fn a_circular_component_straddling_the_seam_has_its_mean_at_the_seam() {
        // Angles ~ N(0, 0.2²) wrapped: a linear fit would put the mean at π.
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let data: Vec<f64> = (0..4000)
            .map(|_| {
                let z: f64 = StandardNormal.sample(&mut rng);
                (0.2 * z).rem_euclid(TAU)
            })
            .collect();
        let (g, _) = fit(&data, 1, &[true], 1, &FitOptions::default()).unwrap();
        assert!(wrap_pi(g.mean(0)[0]).abs() < 0.02, "mean {}", g.mean(0)[0]);
        assert!((g.cov(0)[0] - 0.04).abs() < 0.005, "var {}", g.cov(0)[0]);
        // Density at 2π - 0.1 equals density at 0.1.
        let a = g.log_pdf(&[0.1]).unwrap();
        let b = g.log_pdf(&[TAU - 0.1]).unwrap();
        assert!((a - b).abs() < 0.05);
    }

    #[test]
    fn constant_data_gets_the_floor_not_a_singular_covariance() {
        let data = vec![1.5; 300];
        let (g, _) = fit(&data, 3, &[false; 3], 5, &FitOptions::default()).unwrap();
        g.validate().unwrap();
        assert!(g.log_likelihood(&data).unwrap().is_finite());
    }

    #[test]
    fn more_components_than_points_is_clamped() {
        let data = vec![0.0, 1.0, 2.0];
        let (g, _) = fit(&data, 1, &[false], 10, &FitOptions::default()).unwrap();
        assert!(g.k() <= 3);
        g.validate().unwrap();
    }

    /// A noisy closed curve in `d` dimensions, `circular` dimensions as phases, `n` points in
    /// order along the curve (`shuffle`: in a scrambled order).
    fn curve(n: usize, d: usize, circular: &[bool], shuffle: bool, seed: u64) -> Vec<f64> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut out = Vec::with_capacity(n * d);
        for i in 0..n {
            let i = if shuffle { (i * 7919) % n } else { i };
            let s = TAU * i as f64 / n as f64;
            for (j, &c) in circular.iter().enumerate() {
                let z: f64 = StandardNormal.sample(&mut rng);
                out.push(if c {
                    (s * (j % 2 + 1) as f64 + 0.05 * z).rem_euclid(TAU)
                } else {
                    ((j + 1) as f64 * s).sin() + 0.3 * (j as f64 * s).cos() + 0.05 * z
                });
            }
        }
        out
    }

    fn layouts() -> Vec<Vec<bool>> {
        let last = |d: usize| (0..d).map(|j| j + 1 == d).collect::<Vec<bool>>();
        vec![
            last(3),
            last(7),
            vec![false; 4],
            vec![true, false, true, false, false],
            last(10),
            vec![true],
        ]
    }

    #[test]
    fn every_simd_level_fits_the_same_model() {
        for circ in layouts() {
            let d = circ.len();
            // Not a multiple of the 64-point block, so the padding is exercised.
            let data = curve(2_011, d, &circ, false, 4);
            let o = FitOptions {
                max_iterations: 6,
                tolerance: 0.0,
                seed: 3,
                ..FitOptions::default()
            };
            let base = fit_at(&data, d, &circ, 9, &o, Level::Baseline).unwrap();
            let warm = fit_from_at(&base.0, &data, &o, Level::Baseline).unwrap();
            let ll = base.0.log_likelihood_at(&data, Level::Baseline).unwrap();
            for level in [Level::Avx2, Level::Avx512] {
                assert_eq!(
                    fit_at(&data, d, &circ, 9, &o, level).unwrap(),
                    base,
                    "{circ:?} {level:?}"
                );
                assert_eq!(
                    fit_from_at(&base.0, &data, &o, level).unwrap(),
                    warm,
                    "{circ:?} {level:?}"
                );
                assert_eq!(
                    base.0.log_likelihood_at(&data, level).unwrap(),
                    ll,
                    "{circ:?} {level:?}"
                );
            }
        }
    }

    /// The E-step against a direct per-point evaluation (forward solves, every component, the
    /// same cut at e⁻³⁶), in data order and shuffled (where the block bound prunes little).
    #[test]
    fn the_e_step_matches_a_direct_evaluation() {
        for circ in layouts() {
            let mut stored = [0usize; 2];
            for shuffle in [false, true] {
                let d = circ.len();
                let data = curve(1_500, d, &circ, shuffle, 5);
                let o = FitOptions {
                    max_iterations: 4,
                    seed: 1,
                    ..FitOptions::default()
                };
                let (g, _) = fit(&data, d, &circ, 8, &o).unwrap();
                let mut em = Em::new(&data, d, &circ, g.k(), &o).unwrap();
                em.weights.copy_from_slice(g.weights());
                em.means.copy_from_slice(&g.means);
                em.covs.copy_from_slice(&g.covs);
                let total = em.e_step();
                stored[shuffle as usize] = em.resp.len();
                let (chol, lognorm) = g.factors().unwrap();
                let mut z = vec![0.0; d];
                let mut lp = vec![0.0; g.k()];
                let mut want_total = 0.0;
                for (i, x) in data.chunks_exact(d).enumerate() {
                    for (c, l) in lp.iter_mut().enumerate() {
                        *l = g.component_log(c, x, &chol, &lognorm, &mut z);
                    }
                    let m = lp.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                    let e: Vec<f64> = lp
                        .iter()
                        .map(|&v| if v < m - 36.0 { 0.0 } else { (v - m).exp() })
                        .collect();
                    let s: f64 = e.iter().sum();
                    want_total += m + s.ln();
                    assert!(
                        (em.point_ll[i] - (m + s.ln())).abs() < 1e-9,
                        "{circ:?} point {i}"
                    );
                    for c in 0..g.k() {
                        let (got, want) = (em.resp(i, c), e[c] / s);
                        assert!(
                            (got - want).abs() < 1e-12,
                            "{circ:?} {shuffle} r({i}, {c}) = {got}, not {want}"
                        );
                    }
                }
                assert!(
                    (total - want_total).abs() < 1e-9 * want_total.abs(),
                    "{total} vs {want_total}"
                );
                let ll = g.log_likelihood(&data).unwrap();
                assert!((ll - want_total).abs() < 1e-9 * want_total.abs());
            }
            // In data order a block of 64 neighbours has few components: fewer stored blocks.
            assert!(stored[0] < stored[1], "{circ:?}: stored {stored:?}");
        }
    }

    #[test]
    fn marginal_of_a_single_gaussian_selects_the_blocks() {
        let g = Gmm::new(
            3,
            vec![1.0],
            vec![1.0, 2.0, 3.0],
            vec![2.0, 0.5, 0.1, 0.5, 3.0, 0.2, 0.1, 0.2, 4.0],
            vec![false; 3],
        )
        .unwrap();
        let m = g.marginal(&[2, 0]).unwrap();
        assert_eq!(m.mean(0), &[3.0, 1.0]);
        assert_eq!(m.cov(0), &[4.0, 0.1, 0.1, 2.0]);
    }
}
