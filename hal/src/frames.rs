//! Frames: the map from the master base frame to the slave base frame.
//!
//! Teleoperation maps the stylus tip `p_m` (master base frame) to a slave setpoint
//! `p_s` (slave base frame, where the task lives) by a rotation `R`, a uniform scale `s` and an
//! offset `o` (docs/architecture.md, "Units and frames"):
//!
//! ```text
//! p_s = o + s · R · p_m          (position)
//! v_s = s · R · v_m              (velocity)
//! p_m = Rᵀ · (p_s − o) / s       (inverse)
//! f_m = Rᵀ · f_s                 (force fed back to the master)
//! ```
//!
//! The clutch moves only the offset ([`MasterToSlave::with_offset_for`]). Force feedback is
//! rotated, not scaled: a force gain (and the master's own limits) is the teleop controller's
//! decision, not the frame's.
//!
//! The default map takes the Omni's workspace (±80 × ±60 × ±35 mm) with a scale of 1.5 to
//! ±120 × ±90 × ±52 mm in the Premium's frame, centred 20 mm above the plate centre of the
//! simulator's default world (plate top at y = −0.05 m): `o = (0, −0.03, 0)` m, `R = I`.

use crate::error::{DeviceError, ErrorKind};
use crate::types::Vec3;
use nalgebra::UnitQuaternion;
use serde::{Deserialize, Serialize};

/// Rotation + uniform scale + offset from the master base frame to the slave base frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MasterToSlave {
    /// `R`: orientation of the master base frame in the slave base frame.
    pub rotation: UnitQuaternion<f64>,
    /// `s`: slave metres per master metre (> 0).
    pub scale: f64,
    /// `o`: where the master origin lands in the slave base frame, m.
    pub offset_m: Vec3,
}

impl Default for MasterToSlave {
    /// `R = I`, `s = 1.5`, `o = (0, −0.03, 0)` m (see the module docs).
    fn default() -> Self {
        Self {
            rotation: UnitQuaternion::identity(),
            scale: Self::DEFAULT_SCALE,
            offset_m: Vec3::new(0.0, -0.03, 0.0),
        }
    }
}

impl MasterToSlave {
    /// Default scale: slave metres per master metre.
    pub const DEFAULT_SCALE: f64 = 1.5;

    /// A map with rotation `rotation`, scale `scale` and offset `offset_m`.
    pub fn new(rotation: UnitQuaternion<f64>, scale: f64, offset_m: Vec3) -> Self {
        Self {
            rotation,
            scale,
            offset_m,
        }
    }

    /// Check the map: finite figures and a positive scale.
    pub fn validate(&self) -> Result<(), DeviceError> {
        let q = self.rotation.coords;
        let finite =
            q.iter().chain(self.offset_m.iter()).all(|v| v.is_finite()) && self.scale.is_finite();
        if !finite {
            return Err(DeviceError::new(
                ErrorKind::InvalidCommand,
                "master-to-slave map is not finite",
            ));
        }
        if self.scale <= 0.0 {
            return Err(DeviceError::new(
                ErrorKind::InvalidCommand,
                "master-to-slave scale must be positive",
            ));
        }
        Ok(())
    }

    /// `p_s = o + s · R · p_m`.
    pub fn map_position(&self, master_p_m: &Vec3) -> Vec3 {
        self.offset_m + self.scale * (self.rotation * master_p_m)
    }

    /// `v_s = s · R · v_m`.
    pub fn map_velocity(&self, master_v_mps: &Vec3) -> Vec3 {
        self.scale * (self.rotation * master_v_mps)
    }

    /// `p_m = Rᵀ · (p_s − o) / s`, the master position that maps to `slave_p_m`.
    pub fn inverse_position(&self, slave_p_m: &Vec3) -> Vec3 {
        self.rotation
            .inverse_transform_vector(&(slave_p_m - self.offset_m))
            / self.scale
    }

    /// `v_m = Rᵀ · v_s / s`.
    pub fn inverse_velocity(&self, slave_v_mps: &Vec3) -> Vec3 {
        self.rotation.inverse_transform_vector(slave_v_mps) / self.scale
    }

    /// `f_m = Rᵀ · f_s`: a force in the slave frame expressed in the master frame (rotated, not
    /// scaled; the teleop controller applies its own force gain and the master's limits).
    pub fn force_to_master(&self, slave_force_n: &Vec3) -> Vec3 {
        self.rotation.inverse_transform_vector(slave_force_n)
    }

    /// The same map with the offset chosen so that `master_p_m` maps to `slave_p_m` (the clutch:
    /// `o' = p_s − s · R · p_m`).
    pub fn with_offset_for(&self, master_p_m: &Vec3, slave_p_m: &Vec3) -> Self {
        Self {
            offset_m: slave_p_m - self.scale * (self.rotation * master_p_m),
            ..*self
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tilted() -> MasterToSlave {
        MasterToSlave::new(
            UnitQuaternion::from_euler_angles(0.1, -0.4, 0.7),
            1.7,
            Vec3::new(0.01, -0.02, 0.03),
        )
    }

    #[test]
    fn inverse_position_undoes_map_position() {
        let m = tilted();
        let p = Vec3::new(0.03, -0.01, 0.02);
        assert!((m.inverse_position(&m.map_position(&p)) - p).norm() < 1e-15);
        assert!((m.inverse_velocity(&m.map_velocity(&p)) - p).norm() < 1e-15);
    }

    #[test]
    fn force_feedback_conserves_power_up_to_the_scale() {
        // f_m · v_m = (Rᵀ f_s) · (Rᵀ v_s / s) = f_s · v_s / s.
        let m = tilted();
        let f_s = Vec3::new(1.0, -2.0, 0.5);
        let v_m = Vec3::new(0.1, 0.2, -0.3);
        let v_s = m.map_velocity(&v_m);
        let lhs = m.force_to_master(&f_s).dot(&v_m);
        assert!((lhs - f_s.dot(&v_s) / m.scale).abs() < 1e-14);
    }

    #[test]
    fn clutch_offset_maps_the_given_master_point_to_the_given_slave_point() {
        let m = tilted();
        let (pm, ps) = (Vec3::new(0.02, 0.0, -0.01), Vec3::new(-0.03, -0.05, 0.01));
        let c = m.with_offset_for(&pm, &ps);
        assert!((c.map_position(&pm) - ps).norm() < 1e-15);
        assert_eq!(c.rotation, m.rotation);
        assert_eq!(c.scale, m.scale);
    }

    #[test]
    fn default_map_takes_the_omni_workspace_into_the_premium_workspace() {
        let m = MasterToSlave::default();
        let omni = crate::DeviceInfo::phantom_omni("m", "test");
        let premium = crate::DeviceInfo::phantom_premium_15a("s", "test");
        for corner in 0..8 {
            let pick = |i: usize| {
                if corner >> i & 1 == 1 {
                    omni.workspace_max_m[i]
                } else {
                    omni.workspace_min_m[i]
                }
            };
            let p = Vec3::new(pick(0), pick(1), pick(2));
            assert!(premium.in_workspace(&m.map_position(&p)), "corner {p:?}");
        }
        assert!(m.validate().is_ok());
        assert!(MasterToSlave { scale: 0.0, ..m }.validate().is_err());
    }
}
