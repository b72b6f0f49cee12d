//! Contact between the peg and the plate: a penalty spring–damper along the direction of least
//! penetration.
//!
//! The peg is a vertical cylinder of radius `r_p` whose bottom end is the tip `p`. Against the
//! plate it can penetrate in up to three ways, and the force pushes it out along the shortest:
//!
//! - through the **top face** (`δ_top = y_top − y`, normal `+y`), when the peg overlaps plate
//!   material, i.e. it is not wholly inside a hole's column (`ρ > R − r_p`, `ρ` the horizontal
//!   distance to the nearest hole axis);
//! - into a **hole wall** (`δ_wall = ρ − (R − r_p)`, normal towards the hole axis), when the tip is
//!   below the top face and within `R + r_p` of the hole axis (there the way out is always into the
//!   hole or up, never down through the plate);
//! - into a **hole bottom** (`δ_bottom = y_bottom − y`, normal `+y`), inside the hole's column;
//! - through the plate's **outer edges** when it comes from the side.
//!
//! The force is `F = max(0, k δ + c δ̇) n` with `δ̇ = −v·n` (Hunt–Crossley-like: it never pulls),
//! frictionless. Penetration is bounded: a steady push `F` sinks the peg `F / k` (0.43 mm for the
//! Premium's 8.5 N peak at the default 20 kN/m).

use crate::world::WorldConfig;
use reprise_hal::Vec3;

/// Contact force on the peg tip at position `p_m` moving at `v_mps`, N (module docs).
pub fn contact_force_n(world: &WorldConfig, p_m: &Vec3, v_mps: &Vec3) -> Vec3 {
    match penetration(world, p_m) {
        Some((depth_m, normal)) => {
            let rate = -v_mps.dot(&normal);
            let f =
                world.contact.stiffness_n_per_m * depth_m + world.contact.damping_ns_per_m * rate;
            normal * f.max(0.0)
        }
        None => Vec3::zeros(),
    }
}

/// Penetration depth (m, > 0) and outward unit normal, or `None` when the peg touches nothing.
pub fn penetration(world: &WorldConfig, p: &Vec3) -> Option<(f64, Vec3)> {
    let plate = &world.plate;
    let top = plate.top_centre_m.y;
    let bottom_face = top - plate.thickness_m;
    let r_peg = world.peg.radius_m;
    let (hole, rho) = world.nearest_hole(p);
    let free_radius = plate.hole_radius_m - r_peg;
    // Beside the plate's edges, in the plate's own (turned) axes.
    let (dx, dz) = world.world_to_plate(p);
    let half = plate.half_size_m + r_peg;
    // Entirely beside, above or below the plate.
    if p.y >= top || p.y <= bottom_face || dx.abs() >= half || dz.abs() >= half {
        return None;
    }
    if rho <= free_radius {
        // Inside a hole's column: only its bottom can be touched.
        let d = world.hole_bottom_y_m() - p.y;
        return (d > 0.0).then_some((d, Vec3::y()));
    }
    let mut best = (top - p.y, Vec3::y());
    let mut consider = |d: f64, n: Vec3| {
        if d < best.0 {
            best = (d, n);
        }
    };
    if rho < plate.hole_radius_m + r_peg {
        // Overlapping a hole's column: the way out is into the hole (wall) or up (its bottom,
        // when below it, else the top face); never down through the plate.
        let hc = world.hole_centre_m(hole);
        let radial = Vec3::new(hc.x - p.x, 0.0, hc.z - p.z);
        let n = if rho > 1e-12 { radial / rho } else { Vec3::x() };
        consider(rho - free_radius, n);
        let below_bottom = world.hole_bottom_y_m() - p.y;
        if below_bottom > 0.0 {
            consider(below_bottom, Vec3::y());
        }
        return Some(best);
    }
    let (ex, ez) = (
        world.plate_to_world(1.0, 0.0),
        world.plate_to_world(0.0, 1.0),
    );
    consider(half - dx, ex);
    consider(half + dx, -ex);
    consider(half - dz, ez);
    consider(half + dz, -ez);
    consider(p.y - bottom_face, -Vec3::y());
    Some(best)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn free_space_and_aligned_pegs_feel_nothing() {
        let w = WorldConfig::default();
        let above = Vec3::new(0.0, -0.049, 0.0);
        assert!(penetration(&w, &above).is_none());
        let in_hole = w.hole_centre_m(2) + Vec3::new(0.0009, -0.02, 0.0);
        assert!(penetration(&w, &in_hole).is_none());
    }

    #[test]
    fn top_face_pushes_up_by_stiffness_times_depth() {
        let w = WorldConfig::default();
        let p = Vec3::new(0.0, -0.0501, 0.0);
        let f = contact_force_n(&w, &p, &Vec3::zeros());
        assert!((f - Vec3::new(0.0, 2.0, 0.0)).norm() < 1e-9, "{f:?}");
        // moving away from the surface the damper may reduce the force but never pull
        let f = contact_force_n(&w, &p, &Vec3::new(0.0, 1.0, 0.0));
        assert_eq!(f, Vec3::zeros());
    }

    #[test]
    fn hole_wall_pushes_towards_the_axis_and_bottom_pushes_up() {
        let w = WorldConfig::default();
        let c = w.hole_centre_m(0);
        let p = c + Vec3::new(0.0011, -0.01, 0.0);
        let (d, n) = penetration(&w, &p).unwrap_or((0.0, Vec3::zeros()));
        assert!((d - 0.0001).abs() < 1e-12);
        assert!((n + Vec3::x()).norm() < 1e-12);
        let p = c + Vec3::new(0.0, -0.0252, 0.0);
        let (d, n) = penetration(&w, &p).unwrap_or((0.0, Vec3::zeros()));
        assert!((d - 0.0002).abs() < 1e-12);
        assert_eq!(n, Vec3::y());
    }
}
