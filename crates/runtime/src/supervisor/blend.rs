//! Bumpless transfer: fade the outgoing controller's last command into the incoming one's.
//!
//! The incoming controller is seeded from the *measured* state, so its first setpoint differs
//! from the last one that went out by the outgoing controller's tracking error
//! `δx = x_prev − x_new(t₀)` (and `δv = v_prev − v_new(t₀)`). The blend adds that difference back
//! and lets it decay with a quintic smoothstep weight over `T`:
//!
//! ```text
//! τ = (t − t₀) / T,        w(τ) = 1 − (10τ³ − 15τ⁴ + 6τ⁵),   w(0) = 1, w(1) = 0, w' = w'' = 0 at both ends
//! x_d = x_new + w · δx
//! v_d = v_new + w · δv + (dw/dt) · δx,          |dw/dt| ≤ 1.875 / T
//! K   = w · K_prev + (1 − w) · K_new            (likewise D and F_ff)
//! ```
//!
//! so the commanded position and velocity are continuous at the switch, the added velocity is at
//! most `1.875 |δx| / T`, and after `T` the incoming controller commands alone.

use crate::profile::minimum_jerk;
use reprise_hal::{ImpedanceCommand, SlaveCommand, Vec3};

/// The transfer in progress, if any.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TransferBlend {
    from: Option<ImpedanceCommand>,
    offset: Option<(Vec3, Vec3)>,
    start_s: f64,
    duration_s: f64,
}

/// `w(τ) = 1 − s(τ)` and `dw/dτ`, for `τ` clamped to `[0, 1]`, with `s` the minimum-jerk shape
/// `10τ³ − 15τ⁴ + 6τ⁵` ([`minimum_jerk`]).
pub fn smoothstep_weight(tau: f64) -> (f64, f64) {
    let (s, ds) = minimum_jerk(tau);
    (1.0 - s, -ds)
}

impl TransferBlend {
    /// Start a transfer at `t_s` from `from` (the last command that went out; no blend when it
    /// is `Idle` or absent) over `duration_s`.
    pub fn start(&mut self, from: Option<SlaveCommand>, t_s: f64, duration_s: f64) {
        self.from = match from {
            Some(SlaveCommand::Impedance(c)) if duration_s > 0.0 => Some(c),
            _ => None,
        };
        self.offset = None;
        self.start_s = t_s;
        self.duration_s = duration_s;
    }

    /// Stop blending at once (a trip: the safe state must not be mixed with what caused it).
    pub fn cancel(&mut self) {
        self.from = None;
        self.offset = None;
    }

    /// Whether a transfer is in progress.
    pub fn active(&self) -> bool {
        self.from.is_some()
    }

    /// Blend `new` (the incoming controller's command at `t_s`).
    pub fn apply(&mut self, new: SlaveCommand, t_s: f64) -> SlaveCommand {
        let (Some(from), SlaveCommand::Impedance(n)) = (self.from, new) else {
            return new;
        };
        let tau = (t_s - self.start_s) / self.duration_s;
        // `tau` is NaN only for a NaN time: end the blend then as well.
        if tau >= 1.0 || tau.is_nan() {
            self.cancel();
            return new;
        }
        let (dx, dv) = *self.offset.get_or_insert((
            from.position_m - n.position_m,
            from.velocity_mps - n.velocity_mps,
        ));
        let (w, dw_dtau) = smoothstep_weight(tau);
        let dw_dt = dw_dtau / self.duration_s;
        let mix = |a: &Vec3, b: &Vec3| a * w + b * (1.0 - w);
        SlaveCommand::Impedance(ImpedanceCommand {
            position_m: n.position_m + dx * w,
            velocity_mps: n.velocity_mps + dv * w + dx * dw_dt,
            stiffness_n_per_m: mix(&from.stiffness_n_per_m, &n.stiffness_n_per_m),
            damping_ns_per_m: mix(&from.damping_ns_per_m, &n.damping_ns_per_m),
            feedforward_n: mix(&from.feedforward_n, &n.feedforward_n),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(p: Vec3, k: f64) -> SlaveCommand {
        SlaveCommand::Impedance(ImpedanceCommand::hold(
            p,
            Vec3::repeat(k),
            Vec3::repeat(5.0),
        ))
    }

    fn pos(c: SlaveCommand) -> Vec3 {
        match c {
            SlaveCommand::Impedance(c) => c.position_m,
            SlaveCommand::Idle => Vec3::repeat(f64::NAN),
        }
    }

    #[test]
    fn the_weight_is_one_then_zero_with_flat_ends() {
        assert_eq!(smoothstep_weight(0.0), (1.0, 0.0));
        assert_eq!(smoothstep_weight(1.0), (0.0, 0.0));
        // Peak slope of the quintic smoothstep: 30 τ²(1−τ)² at τ = 1/2 is 1.875.
        assert!((smoothstep_weight(0.5).1 + 1.875).abs() < 1e-12);
    }

    #[test]
    fn the_first_blended_command_is_the_last_one_and_the_blend_ends_on_the_new_one() {
        let mut b = TransferBlend::default();
        let prev = Vec3::new(0.0, 0.004, 0.0);
        b.start(Some(at(prev, 300.0)), 1.0, 0.1);
        assert_eq!(pos(b.apply(at(Vec3::zeros(), 800.0), 1.0)), prev);
        let mid = pos(b.apply(at(Vec3::zeros(), 800.0), 1.05));
        assert!((mid.y - 0.002).abs() < 1e-12);
        assert_eq!(pos(b.apply(at(Vec3::zeros(), 800.0), 1.1)), Vec3::zeros());
        assert!(!b.active());
    }
}
