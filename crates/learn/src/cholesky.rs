//! Cholesky factorisation of small dense symmetric matrices, and the solves built on it.
//!
//! Matrices are row-major `d × d` slices. A covariance is never inverted: a Mahalanobis distance
//! `(x-μ)ᵀ Σ⁻¹ (x-μ)` is `|L⁻¹(x-μ)|²` with `Σ = L Lᵀ`, and `ln|Σ| = 2 Σᵢ ln Lᵢᵢ`.

/// `ln(2π)`, the constant of every Gaussian log-density
/// `ln N(x; μ, Σ) = −½ (d ln 2π + ln|Σ| + |L⁻¹(x − μ)|²)`.
pub const LN_2PI: f64 = 1.837_877_066_409_345_5;

/// Factors `a = L Lᵀ` into `l` (lower triangle, row-major; the upper triangle is zeroed).
/// Returns `false` when `a` is not (numerically) positive definite or not finite.
pub fn cholesky(a: &[f64], d: usize, l: &mut [f64]) -> bool {
    if a.len() < d * d || l.len() < d * d {
        return false;
    }
    for v in l.iter_mut().take(d * d) {
        *v = 0.0;
    }
    for i in 0..d {
        for j in 0..=i {
            let mut s = a[i * d + j];
            for k in 0..j {
                s -= l[i * d + k] * l[j * d + k];
            }
            if i == j {
                if !(s > 0.0) || !s.is_finite() {
                    return false;
                }
                l[i * d + i] = s.sqrt();
            } else {
                l[i * d + j] = s / l[j * d + j];
            }
        }
    }
    true
}

/// Solves `L y = b` in place (`b` becomes `y`), `L` lower triangular from [`cholesky`].
#[inline]
pub fn forward_solve(l: &[f64], d: usize, b: &mut [f64]) {
    for i in 0..d {
        let mut s = b[i];
        for k in 0..i {
            s -= l[i * d + k] * b[k];
        }
        b[i] = s / l[i * d + i];
    }
}

/// Solves `Lᵀ x = y` in place.
#[inline]
pub fn backward_solve(l: &[f64], d: usize, y: &mut [f64]) {
    for i in (0..d).rev() {
        let mut s = y[i];
        for k in i + 1..d {
            s -= l[k * d + i] * y[k];
        }
        y[i] = s / l[i * d + i];
    }
}

/// `ln |Σ| = 2 Σᵢ ln Lᵢᵢ`.
pub fn log_det(l: &[f64], d: usize) -> f64 {
    (0..d).map(|i| l[i * d + i].ln()).sum::<f64>() * 2.0
}

/// Solves `Σ x = b` with `Σ = L Lᵀ` (in place).
pub fn solve(l: &[f64], d: usize, b: &mut [f64]) {
    forward_solve(l, d, b);
    backward_solve(l, d, b);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn factor_reconstructs_a_known_spd_matrix() {
        let a = [4.0, 2.0, 0.4, 2.0, 5.0, 1.0, 0.4, 1.0, 3.0];
        let mut l = [0.0; 9];
        assert!(cholesky(&a, 3, &mut l));
        for i in 0..3 {
            for j in 0..3 {
                let s: f64 = (0..3).map(|k| l[i * 3 + k] * l[j * 3 + k]).sum();
                assert!((s - a[i * 3 + j]).abs() < 1e-12);
            }
        }
        let mut x = [1.0, 2.0, 3.0];
        solve(&l, 3, &mut x);
        for i in 0..3 {
            let s: f64 = (0..3).map(|k| a[i * 3 + k] * x[k]).sum();
            assert!((s - [1.0, 2.0, 3.0][i]).abs() < 1e-12);
        }
        // det = 4(15-1) - 2(6-0.4) + 0.4(2-2) = 44.8
        assert!((log_det(&l, 3) - 44.8f64.ln()).abs() < 1e-12);
    }

    #[test]
    fn indefinite_and_non_finite_matrices_are_rejected() {
        let mut l = [0.0; 4];
        assert!(!cholesky(&[1.0, 2.0, 2.0, 1.0], 2, &mut l));
        assert!(!cholesky(&[f64::NAN, 0.0, 0.0, 1.0], 2, &mut l));
        assert!(!cholesky(&[1.0, 0.0, 0.0, 0.0], 2, &mut l));
    }
}
