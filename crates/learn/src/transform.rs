//! The transformation system: one critically damped spring per DOF, driven by the forcing term
//! (paper III-A):
//!
//! ```text
//! dv/dt = τ α_x (β_x (g − x) − v) + τ a F(s)
//! dx/dt = τ v
//! ```
//!
//! In terms of the physical velocity `ẋ = τ v` the acceleration is
//! `ẍ = τ² (α_x (β_x (g − x) − ẋ/τ) + a F(s))`. `g` is the goal (discrete) or the anchor, the
//! mean position (rhythmic); `a` the amplitude term.

use serde::{Deserialize, Serialize};

/// Gains of the spring-damper, shared by every DOF.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Gains {
    /// `α_x`, per unit of DMP time.
    pub alpha_x: f64,
    /// `β_x`; critically damped when `β_x = α_x / 4`.
    pub beta_x: f64,
}

impl Gains {
    /// Critically damped gains `β_x = α_x/4`.
    pub fn critically_damped(alpha_x: f64) -> Self {
        Self {
            alpha_x,
            beta_x: alpha_x / 4.0,
        }
    }
}

impl Default for Gains {
    /// `α_x = 100`, `β_x = 25` per unit of DMP time (one reference period): a spring time
    /// constant of 1/50 of the period, faster than a peg insertion (docs/method.md).
    fn default() -> Self {
        Self::critically_damped(100.0)
    }
}

/// Physical acceleration `ẍ = τ² (α_x (β_x (g − x) − ẋ/τ) + a F)` of one DOF.
#[inline]
pub fn acceleration(
    gains: Gains,
    tau: f64,
    goal: f64,
    amplitude: f64,
    x: f64,
    xdot: f64,
    f: f64,
) -> f64 {
    tau * tau * (gains.alpha_x * (gains.beta_x * (goal - x) - xdot / tau) + amplitude * f)
}

/// Forcing-term target from a demonstrated sample (paper III-B, the DMP equation rearranged):
/// `F = v̇/(τ a) − α_x (β_x (g − x) − v)/a` with `v = ẋ/τ`, `v̇ = ẍ/τ`.
#[inline]
pub fn forcing_target(
    gains: Gains,
    tau: f64,
    goal: f64,
    amplitude: f64,
    x: f64,
    xdot: f64,
    xddot: f64,
) -> f64 {
    let v = xdot / tau;
    let vdot = xddot / tau;
    vdot / (tau * amplitude) - gains.alpha_x * (gains.beta_x * (goal - x) - v) / amplitude
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn forcing_target_inverts_acceleration() {
        let g = Gains::default();
        let (tau, goal, a) = (0.2, 0.3, 1.7);
        let (x, xd, f) = (0.1, -0.05, 12.0);
        let xdd = acceleration(g, tau, goal, a, x, xd, f);
        assert!((forcing_target(g, tau, goal, a, x, xd, xdd) - f).abs() < 1e-10);
    }
}
