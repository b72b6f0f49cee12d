//! A smooth approach to a rest point: the quintic that leaves the current state `(p₀, v₀)` with
//! zero acceleration and arrives at `p₁` at rest after `T`.
//!
//! Per axis, with `Δ = p₁ − p₀` (the general quintic with `a₀ = a₁ = v₁ = 0`):
//!
//! ```text
//! p(t) = p₀ + v₀ t + c₃ t³ + c₄ t⁴ + c₅ t⁵
//! c₃ = (20 Δ − 12 v₀ T) / (2 T³),  c₄ = (−30 Δ + 16 v₀ T) / (2 T⁴),  c₅ = (12 Δ − 6 v₀ T) / (2 T⁵)
//! ```
//!
//! From rest its peak speed is `1.875 |Δ| / T`, so `T = max(T_min, 1.875 |Δ| / v_max)` keeps the
//! approach below `v_max`.

use reprise_hal::Vec3;

/// The approach trajectory.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Approach {
    p0: Vec3,
    v0: Vec3,
    c3: Vec3,
    c4: Vec3,
    c5: Vec3,
    duration_s: f64,
    target_m: Vec3,
}

impl Approach {
    /// From `(p0, v0)` to `target_m` at rest, lasting `max(min_duration_s, 1.875 |Δ| / max_speed_mps)`.
    pub fn new(
        p0: Vec3,
        v0: Vec3,
        target_m: Vec3,
        min_duration_s: f64,
        max_speed_mps: f64,
    ) -> Self {
        let d = target_m - p0;
        let by_speed = if max_speed_mps > 0.0 {
            1.875 * d.norm() / max_speed_mps
        } else {
            0.0
        };
        let t = min_duration_s.max(by_speed).max(1e-3);
        Self {
            p0,
            v0,
            c3: (d * 20.0 - v0 * (12.0 * t)) / (2.0 * t.powi(3)),
            c4: (d * -30.0 + v0 * (16.0 * t)) / (2.0 * t.powi(4)),
            c5: (d * 12.0 - v0 * (6.0 * t)) / (2.0 * t.powi(5)),
            duration_s: t,
            target_m,
        }
    }

    /// How long the approach lasts, s.
    pub fn duration_s(&self) -> f64 {
        self.duration_s
    }

    /// Position, velocity and acceleration `t_s` after the start (the target at rest after the end).
    pub fn at(&self, t_s: f64) -> (Vec3, Vec3, Vec3) {
        if t_s >= self.duration_s {
            return (self.target_m, Vec3::zeros(), Vec3::zeros());
        }
        let t = t_s.max(0.0);
        let p =
            self.p0 + self.v0 * t + self.c3 * t.powi(3) + self.c4 * t.powi(4) + self.c5 * t.powi(5);
        let v = self.v0
            + self.c3 * (3.0 * t * t)
            + self.c4 * (4.0 * t.powi(3))
            + self.c5 * (5.0 * t.powi(4));
        let a = self.c3 * (6.0 * t) + self.c4 * (12.0 * t * t) + self.c5 * (20.0 * t.powi(3));
        (p, v, a)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_approach_matches_both_end_states() {
        let p0 = Vec3::new(0.01, 0.02, -0.01);
        let v0 = Vec3::new(0.05, 0.0, -0.02);
        let target = Vec3::new(0.0, -0.01, 0.03);
        let a = Approach::new(p0, v0, target, 1.0, 0.05);
        let (p, v, acc) = a.at(0.0);
        assert!((p - p0).norm() < 1e-15 && (v - v0).norm() < 1e-15 && acc.norm() < 1e-15);
        let t = a.duration_s() - 1e-9;
        let (p, v, _) = a.at(t);
        assert!((p - target).norm() < 1e-9, "{:?}", p - target);
        assert!(v.norm() < 1e-6);
    }

    #[test]
    fn from_rest_the_peak_speed_stays_below_the_limit() {
        let a = Approach::new(
            Vec3::zeros(),
            Vec3::zeros(),
            Vec3::new(0.1, 0.0, 0.0),
            0.1,
            0.05,
        );
        let peak = (0..=1000)
            .map(|i| a.at(a.duration_s() * f64::from(i) / 1000.0).1.norm())
            .fold(0.0, f64::max);
        assert!(peak <= 0.05 * (1.0 + 1e-9), "{peak}");
    }
}
