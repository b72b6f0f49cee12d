//! Sensing: encoder quantisation and the velocity estimate a device computes from it.
//!
//! An encoder reports `round(q / Δ) · Δ` for a count size `Δ`. A device estimates velocity by
//! differencing successive quantised readings over the servo period `T` and smoothing with a
//! first-order low-pass filter of cutoff `f_c`:
//!
//! ```text
//! v_raw[k] = (x[k] − x[k−1]) / T
//! v[k]     = v[k−1] + α (v_raw[k] − v[k−1]),    α = 1 − exp(−2π f_c T)
//! ```

use reprise_hal::Vec3;

/// `round(x / step) · step`; `step ≤ 0` turns quantisation off.
pub fn quantise(x: f64, step: f64) -> f64 {
    if step > 0.0 {
        (x / step).round() * step
    } else {
        x
    }
}

/// Quantise every component of `v` to `step`.
pub fn quantise_vec(v: &Vec3, step: f64) -> Vec3 {
    v.map(|x| quantise(x, step))
}

/// Filtered finite-difference velocity estimate (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VelocityFilter {
    alpha: f64,
    period_s: f64,
    last: Option<Vec3>,
    velocity: Vec3,
}

impl VelocityFilter {
    /// A filter for samples every `period_s` with cutoff `cutoff_hz` (≥ the Nyquist rate means
    /// no smoothing).
    pub fn new(period_s: f64, cutoff_hz: f64) -> Self {
        let alpha =
            (1.0 - (-2.0 * std::f64::consts::PI * cutoff_hz * period_s).exp()).clamp(0.0, 1.0);
        Self {
            alpha,
            period_s,
            last: None,
            velocity: Vec3::zeros(),
        }
    }

    /// Feed the next sample; returns the velocity estimate.
    pub fn update(&mut self, x: &Vec3) -> Vec3 {
        if let Some(last) = self.last {
            let raw = (x - last) / self.period_s;
            self.velocity += self.alpha * (raw - self.velocity);
        }
        self.last = Some(*x);
        self.velocity
    }

    /// Forget the history (after a jump, e.g. recalibration).
    pub fn reset(&mut self) {
        self.last = None;
        self.velocity = Vec3::zeros();
    }

    /// The current estimate.
    pub fn velocity(&self) -> Vec3 {
        self.velocity
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantisation_error_is_at_most_half_a_count() {
        for i in 0..1000 {
            let x = (i as f64) * 1.234_567e-5 - 0.006;
            assert!((quantise(x, 3e-5) - x).abs() <= 1.5e-5 + 1e-18);
        }
        assert_eq!(quantise(0.123, 0.0), 0.123);
    }

    #[test]
    fn velocity_filter_converges_to_a_constant_ramp_rate() {
        let mut f = VelocityFilter::new(1e-3, 100.0);
        let v = Vec3::new(0.1, -0.2, 0.05);
        let mut est = Vec3::zeros();
        for k in 0..200 {
            est = f.update(&(v * (k as f64) * 1e-3));
        }
        assert!((est - v).norm() < 1e-9);
    }
}
