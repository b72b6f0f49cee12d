//! The one place where device units and axes become HAL units and frames.
//!
//! OpenHaptics reports positions in millimetres and velocities in mm/s in the device's own axes
//! (origin near the centre of the workspace, `x` right, `y` up, `z` towards the operator: the same
//! convention as the HAL's base frames). Forces are newtons in the same axes. A device mounted
//! differently (a slave turned on its base, say) is described by an [`AxisMap`] (which device axis,
//! with which sign, each HAL axis is) and an origin offset:
//!
//! ```text
//! p_hal = R · (p_dev / 1000) + o        (m)
//! v_hal = R · (v_dev / 1000)            (m/s)
//! q_hal = R · q_dev                     (orientation)
//! f_dev = Rᵀ · f_hal                    (N)
//! ```

use crate::types::Vec3;
use nalgebra::{Matrix3, Rotation3, UnitQuaternion};
use serde::{Deserialize, Serialize};

/// Millimetres per metre.
pub const MM_PER_M: f64 = 1000.0;

/// A device axis with a sign.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Axis {
    /// `+x` of the device.
    PosX,
    /// `−x` of the device.
    NegX,
    /// `+y` of the device.
    PosY,
    /// `−y` of the device.
    NegY,
    /// `+z` of the device.
    PosZ,
    /// `−z` of the device.
    NegZ,
}

impl Axis {
    fn unit(self) -> [f64; 3] {
        match self {
            Axis::PosX => [1.0, 0.0, 0.0],
            Axis::NegX => [-1.0, 0.0, 0.0],
            Axis::PosY => [0.0, 1.0, 0.0],
            Axis::NegY => [0.0, -1.0, 0.0],
            Axis::PosZ => [0.0, 0.0, 1.0],
            Axis::NegZ => [0.0, 0.0, -1.0],
        }
    }
}

/// Which device axis each HAL axis is: `AxisMap([x, y, z])`. The default is the identity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct AxisMap(pub [Axis; 3]);

impl Default for AxisMap {
    fn default() -> Self {
        Self([Axis::PosX, Axis::PosY, Axis::PosZ])
    }
}

impl AxisMap {
    /// The rotation `R` (device → HAL); `None` unless the map is a proper rotation (each device
    /// axis used once, right-handed).
    pub fn rotation(&self) -> Option<Rotation3<f64>> {
        let rows = self.0.map(Axis::unit);
        let m = Matrix3::from_row_slice(&[
            rows[0][0], rows[0][1], rows[0][2], rows[1][0], rows[1][1], rows[1][2], rows[2][0],
            rows[2][1], rows[2][2],
        ]);
        ((m.determinant() - 1.0).abs() < 1e-12).then(|| Rotation3::from_matrix_unchecked(m))
    }
}

/// Device ↔ HAL conversion of one device.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeviceFrame {
    /// `R`: device axes → HAL axes.
    pub rotation: Rotation3<f64>,
    /// `o`: where the device origin is in the HAL base frame, m.
    pub origin_m: Vec3,
}

impl Default for DeviceFrame {
    fn default() -> Self {
        Self {
            rotation: Rotation3::identity(),
            origin_m: Vec3::zeros(),
        }
    }
}

impl DeviceFrame {
    /// A frame from an axis map and an origin; `None` if the map is not a proper rotation.
    pub fn new(axes: AxisMap, origin_m: Vec3) -> Option<Self> {
        Some(Self {
            rotation: axes.rotation()?,
            origin_m,
        })
    }

    /// Tip position: device mm → HAL m.
    pub fn position_m(&self, p_mm: &[f64; 3]) -> Vec3 {
        self.rotation * (Vec3::from(*p_mm) / MM_PER_M) + self.origin_m
    }

    /// Tip velocity: device mm/s → HAL m/s.
    pub fn velocity_mps(&self, v_mm_s: &[f64; 3]) -> Vec3 {
        self.rotation * (Vec3::from(*v_mm_s) / MM_PER_M)
    }

    /// Stylus orientation from `HD_CURRENT_TRANSFORM` (column-major 4 × 4): the rotation block,
    /// expressed in HAL axes. A degenerate block gives the identity.
    pub fn orientation(&self, transform: &[f64; 16]) -> UnitQuaternion<f64> {
        let [a, b, c, _, d, e, f, _, g, h, i, ..] = *transform;
        // Column-major: columns (a b c), (d e f), (g h i).
        let m = Matrix3::new(a, d, g, b, e, h, c, f, i);
        if !m.iter().all(|v| v.is_finite()) || (m.determinant() - 1.0).abs() > 1e-3 {
            return UnitQuaternion::from_rotation_matrix(&self.rotation);
        }
        let dev = UnitQuaternion::from_matrix(&m);
        UnitQuaternion::from_rotation_matrix(&self.rotation) * dev
    }

    /// Force: HAL N → device N.
    pub fn force_to_device(&self, f_n: &Vec3) -> [f64; 3] {
        let d = self.rotation.inverse() * f_n;
        [d.x, d.y, d.z]
    }

    /// Force: device N → HAL N.
    pub fn force_from_device(&self, f_dev: &[f64; 3]) -> Vec3 {
        self.rotation * Vec3::from(*f_dev)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn identity_map_only_scales_millimetres_to_metres() {
        let f = DeviceFrame::default();
        assert_eq!(
            f.position_m(&[10.0, -20.0, 30.0]),
            Vec3::new(0.010, -0.020, 0.030)
        );
        assert_eq!(
            f.velocity_mps(&[1000.0, 0.0, -500.0]),
            Vec3::new(1.0, 0.0, -0.5)
        );
    }

    #[test]
    fn a_permuted_map_moves_positions_and_forces_consistently() {
        // HAL x = −device z, HAL y = device y, HAL z = device x: a quarter turn about y.
        let f = DeviceFrame::new(
            AxisMap([Axis::NegZ, Axis::PosY, Axis::PosX]),
            Vec3::new(0.0, 0.1, 0.0),
        )
        .unwrap();
        let p = f.position_m(&[10.0, 20.0, -30.0]);
        assert!((p - Vec3::new(0.030, 0.120, 0.010)).norm() < 1e-15);
        // A force along HAL x pushes along device −z; converting back is the identity.
        let d = f.force_to_device(&Vec3::new(1.0, 0.0, 0.0));
        assert!((Vec3::from(d) - Vec3::new(0.0, 0.0, -1.0)).norm() < 1e-15);
        let back = f.force_from_device(&d);
        assert!((back - Vec3::new(1.0, 0.0, 0.0)).norm() < 1e-15);
        // Power is frame-independent: f·v is the same in both frames.
        let v_dev = [3.0, -2.0, 5.0];
        let f_hal = Vec3::new(0.3, 0.2, -0.7);
        let p_dev: f64 = f
            .force_to_device(&f_hal)
            .iter()
            .zip(v_dev)
            .map(|(a, b)| a * b)
            .sum();
        assert!((p_dev / MM_PER_M - f_hal.dot(&f.velocity_mps(&v_dev))).abs() < 1e-15);
    }

    #[test]
    fn improper_or_repeated_axis_maps_are_refused() {
        assert!(AxisMap([Axis::NegX, Axis::PosY, Axis::PosZ])
            .rotation()
            .is_none());
        assert!(AxisMap([Axis::PosX, Axis::PosX, Axis::PosZ])
            .rotation()
            .is_none());
        assert!(AxisMap([Axis::PosY, Axis::PosX, Axis::NegZ])
            .rotation()
            .is_some());
    }

    #[test]
    fn orientation_is_the_transform_rotation_in_hal_axes() {
        let f = DeviceFrame::default();
        // A rotation of 90° about device y, column-major with a translation in mm.
        let r = Rotation3::from_axis_angle(&Vec3::y_axis(), std::f64::consts::FRAC_PI_2);
        let m = r.matrix();
        let t = [
            m[(0, 0)],
            m[(1, 0)],
            m[(2, 0)],
            0.0,
            m[(0, 1)],
            m[(1, 1)],
            m[(2, 1)],
            0.0,
            m[(0, 2)],
            m[(1, 2)],
            m[(2, 2)],
            0.0,
            5.0,
            6.0,
            7.0,
            1.0,
        ];
        let q = f.orientation(&t);
        assert!(q.angle_to(&UnitQuaternion::from_rotation_matrix(&r)) < 1e-12);
        assert_eq!(f.orientation(&[0.0; 16]), UnitQuaternion::identity());
    }
}
