//! The peg-in-hole world: a plate with four holes at the corners of a square, and the peg the
//! slave carries.
//!
//! Slave base frame (`x` right, `y` up, `z` towards the operator). Defaults: plate top at
//! `y = −0.05 m`, 30 mm thick, 200 × 200 mm, square of side 60 mm centred at `x = z = 0`; holes of
//! radius 5 mm and depth 25 mm; peg radius 4 mm (clearance 1 mm); the plate square with the
//! frame's axes (`yaw_rad` turns it about the vertical through its top centre). The peg hangs vertically from the
//! end effector with its tip at the end-effector point (the Premium 1.5A's gimbal is passive).
//!
//! Holes are numbered counter-clockwise seen from above (looking down `−y`, a positive rotation
//! about `+y`), starting at the corner on the operator's right:
//!
//! ```text
//!            −z (far)
//!     hole 2 ──── hole 1
//!       │           │        hole k at centre + (a, a), (a, −a), (−a, −a), (−a, a), a = side/2
//!     hole 3 ──── hole 0
//!            +z (operator)
//! ```

use reprise_hal::Vec3;
use serde::{Deserialize, Serialize};

/// The plate and its holes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlateConfig {
    /// Centre of the plate's top face, slave base frame, m.
    pub top_centre_m: Vec3,
    /// Thickness, m.
    pub thickness_m: f64,
    /// Half the plate's side in `x` and `z`, m.
    pub half_size_m: f64,
    /// Side of the square whose corners carry the holes, m.
    pub square_side_m: f64,
    /// Hole radius, m.
    pub hole_radius_m: f64,
    /// Hole depth (blind holes), m.
    pub hole_depth_m: f64,
    /// Turn of the plate about the vertical (`+y`) through `top_centre_m`, rad (default 0;
    /// positive counter-clockwise seen from above).
    pub yaw_rad: f64,
}

impl Default for PlateConfig {
    fn default() -> Self {
        Self {
            top_centre_m: Vec3::new(0.0, -0.05, 0.0),
            thickness_m: 0.03,
            half_size_m: 0.1,
            square_side_m: 0.06,
            hole_radius_m: 0.005,
            hole_depth_m: 0.025,
            yaw_rad: 0.0,
        }
    }
}

/// The peg.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PegConfig {
    /// Peg radius, m.
    pub radius_m: f64,
}

impl Default for PegConfig {
    fn default() -> Self {
        Self { radius_m: 0.004 }
    }
}

/// Contact model figures (see `contact.rs`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ContactConfig {
    /// Penalty stiffness, N/m.
    pub stiffness_n_per_m: f64,
    /// Penalty damping, N·s/m.
    pub damping_ns_per_m: f64,
}

impl Default for ContactConfig {
    /// 20 kN/m and 15 N·s/m: 8.5 N (the Premium's peak) sinks the peg 0.43 mm.
    fn default() -> Self {
        Self {
            stiffness_n_per_m: 20_000.0,
            damping_ns_per_m: 15.0,
        }
    }
}

/// Everything the slave can touch.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WorldConfig {
    /// The plate.
    pub plate: PlateConfig,
    /// The peg.
    pub peg: PegConfig,
    /// Contact stiffness and damping.
    pub contact: ContactConfig,
}

/// A world that makes no sense.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WorldError {
    /// A figure is not finite or not positive.
    #[error("world figure `{0}` must be finite and positive")]
    NotPositive(&'static str),
    /// The peg does not fit the holes.
    #[error("peg radius {peg_m} m does not fit holes of radius {hole_m} m")]
    PegTooWide {
        /// Peg radius, m.
        peg_m: f64,
        /// Hole radius, m.
        hole_m: f64,
    },
    /// Holes overlap each other or the plate's edge.
    #[error("holes do not fit: square side {side_m} m, hole radius {hole_m} m, plate half size {half_m} m")]
    HolesDoNotFit {
        /// Square side, m.
        side_m: f64,
        /// Hole radius, m.
        hole_m: f64,
        /// Plate half size, m.
        half_m: f64,
    },
    /// Holes are deeper than the plate.
    #[error("hole depth {depth_m} m exceeds the plate thickness {thickness_m} m")]
    HolesTooDeep {
        /// Hole depth, m.
        depth_m: f64,
        /// Thickness, m.
        thickness_m: f64,
    },
}

impl WorldConfig {
    /// Number of holes.
    pub const HOLES: usize = 4;

    /// Check the figures.
    pub fn validate(&self) -> Result<(), WorldError> {
        let p = &self.plate;
        let positive = [
            ("plate.thickness_m", p.thickness_m),
            ("plate.half_size_m", p.half_size_m),
            ("plate.square_side_m", p.square_side_m),
            ("plate.hole_radius_m", p.hole_radius_m),
            ("plate.hole_depth_m", p.hole_depth_m),
            ("peg.radius_m", self.peg.radius_m),
            ("contact.stiffness_n_per_m", self.contact.stiffness_n_per_m),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(WorldError::NotPositive(name));
            }
        }
        if !(self.contact.damping_ns_per_m.is_finite() && self.contact.damping_ns_per_m >= 0.0) {
            return Err(WorldError::NotPositive("contact.damping_ns_per_m"));
        }
        if !p.yaw_rad.is_finite() {
            return Err(WorldError::NotPositive("plate.yaw_rad"));
        }
        if !p.top_centre_m.iter().all(|v| v.is_finite()) {
            return Err(WorldError::NotPositive("plate.top_centre_m"));
        }
        if self.peg.radius_m >= p.hole_radius_m {
            return Err(WorldError::PegTooWide {
                peg_m: self.peg.radius_m,
                hole_m: p.hole_radius_m,
            });
        }
        let a = p.square_side_m / 2.0;
        if p.square_side_m <= 2.0 * p.hole_radius_m || a + p.hole_radius_m >= p.half_size_m {
            return Err(WorldError::HolesDoNotFit {
                side_m: p.square_side_m,
                hole_m: p.hole_radius_m,
                half_m: p.half_size_m,
            });
        }
        if p.hole_depth_m >= p.thickness_m {
            return Err(WorldError::HolesTooDeep {
                depth_m: p.hole_depth_m,
                thickness_m: p.thickness_m,
            });
        }
        Ok(())
    }

    /// Height of the plate's top face, m.
    pub fn plate_top_y_m(&self) -> f64 {
        self.plate.top_centre_m.y
    }

    /// Height of the hole bottoms, m.
    pub fn hole_bottom_y_m(&self) -> f64 {
        self.plate.top_centre_m.y - self.plate.hole_depth_m
    }

    /// Centre of hole `k` (mod 4) on the plate's top face, m (numbering in the module docs).
    pub fn hole_centre_m(&self, k: usize) -> Vec3 {
        let a = self.plate.square_side_m / 2.0;
        let (sx, sz) = match k % Self::HOLES {
            0 => (1.0, 1.0),
            1 => (1.0, -1.0),
            2 => (-1.0, -1.0),
            _ => (-1.0, 1.0),
        };
        self.plate.top_centre_m + self.plate_to_world(sx * a, sz * a)
    }

    /// A horizontal offset `(u, w)` in the plate's own axes as an offset in the slave frame
    /// (turned by `yaw_rad` about `+y`), m.
    pub fn plate_to_world(&self, u: f64, w: f64) -> Vec3 {
        let (s, c) = self.plate.yaw_rad.sin_cos();
        Vec3::new(c * u + s * w, 0.0, -s * u + c * w)
    }

    /// The horizontal offset of `p` from the plate's top centre in the plate's own axes
    /// `(u, w)`, m (the inverse of [`Self::plate_to_world`]).
    pub fn world_to_plate(&self, p: &Vec3) -> (f64, f64) {
        let (s, c) = self.plate.yaw_rad.sin_cos();
        let (dx, dz) = (
            p.x - self.plate.top_centre_m.x,
            p.z - self.plate.top_centre_m.z,
        );
        (c * dx - s * dz, s * dx + c * dz)
    }

    /// Radial room the peg has in a hole: hole radius − peg radius, m.
    pub fn clearance_m(&self) -> f64 {
        self.plate.hole_radius_m - self.peg.radius_m
    }

    /// Horizontal (`x`–`z`) distance from `p` to the axis of hole `k`, m.
    pub fn horizontal_distance_m(&self, p: &Vec3, k: usize) -> f64 {
        let c = self.hole_centre_m(k);
        (p.x - c.x).hypot(p.z - c.z)
    }

    /// The hole whose axis is nearest to `p` horizontally, and the distance, m.
    pub fn nearest_hole(&self, p: &Vec3) -> (usize, f64) {
        (0..Self::HOLES)
            .map(|k| (k, self.horizontal_distance_m(p, k)))
            .fold(
                (0, f64::INFINITY),
                |best, c| if c.1 < best.1 { c } else { best },
            )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn holes_run_counter_clockwise_seen_from_above() {
        let w = WorldConfig::default();
        for k in 0..4 {
            let (a, b) = (
                w.hole_centre_m(k) - w.plate.top_centre_m,
                w.hole_centre_m(k + 1) - w.plate.top_centre_m,
            );
            // A positive rotation about +y takes a to b: (a × b)·ŷ > 0.
            assert!(a.cross(&b).y > 0.0, "hole {k}");
        }
        assert!(w.validate().is_ok());
        assert!((w.clearance_m() - 0.001).abs() < 1e-15);
    }

    #[test]
    fn a_turned_plate_turns_its_holes_about_its_centre() {
        let mut w = WorldConfig::default();
        w.plate.top_centre_m += Vec3::new(0.004, 0.0, -0.001);
        w.plate.yaw_rad = 3f64.to_radians();
        let flat = WorldConfig {
            plate: PlateConfig {
                yaw_rad: 0.0,
                ..w.plate
            },
            ..w
        };
        for k in 0..4 {
            let (a, b) = (
                flat.hole_centre_m(k) - w.plate.top_centre_m,
                w.hole_centre_m(k) - w.plate.top_centre_m,
            );
            // Same distance from the centre, turned by +3° about +y.
            assert!((a.norm() - b.norm()).abs() < 1e-12);
            let turn = a.cross(&b).y.atan2(a.dot(&b));
            assert!((turn - 3f64.to_radians()).abs() < 1e-12, "hole {k}: {turn}");
            let (u, v) = w.world_to_plate(&w.hole_centre_m(k));
            let back = w.plate.top_centre_m + w.plate_to_world(u, v);
            assert!((back - w.hole_centre_m(k)).norm() < 1e-15);
        }
        assert!(w.validate().is_ok());
        w.plate.yaw_rad = f64::NAN;
        assert!(matches!(w.validate(), Err(WorldError::NotPositive(_))));
    }

    #[test]
    fn nonsense_worlds_are_refused() {
        let mut w = WorldConfig::default();
        w.peg.radius_m = 0.006;
        assert!(matches!(w.validate(), Err(WorldError::PegTooWide { .. })));
        let mut w = WorldConfig::default();
        w.plate.hole_depth_m = 0.05;
        assert!(matches!(w.validate(), Err(WorldError::HolesTooDeep { .. })));
        let mut w = WorldConfig::default();
        w.plate.square_side_m = f64::NAN;
        assert!(matches!(w.validate(), Err(WorldError::NotPositive(_))));
    }
}
