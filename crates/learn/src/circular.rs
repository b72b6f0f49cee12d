//! Circular statistics for the rhythmic phase, which lives on `[0, 2π)`.
//!
//! The paper (section III-C) maps a phase into `[μ - π, μ + π)` before evaluating a Gaussian of
//! mean `μ`, and averages phases through their cosines and sines. These helpers are those two
//! operations and the ones built on them.

use std::f64::consts::{PI, TAU};

/// Wraps an angle into `[0, 2π)`.
#[inline]
pub fn wrap_2pi(a: f64) -> f64 {
    let r = a.rem_euclid(TAU);
    // rem_euclid can return TAU itself for tiny negative inputs (rounding).
    if r >= TAU {
        0.0
    } else {
        r
    }
}

/// Wraps an angle difference into `[-π, π)`: the shortest signed arc from `b` to `a` when called
/// with `a - b`.
#[inline]
pub fn wrap_pi(d: f64) -> f64 {
    // Fast path for the common case of a difference of two wrapped angles.
    if (-PI..PI).contains(&d) {
        return d;
    }
    if (PI..PI + TAU).contains(&d) {
        let r = d - TAU;
        return if r >= PI { r - TAU } else { r };
    }
    if (-PI - TAU..-PI).contains(&d) {
        let r = d + TAU;
        return if r >= PI { r - TAU } else { r };
    }
    let r = (d + PI).rem_euclid(TAU) - PI;
    if r >= PI {
        r - TAU
    } else {
        r
    }
}

/// Weighted circular mean `atan2(Σ wᵢ sin aᵢ, Σ wᵢ cos aᵢ)` wrapped to `[0, 2π)` (paper III-C,
/// the `c̄x`/`s̄x` averages). Returns `None` when the resultant vanishes (no preferred direction)
/// or there is no weight.
pub fn circular_mean(angles: impl IntoIterator<Item = (f64, f64)>) -> Option<f64> {
    let (mut s, mut c, mut w) = (0.0, 0.0, 0.0);
    for (a, wi) in angles {
        s += wi * a.sin();
        c += wi * a.cos();
        w += wi;
    }
    if w <= 0.0 || !(s.is_finite() && c.is_finite()) {
        return None;
    }
    let r = (s * s + c * c).sqrt() / w;
    if r < 1e-12 {
        return None;
    }
    Some(wrap_2pi(s.atan2(c)))
}

/// Unwraps a sequence of angles in place so that consecutive differences lie in `[-π, π)`:
/// `uᵢ = uᵢ₋₁ + wrap_pi(aᵢ - aᵢ₋₁)`.
pub fn unwrap_in_place(a: &mut [f64]) {
    let mut prev_raw = match a.first() {
        Some(&v) => v,
        None => return,
    };
    let mut acc = prev_raw;
    for v in a.iter_mut().skip(1) {
        let raw = *v;
        acc += wrap_pi(raw - prev_raw);
        prev_raw = raw;
        *v = acc;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_pi_takes_the_short_way_across_the_seam() {
        assert!((wrap_pi(0.1 - (TAU - 0.1)) - 0.2).abs() < 1e-12);
        assert!((wrap_pi((TAU - 0.1) - 0.1) + 0.2).abs() < 1e-12);
        assert!(
            (wrap_pi(PI) + PI).abs() < 1e-12,
            "π maps to -π (half-open interval)"
        );
        assert!(wrap_2pi(-1e-18) < TAU);
        assert!((wrap_2pi(-0.5) - (TAU - 0.5)).abs() < 1e-12);
    }

    #[test]
    fn circular_mean_of_angles_straddling_zero_is_near_zero_not_pi() {
        // 0.2 and 2π-0.2: the plain average is π, the circular one 0.
        let m = circular_mean([(0.2, 1.0), (TAU - 0.2, 1.0)]).unwrap();
        assert!(wrap_pi(m).abs() < 1e-12, "mean {m}");
        // Weighted: 3 parts at 0.3, 1 part at -0.1 → atan2 of the weighted resultant.
        let m = circular_mean([(0.3, 3.0), (TAU - 0.1, 1.0)]).unwrap();
        let expect = (3.0 * 0.3f64.sin() - 0.1f64.sin()).atan2(3.0 * 0.3f64.cos() + 0.1f64.cos());
        assert!((wrap_pi(m) - expect).abs() < 1e-12);
    }

    #[test]
    fn circular_mean_of_opposite_angles_is_undefined() {
        assert!(circular_mean([(0.0, 1.0), (PI, 1.0)]).is_none());
        assert!(circular_mean(std::iter::empty()).is_none());
    }

    #[test]
    fn unwrap_removes_the_jumps_at_the_seam() {
        let mut a = [6.0, 6.2, 0.1, 0.3, 6.25];
        unwrap_in_place(&mut a);
        assert!((a[2] - (0.1 + TAU)).abs() < 1e-12);
        assert!(
            (a[4] - 6.25).abs() < 1e-12,
            "went back across the seam: {a:?}"
        );
    }
}
