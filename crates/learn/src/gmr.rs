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

use crate::cholesky::{cholesky, forward_solve, log_det, solve, LN_2PI};
use crate::circular::{circular_mean, wrap_2pi};
use crate::error::{LearnError, Result};
use crate::gmm::{log_sum_exp, Gmm};
use crate::simd::Level;
use serde::{Deserialize, Serialize};
use std::f64::consts::{PI, TAU};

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

/// Lanes per vector group of [`GmrQuery`]'s tables: eight f64, one AVX-512 register.
const LANES: usize = 8;
/// Lane groups per block of a query (64 components): the block's weights and differences are
/// kept on the stack between the exponential pass and the output pass.
const BLOCK: usize = 8;
/// Floor of a component's `ln π_k − ½ ln(2π σ²_k)`, so that a zero-weight component is very
/// unlikely rather than `−∞` (padding lanes alone are `−∞`).
const LOG_W_FLOOR: f64 = -1e300;
/// Below this sum of weights relative to the precomputed bound, [`GmrQuery::query`] recomputes
/// relative to the exact maximum (see there).
const TINY_TOTAL: f64 = 1e-200;

/// Precomputed GMR for one scalar input (the phase) and a fixed list of outputs: per component
/// `ln π_k − ½ ln(2π σ²_k)`, `1/(2σ²_k)`, `μ_I,k`, `μ_O,k` and the slope `Σ_OI,k / σ²_k`, so a
/// query is `K` exponentials and `K × |O|` multiply-adds, with no allocation:
///
/// `f(s) = Σ_k w_k(s) (μ_O,k + b_k δ_k)`, `δ_k = s − μ_I,k` (wrapped), `w_k ∝ π_k N(s; μ_I,k, σ²_k)`.
///
/// Layout: the components are padded to a multiple of eight (padding has weight zero) and stored
/// in groups of eight lanes, one vector register; the output tables are output-major (output
/// `o`'s lane groups are contiguous), so that each output is a dot product over the components.
/// A circular input's means are stored wrapped into `[0, 2π)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GmrQuery {
    k: usize,
    n_out: usize,
    circular_input: bool,
    /// `max_k` of `log_w0`: an upper bound of every `ln w_k(s)`.
    log_w_max: f64,
    /// `ln π_k − ½ ln(2π σ²_k)` per component (floored at `LOG_W_FLOOR`; padding `−∞`).
    log_w0: Vec<[f64; LANES]>,
    /// `μ_I,k` (wrapped into `[0, 2π)` for a circular input; padding 0).
    mu_in: Vec<[f64; LANES]>,
    /// `1/(2σ²_k)` (padding 0).
    half_inv_var: Vec<[f64; LANES]>,
    /// `μ_O,k`, output-major: output `o` is groups `o·G .. (o+1)·G`, `G` = groups per output.
    mu_out: Vec<[f64; LANES]>,
    /// `Σ_OI,k / σ²_k`, laid out as `mu_out`.
    slope: Vec<[f64; LANES]>,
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
        let groups = k.div_ceil(LANES);
        let circular_input = gmm.circular()[input];
        let mean_in = |c: usize| {
            let m = gmm.mean(c)[input];
            if circular_input {
                wrap_2pi(m)
            } else {
                m
            }
        };
        let mut log_w0 = vec![[f64::NEG_INFINITY; LANES]; groups];
        let mut mu_in = vec![[0.0; LANES]; groups];
        let mut half_inv_var = vec![[0.0; LANES]; groups];
        let mut mu_out = vec![[0.0; LANES]; groups * n_out];
        let mut slope = vec![[0.0; LANES]; groups * n_out];
        let mut log_w_max = f64::NEG_INFINITY;
        for c in 0..k {
            let (g, l) = (c / LANES, c % LANES);
            let var = gmm.cov(c)[input * d + input];
            if !(var > 0.0 && var.is_finite()) {
                return Err(LearnError::Numerical(format!(
                    "component {c}: input variance {var}"
                )));
            }
            let lw = (gmm.weights()[c].ln() - 0.5 * (LN_2PI + var.ln())).max(LOG_W_FLOOR);
            log_w0[g][l] = lw;
            log_w_max = log_w_max.max(lw);
            mu_in[g][l] = mean_in(c);
            half_inv_var[g][l] = 0.5 / var;
            for (j, &o) in outputs.iter().enumerate() {
                mu_out[j * groups + g][l] = gmm.mean(c)[o];
                slope[j * groups + g][l] = gmm.cov(c)[o * d + input] / var;
            }
        }
        if !log_w_max.is_finite() {
            return Err(LearnError::Numerical(
                "GMR query of a mixture without components".into(),
            ));
        }
        Ok(Self {
            k,
            n_out,
            circular_input,
            log_w_max,
            log_w0,
            mu_in,
            half_inv_var,
            mu_out,
            slope,
        })
    }

    /// Number of outputs.
    pub fn n_outputs(&self) -> usize {
        self.n_out
    }

    /// Number of components.
    pub fn components(&self) -> usize {
        self.k
    }

    /// Writes `E[x_O | s]` into `out` (length [`GmrQuery::n_outputs`]; extra entries untouched).
    /// A circular input is wrapped first, so `s` and `s + 2π` give the same result. A non-finite
    /// `s`, or one at which every component's density underflows, gives NaN outputs. Never
    /// allocates.
    ///
    /// Every component is evaluated, branch-free and vectorised through
    /// [`crate::simd::dispatch`]: per block of up to 64 components one pass computes `δ_k`,
    /// `ln w_k` and `w_k = exp(ln w_k − m)`, then one dot product per output. The reference `m`
    /// is the precomputed bound `max_k (ln π_k − ½ ln(2π σ²_k)) ≥ ln w_k(s)`, so no exponential
    /// overflows and there is no pass for the maximum. Where the weights' sum falls below 1e-200
    /// (the densities at `s` are all more than ~460 nats below the bound, so some could have
    /// underflowed), the query is redone relative to the exact maximum. Either way, terms lost
    /// to underflow are over 230 nats below the largest: the result is the regression to
    /// rounding. (Skipping the exponentials of far components by a branch per lane group, or a
    /// pass for the exact maximum first, measured slower.)
    #[inline]
    pub fn query(&self, s: f64, out: &mut [f64]) {
        self.query_at(crate::simd::level(), s, out);
    }

    /// [`GmrQuery::query`] compiled for instruction set `level`, or for the best below it that
    /// [`crate::simd::level`] allows: every level gives the same result up to rounding.
    #[inline]
    pub fn query_at(&self, level: Level, s: f64, out: &mut [f64]) {
        let n_out = self.n_out.min(out.len());
        let out = out.get_mut(..n_out).unwrap_or_default();
        let s = if !self.circular_input || (0.0..TAU).contains(&s) {
            s
        } else {
            // Means are in [0, 2π): with s there too, δ ∈ (−2π, 2π) and two selects wrap it.
            wrap_2pi(s)
        };
        if !s.is_finite() {
            out.iter_mut().for_each(|v| *v = f64::NAN);
            return;
        }
        let level = cap(level, crate::simd::level());
        let fma = level != Level::Baseline;
        let run = |m: f64, out: &mut [f64]| -> f64 {
            crate::simd::dispatch_at(
                level,
                #[inline(always)]
                || match (self.circular_input, fma) {
                    (true, true) => self.weighted_sums::<true, true>(s, m, out),
                    (true, false) => self.weighted_sums::<true, false>(s, m, out),
                    (false, true) => self.weighted_sums::<false, true>(s, m, out),
                    (false, false) => self.weighted_sums::<false, false>(s, m, out),
                },
            )
        };
        let mut total = run(self.log_w_max, out);
        if !(total >= TINY_TOTAL) {
            // Rare: far from every component. Redo relative to the exact maximum.
            let m = self.max_log_weight(s);
            total = if m.is_finite() { run(m, out) } else { 0.0 };
        }
        if total > 0.0 && total.is_finite() {
            out.iter_mut().for_each(|v| *v /= total);
        } else {
            out.iter_mut().for_each(|v| *v = f64::NAN);
        }
    }

    /// `out[o] = Σ_k w_k (μ_O,k + b_k δ_k)` with `w_k = exp(ln w_k(s) − m)`, `m ≥ ln w_k(s)`;
    /// returns `Σ_k w_k` (0 for tables of inconsistent lengths, which [`GmrQuery::new`] never
    /// makes). For `CIRCULAR`, `s` must be in `[0, 2π)`. With `FMA`, multiply-adds are fused
    /// (only where the CPU has FMA: elsewhere `mul_add` is a slow library call).
    #[inline(always)]
    fn weighted_sums<const CIRCULAR: bool, const FMA: bool>(
        &self,
        s: f64,
        m: f64,
        out: &mut [f64],
    ) -> f64 {
        let groups = self.log_w0.len();
        let mut tot = [0.0; LANES];
        let mut start = 0;
        while start < groups {
            let end = (start + BLOCK).min(groups);
            let (Some(lw0), Some(mu), Some(hv)) = (
                self.log_w0.get(start..end),
                self.mu_in.get(start..end),
                self.half_inv_var.get(start..end),
            ) else {
                return 0.0;
            };
            // δ_k, and w_k = exp(ln π_k − ½ ln(2π σ²_k) − δ_k²/(2σ²_k) − m).
            let mut dl = [[0.0; LANES]; BLOCK];
            let mut w = [[0.0; LANES]; BLOCK];
            for ((((dl, w), lw0), mu), hv) in
                dl.iter_mut().zip(w.iter_mut()).zip(lw0).zip(mu).zip(hv)
            {
                for l in 0..LANES {
                    let d = delta::<CIRCULAR>(s, mu[l]);
                    let e = exp_nonpositive::<FMA>(lw0[l] - hv[l] * d * d - m);
                    dl[l] = d;
                    w[l] = e;
                    tot[l] += e;
                }
            }
            // Σ_k w_k (μ_O,k + b_k δ_k) per output.
            for (o, v) in out.iter_mut().enumerate() {
                let range = o * groups + start..o * groups + end;
                let (Some(mo), Some(sl)) = (self.mu_out.get(range.clone()), self.slope.get(range))
                else {
                    return 0.0;
                };
                let mut acc = [0.0; LANES];
                for (((w, dl), mo), sl) in w.iter().zip(&dl).zip(mo).zip(sl) {
                    for l in 0..LANES {
                        acc[l] += w[l] * fmadd::<FMA>(sl[l], dl[l], mo[l]);
                    }
                }
                // The first block assigns (no separate zeroing pass over `out`).
                let x = sum_lanes(&acc);
                *v = if start == 0 { x } else { *v + x };
            }
            start = end;
        }
        sum_lanes(&tot)
    }

    /// `max_k ln w_k(s)` (not vectorised: only for the rare fallback of [`GmrQuery::query`]).
    fn max_log_weight(&self, s: f64) -> f64 {
        let mut m = f64::NEG_INFINITY;
        for ((lw0, mu), hv) in self.log_w0.iter().zip(&self.mu_in).zip(&self.half_inv_var) {
            for l in 0..LANES {
                let d = if self.circular_input {
                    delta::<true>(s, mu[l])
                } else {
                    delta::<false>(s, mu[l])
                };
                m = m.max(lw0[l] - hv[l] * d * d);
            }
        }
        m
    }
}

/// `δ = s − μ`, for `CIRCULAR` wrapped into `[−π, π)` by two selects (`s` and `μ` in
/// `[0, 2π)`, so `δ ∈ (−2π, 2π)`).
#[inline(always)]
fn delta<const CIRCULAR: bool>(s: f64, mu: f64) -> f64 {
    let d = s - mu;
    if CIRCULAR {
        let d = if d >= PI { d - TAU } else { d };
        if d < -PI {
            d + TAU
        } else {
            d
        }
    } else {
        d
    }
}

/// `level`, lowered to `best` where it is above (the dispatcher lowers it to what the CPU has;
/// this also keeps the FMA choice of [`GmrQuery::query_at`] consistent with it).
fn cap(level: Level, best: Level) -> Level {
    let rank = |l: Level| match l {
        Level::Baseline => 0,
        Level::Avx2 => 1,
        Level::Avx512 => 2,
    };
    if rank(level) <= rank(best) {
        level
    } else {
        best
    }
}

/// `a·b + c`, fused with `FMA`.
#[inline(always)]
fn fmadd<const FMA: bool>(a: f64, b: f64, c: f64) -> f64 {
    if FMA {
        a.mul_add(b, c)
    } else {
        a * b + c
    }
}

/// Sum of the eight lanes as a tree (three dependent additions, not seven).
#[inline(always)]
fn sum_lanes(a: &[f64; LANES]) -> f64 {
    let s4 = [a[0] + a[4], a[1] + a[5], a[2] + a[6], a[3] + a[7]];
    let s2 = [s4[0] + s4[2], s4[1] + s4[3]];
    s2[0] + s2[1]
}

/// `eˣ` for `x ≤ 0` (including `−∞`; not NaN), branch-free, within 2 ulp of [`f64::exp`]
/// (tested). Like [`crate::simd::exp`] — the same reduction `x = n ln 2 + r`, `|r| ≤ ½ ln 2`,
/// and Taylor polynomial of degree 13 — but restricted to `x ≤ 0` (no overflow, `2ⁿ` with
/// `n ≥ −1021` in one step), with the polynomial evaluated by Estrin's scheme (depth 4 instead
/// of Horner's 13) and fused multiply-adds with `FMA`: a GMR query's latency is mostly this
/// chain. `x < −708` gives 0.
#[inline(always)]
fn exp_nonpositive<const FMA: bool>(x: f64) -> f64 {
    const LOG2E: f64 = std::f64::consts::LOG2_E;
    const LN2_HI: f64 = 6.931_471_803_691_238e-1;
    const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
    // 1.5 · 2⁵²: adding it rounds to an integer held in the low mantissa bits.
    const MAGIC: f64 = 6_755_399_441_055_744.0;
    const LO: f64 = -708.0;
    const C: [f64; 14] = [
        1.0,
        1.0,
        0.5,
        1.0 / 6.0,
        1.0 / 24.0,
        1.0 / 120.0,
        1.0 / 720.0,
        1.0 / 5_040.0,
        1.0 / 40_320.0,
        1.0 / 362_880.0,
        1.0 / 3_628_800.0,
        1.0 / 39_916_800.0,
        1.0 / 479_001_600.0,
        1.0 / 6_227_020_800.0,
    ];
    let xc = if x > LO { x } else { LO };
    let t = fmadd::<FMA>(xc, LOG2E, MAGIC);
    let n = t - MAGIC;
    // n · LN2_HI is exact (LN2_HI has 32 trailing zero bits), fused or not.
    let r = fmadd::<FMA>(-n, LN2_LO, fmadd::<FMA>(-n, LN2_HI, xc));
    let r2 = r * r;
    let r4 = r2 * r2;
    let r8 = r4 * r4;
    let p = |i: usize| fmadd::<FMA>(C[i + 1], r, C[i]);
    let q0 = fmadd::<FMA>(p(2), r2, p(0));
    let q1 = fmadd::<FMA>(p(6), r2, p(4));
    let q2 = fmadd::<FMA>(p(10), r2, p(8));
    let q3 = p(12);
    let s0 = fmadd::<FMA>(q1, r4, q0);
    let s1 = fmadd::<FMA>(q3, r4, q2);
    let poly = fmadd::<FMA>(s1, r8, s0);
    // n ∈ [−1021, 0]: 2ⁿ is a normal number, assembled in the exponent bits.
    let ni = t.to_bits().wrapping_sub(MAGIC.to_bits()) as i64;
    let scale = f64::from_bits(((ni + 1023) as u64) << 52);
    let y = poly * scale;
    if x < LO {
        0.0
    } else {
        y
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
                (out[0] - m[0]).abs() < 1e-12 * m[0].abs().max(1.0)
                    && (out[1] - m[1]).abs() < 1e-12 * m[1].abs().max(1.0),
                "at {s}"
            );
        }
        // Across the seam: 6.2 and 6.2 - 2π are the same phase.
        let mut a = [0.0; 2];
        q.query(6.2 - std::f64::consts::TAU, &mut a);
        q.query(6.2, &mut out);
        assert!((a[0] - out[0]).abs() < 1e-12);
    }

    /// A `k`-component mixture over `(phase, o_1, …, o_n)` with random means, weights and
    /// positive definite covariances; the phase (dimension 0) is circular when `circular`.
    fn random_gmm(k: usize, n_out: usize, circular: bool, seed: u64) -> Gmm {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let d = n_out + 1;
        let mut weights: Vec<f64> = (0..k).map(|_| rng.random_range(0.05..1.0)).collect();
        let sum: f64 = weights.iter().sum();
        weights.iter_mut().for_each(|w| *w /= sum);
        let mut means = Vec::with_capacity(k * d);
        let mut covs = Vec::with_capacity(k * d * d);
        for _ in 0..k {
            means.push(rng.random_range(0.0..TAU));
            means.extend((0..n_out).map(|_| rng.random_range(-3.0..3.0)));
            // Σ = A Aᵀ + εI, with the phase's standard deviation 0.03–0.6 rad.
            let a: Vec<f64> = (0..d * d).map(|_| rng.random_range(-0.5..0.5)).collect();
            let sd: f64 = rng.random_range(0.03..0.6);
            let mut c = vec![0.0; d * d];
            for i in 0..d {
                for j in 0..d {
                    c[i * d + j] = (0..d).map(|t| a[i * d + t] * a[j * d + t]).sum::<f64>()
                        + if i == j { 0.05 } else { 0.0 };
                }
            }
            // Scale the phase row and column so that its variance is sd².
            let f = sd / c[0].sqrt();
            for j in 0..d {
                c[j] *= f;
                c[j * d] *= f;
            }
            covs.extend(c);
        }
        let mut circ = vec![false; d];
        circ[0] = circular;
        Gmm::new(d, weights, means, covs, circ).unwrap()
    }

    /// `|a − b| ≤ 1e-12 · max(|b|, 1)` on every output, at every instruction-set level.
    fn check_against_regress(g: &Gmm, phases: &[f64]) {
        let outs: Vec<usize> = (1..g.dim()).collect();
        let q = GmrQuery::new(g, 0, &outs).unwrap();
        let mut out = vec![0.0; outs.len()];
        let mut worst = 0.0f64;
        for &s in phases {
            let (m, _) = g.regress(&[0], &[s]).unwrap();
            for level in [
                crate::simd::Level::Baseline,
                crate::simd::Level::Avx2,
                crate::simd::Level::Avx512,
            ] {
                q.query_at(level, s, &mut out);
                for (a, b) in out.iter().zip(&m) {
                    let rel = (a - b).abs() / b.abs().max(1.0);
                    worst = worst.max(rel);
                    assert!(rel < 1e-12, "s = {s}, {level:?}: {a} vs {b} ({rel:e})");
                }
            }
        }
        assert!(worst.is_finite());
    }

    #[test]
    fn the_fast_query_equals_the_general_regression_at_k40_circular() {
        // The executor's case: K = 40 components, phase → 3 outputs, circular phase; phases
        // across the whole circle, on the seam and outside [0, 2π).
        let g = random_gmm(40, 3, true, 11);
        let mut phases: Vec<f64> = (0..400).map(|i| TAU * i as f64 / 400.0).collect();
        phases.extend([
            1e-17,
            TAU - 1e-15,
            -0.3,
            TAU + 0.2,
            5.0 * TAU + 1.0,
            -3.0 * TAU,
        ]);
        // At every component's mean, and half a turn from it.
        for c in 0..g.k() {
            phases.push(g.mean(c)[0]);
            phases.push(wrap_2pi(g.mean(c)[0] + std::f64::consts::PI));
        }
        check_against_regress(&g, &phases);
    }

    #[test]
    fn the_fast_query_equals_the_general_regression_across_blocks_and_linear_inputs() {
        // K = 150: three blocks of up to 64 components (the running maximum rescales), a
        // partial last lane group; and K = 20 with six outputs (the GMR benchmark's shape).
        let phases: Vec<f64> = (0..157).map(|i| TAU * i as f64 / 157.0).collect();
        check_against_regress(&random_gmm(150, 2, true, 5), &phases);
        check_against_regress(&random_gmm(20, 6, true, 6), &phases);
        // A linear input, including phases far outside the data (few components matter).
        let mut wide: Vec<f64> = (0..200).map(|i| -4.0 + 14.0 * i as f64 / 200.0).collect();
        wide.extend([-20.0, 30.0]);
        check_against_regress(&random_gmm(40, 3, false, 7), &wide);
        check_against_regress(&random_gmm(3, 1, false, 8), &wide);
    }

    #[test]
    fn far_from_every_component_the_query_falls_back_to_the_exact_maximum() {
        // A linear input 40–400 input standard deviations beyond the data: every density is
        // thousands of nats below the precomputed bound, so the first pass sums to (nearly) 0.
        let g = random_gmm(40, 3, false, 9);
        let q = GmrQuery::new(&g, 0, &[1, 2, 3]).unwrap();
        let far = [-25.0, 40.0, 250.0, -1e3];
        for &s in &far {
            let mut out = [0.0; 3];
            let total = q.weighted_sums::<false, false>(s, q.log_w_max, &mut out);
            assert!(total < TINY_TOTAL, "{s}: {total}");
        }
        check_against_regress(&g, &far);
    }

    fn ulps(a: f64, b: f64) -> f64 {
        if a == b {
            return 0.0;
        }
        (a - b).abs() / (b.abs() * f64::EPSILON)
    }

    #[test]
    fn the_exponential_is_within_two_ulp_of_std_for_non_positive_arguments() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(17);
        let mut xs: Vec<f64> = (0..200_000)
            .map(|_| rng.random_range(-708.0..0.0))
            .collect();
        xs.extend((0..200_000).map(|_| rng.random_range(-40.0..0.0)));
        xs.extend((0..1000).map(|i| -(i as f64) * 1e-3));
        xs.extend([
            0.0,
            -0.0,
            -1e-300,
            -1e-17,
            0.5f64.ln(),
            -1.0,
            -707.99,
            -708.0,
        ]);
        for fma in [false, true] {
            let mut worst = (0.0f64, 0.0f64);
            for &x in &xs {
                let y = if fma {
                    exp_nonpositive::<true>(x)
                } else {
                    exp_nonpositive::<false>(x)
                };
                let e = ulps(y, x.exp());
                if e > worst.0 {
                    worst = (e, x);
                }
            }
            assert!(worst.0 <= 2.0, "fma {fma}: {} ulp at {}", worst.0, worst.1);
            for x in [-708.01, -709.0, -1e4, f64::NEG_INFINITY] {
                assert_eq!(exp_nonpositive::<false>(x), 0.0);
                assert_eq!(exp_nonpositive::<true>(x), 0.0);
            }
            assert_eq!(exp_nonpositive::<false>(0.0), 1.0);
            assert_eq!(exp_nonpositive::<true>(0.0), 1.0);
        }
    }

    #[test]
    fn a_non_finite_phase_gives_nan_and_short_outputs_are_filled_partly() {
        let g = random_gmm(40, 3, true, 11);
        let q = GmrQuery::new(&g, 0, &[1, 2, 3]).unwrap();
        for s in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let mut out = [0.0; 3];
            q.query(s, &mut out);
            assert!(out.iter().all(|v| v.is_nan()), "{s}: {out:?}");
        }
        let lin = random_gmm(40, 3, false, 11);
        let q = GmrQuery::new(&lin, 0, &[1, 2, 3]).unwrap();
        let mut out = [0.0; 3];
        q.query(f64::INFINITY, &mut out);
        assert!(out.iter().all(|v| v.is_nan()), "{out:?}");
        // Two slots for three outputs: the first two are written; an extra slot is untouched.
        let mut full = [0.0; 3];
        q.query(1.0, &mut full);
        let mut two = [0.0; 2];
        q.query(1.0, &mut two);
        assert_eq!(two, [full[0], full[1]]);
        let mut four = [7.0; 4];
        q.query(1.0, &mut four);
        assert_eq!(&four[..3], &full);
        assert_eq!(four[3], 7.0);
    }
}
