//! An analytic rhythmic primitive: a DMP whose forcing term is known in closed form.
//!
//! The reference cycle is a circle of radius `r` about `c` in the plane spanned by the unit
//! vectors `e₁`, `e₂`, traversed at angular rate `ω = 2π / T`:
//!
//! ```text
//! y(φ) = c + r (cos φ e₁ + sin φ e₂),   ẏ = ω r (−sin φ e₁ + cos φ e₂),   ÿ = −ω² (y − c)
//! ```
//!
//! The state `(x, v)` follows it through a critically damped transformation system with the
//! reference acceleration as forcing term (the DMP form of docs/method.md, "Reproduction", with `F = ÿ`):
//!
//! ```text
//! a = ÿ(φ) + α (β (y(φ) − x) + (ẏ(φ) − v)),    β = α / 4,    φ̇ = ω
//! ```
//!
//! so it converges to the cycle from any start without a jump. The start phase is the one of
//! least `|a|` at the measured state with `v` the measured velocity (docs/method.md, "Reproduction"),
//! searched over a fixed grid. Used to test the executor and the supervisor without a learned
//! skill.

use super::primitive::{Primitive, PrimitiveSample};
use reprise_hal::Vec3;
use std::f64::consts::TAU;

/// Phases searched for the start phase.
const START_GRID: usize = 360;

/// The circle primitive.
#[derive(Debug, Clone, PartialEq)]
pub struct Circle {
    centre_m: Vec3,
    radius_m: f64,
    e1: Vec3,
    e2: Vec3,
    omega_radps: f64,
    alpha: f64,
    phase_rad: f64,
    travelled_rad: f64,
    x: Vec3,
    v: Vec3,
}

impl Circle {
    /// A circle of `radius_m` about `centre_m` in the horizontal (x–z) plane, period `period_s`.
    pub fn horizontal(centre_m: Vec3, radius_m: f64, period_s: f64) -> Self {
        Self {
            centre_m,
            radius_m,
            e1: Vec3::x(),
            e2: -Vec3::z(),
            omega_radps: TAU / period_s.max(1e-6),
            alpha: 25.0,
            phase_rad: 0.0,
            travelled_rad: 0.0,
            x: centre_m,
            v: Vec3::zeros(),
        }
    }

    /// `(y, ẏ, ÿ)` at phase `phi`.
    pub fn reference(&self, phi: f64) -> (Vec3, Vec3, Vec3) {
        let (s, c) = phi.sin_cos();
        let rel = (self.e1 * c + self.e2 * s) * self.radius_m;
        let vel = (self.e1 * -s + self.e2 * c) * (self.radius_m * self.omega_radps);
        (
            self.centre_m + rel,
            vel,
            rel * -(self.omega_radps * self.omega_radps),
        )
    }

    fn acceleration(&self, phi: f64, x: &Vec3, v: &Vec3) -> Vec3 {
        let (y, yd, ydd) = self.reference(phi);
        ydd + ((y - x) * (self.alpha / 4.0) + (yd - v)) * self.alpha
    }
}

impl Primitive for Circle {
    fn reset(&mut self, position_m: &Vec3, velocity_mps: &Vec3) -> f64 {
        self.x = *position_m;
        self.v = *velocity_mps;
        let mut best = (f64::INFINITY, 0.0);
        for i in 0..START_GRID {
            let phi = TAU * i as f64 / START_GRID as f64;
            let a = self.acceleration(phi, position_m, velocity_mps);
            let cost = a.x.abs() + a.y.abs() + a.z.abs();
            if cost < best.0 {
                best = (cost, phi);
            }
        }
        self.phase_rad = best.1;
        self.travelled_rad = 0.0;
        self.phase_rad
    }

    fn step(&mut self, dt_s: f64) -> PrimitiveSample {
        // Semi-implicit Euler: v then x with the new v.
        let a = self.acceleration(self.phase_rad, &self.x, &self.v);
        self.v += a * dt_s;
        self.x += self.v * dt_s;
        let dphi = self.omega_radps * dt_s;
        self.phase_rad = (self.phase_rad + dphi) % TAU;
        self.travelled_rad += dphi;
        PrimitiveSample {
            position_m: self.x,
            velocity_mps: self.v,
            acceleration_mps2: a,
        }
    }

    fn cycles_completed(&self) -> f64 {
        self.travelled_rad / TAU
    }

    fn phase(&self) -> f64 {
        self.phase_rad
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn starting_on_the_cycle_infers_the_phase_of_that_point_and_stays_on_it() {
        let mut c = Circle::horizontal(Vec3::new(0.0, -0.03, 0.0), 0.04, 2.0);
        let phi0 = 1.0;
        let (y, yd, _) = c.reference(phi0);
        let phi = c.reset(&y, &yd);
        // Least |a| is not exactly the true phase: the centripetal term ÿ(φ) varies with φ too,
        // so the minimum sits a little off; within a few grid steps (0.0175 rad each).
        assert!((phi - phi0).abs() < 0.05, "{phi}");
        let mut worst: f64 = 0.0;
        for _ in 0..2000 {
            let s = c.step(1e-3);
            worst = worst.max(((s.position_m - c.centre_m).norm() - 0.04).abs());
        }
        // On the cycle from the start: only the phase-grid error and the integrator's drift.
        assert!(worst < 2e-3, "{worst}");
        assert!((c.cycles_completed() - 1.0).abs() < 1e-9);
    }
}
