//! Rigid-body model of the Premium 1.5A arm: link inertias, joint friction, integration.
//!
//! **Inertia.** Point masses at the tip (`m_tip`: peg, gimbal, forearm end) and at the elbow
//! (`m_elbow`), plus the motor and capstan inertias reflected to each joint (`I_m`). For point
//! masses the Lagrangian mass matrix is exact:
//!
//! ```text
//! M(q) = diag(I_m) + m_tip J_tipᵀ J_tip + m_elbow J_elbowᵀ J_elbow
//! ```
//!
//! Defaults give an apparent tip mass of 45–75 g across the workspace (published: < 75 g).
//! Coriolis and centrifugal terms `C(q, q̇) q̇` are neglected: at the task's speeds (≤ 0.3 m/s) they
//! are of order `m v² / l ≈ 0.05 · 0.3² / 0.21 ≈ 0.02 N`, below the joint friction.
//!
//! **Gravity** is not modelled: the Premium is counterbalanced and its driver compensates the
//! remainder, so a powered-down arm at rest stays at rest.
//!
//! **Friction** per joint: viscous `b q̇` plus Coulomb `τ_c sign(q̇)` with stiction, integrated
//! implicitly so that it stops a joint instead of making it chatter: after the frictionless
//! velocity update, a joint whose speed is below what Coulomb friction removes in one step
//! `τ_c dt (M⁻¹)_ii` stops; otherwise its speed is reduced by that amount.
//!
//! **Integration**: semi-implicit Euler, `q̇ += M⁻¹ (τ − b q̇) dt` (then Coulomb), `q += q̇ dt`.

use crate::kinematics::{Joints, Kinematics, Mat3};
use reprise_hal::Vec3;
use serde::{Deserialize, Serialize};

/// Mass and friction figures of the arm.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ArmConfig {
    /// Link lengths.
    pub kinematics: Kinematics,
    /// Point mass at the tip, kg.
    pub tip_mass_kg: f64,
    /// Point mass at the elbow, kg.
    pub elbow_mass_kg: f64,
    /// Motor + capstan inertia reflected to each joint, kg·m².
    pub joint_inertia_kgm2: [f64; 3],
    /// Viscous friction per joint, N·m·s/rad.
    pub viscous_nms_per_rad: [f64; 3],
    /// Coulomb friction per joint, N·m (0.006 N·m ≈ 0.03 N at the tip).
    pub coulomb_nm: [f64; 3],
}

impl Default for ArmConfig {
    fn default() -> Self {
        Self {
            kinematics: Kinematics::default(),
            tip_mass_kg: 0.030,
            elbow_mass_kg: 0.025,
            joint_inertia_kgm2: [8.0e-4, 6.0e-4, 6.0e-4],
            viscous_nms_per_rad: [2.0e-4; 3],
            coulomb_nm: [0.006; 3],
        }
    }
}

impl ArmConfig {
    /// The same arm without friction (for tests against closed forms).
    pub fn frictionless(self) -> Self {
        Self {
            viscous_nms_per_rad: [0.0; 3],
            coulomb_nm: [0.0; 3],
            ..self
        }
    }

    /// Joint-space mass matrix `M(q)` (module docs), kg·m².
    pub fn mass_matrix(&self, q: &Joints) -> Mat3 {
        let j = self.kinematics.jacobian(q);
        let je = self.kinematics.elbow_jacobian(q);
        Mat3::from_diagonal(&Vec3::from(self.joint_inertia_kgm2))
            + self.tip_mass_kg * j.transpose() * j
            + self.elbow_mass_kg * je.transpose() * je
    }

    /// Apparent mass at the tip along unit direction `dir`: `1 / (dᵀ J M⁻¹ Jᵀ d)`, kg.
    pub fn apparent_mass_kg(&self, q: &Joints, dir: &Vec3) -> f64 {
        let j = self.kinematics.jacobian(q);
        let m_inv = self
            .mass_matrix(q)
            .try_inverse()
            .unwrap_or_else(Mat3::zeros);
        let mobility = (dir.transpose() * j * m_inv * j.transpose() * dir)[(0, 0)];
        if mobility > 0.0 {
            1.0 / mobility
        } else {
            f64::INFINITY
        }
    }
}

/// The arm's true (unquantised) state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ArmState {
    /// Joint angles, rad.
    pub q: Joints,
    /// Joint velocities, rad/s.
    pub qd: Joints,
}

impl ArmConfig {
    /// Advance `s` by `dt_s` under joint torques `tau_nm` (module docs).
    pub fn step(&self, s: &mut ArmState, tau_nm: &Vec3, dt_s: f64) {
        let m = self.mass_matrix(&s.q);
        let m_inv = m.try_inverse().unwrap_or_else(Mat3::zeros);
        let qd = Vec3::from(s.qd);
        let viscous = Vec3::from(self.viscous_nms_per_rad).component_mul(&qd);
        let mut qd_new = qd + m_inv * (tau_nm - viscous) * dt_s;
        for i in 0..3 {
            let drop = self.coulomb_nm[i] * dt_s * m_inv[(i, i)];
            let v = qd_new[i];
            qd_new[i] = if v.abs() <= drop {
                0.0
            } else {
                v - drop * v.signum()
            };
        }
        for i in 0..3 {
            s.qd[i] = qd_new[i];
            s.q[i] += qd_new[i] * dt_s;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mass_matrix_is_symmetric_positive_definite() {
        let a = ArmConfig::default();
        for q in [[0.0; 3], [0.4, -0.3, 0.5], [-0.8, 0.6, -0.2]] {
            let m = a.mass_matrix(&q);
            assert!((m - m.transpose()).norm() < 1e-15);
            assert!(m.cholesky().is_some());
        }
    }

    #[test]
    fn apparent_tip_mass_is_within_the_published_figure_at_home() {
        let a = ArmConfig::default();
        for d in [Vec3::x(), Vec3::y(), Vec3::z()] {
            let m = a.apparent_mass_kg(&[0.0; 3], &d);
            assert!((0.04..=0.075).contains(&m), "{d:?}: {m} kg");
        }
        // At home J is diagonal, so along y: m = m_tip + m_elbow + I_m2 / l1².
        let l1 = a.kinematics.l1_m;
        let expected = a.tip_mass_kg + a.elbow_mass_kg + a.joint_inertia_kgm2[1] / (l1 * l1);
        assert!((a.apparent_mass_kg(&[0.0; 3], &Vec3::y()) - expected).abs() < 1e-12);
    }

    #[test]
    fn unforced_arm_at_rest_stays_at_rest_and_friction_stops_a_moving_one() {
        let a = ArmConfig::default();
        let mut s = ArmState {
            q: [0.1, -0.2, 0.3],
            qd: [0.0; 3],
        };
        for _ in 0..10_000 {
            a.step(&mut s, &Vec3::zeros(), 1e-4);
        }
        assert_eq!(s.q, [0.1, -0.2, 0.3]);
        s.qd = [0.5, -0.5, 0.5];
        for _ in 0..50_000 {
            a.step(&mut s, &Vec3::zeros(), 1e-4);
        }
        assert_eq!(s.qd, [0.0; 3]);
    }
}
