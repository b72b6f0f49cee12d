//! The nominal peg-in-hole cycle and its phase.
//!
//! One cycle visits the four holes counter-clockwise (`world.rs`), starting above hole 0 by
//! convention. The phase `φ ∈ [0, 2π)` is split into four equal quarters, quarter `k` belonging to
//! hole `k`; within a quarter, `u = 4φ/2π − k ∈ [0, 1)` runs through
//!
//! | `u` from | to | segment |
//! |---|---|---|
//! | 0 | `d` | descend from the hover height into hole `k` to the insertion depth |
//! | `d` | `d + w` | dwell at the insertion depth |
//! | `d + w` | `2d + w` | ascend back to the hover height |
//! | `2d + w` | 1 | traverse, arcing up by `lift`, to above hole `k + 1` |
//!
//! with defaults `d = 0.22`, `w = 0.06`, hover 20 mm above the plate top, insertion depth 18 mm
//! below it, lift 5 mm. Every segment follows the minimum-jerk profile
//! `s(τ) = 10τ³ − 15τ⁴ + 6τ⁵`, so the nominal trajectory is smooth and at rest above each hole.
//! At the nominal speed the phase advances uniformly in time (`φ = 2π t / T`).

use crate::world::WorldConfig;
use reprise_hal::Vec3;
use serde::{Deserialize, Serialize};
use std::f64::consts::{PI, TAU};

/// Shape of the nominal cycle.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CycleShape {
    /// Height of travel above the plate top, m.
    pub hover_m: f64,
    /// How far below the plate top the peg tip goes in each hole, m.
    pub insertion_depth_m: f64,
    /// Extra height of the arc between holes, m.
    pub lift_m: f64,
    /// Fraction `d` of a quarter spent descending (and again ascending).
    pub descend_fraction: f64,
    /// Fraction `w` of a quarter spent at the insertion depth.
    pub dwell_fraction: f64,
}

impl Default for CycleShape {
    fn default() -> Self {
        Self {
            hover_m: 0.02,
            insertion_depth_m: 0.018,
            lift_m: 0.005,
            descend_fraction: 0.22,
            dwell_fraction: 0.06,
        }
    }
}

/// Which part of a quarter a phase falls in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Segment {
    /// Going down into the hole.
    Descend,
    /// At the insertion depth.
    Dwell,
    /// Coming up out of the hole.
    Ascend,
    /// Moving on to the next hole.
    Traverse,
}

/// Minimum-jerk profile `s(τ) = 10τ³ − 15τ⁴ + 6τ⁵` on `τ ∈ [0, 1]` (clamped outside).
pub fn min_jerk(tau: f64) -> f64 {
    let t = tau.clamp(0.0, 1.0);
    t * t * t * (10.0 + t * (-15.0 + 6.0 * t))
}

/// The nominal cycle in a given world (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CyclePath {
    /// The world whose holes are visited.
    pub world: WorldConfig,
    /// The shape.
    pub shape: CycleShape,
}

/// One sample of the nominal cycle.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CycleSample {
    /// Phase, rad, in `[0, 2π)`.
    pub phase_rad: f64,
    /// Peg tip position, slave base frame, m.
    pub position_m: Vec3,
}

impl CyclePath {
    /// The cycle through `world`'s holes with `shape`.
    pub fn new(world: WorldConfig, shape: CycleShape) -> Self {
        Self { world, shape }
    }

    /// Phase at which the cycle is above hole `k` at hover height, ready to descend: `k π/2`.
    pub fn hole_phase_rad(k: usize) -> f64 {
        (k % WorldConfig::HOLES) as f64 * PI / 2.0
    }

    /// The hole (quarter), segment and the segment's progress `τ ∈ [0, 1)` at `phase_rad` (any real).
    pub fn locate(&self, phase_rad: f64) -> (usize, Segment, f64) {
        let q = phase_rad.rem_euclid(TAU) / (PI / 2.0);
        let k = (q.floor() as usize).min(3);
        let u = (q - k as f64).clamp(0.0, 1.0);
        let d = self.shape.descend_fraction;
        let w = self.shape.dwell_fraction;
        if u < d {
            (k, Segment::Descend, u / d)
        } else if u < d + w {
            (k, Segment::Dwell, (u - d) / w)
        } else if u < 2.0 * d + w {
            (k, Segment::Ascend, (u - d - w) / d)
        } else {
            (
                k,
                Segment::Traverse,
                (u - 2.0 * d - w) / (1.0 - 2.0 * d - w),
            )
        }
    }

    /// Height of travel, m.
    pub fn hover_y_m(&self) -> f64 {
        self.world.plate_top_y_m() + self.shape.hover_m
    }

    /// Where the cycle takes the peg tip at `phase_rad`, m.
    pub fn position_at(&self, phase_rad: f64) -> Vec3 {
        let (k, seg, tau) = self.locate(phase_rad);
        let hover = self.hover_y_m();
        let bottom = self.world.plate_top_y_m() - self.shape.insertion_depth_m;
        let here = self.world.hole_centre_m(k);
        let s = min_jerk(tau);
        match seg {
            Segment::Descend => Vec3::new(here.x, hover + (bottom - hover) * s, here.z),
            Segment::Dwell => Vec3::new(here.x, bottom, here.z),
            Segment::Ascend => Vec3::new(here.x, bottom + (hover - bottom) * s, here.z),
            Segment::Traverse => {
                let next = self.world.hole_centre_m(k + 1);
                let xz = here + (next - here) * s;
                Vec3::new(xz.x, hover + self.shape.lift_m * (PI * s).sin(), xz.z)
            }
        }
    }

    /// How much spatial wander a person allows at `phase_rad`: 0 in and near the holes, rising to 1
    /// in the middle of a traverse (`sin²(π τ)`).
    pub fn wander_envelope(&self, phase_rad: f64) -> f64 {
        match self.locate(phase_rad) {
            (_, Segment::Traverse, tau) => (PI * tau).sin().powi(2),
            _ => 0.0,
        }
    }
}

/// The ideal cycle through `world`'s holes with the default shape, sampled at `samples` phases
/// `φ_i = 2π i / samples`, for trajectory-error metrics.
pub fn nominal_cycle(world: &WorldConfig, samples: usize) -> Vec<CycleSample> {
    let path = CyclePath::new(*world, CycleShape::default());
    (0..samples)
        .map(|i| {
            let phase_rad = TAU * i as f64 / samples.max(1) as f64;
            CycleSample {
                phase_rad,
                position_m: path.position_at(phase_rad),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cycle_is_continuous_and_closes_on_itself() {
        let path = CyclePath::new(WorldConfig::default(), CycleShape::default());
        let n = 20_000;
        let mut prev = path.position_at(0.0);
        for i in 1..=n {
            let p = path.position_at(TAU * i as f64 / n as f64);
            assert!((p - prev).norm() < 1e-3, "jump at sample {i}");
            prev = p;
        }
        assert!((path.position_at(TAU) - path.position_at(0.0)).norm() < 1e-12);
    }

    #[test]
    fn each_quarter_starts_above_its_hole_and_dips_into_it() {
        let w = WorldConfig::default();
        let path = CyclePath::new(w, CycleShape::default());
        for k in 0..4 {
            let top = path.position_at(CyclePath::hole_phase_rad(k));
            let c = w.hole_centre_m(k);
            assert!((top - (c + Vec3::new(0.0, 0.02, 0.0))).norm() < 1e-12);
            let bottom = path.position_at(CyclePath::hole_phase_rad(k) + 0.25 * PI / 2.0);
            assert!((bottom - (c - Vec3::new(0.0, 0.018, 0.0))).norm() < 1e-12);
        }
        assert_eq!(nominal_cycle(&w, 100).len(), 100);
    }
}
