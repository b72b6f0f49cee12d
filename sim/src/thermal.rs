//! The continuous-force budget of a haptic device (the thermal limit of its motors).
//!
//! Motor heating follows the square of the current, so the budget is an I²t model with first-order
//! forgetting: the device tracks the mean square force over a time constant `τ`,
//!
//! ```text
//! e[k+1] = e[k] + (dt/τ) (|F[k]|² − e[k])
//! ```
//!
//! and keeps `e ≤ F_cont²` at all times by limiting each force to
//!
//! ```text
//! |F[k]| ≤ min(F_peak, √(e[k] + (F_cont² − e[k]) τ/dt))
//! ```
//!
//! A cold device renders the peak force for `t* = −τ ln(1 − F_cont²/F_peak²)` and then settles to the
//! continuous force for as long as the demand lasts.

/// I²t budget (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThermalBudget {
    peak_n: f64,
    continuous_n: f64,
    tau_s: f64,
    mean_square_n2: f64,
}

impl ThermalBudget {
    /// A cold budget for `peak_n`, `continuous_n` over the time constant `tau_s`.
    pub fn new(peak_n: f64, continuous_n: f64, tau_s: f64) -> Self {
        Self {
            peak_n,
            continuous_n: continuous_n.min(peak_n),
            tau_s: tau_s.max(1e-6),
            mean_square_n2: 0.0,
        }
    }

    /// The largest force norm allowed for the next `dt_s`, N.
    pub fn allowed_n(&self, dt_s: f64) -> f64 {
        let c2 = self.continuous_n * self.continuous_n;
        let room = self.mean_square_n2 + (c2 - self.mean_square_n2) * self.tau_s / dt_s.max(1e-12);
        room.max(0.0).sqrt().min(self.peak_n)
    }

    /// Account for a force of norm `force_n` applied over `dt_s`.
    pub fn record(&mut self, force_n: f64, dt_s: f64) {
        let a = (dt_s / self.tau_s).min(1.0);
        self.mean_square_n2 += a * (force_n * force_n - self.mean_square_n2);
    }

    /// The tracked mean square force `e`, N².
    pub fn mean_square_n2(&self) -> f64 {
        self.mean_square_n2
    }

    /// Cool down completely.
    pub fn reset(&mut self) {
        self.mean_square_n2 = 0.0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn peak_lasts_the_closed_form_time_then_the_force_settles_to_continuous() {
        let (peak, cont, tau, dt) = (8.5, 1.4, 2.0, 1e-3);
        let mut b = ThermalBudget::new(peak, cont, tau);
        let t_star = -tau * (1.0 - cont * cont / (peak * peak)).ln();
        let mut peak_until = 0.0;
        for k in 0..20_000 {
            let f = b.allowed_n(dt);
            if f >= peak - 1e-9 {
                peak_until = (k + 1) as f64 * dt;
            }
            b.record(f, dt);
            assert!(b.mean_square_n2() <= cont * cont * (1.0 + 1e-12));
        }
        // the discrete filter approaches the closed form to O(dt/τ)
        assert!(
            (peak_until - t_star).abs() < 0.01 * t_star + 2.0 * dt,
            "{peak_until} vs {t_star}"
        );
        assert!((b.allowed_n(dt) - cont).abs() < 1e-6);
    }

    #[test]
    fn small_forces_are_never_limited() {
        let mut b = ThermalBudget::new(3.3, 0.88, 1.0);
        for _ in 0..100_000 {
            assert!(b.allowed_n(1e-3) >= 0.8);
            b.record(0.8, 1e-3);
        }
    }
}
