//! Thermal budget of a force-rendering device: the peak force for a short time, the continuous
//! force for ever.
//!
//! An I²t model, the usual one for DC motor windings: the winding heats with the square of the
//! current (∝ force) and cools at the rate the continuous rating allows,
//!
//! ```text
//! dH/dt = |F|² − F_c²,   0 ≤ H ≤ H_max,   H_max = (F_p² − F_c²) · t_p
//! F_lim(H) = F_c + (F_p − F_c) · (1 − H / H_max)
//! ```
//!
//! where `F_p` is the peak force, `F_c` the continuous force and `t_p` how long the device may
//! render its peak from cold. A cold device renders up to `F_p`; under a sustained demand the
//! limit derates smoothly to `F_c`, where heating and cooling balance (`dH/dt = 0`), and it
//! recovers at the rate `F_c² − |F|²` when the demand drops.
//!
//! The limit ramps: it never steps from the peak to the continuous force in one period. This is
//! the one thermal model of Reprise: the OpenHaptics backend's servo callback, the simulated
//! devices, the network server's envelope and the runtime's safety layer all use it, so a
//! simulated run derates exactly as the hardware backend does. A device that reports its own
//! motor temperature (OpenHaptics' `HD_MOTOR_TEMPERATURE`, 0 ambient to 1 overheated) sets a
//! floor under the model's heat with [`ThermalBudget::warm_to`], and a budget carried over from
//! a previous session keeps its heat ([`ThermalBudget::heat_n2s`], [`ThermalBudget::set_heat_n2s`]).

use crate::types::Vec3;

/// The thermal state and the force limit it allows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThermalBudget {
    peak_n: f64,
    continuous_n: f64,
    capacity_n2s: f64,
    heat_n2s: f64,
}

impl ThermalBudget {
    /// A cold budget for a device with peak force `peak_n`, continuous force `continuous_n`
    /// (clamped to at most the peak) that may render its peak for `peak_time_s` from cold.
    pub fn new(peak_n: f64, continuous_n: f64, peak_time_s: f64) -> Self {
        let peak_n = peak_n.max(0.0);
        let continuous_n = continuous_n.clamp(0.0, peak_n);
        Self {
            peak_n,
            continuous_n,
            capacity_n2s: (peak_n * peak_n - continuous_n * continuous_n) * peak_time_s.max(0.0),
            heat_n2s: 0.0,
        }
    }

    /// The force limit now, N: `F_lim(H)`.
    pub fn limit_n(&self) -> f64 {
        if self.capacity_n2s <= 0.0 {
            return self.continuous_n;
        }
        let used = (self.heat_n2s / self.capacity_n2s).clamp(0.0, 1.0);
        self.continuous_n + (self.peak_n - self.continuous_n) * (1.0 - used)
    }

    /// Fraction of the budget used, 0 (cold) to 1 (derated to the continuous force).
    pub fn used_fraction(&self) -> f64 {
        if self.capacity_n2s <= 0.0 {
            1.0
        } else {
            (self.heat_n2s / self.capacity_n2s).clamp(0.0, 1.0)
        }
    }

    /// The heat `H`, N²·s.
    pub fn heat_n2s(&self) -> f64 {
        self.heat_n2s
    }

    /// `H_max`, N²·s.
    pub fn capacity_n2s(&self) -> f64 {
        self.capacity_n2s
    }

    /// Set the heat (clamped to `[0, H_max]`; a non-finite value is taken as fully warm).
    pub fn set_heat_n2s(&mut self, heat_n2s: f64) {
        let cap = self.capacity_n2s.max(0.0);
        self.heat_n2s = if heat_n2s.is_finite() {
            heat_n2s.clamp(0.0, cap)
        } else {
            cap
        };
    }

    /// Raise the heat to at least `fraction` of the budget (a measured temperature, 0 ambient to 1
    /// derated to the continuous force); never lowers it.
    pub fn warm_to(&mut self, fraction: f64) {
        let f = if fraction.is_finite() {
            fraction.clamp(0.0, 1.0)
        } else {
            1.0
        };
        self.heat_n2s = self.heat_n2s.max(f * self.capacity_n2s.max(0.0));
    }

    /// The peak force, N.
    pub fn peak_n(&self) -> f64 {
        self.peak_n
    }

    /// The continuous force, N.
    pub fn continuous_n(&self) -> f64 {
        self.continuous_n
    }

    /// Account for rendering a force of magnitude `force_n` for `dt_s` (the slave's force is
    /// limited elsewhere, through its gains, against [`Self::limit_n`]).
    pub fn heat(&mut self, force_n: f64, dt_s: f64) {
        let dh = (force_n * force_n - self.continuous_n * self.continuous_n) * dt_s.max(0.0);
        self.heat_n2s = (self.heat_n2s + dh).clamp(0.0, self.capacity_n2s.max(0.0));
    }

    /// Limit `force_n` to the current limit (direction kept), account for rendering it for
    /// `dt_s`, and return it with whether it was clamped.
    pub fn apply(&mut self, force_n: Vec3, dt_s: f64) -> (Vec3, bool) {
        let lim = self.limit_n();
        let norm = force_n.norm();
        let (out, clamped) = if norm > lim && norm > 0.0 {
            (force_n * (lim / norm), true)
        } else {
            (force_n, false)
        };
        self.heat(out.norm(), dt_s);
        (out, clamped)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cold_device_renders_its_peak_force() {
        let mut b = ThermalBudget::new(3.3, 0.88, 2.0);
        let (f, clamped) = b.apply(Vec3::new(3.3, 0.0, 0.0), 1e-3);
        assert!(!clamped);
        assert!((f.norm() - 3.3).abs() < 1e-12);
    }

    #[test]
    fn a_sustained_demand_derates_to_the_continuous_force_where_heating_balances_cooling() {
        let mut b = ThermalBudget::new(3.3, 0.88, 2.0);
        let mut f = Vec3::zeros();
        for _ in 0..200_000 {
            f = b.apply(Vec3::new(0.0, 5.0, 0.0), 1e-3).0;
        }
        // Fixed point of dH/dt = |F|² − F_c² with |F| = F_lim(H): F_lim = F_c.
        assert!((f.norm() - 0.88).abs() < 1e-2, "{}", f.norm());
        assert!(b.used_fraction() > 0.99);
    }

    #[test]
    fn the_limit_ramps_from_peak_to_continuous_without_a_step() {
        // The old limiter jumped 8.5 N → 1.4 N in one period; this one moves by at most
        // (F_p − F_c) · (F_p² − F_c²) dt / H_max per period under a peak demand.
        let (p, c, t) = (8.5, 1.4, 2.0);
        let mut b = ThermalBudget::new(p, c, t);
        let mut prev = b.limit_n();
        let bound = (p - c) * (p * p - c * c) * 1e-3 / b.capacity_n2s();
        for _ in 0..10_000 {
            b.apply(Vec3::new(0.0, 0.0, 20.0), 1e-3);
            let now = b.limit_n();
            assert!(prev - now <= bound * (1.0 + 1e-9), "{prev} -> {now}");
            prev = now;
        }
    }

    #[test]
    fn a_reported_temperature_is_a_floor_and_carried_heat_is_kept() {
        let mut b = ThermalBudget::new(3.3, 0.88, 2.0);
        b.warm_to(0.5);
        assert!((b.used_fraction() - 0.5).abs() < 1e-12);
        b.warm_to(0.2);
        assert!(
            (b.used_fraction() - 0.5).abs() < 1e-12,
            "a floor never cools"
        );
        let mut c = ThermalBudget::new(3.3, 0.88, 2.0);
        c.set_heat_n2s(b.heat_n2s());
        assert_eq!(c.limit_n(), b.limit_n());
        c.set_heat_n2s(f64::NAN);
        assert_eq!(c.limit_n(), 0.88);
    }

    #[test]
    fn the_budget_recovers_when_the_demand_stops() {
        let mut b = ThermalBudget::new(3.3, 0.88, 2.0);
        for _ in 0..10_000 {
            b.apply(Vec3::new(5.0, 0.0, 0.0), 1e-3);
        }
        let hot = b.limit_n();
        for _ in 0..40_000 {
            b.apply(Vec3::zeros(), 1e-3);
        }
        assert!(b.limit_n() > hot);
        assert!((b.limit_n() - 3.3).abs() < 1e-9);
    }
}
