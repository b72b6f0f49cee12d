//! Gaussian mixture models with full covariances, fitted by EM (Dempster et al. 1977), with
//! wrapped (circular) dimensions for the rhythmic phase (paper III-C).
//!
//! A model is its data: weights `π_k`, means `μ_k`, covariances `Σ_k`, and which dimensions are
//! angles. On a circular dimension every difference to a mean is wrapped into `[-π, π)` before
//! it enters a density (the paper's mapping into `[μ − π, μ + π)`), the mean is the circular mean
//! `atan2(Σ r sin, Σ r cos)`, and the mean is stored in `[0, 2π)`.
//!
//! Numerics: log-sum-exp responsibilities; Cholesky factors, never inverses; a covariance floor
//! `Σ_k + diag(ε_j)` with `ε_j = reg_relative·var_j + reg_absolute`; a component left with fewer
//! than two points' worth of responsibility is re-seeded at the worst-explained point; stop on a
//! relative log-likelihood change below `tolerance` or after `max_iterations`.

use crate::cholesky::{cholesky, forward_solve, log_det};
use crate::circular::{wrap_2pi, wrap_pi};
use crate::error::{LearnError, Result};
use crate::kmeans::{kmeans_pp, spreads};
use serde::{Deserialize, Serialize};

const LN_2PI: f64 = 1.837_877_066_409_345_5;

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

    /// Total log-likelihood of `n × dim` row-major data.
    pub fn log_likelihood(&self, data: &[f64]) -> Result<f64> {
        let (chol, lognorm) = self.factors()?;
        let d = self.dim;
        let mut z = vec![0.0; d];
        let mut lp = vec![0.0; self.k()];
        let mut total = 0.0;
        for x in data.chunks_exact(d) {
            for (k, l) in lp.iter_mut().enumerate() {
                *l = self.component_log(k, x, &chol, &lognorm, &mut z);
            }
            total += log_sum_exp(&lp);
        }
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
    let n = check_data(data, d, circular)?;
    let k = k.clamp(1, n);
    let (centres, labels) = kmeans_pp(data, d, k, circular, opts.seed, opts.kmeans_iterations);
    // Initial model: hard responsibilities from the k-means labels, then one M-step.
    let mut em = Em::new(data, d, circular, k, opts)?;
    for (i, &l) in labels.iter().enumerate() {
        em.resp[i * k + l] = 1.0;
    }
    em.means.copy_from_slice(&centres);
    em.m_step(data);
    em.run(data)
}

/// Runs EM from a given model (warm start); the model's `k`, `dim` and circular flags are kept.
pub fn fit_from(init: &Gmm, data: &[f64], opts: &FitOptions) -> Result<(Gmm, FitReport)> {
    check_data(data, init.dim, &init.circular)?;
    let mut em = Em::new(data, init.dim, &init.circular, init.k(), opts)?;
    em.weights.copy_from_slice(&init.weights);
    em.means.copy_from_slice(&init.means);
    em.covs.copy_from_slice(&init.covs);
    em.run(data)
}

/// EM state and scratch for one data set (reused across iterations: no allocation per iteration).
pub(crate) struct Em {
    pub d: usize,
    pub k: usize,
    pub n: usize,
    pub circular: Vec<bool>,
    pub weights: Vec<f64>,
    pub means: Vec<f64>,
    pub covs: Vec<f64>,
    pub resp: Vec<f64>,
    pub floor: Vec<f64>,
    global_var: Vec<f64>,
    chol: Vec<f64>,
    lognorm: Vec<f64>,
    point_ll: Vec<f64>,
    best: Vec<usize>,
    inv_diag: Vec<f64>,
    opts: FitOptions,
    reseeded: usize,
}

impl Em {
    pub(crate) fn new(
        data: &[f64],
        d: usize,
        circular: &[bool],
        k: usize,
        opts: &FitOptions,
    ) -> Result<Self> {
        let n = data.len() / d;
        let sp = spreads(data, d, circular);
        let global_var: Vec<f64> = sp.iter().map(|s| s * s).collect();
        let floor: Vec<f64> = global_var
            .iter()
            .map(|v| opts.reg_relative.max(0.0) * v + opts.reg_absolute.max(1e-300))
            .collect();
        if floor.iter().chain(&global_var).any(|v| !v.is_finite()) {
            return Err(LearnError::Numerical(
                "data spread is not finite (values too large?)".into(),
            ));
        }
        Ok(Self {
            d,
            k,
            n,
            circular: circular.to_vec(),
            weights: vec![1.0 / k as f64; k],
            means: vec![0.0; k * d],
            covs: vec![0.0; k * d * d],
            resp: vec![0.0; n * k],
            floor,
            global_var,
            chol: vec![0.0; k * d * d],
            lognorm: vec![0.0; k],
            point_ll: vec![0.0; n],
            best: vec![0; n],
            inv_diag: vec![0.0; k * d],
            opts: *opts,
            reseeded: 0,
        })
    }

    fn into_model(self) -> Result<Gmm> {
        Gmm::new(self.d, self.weights, self.means, self.covs, self.circular)
    }

    /// Factors every covariance; a covariance that fails is given a growing floor, then reset
    /// to the diagonal of the data's variance.
    fn factor(&mut self) {
        let (d, k) = (self.d, self.k);
        for c in 0..k {
            let cov = &mut self.covs[c * d * d..(c + 1) * d * d];
            let l = &mut self.chol[c * d * d..(c + 1) * d * d];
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
            self.lognorm[c] = w.ln() - 0.5 * (d as f64 * LN_2PI + log_det(l, d));
        }
    }

    /// E-step: responsibilities; returns the total log-likelihood.
    ///
    /// `r_ik = π_k N(x_i; μ_k, Σ_k) / Σ_c π_c N(x_i; μ_c, Σ_c)` in log-sum-exp form, with
    /// `ln N = ln π_k − ½(d ln 2π + ln|Σ_k|) − ½|L_k⁻¹(x_i − μ_k)|²`. The point loop is
    /// monomorphised for `d ≤ 8` ([`Self::e_step_fixed`]); the arithmetic and its order are the
    /// same for every `d`.
    pub(crate) fn e_step(&mut self, data: &[f64]) -> f64 {
        self.factor();
        let (d, k) = (self.d, self.k);
        self.inv_diag.resize(k * d, 0.0);
        for c in 0..k {
            for j in 0..d {
                self.inv_diag[c * d + j] = 1.0 / self.covs[c * d * d + j * d + j];
            }
        }
        match d {
            1 => self.e_step_fixed::<1>(data),
            2 => self.e_step_fixed::<2>(data),
            3 => self.e_step_fixed::<3>(data),
            4 => self.e_step_fixed::<4>(data),
            5 => self.e_step_fixed::<5>(data),
            6 => self.e_step_fixed::<6>(data),
            7 => self.e_step_fixed::<7>(data),
            8 => self.e_step_fixed::<8>(data),
            _ => self.e_step_fixed::<0>(data),
        }
    }

    /// The E-step's point loop for `d = D` (`D = 0`: `d` known only at run time).
    fn e_step_fixed<const D: usize>(&mut self, data: &[f64]) -> f64 {
        let (d, k) = (if D == 0 { self.d } else { D }, self.k);
        let mut z = [0.0f64; 64];
        let mut zv = Vec::new();
        let zbuf: &mut [f64] = if d <= 64 {
            &mut z[..d]
        } else {
            zv.resize(d, 0.0);
            &mut zv
        };
        // A component whose marginal bound max_j δ_j²/Σ_jj (each marginal Mahalanobis distance
        // bounds the full one from below) puts it PRUNE_NATS below the best so far gets
        // responsibility 0 (< e^-PRUNE_NATS relative) without its triangular solve.
        const PRUNE_NATS: f64 = 36.0;
        let (means, chol, lognorm, inv_diag, circular) = (
            &self.means[..k * d],
            &self.chol[..k * d * d],
            &self.lognorm[..k],
            &self.inv_diag[..k * d],
            &self.circular[..d],
        );
        let any_circular = circular.iter().any(|&c| c);
        let mut total = 0.0;
        for (i, x) in data.chunks_exact(d).take(self.n).enumerate() {
            let r = &mut self.resp[i * k..(i + 1) * k];
            let mut m = f64::NEG_INFINITY;
            // Visit last iteration's most responsible component first: the bound then prunes most.
            let first = self.best[i].min(k - 1);
            let mut best = self.best[i];
            for step in 0..k {
                let c = if step == 0 {
                    first
                } else if step <= first {
                    step - 1
                } else {
                    step
                };
                let mu = &means[c * d..(c + 1) * d];
                let idg = &inv_diag[c * d..(c + 1) * d];
                let mut bound = 0.0f64;
                for j in 0..d {
                    let dd = x[j] - mu[j];
                    let dd = if any_circular && circular[j] {
                        wrap_pi(dd)
                    } else {
                        dd
                    };
                    zbuf[j] = dd;
                    bound = bound.max(dd * dd * idg[j]);
                }
                let upper = lognorm[c] - 0.5 * bound;
                if upper < m - PRUNE_NATS {
                    r[c] = f64::NEG_INFINITY;
                    continue;
                }
                // Forward solve L y = δ in place (cholesky::forward_solve, same order).
                let l = &chol[c * d * d..(c + 1) * d * d];
                let mut q = 0.0;
                for a in 0..d {
                    let mut s = zbuf[a];
                    for b in 0..a {
                        s -= l[a * d + b] * zbuf[b];
                    }
                    let y = s / l[a * d + a];
                    zbuf[a] = y;
                }
                for v in zbuf.iter() {
                    q += v * v;
                }
                let lp = lognorm[c] - 0.5 * q;
                r[c] = lp;
                if lp > m {
                    m = lp;
                    best = c;
                }
            }
            self.best[i] = best;
            let mut s = 0.0;
            for v in r.iter_mut() {
                *v = if *v < m - PRUNE_NATS {
                    0.0
                } else {
                    (*v - m).exp()
                };
                s += *v;
            }
            for v in r.iter_mut() {
                *v /= s;
            }
            let ll = m + s.ln();
            self.point_ll[i] = ll;
            total += ll;
        }
        total
    }

    /// M-step from the current responsibilities, with the covariance floor and re-seeding of
    /// empty components:
    ///
    /// `N_k = Σ_i r_ik`, `μ_k = Σ_i r_ik x_i / N_k` (circular: `atan2(Σ r sin x, Σ r cos x)`),
    /// `Σ_k = Σ_i r_ik (x_i − μ_k)(x_i − μ_k)ᵀ / N_k + diag(ε)`.
    ///
    /// Two passes over the points (means, then covariances about the new means), each reading a
    /// point's row of responsibilities once and adding into every component it touches; every
    /// sum still runs over the points in order, so the result is the same as component by
    /// component.
    pub(crate) fn m_step(&mut self, data: &[f64]) {
        match self.d {
            1 => self.m_step_fixed::<1>(data),
            2 => self.m_step_fixed::<2>(data),
            3 => self.m_step_fixed::<3>(data),
            4 => self.m_step_fixed::<4>(data),
            5 => self.m_step_fixed::<5>(data),
            6 => self.m_step_fixed::<6>(data),
            7 => self.m_step_fixed::<7>(data),
            8 => self.m_step_fixed::<8>(data),
            _ => self.m_step_fixed::<0>(data),
        }
    }

    fn m_step_fixed<const D: usize>(&mut self, data: &[f64]) {
        let (d, k, n) = (if D == 0 { self.d } else { D }, self.k, self.n);
        let mut nk = vec![0.0; k];
        for i in 0..n {
            for c in 0..k {
                nk[c] += self.resp[i * k + c];
            }
        }
        // Re-seed empty components first, in component order (as the per-component loop did).
        let mut live = vec![true; k];
        for c in 0..k {
            if !(nk[c] >= 2.0f64.min(n as f64 / k as f64 * 0.5)) {
                // Empty: re-seed at the worst-explained point with a small diagonal covariance.
                let worst = (0..n)
                    .min_by(|&a, &b| self.point_ll[a].total_cmp(&self.point_ll[b]))
                    .unwrap_or(0);
                self.means[c * d..(c + 1) * d].copy_from_slice(&data[worst * d..(worst + 1) * d]);
                self.point_ll[worst] = f64::INFINITY; // do not pick the same point twice
                let cov = &mut self.covs[c * d * d..(c + 1) * d * d];
                cov.iter_mut().for_each(|v| *v = 0.0);
                let shrink = 1.0 / (k as f64 * k as f64);
                for j in 0..d {
                    cov[j * d + j] = self.global_var[j] * shrink + self.floor[j];
                }
                nk[c] = 1.0;
                self.reseeded += 1;
                live[c] = false;
            }
        }
        let circular = &self.circular[..d];
        // Pass 1: first moments (sums; sin and cos sums on circular dimensions).
        let mut sums = vec![0.0; k * d];
        let mut sin = vec![0.0; k * d];
        let mut cos = vec![0.0; k * d];
        let mut sc = [(0.0f64, 0.0f64); 64];
        let mut scv = Vec::new();
        let scbuf: &mut [(f64, f64)] = if d <= 64 {
            &mut sc[..d]
        } else {
            scv.resize(d, (0.0, 0.0));
            &mut scv
        };
        for (i, x) in data.chunks_exact(d).take(n).enumerate() {
            let r = &self.resp[i * k..(i + 1) * k];
            let mut trig = false;
            for c in 0..k {
                let rc = r[c];
                if !live[c] || rc < 1e-12 {
                    continue;
                }
                if !trig {
                    for j in 0..d {
                        if circular[j] {
                            scbuf[j] = (x[j].sin(), x[j].cos());
                        }
                    }
                    trig = true;
                }
                let (su, si, co) = (
                    &mut sums[c * d..(c + 1) * d],
                    &mut sin[c * d..(c + 1) * d],
                    &mut cos[c * d..(c + 1) * d],
                );
                for j in 0..d {
                    if circular[j] {
                        si[j] += rc * scbuf[j].0;
                        co[j] += rc * scbuf[j].1;
                    } else {
                        su[j] += rc * x[j];
                    }
                }
            }
        }
        for c in 0..k {
            if !live[c] {
                continue;
            }
            for j in 0..d {
                let (s, cs) = (sin[c * d + j], cos[c * d + j]);
                self.means[c * d + j] = if circular[j] {
                    if s.abs() + cs.abs() > 0.0 {
                        wrap_2pi(s.atan2(cs))
                    } else {
                        self.means[c * d + j]
                    }
                } else {
                    sums[c * d + j] / nk[c]
                };
            }
            self.covs[c * d * d..(c + 1) * d * d]
                .iter_mut()
                .for_each(|v| *v = 0.0);
        }
        // Pass 2: second moments about the new means (lower triangle).
        let mut diff = [0.0f64; 64];
        let mut diffv = Vec::new();
        let dbuf: &mut [f64] = if d <= 64 {
            &mut diff[..d]
        } else {
            diffv.resize(d, 0.0);
            &mut diffv
        };
        for (i, x) in data.chunks_exact(d).take(n).enumerate() {
            let r = &self.resp[i * k..(i + 1) * k];
            for c in 0..k {
                let rc = r[c];
                if !live[c] || rc < 1e-12 {
                    continue;
                }
                let mu = &self.means[c * d..(c + 1) * d];
                for j in 0..d {
                    let dd = x[j] - mu[j];
                    dbuf[j] = if circular[j] { wrap_pi(dd) } else { dd };
                }
                let cov = &mut self.covs[c * d * d..(c + 1) * d * d];
                for a in 0..d {
                    let ra = rc * dbuf[a];
                    for b in 0..=a {
                        cov[a * d + b] += ra * dbuf[b];
                    }
                }
            }
        }
        for c in 0..k {
            if !live[c] {
                continue;
            }
            let cov = &mut self.covs[c * d * d..(c + 1) * d * d];
            for a in 0..d {
                for b in 0..=a {
                    let v = cov[a * d + b] / nk[c];
                    cov[a * d + b] = v;
                    cov[b * d + a] = v;
                }
                cov[a * d + a] += self.floor[a];
            }
        }
        let total: f64 = nk.iter().sum();
        for c in 0..k {
            self.weights[c] = nk[c] / total;
        }
    }

    fn run(mut self, data: &[f64]) -> Result<(Gmm, FitReport)> {
        let mut prev = f64::NEG_INFINITY;
        let mut iterations = 0;
        let mut converged = false;
        let mut ll = self.e_step(data);
        while iterations < self.opts.max_iterations {
            self.m_step(data);
            ll = self.e_step(data);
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
