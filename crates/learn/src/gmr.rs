//! Gaussian mixture regression: conditioning a [`Gmm`] on some of its dimensions.
//!
//! For a component with blocks `μ = [μ_I; μ_O]`, `Σ = [[Σ_II, Σ_IO], [Σ_OI, Σ_OO]]`, the
//! conditional given `x_I` is Gaussian (Calinon et al. 2007; paper III-B):
//!
//! ```text
//! μ_O|I = μ_O + Σ_OI Σ_II⁻¹ (x_I − μ_I)
//! Σ_O|I = Σ_OO − Σ_OI Σ_II⁻¹ Σ_IO
//! w_k   ∝ π_k N(x_I; μ_I,k, Σ_II,k)
//! ```
//!
//! [`Gmm::condition`] returns that mixture; [`Gmm::regress`] its mean and covariance; and
//! [`GmrQuery`] is the precomputed, allocation-free form for the per-tick query with one input
//! (the phase).

use crate::cholesky::{cholesky, forward_solve, log_det, solve};
use crate::circular::{circular_mean, wrap_2pi, wrap_pi};
use crate::error::{LearnError, Result};
use crate::gmm::{log_sum_exp, Gmm};
use serde::{Deserialize, Serialize};

const LN_2PI: f64 = 1.837_877_066_409_345_5;

impl Gmm {
    /// The conditional mixture over the dimensions not in `inputs` (in increasing index order),
    /// given the values `x` of the `inputs` dimensions. Differences on circular inputs are
    /// wrapped; circular outputs are wrapped into `[0, 2π)`.
    pub fn condition(&self, inputs: &[usize], x: &[f64]) -> Result<Gmm> {
        let d = self.dim();
        if inputs.is_empty() || inputs.len() != x.len() || inputs.iter().any(|&i| i >= d) {
            return Err(LearnError::Usage(format!(
                "condition on {inputs:?} with {} values in a {d}-dim GMM",
                x.len()
            )));
        }
        let outputs: Vec<usize> = (0..d).filter(|j| !inputs.contains(j)).collect();
        if outputs.is_empty() {
            return Err(LearnError::Usage(
                "conditioning on every dimension leaves nothing".into(),
            ));
        }
        let (ni, no) = (inputs.len(), outputs.len());
        let mut logw = Vec::with_capacity(self.k());
        let mut means = Vec::with_capacity(self.k() * no);
        let mut covs = Vec::with_capacity(self.k() * no * no);
        let mut sii = vec![0.0; ni * ni];
        let mut l = vec![0.0; ni * ni];
        let mut diff = vec![0.0; ni];
        let mut col = vec![0.0; ni];
        for k in 0..self.k() {
            let mu = self.mean(k);
            let c = self.cov(k);
            for (a, &ia) in inputs.iter().enumerate() {
                for (b, &ib) in inputs.iter().enumerate() {
                    sii[a * ni + b] = c[ia * d + ib];
                }
                diff[a] = self.diff(ia, x[a], mu[ia]);
            }
            if !cholesky(&sii, ni, &mut l) {
                return Err(LearnError::Numerical(format!(
                    "component {k}: input block not PD"
                )));
            }
            let mut z = diff.clone();
            forward_solve(&l, ni, &mut z);
            logw.push(
                self.weights()[k].ln()
                    - 0.5
                        * (ni as f64 * LN_2PI
                            + log_det(&l, ni)
                            + z.iter().map(|v| v * v).sum::<f64>()),
            );
            // Σ_II⁻¹ (x_I − μ_I)
            let mut alpha = diff.clone();
            solve(&l, ni, &mut alpha);
            // K = Σ_OI Σ_II⁻¹ row by row: for output o, solve Σ_II k_o = Σ_IO[:, o].
            let mut gains = vec![0.0; no * ni];
            for (o, &io) in outputs.iter().enumerate() {
                for (a, &ia) in inputs.iter().enumerate() {
                    col[a] = c[io * d + ia];
                }
                solve(&l, ni, &mut col);
                gains[o * ni..(o + 1) * ni].copy_from_slice(&col);
            }
            for &io in &outputs {
                let shift: f64 = (0..ni).map(|a| c[io * d + inputs[a]] * alpha[a]).sum();
                let m = mu[io] + shift;
                means.push(if self.circular()[io] { wrap_2pi(m) } else { m });
            }
            for (o1, &i1) in outputs.iter().enumerate() {
                for &i2 in &outputs {
                    let corr: f64 = (0..ni)
                        .map(|a| gains[o1 * ni + a] * c[inputs[a] * d + i2])
                        .sum();
                    covs.push(c[i1 * d + i2] - corr);
                }
            }
            // Symmetrise against rounding.
            let base = k * no * no;
            for a in 0..no {
                for b in 0..a {
                    let v = 0.5 * (covs[base + a * no + b] + covs[base + b * no + a]);
                    covs[base + a * no + b] = v;
                    covs[base + b * no + a] = v;
                }
            }
        }
        let lse = log_sum_exp(&logw);
        if !lse.is_finite() {
            return Err(LearnError::Numerical(
                "conditioning point has zero density".into(),
            ));
        }
        let weights: Vec<f64> = logw.iter().map(|v| (v - lse).exp()).collect();
        let circ = outputs.iter().map(|&o| self.circular()[o]).collect();
        Gmm::new(no, weights, means, covs, circ)
    }

    /// GMR: mean and covariance of the conditional mixture `p(x_O | x_I)`:
    /// `μ = Σ w_k μ_k`, `Σ = Σ w_k (Σ_k + μ_k μ_kᵀ) − μ μᵀ` (differences to `μ` wrapped on
    /// circular outputs, whose mean is the circular mean).
    pub fn regress(&self, inputs: &[usize], x: &[f64]) -> Result<(Vec<f64>, Vec<f64>)> {
        let c = self.condition(inputs, x)?;
        let d = c.dim();
        let mut mean = vec![0.0; d];
        for (j, m) in mean.iter_mut().enumerate() {
            *m = if c.circular()[j] {
                circular_mean((0..c.k()).map(|k| (c.mean(k)[j], c.weights()[k]))).unwrap_or(0.0)
            } else {
                (0..c.k()).map(|k| c.weights()[k] * c.mean(k)[j]).sum()
            };
        }
        let mut cov = vec![0.0; d * d];
        for k in 0..c.k() {
            let w = c.weights()[k];
            let mk = c.mean(k);
            let dk: Vec<f64> = (0..d).map(|j| c.diff(j, mk[j], mean[j])).collect();
            for a in 0..d {
                for b in 0..d {
                    cov[a * d + b] += w * (c.cov(k)[a * d + b] + dk[a] * dk[b]);
                }
            }
        }
        Ok((mean, cov))
    }
}

/// Precomputed GMR for one scalar input (the phase) and a fixed list of outputs: per component
/// `ln π_k − ½ ln(2π σ²_k)`, `1/σ²_k`, `μ_O,k` and the slope `Σ_OI,k / σ²_k`, so a query is
/// `K` exponentials and `K × |O|` multiply-adds, with no allocation:
///
/// `f(s) = Σ_k w_k(s) (μ_O,k + b_k δ_k)`, `δ_k = s − μ_I,k` (wrapped), `w_k ∝ π_k N(s; μ_I,k, σ²_k)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GmrQuery {
    k: usize,
    n_out: usize,
    circular_input: bool,
    log_w0: Vec<f64>,
    mu_in: Vec<f64>,
    half_inv_var: Vec<f64>,
    mu_out: Vec<f64>,
    slope: Vec<f64>,
}

impl GmrQuery {
    /// Precomputes the query of `outputs` given dimension `input` of `gmm`.
    pub fn new(gmm: &Gmm, input: usize, outputs: &[usize]) -> Result<Self> {
        let d = gmm.dim();
        if input >= d || outputs.iter().any(|&o| o >= d || o == input) || outputs.is_empty() {
            return Err(LearnError::Usage(format!(
                "GMR query input {input} outputs {outputs:?} invalid for a {d}-dim GMM"
            )));
        }
        let k = gmm.k();
        let n_out = outputs.len();
        let mut q = Self {
            k,
            n_out,
            circular_input: gmm.circular()[input],
            log_w0: Vec::with_capacity(k),
            mu_in: Vec::with_capacity(k),
            half_inv_var: Vec::with_capacity(k),
            mu_out: Vec::with_capacity(k * n_out),
            slope: Vec::with_capacity(k * n_out),
        };
        for c in 0..k {
            let var = gmm.cov(c)[input * d + input];
            if !(var > 0.0 && var.is_finite()) {
                return Err(LearnError::Numerical(format!(
                    "component {c}: input variance {var}"
                )));
            }
            q.log_w0
                .push(gmm.weights()[c].ln() - 0.5 * (LN_2PI + var.ln()));
            q.mu_in.push(gmm.mean(c)[input]);
            q.half_inv_var.push(0.5 / var);
            for &o in outputs {
                q.mu_out.push(gmm.mean(c)[o]);
                q.slope.push(gmm.cov(c)[o * d + input] / var);
            }
        }
        Ok(q)
    }

    /// Number of outputs.
    pub fn n_outputs(&self) -> usize {
        self.n_out
    }

    /// Writes `E[x_O | s]` into `out` (length [`GmrQuery::n_outputs`]; extra entries untouched).
    /// Never allocates.
    #[inline]
    pub fn query(&self, s: f64, out: &mut [f64]) {
        // δ_k and ln w_k are computed once per component (cached on the stack for K ≤ 64), and
        // the exponential is skipped where it is certainly below the 1e-16 cut-off
        // (ln 1e-16 = −36.84): the result is the same as evaluating every term.
        const CACHE: usize = 64;
        const SKIP_NATS: f64 = 36.9;
        let n_out = self.n_out.min(out.len());
        let mut dls = [0.0f64; CACHE];
        let mut lws = [0.0f64; CACHE];
        let cached = self.k <= CACHE;
        let mut m = f64::NEG_INFINITY;
        for c in 0..self.k {
            let dl = self.delta(c, s);
            let lw = self.log_w0[c] - self.half_inv_var[c] * dl * dl;
            if cached {
                dls[c] = dl;
                lws[c] = lw;
            }
            if lw > m {
                m = lw;
            }
        }
        out[..n_out].iter_mut().for_each(|v| *v = 0.0);
        let mut total = 0.0;
        for c in 0..self.k {
            let (dl, lw) = if cached {
                (dls[c], lws[c])
            } else {
                let dl = self.delta(c, s);
                (dl, self.log_w0[c] - self.half_inv_var[c] * dl * dl)
            };
            if lw - m < -SKIP_NATS {
                continue;
            }
            let w = (lw - m).exp();
            if w < 1e-16 {
                continue;
            }
            total += w;
            let base = c * self.n_out;
            for (o, v) in out[..n_out].iter_mut().enumerate() {
                *v += w * (self.mu_out[base + o] + self.slope[base + o] * dl);
            }
        }
        if total > 0.0 {
            out[..n_out].iter_mut().for_each(|v| *v /= total);
        }
    }

    #[inline]
    fn delta(&self, c: usize, s: f64) -> f64 {
        let d = s - self.mu_in[c];
        if self.circular_input {
            wrap_pi(d)
        } else {
            d
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn single() -> Gmm {
        Gmm::new(
            3,
            vec![1.0],
            vec![1.0, -2.0, 0.5],
            vec![2.0, 0.6, 0.3, 0.6, 1.0, -0.2, 0.3, -0.2, 0.5],
            vec![false; 3],
        )
        .unwrap()
    }

    #[test]
    fn gmr_of_a_single_gaussian_equals_the_analytic_conditional() {
        let g = single();
        // Condition on x0 = 2: μ_O|I = μ_O + Σ_OI/σ_II (x − μ_I); Σ_O|I = Σ_OO − Σ_OI Σ_IO/σ_II.
        let (m, c) = g.regress(&[0], &[2.0]).unwrap();
        assert!((m[0] - (-2.0 + 0.6 / 2.0 * 1.0)).abs() < 1e-12);
        assert!((m[1] - (0.5 + 0.3 / 2.0 * 1.0)).abs() < 1e-12);
        assert!((c[0] - (1.0 - 0.36 / 2.0)).abs() < 1e-12);
        assert!((c[1] - (-0.2 - 0.6 * 0.3 / 2.0)).abs() < 1e-12);
        assert!((c[3] - (0.5 - 0.09 / 2.0)).abs() < 1e-12);
        // Two inputs: check against the closed form for a 2×2 Σ_II.
        let (m2, c2) = g.regress(&[0, 1], &[2.0, -1.0]).unwrap();
        let (a, b, d) = (2.0, 0.6, 1.0);
        let det = a * d - b * b;
        let inv = [d / det, -b / det, -b / det, a / det];
        let s_oi = [0.3, -0.2];
        let dx = [1.0, 1.0];
        let k0 = s_oi[0] * inv[0] + s_oi[1] * inv[2];
        let k1 = s_oi[0] * inv[1] + s_oi[1] * inv[3];
        assert!((m2[0] - (0.5 + k0 * dx[0] + k1 * dx[1])).abs() < 1e-12);
        assert!((c2[0] - (0.5 - (k0 * s_oi[0] + k1 * s_oi[1]))).abs() < 1e-12);
    }

    #[test]
    fn the_fast_query_equals_the_general_regression() {
        let g = Gmm::new(
            3,
            vec![0.25, 0.75],
            vec![0.5, 1.0, -1.0, 5.5, -1.0, 2.0],
            vec![
                0.3, 0.1, 0.05, 0.1, 1.0, 0.2, 0.05, 0.2, 2.0, //
                0.5, -0.2, 0.1, -0.2, 1.5, 0.0, 0.1, 0.0, 0.7,
            ],
            vec![true, false, false],
        )
        .unwrap();
        let q = GmrQuery::new(&g, 0, &[1, 2]).unwrap();
        let mut out = [0.0; 2];
        for s in [0.0, 0.3, 3.0, 5.9, 6.2] {
            q.query(s, &mut out);
            let (m, _) = g.regress(&[0], &[s]).unwrap();
            assert!(
                (out[0] - m[0]).abs() < 1e-9 && (out[1] - m[1]).abs() < 1e-9,
                "at {s}"
            );
        }
        // Across the seam: 6.2 and 6.2 - 2π are the same phase.
        let mut a = [0.0; 2];
        q.query(6.2 - std::f64::consts::TAU, &mut a);
        q.query(6.2, &mut out);
        assert!((a[0] - out[0]).abs() < 1e-12);
    }
}
