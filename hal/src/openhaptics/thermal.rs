//! Force limits: the peak the device reports, and its continuous limit enforced as a thermal
//! budget.
//!
//! Motor heating grows with the square of the current, i.e. of the force. The budget integrates
//! the excess over the continuous limit `F_c`,
//!
//! ```text
//! E(t + dt) = clamp( E(t) + (|F|² − F_c²) · dt,  0,  E_max ),     E_max = (F_p² − F_c²) · T_p
//! ```
//!
//! and allows up to the peak `F_p` while `E < E_max`, only `F_c` once the budget is spent. From
//! cold, a force `F` above `F_c` can be held for `E_max / (F² − F_c²)` seconds (`T_p` at the
//! peak); below `F_c` the budget refills at the rate `F_c² − F²`.

/// The limits and the budget of one device.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThermalBudget {
    /// Peak force, N.
    pub peak_n: f64,
    /// Continuous force, N.
    pub continuous_n: f64,
    /// `E_max`, N²·s.
    pub capacity_n2s: f64,
}

/// What the limiter did to one force request.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limited {
    /// Scale applied to the requested force (1 when untouched).
    pub scale: f64,
    /// Whether the force was reduced.
    pub saturated: bool,
    /// The budget after this period, N²·s.
    pub energy_n2s: f64,
}

impl ThermalBudget {
    /// A budget that allows the peak for `peak_duration_s` from cold.
    pub fn new(peak_n: f64, continuous_n: f64, peak_duration_s: f64) -> Self {
        let continuous_n = continuous_n.min(peak_n);
        Self {
            peak_n,
            continuous_n,
            capacity_n2s: (peak_n * peak_n - continuous_n * continuous_n).max(0.0)
                * peak_duration_s.max(0.0),
        }
    }

    /// The force norm allowed with `energy_n2s` spent.
    pub fn allowed_n(&self, energy_n2s: f64) -> f64 {
        if energy_n2s >= self.capacity_n2s {
            self.continuous_n
        } else {
            self.peak_n
        }
    }

    /// Limit a request of norm `requested_n` held for `dt_s` with `energy_n2s` spent.
    pub fn limit(&self, requested_n: f64, energy_n2s: f64, dt_s: f64) -> Limited {
        let allowed = self.allowed_n(energy_n2s);
        let (applied, scale, saturated) = if requested_n.is_finite() && requested_n <= allowed {
            (requested_n, 1.0, false)
        } else if requested_n.is_finite() && requested_n > 0.0 {
            (allowed, allowed / requested_n, true)
        } else {
            (0.0, 0.0, true)
        };
        let c2 = self.continuous_n * self.continuous_n;
        let e =
            (energy_n2s + (applied * applied - c2) * dt_s.max(0.0)).clamp(0.0, self.capacity_n2s);
        Limited {
            scale,
            saturated,
            energy_n2s: e,
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    /// Hold `f` from cold at 1 kHz; how long until the limiter cuts to the continuous force.
    fn time_to_cut(b: &ThermalBudget, f: f64) -> f64 {
        let (dt, mut e, mut t) = (1e-3, 0.0, 0.0);
        loop {
            let l = b.limit(f, e, dt);
            if l.saturated && (f * l.scale - b.continuous_n).abs() < 1e-12 {
                return t;
            }
            e = l.energy_n2s;
            t += dt;
            assert!(t < 100.0);
        }
    }

    #[test]
    fn the_peak_is_held_for_the_configured_time_then_cut_to_continuous() {
        let b = ThermalBudget::new(3.3, 0.88, 2.0);
        let t = time_to_cut(&b, 3.3);
        assert!((t - 2.0).abs() <= 2e-3, "{t}");
    }

    #[test]
    fn a_force_between_continuous_and_peak_lasts_capacity_over_excess_power() {
        let b = ThermalBudget::new(8.5, 1.4, 1.0);
        let f = 4.0;
        let expected = b.capacity_n2s / (f * f - 1.4 * 1.4);
        let t = time_to_cut(&b, f);
        assert!((t - expected).abs() <= 2e-3, "{t} vs {expected}");
    }

    #[test]
    fn forces_at_or_below_continuous_never_saturate_and_cool_the_budget() {
        let b = ThermalBudget::new(3.3, 0.88, 2.0);
        let mut e = b.capacity_n2s;
        for _ in 0..10_000 {
            let l = b.limit(0.88, e, 1e-3);
            assert!(!l.saturated);
            e = l.energy_n2s;
        }
        assert_eq!(
            e, b.capacity_n2s,
            "at exactly F_c the budget neither fills nor empties"
        );
        let l = b.limit(0.0, e, 1.0);
        assert!((l.energy_n2s - (b.capacity_n2s - 0.88 * 0.88)).abs() < 1e-12);
    }

    #[test]
    fn above_peak_requests_are_scaled_to_the_peak_and_non_finite_to_zero() {
        let b = ThermalBudget::new(3.3, 0.88, 2.0);
        let l = b.limit(6.6, 0.0, 1e-3);
        assert!(l.saturated && (l.scale - 0.5).abs() < 1e-15);
        let l = b.limit(f64::NAN, 0.0, 1e-3);
        assert!(l.saturated && l.scale == 0.0);
    }
}
