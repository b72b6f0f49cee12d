//! Kinematics of the PHANToM Premium 1.5A's actuated chain: base yaw `q1`, shoulder `q2`, elbow
//! `q3` (Çavuşoğlu, Feygin & Tendick, "A critical study of the mechanical and electrical
//! properties of the PHANToM haptic interface and improvements for high-performance control",
//! Presence 11(6), 2002, section 3).
//!
//! The elbow is driven from the base through a parallel linkage, so `q3` is the *absolute*
//! angle of the forearm from the vertical, not an angle relative to the upper arm. With
//! `q = 0` the upper arm points horizontally towards the operator and the forearm hangs straight
//! down. Frame: `x` to the operator's right, `y` up, `z` towards the operator, origin at the
//! workspace centre, which sits at `c` from the shoulder. Link lengths `l1 = l2 = 0.2096 m`
//! (8.25 in, the published figure for the 1.5 series).
//!
//! ```text
//! r = l1 cos q2 + l2 sin q3                (horizontal reach in the arm plane)
//! h = l1 sin q2 − l2 cos q3                (height of the tip relative to the shoulder)
//! p = (r sin q1, h, r cos q1) − c
//! ```
//!
//! `c = (0, −0.10, 0.13) m` (workspace centre 10 cm below and 13 cm in front of the shoulder) is
//! our choice, not a published figure: it puts every corner of the nominal 381 × 267 × 191 mm box
//! within `|c| + ½·diagonal = 0.415 m < l1 + l2` of the shoulder, so the whole box is reachable,
//! and the plate region sits mid-reach where the arm is well conditioned.

use reprise_hal::Vec3;
use serde::{Deserialize, Serialize};

/// A 3×3 matrix (Jacobians, mass matrices).
pub type Mat3 = nalgebra::Matrix3<f64>;

/// Joint angles `[q1 base yaw, q2 shoulder, q3 elbow]`, rad.
pub type Joints = [f64; 3];

/// Link lengths of the chain.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Kinematics {
    /// Upper arm (shoulder to elbow), m.
    pub l1_m: f64,
    /// Forearm (elbow to tip), m.
    pub l2_m: f64,
    /// `c`: the workspace centre (base-frame origin) relative to the shoulder, m.
    pub centre_from_shoulder_m: Vec3,
}

impl Default for Kinematics {
    /// `l1 = l2 = 0.2096 m` (PHANToM 1.5 series), `c = (0, −0.10, 0.13) m`.
    fn default() -> Self {
        Self {
            l1_m: 0.2096,
            l2_m: 0.2096,
            centre_from_shoulder_m: Vec3::new(0.0, -0.10, 0.13),
        }
    }
}

/// Why inverse kinematics has no answer.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum IkError {
    /// The point is farther from the shoulder than `l1 + l2` or nearer than `|l1 − l2|`.
    #[error("point out of reach: {distance_m} m from the shoulder, reach is {min_m}..{max_m} m")]
    OutOfReach {
        /// Distance from the shoulder, m.
        distance_m: f64,
        /// Nearest reachable distance, m.
        min_m: f64,
        /// Farthest reachable distance, m.
        max_m: f64,
    },
    /// A coordinate is not finite.
    #[error("point is not finite")]
    NotFinite,
}

impl Kinematics {
    /// Tip position for joint angles `q` (module docs).
    pub fn forward(&self, q: &Joints) -> Vec3 {
        let [q1, q2, q3] = *q;
        let r = self.l1_m * q2.cos() + self.l2_m * q3.sin();
        let h = self.l1_m * q2.sin() - self.l2_m * q3.cos();
        Vec3::new(r * q1.sin(), h, r * q1.cos()) - self.centre_from_shoulder_m
    }

    /// Elbow position for joint angles `q` (where the upper arm ends).
    pub fn elbow(&self, q: &Joints) -> Vec3 {
        let [q1, q2, _] = *q;
        let r = self.l1_m * q2.cos();
        Vec3::new(r * q1.sin(), self.l1_m * q2.sin(), r * q1.cos()) - self.centre_from_shoulder_m
    }

    /// Tip Jacobian `J = ∂p/∂q` (columns: `q1`, `q2`, `q3`).
    ///
    /// ```text
    /// ∂p/∂q1 = ( r cos q1,            0,          −r sin q1 )
    /// ∂p/∂q2 = (−l1 sin q2 sin q1,    l1 cos q2,  −l1 sin q2 cos q1 )
    /// ∂p/∂q3 = ( l2 cos q3 sin q1,    l2 sin q3,   l2 cos q3 cos q1 )
    /// ```
    pub fn jacobian(&self, q: &Joints) -> Mat3 {
        let [q1, q2, q3] = *q;
        let (s1, c1) = q1.sin_cos();
        let (s2, c2) = q2.sin_cos();
        let (s3, c3) = q3.sin_cos();
        let (l1, l2) = (self.l1_m, self.l2_m);
        let r = l1 * c2 + l2 * s3;
        Mat3::new(
            r * c1,
            -l1 * s2 * s1,
            l2 * c3 * s1,
            0.0,
            l1 * c2,
            l2 * s3,
            -r * s1,
            -l1 * s2 * c1,
            l2 * c3 * c1,
        )
    }

    /// Elbow Jacobian `∂e/∂q` (the elbow does not move with `q3`).
    pub fn elbow_jacobian(&self, q: &Joints) -> Mat3 {
        let [q1, q2, _] = *q;
        let (s1, c1) = q1.sin_cos();
        let (s2, c2) = q2.sin_cos();
        let l1 = self.l1_m;
        Mat3::new(
            l1 * c2 * c1,
            -l1 * s2 * s1,
            0.0,
            0.0,
            l1 * c2,
            0.0,
            -l1 * c2 * s1,
            -l1 * s2 * c1,
            0.0,
        )
    }

    /// Joint angles that put the tip at `p`, elbow-up branch (the PHANToM's only assembly).
    ///
    /// With `P = p + c`: `q1 = atan2(Px, Pz)`, `r = √(Px² + Pz²)`, `h = Py`; the arm plane
    /// is a two-link chain with absolute link angles `a = q2` and `b = q3 − π/2`:
    /// `cos(b − a) = (r² + h² − l1² − l2²) / (2 l1 l2)`, `b − a = −acos(…)`,
    /// `a = atan2(h, r) − atan2(l2 sin(b − a), l1 + l2 cos(b − a))`.
    pub fn inverse(&self, p: &Vec3) -> Result<Joints, IkError> {
        if !p.iter().all(|v| v.is_finite()) {
            return Err(IkError::NotFinite);
        }
        let (l1, l2) = (self.l1_m, self.l2_m);
        let shoulder = p + self.centre_from_shoulder_m;
        let (px, py, pz) = (shoulder.x, shoulder.y, shoulder.z);
        let q1 = px.atan2(pz);
        let r = px.hypot(pz);
        let h = py;
        let d2 = r * r + h * h;
        let (min_m, max_m) = ((l1 - l2).abs(), l1 + l2);
        let d = d2.sqrt();
        if d > max_m || d < min_m {
            return Err(IkError::OutOfReach {
                distance_m: d,
                min_m,
                max_m,
            });
        }
        let c = ((d2 - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)).clamp(-1.0, 1.0);
        let rel = -c.acos();
        let a = h.atan2(r) - (l2 * rel.sin()).atan2(l1 + l2 * rel.cos());
        let b = a + rel;
        Ok([q1, a, b + std::f64::consts::FRAC_PI_2])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn home_configuration_puts_the_tip_at_l1_forward_l2_down_from_the_shoulder() {
        let k = Kinematics::default();
        let home = Vec3::new(0.0, -k.l2_m, k.l1_m) - k.centre_from_shoulder_m;
        assert!((k.forward(&[0.0; 3]) - home).norm() < 1e-15);
        let j = k.jacobian(&[0.0; 3]);
        assert!((j - Mat3::from_diagonal(&Vec3::new(k.l1_m, k.l1_m, k.l2_m))).norm() < 1e-15);
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let k = Kinematics::default();
        let q = [0.3, -0.2, 0.4];
        let j = k.jacobian(&q);
        let je = k.elbow_jacobian(&q);
        let h = 1e-7;
        for i in 0..3 {
            let (mut a, mut b) = (q, q);
            a[i] += h;
            b[i] -= h;
            let col = (k.forward(&a) - k.forward(&b)) / (2.0 * h);
            let cole = (k.elbow(&a) - k.elbow(&b)) / (2.0 * h);
            assert!((col - j.column(i)).norm() < 1e-8, "column {i}");
            assert!((cole - je.column(i)).norm() < 1e-8, "elbow column {i}");
        }
    }

    #[test]
    fn inverse_then_forward_returns_the_point_across_the_workspace() {
        let k = Kinematics::default();
        let info = reprise_hal::DeviceInfo::phantom_premium_15a("s", "test");
        for ix in 0..=4 {
            for iy in 0..=4 {
                for iz in 0..=4 {
                    let f = Vec3::new(ix as f64, iy as f64, iz as f64) / 4.0;
                    let p = info.workspace_min_m
                        + (info.workspace_max_m - info.workspace_min_m).component_mul(&f);
                    let q = k.inverse(&p);
                    assert!(q.is_ok(), "{p:?} unreachable");
                    let q = q.unwrap_or([0.0; 3]);
                    assert!((k.forward(&q) - p).norm() < 1e-12, "{p:?}");
                }
            }
        }
    }

    #[test]
    fn out_of_reach_and_non_finite_points_are_errors() {
        let k = Kinematics::default();
        assert!(matches!(
            k.inverse(&Vec3::new(0.0, 0.0, 0.5)),
            Err(IkError::OutOfReach { .. })
        ));
        assert_eq!(
            k.inverse(&Vec3::new(f64::NAN, 0.0, 0.0)),
            Err(IkError::NotFinite)
        );
    }
}
