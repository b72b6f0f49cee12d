//! Least-squares fit of a mixture's regression on the phase to known targets.
//!
//! Gaussian mixture regression of outputs `o` on the phase `s` is
//! `ô(s) = Σ_k h_k(s) (μ_o,k + b_k δ_k(s))`, with `h_k(s)` the responsibilities of the
//! components on the phase alone, `δ_k(s) = s − μ_s,k` (wrapped on a circular phase) and
//! `b_k = Σ_os,k / Σ_ss,k`. Given the phase parts of the components (weights, phase means and
//! variances), `ô` is linear in the `μ_o,k` and `b_k`. EM fits them to maximise the likelihood
//! of the rows, which, with a few components across a short movement, leaves `ô` short of the
//! peaks of a target it could follow. When the target is a known function of the phase (the
//! mean path's forcing term, [`crate::mean_path`]), this module refits those `2K` numbers per
//! output so that `ô` follows the target at given phases in the least-squares sense, with a
//! small ridge towards the EM values where a component has little say.
//!
//! The refit keeps every component's phase part and its conditional covariance of the other
//! dimensions given the phase: with `B` the regression of all other dimensions on the phase and
//! `C = Σ_oo − B Σ_ss Bᵀ` (positive definite, the Schur complement), the new covariance is
//! `[[C + B' Σ_ss B'ᵀ, B' Σ_ss], [Σ_ss B'ᵀ, Σ_ss]]` with `B'` the refitted rows, positive
//! definite by construction. The model of the positions (used for the phase of a state and by
//! the adaptation) is left as EM fitted it.

use crate::cholesky::{cholesky, solve};
use crate::error::{LearnError, Result};
use crate::gmm::Gmm;

/// Responsibilities below this share of the largest are left out of a phase's row.
const MIN_RESPONSIBILITY: f64 = 1e-12;

/// The ridge towards the EM values, relative to the mean diagonal of the normal matrix (per
/// block of unknowns, means and slopes apart).
pub(crate) const RIDGE: f64 = 1e-4;

/// `gmm` with the conditional means and slopes of `outputs` on dimension `phase_dim` refitted
/// by least squares to `targets` (row-major, `outputs.len()` values per phase) at `phases`
/// (module docs). `ridge`: relative to the normal matrix's mean diagonal, `> 0`.
pub(crate) fn fit_regression(
    gmm: &Gmm,
    phase_dim: usize,
    outputs: &[usize],
    phases: &[f64],
    targets: &[f64],
    ridge: f64,
) -> Result<Gmm> {
    let d = gmm.dim();
    let k = gmm.k();
    let no = outputs.len();
    if phase_dim >= d
        || no == 0
        || outputs.iter().any(|&o| o >= d || o == phase_dim)
        || targets.len() != phases.len() * no
        || !(ridge > 0.0 && ridge.is_finite())
    {
        return Err(LearnError::Usage(format!(
            "regression fit: phase dimension {phase_dim}, outputs {outputs:?} of a {d}-dim \
             mixture, {} targets for {} phases, ridge {ridge}",
            targets.len(),
            phases.len()
        )));
    }
    if phases.iter().chain(targets).any(|v| !v.is_finite()) {
        return Err(LearnError::Numerical(
            "regression fit: phases and targets must be finite".into(),
        ));
    }
    let var: Vec<f64> = (0..k)
        .map(|c| gmm.cov(c)[phase_dim * d + phase_dim])
        .collect();
    if var.iter().any(|v| !(*v > 0.0 && v.is_finite())) {
        return Err(LearnError::Numerical(
            "regression fit: a component has no phase variance".into(),
        ));
    }
    let log_w: Vec<f64> = (0..k)
        .map(|c| gmm.weights()[c].ln() - 0.5 * var[c].ln())
        .collect();
    // Unknowns: μ_o,c at c, b_c at k + c; one right-hand side per output.
    let n_unk = 2 * k;
    let mut m = vec![0.0; n_unk * n_unk];
    let mut rhs = vec![0.0; n_unk * no];
    let mut logit = vec![0.0; k];
    let mut delta = vec![0.0; k];
    let mut support: Vec<(usize, f64, f64)> = Vec::with_capacity(k);
    for (i, &s) in phases.iter().enumerate() {
        let mut best = f64::NEG_INFINITY;
        for c in 0..k {
            delta[c] = gmm.diff(phase_dim, s, gmm.mean(c)[phase_dim]);
            logit[c] = log_w[c] - 0.5 * delta[c] * delta[c] / var[c];
            best = best.max(logit[c]);
        }
        if !best.is_finite() {
            continue;
        }
        support.clear();
        let mut total = 0.0;
        for (c, (&l, &dl)) in logit.iter().zip(&delta).enumerate() {
            let h = (l - best).exp();
            if h >= MIN_RESPONSIBILITY {
                support.push((c, h, dl));
                total += h;
            }
        }
        let target = &targets[i * no..(i + 1) * no];
        for &(a, ha, da) in &support {
            let ha = ha / total;
            for &(b, hb, db) in &support {
                let hb = hb / total;
                m[a * n_unk + b] += ha * hb;
                m[a * n_unk + k + b] += ha * hb * db;
                m[(k + a) * n_unk + b] += ha * da * hb;
                m[(k + a) * n_unk + k + b] += ha * da * hb * db;
            }
            for (j, &t) in target.iter().enumerate() {
                rhs[a * no + j] += ha * t;
                rhs[(k + a) * no + j] += ha * da * t;
            }
        }
    }
    // The ridge pulls every unknown towards its EM value, each block scaled by its own mean
    // diagonal so it is unit-free.
    let block_mean = |lo: usize| (lo..lo + k).map(|c| m[c * n_unk + c]).sum::<f64>() / k as f64;
    let (lam_mu, lam_b) = (ridge * block_mean(0), ridge * block_mean(k));
    if !(lam_mu > 0.0 && lam_b > 0.0) {
        return Err(LearnError::Numerical(
            "regression fit: no phase falls under the mixture".into(),
        ));
    }
    for c in 0..k {
        let mean = gmm.mean(c);
        let cov = gmm.cov(c);
        m[c * n_unk + c] += lam_mu;
        m[(k + c) * n_unk + k + c] += lam_b;
        for (j, &o) in outputs.iter().enumerate() {
            rhs[c * no + j] += lam_mu * mean[o];
            rhs[(k + c) * no + j] += lam_b * cov[o * d + phase_dim] / var[c];
        }
    }
    let mut l = vec![0.0; n_unk * n_unk];
    if !cholesky(&m, n_unk, &mut l) {
        return Err(LearnError::Numerical(
            "regression fit: the normal matrix is not positive definite".into(),
        ));
    }
    let mut solved = vec![vec![0.0; n_unk]; no];
    for (j, col) in solved.iter_mut().enumerate() {
        for (u, v) in col.iter_mut().enumerate() {
            *v = rhs[u * no + j];
        }
        solve(&l, n_unk, col);
        if col.iter().any(|v| !v.is_finite()) {
            return Err(LearnError::Numerical(
                "regression fit: the solution is not finite".into(),
            ));
        }
    }
    // Rebuild every component from its phase part, its conditional covariance and the new
    // regression rows.
    let others: Vec<usize> = (0..d).filter(|&i| i != phase_dim).collect();
    let mut means = Vec::with_capacity(k * d);
    let mut covs = Vec::with_capacity(k * d * d);
    for c in 0..k {
        let (mean, cov, vs) = (gmm.mean(c), gmm.cov(c), var[c]);
        let mut mu = mean.to_vec();
        let mut slope: Vec<f64> = (0..d).map(|i| cov[i * d + phase_dim] / vs).collect();
        let mut new = cov.to_vec();
        // Conditional covariance C of the other dimensions, kept.
        for &i in &others {
            for &jd in &others {
                new[i * d + jd] = cov[i * d + jd] - slope[i] * slope[jd] * vs;
            }
        }
        for (j, &o) in outputs.iter().enumerate() {
            mu[o] = solved[j][c];
            slope[o] = solved[j][k + c];
        }
        for &i in &others {
            for &jd in &others {
                new[i * d + jd] += slope[i] * slope[jd] * vs;
            }
            new[i * d + phase_dim] = slope[i] * vs;
            new[phase_dim * d + i] = slope[i] * vs;
        }
        means.extend_from_slice(&mu);
        covs.extend_from_slice(&new);
    }
    Gmm::new(
        d,
        gmm.weights().to_vec(),
        means,
        covs,
        gmm.circular().to_vec(),
    )
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]
    use super::*;
    use crate::gmr::GmrQuery;
    use std::f64::consts::TAU;

    /// A mixture of `k` components evenly over a circular phase (dimension 2), outputs 0 and 1
    /// regressed flat at 0.
    fn flat(k: usize) -> Gmm {
        let d = 3;
        let mut means = Vec::new();
        let mut covs = Vec::new();
        let sd = TAU / k as f64;
        for c in 0..k {
            means.extend_from_slice(&[0.0, 0.0, (c as f64 + 0.5) * sd]);
            covs.extend_from_slice(&[1.0, 0.2, 0.0, 0.2, 1.0, 0.0, 0.0, 0.0, sd * sd]);
        }
        Gmm::new(
            d,
            vec![1.0 / k as f64; k],
            means,
            covs,
            vec![false, false, true],
        )
        .unwrap()
    }

    fn rms_error(g: &Gmm, f: &dyn Fn(f64) -> f64, n: usize) -> f64 {
        let q = GmrQuery::new(g, 2, &[0]).unwrap();
        let mut out = [0.0];
        let mut se = 0.0;
        for i in 0..n {
            let s = TAU * i as f64 / n as f64;
            q.query(s, &mut out);
            se += (out[0] - f(s)).powi(2);
        }
        (se / n as f64).sqrt()
    }

    #[test]
    fn the_regression_follows_a_narrow_peak_it_is_fitted_to() {
        let g = flat(24);
        // A narrow pulse, a quarter of the components' spacing wide, on a slow wave.
        let f = |s: f64| (s).sin() + 3.0 * (-0.5 * ((s - 2.0) / 0.15).powi(2)).exp();
        let phases: Vec<f64> = (0..720).map(|i| TAU * i as f64 / 720.0).collect();
        let targets: Vec<f64> = phases.iter().flat_map(|&s| [f(s), 0.5]).collect();
        let fitted = fit_regression(&g, 2, &[0, 1], &phases, &targets, RIDGE).unwrap();
        let before = rms_error(&g, &f, 1000);
        let after = rms_error(&fitted, &f, 1000);
        assert!(after < 0.1 * before, "before {before}, after {after}");
        // The second output follows its own (constant) target.
        let q = GmrQuery::new(&fitted, 2, &[1]).unwrap();
        let mut out = [0.0];
        q.query(1.0, &mut out);
        assert!((out[0] - 0.5).abs() < 1e-3, "{}", out[0]);
        // Phase parts and the conditional spread given the phase are kept.
        for c in 0..g.k() {
            assert_eq!(g.mean(c)[2], fitted.mean(c)[2]);
            assert_eq!(g.cov(c)[8], fitted.cov(c)[8]);
            let cond = |m: &Gmm| {
                let cv = m.cov(c);
                cv[0] - cv[2] * cv[2] / cv[8]
            };
            assert!((cond(&g) - cond(&fitted)).abs() < 1e-9);
        }
    }

    #[test]
    fn bad_shapes_and_values_are_refused() {
        let g = flat(4);
        let p = [0.0, 1.0];
        assert!(fit_regression(&g, 2, &[0], &p, &[0.0], RIDGE).is_err());
        assert!(fit_regression(&g, 2, &[2], &p, &[0.0, 0.0], RIDGE).is_err());
        assert!(fit_regression(&g, 3, &[0], &p, &[0.0, 0.0], RIDGE).is_err());
        assert!(fit_regression(&g, 2, &[0], &p, &[0.0, f64::NAN], RIDGE).is_err());
        assert!(fit_regression(&g, 2, &[0], &p, &[0.0, 0.0], 0.0).is_err());
        assert!(fit_regression(&g, 2, &[0], &p, &[0.0, 0.0], RIDGE).is_ok());
    }
}
