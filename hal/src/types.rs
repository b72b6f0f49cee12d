//! Device data: what a device is ([`DeviceInfo`]), what it senses ([`MasterState`],
//! [`SlaveState`]) and what it is told ([`MasterCommand`], [`SlaveCommand`]).
//!
//! Frames: every device reports in its own **base frame**, OpenHaptics convention — origin at the
//! centre of the nominal workspace, `x` to the operator's right, `y` up, `z` towards the operator.
//! The task (plate, holes, demonstrations, skills) is expressed in the **slave base frame**. Units
//! are SI: metres, seconds, newtons, radians.

use crate::error::{DeviceError, ErrorKind};
use serde::{Deserialize, Serialize};

/// A 3-vector in SI units; the frame is named by the field that holds it.
pub type Vec3 = nalgebra::Vector3<f64>;

/// When and in what order a sample was taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Stamp {
    /// Device time of the sample, nanoseconds since the device's time origin.
    pub device_time_ns: u64,
    /// Sample number: increases by one for every new sample the device produces.
    pub seq: u64,
}

/// Which side of the teleoperation system a device is on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum DeviceRole {
    /// The haptic interface the operator holds.
    Master,
    /// The arm that does the task.
    Slave,
}

/// The device model, for figures that differ between models.
#[non_exhaustive]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum DeviceModel {
    /// SensAble / 3D Systems PHANToM Omni (Touch).
    PhantomOmni,
    /// SensAble / 3D Systems PHANToM Premium 1.5A (3 actuated DOF).
    PhantomPremium15A,
    /// Anything else.
    Other,
}

/// What a device is and what it can do. Controllers read limits from here, never from constants.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DeviceInfo {
    /// Configured or reported device name (e.g. "Default PHANToM", "omni-left").
    pub name: String,
    /// Model.
    pub model: DeviceModel,
    /// Master or slave.
    pub role: DeviceRole,
    /// Backend that serves it: "sim", "net", "openhaptics".
    pub backend: String,
    /// Serial number or another identifier; empty when unknown.
    pub serial: String,
    /// Lower corner of the nominal workspace box, base frame, m.
    pub workspace_min_m: Vec3,
    /// Upper corner of the nominal workspace box, base frame, m.
    pub workspace_max_m: Vec3,
    /// Peak force the device may render, N (norm of the tip force).
    pub peak_force_n: f64,
    /// Force the device may render continuously (thermal limit), N.
    pub continuous_force_n: f64,
    /// Position resolution at the tip, m.
    pub position_resolution_m: f64,
    /// Rate at which the device servo loop runs, Hz.
    pub servo_rate_hz: f64,
    /// Highest stiffness the device renders stably, N/m (per axis).
    pub max_stiffness_n_per_m: f64,
    /// Highest damping the device renders stably, N·s/m (per axis).
    pub max_damping_ns_per_m: f64,
    /// Number of stylus buttons.
    pub buttons: u8,
    /// Whether the device senses a gimbal orientation.
    pub has_gimbal: bool,
}

impl DeviceInfo {
    /// Nominal figures of a PHANToM Omni: workspace 160 × 120 × 70 mm, 3.3 N peak, 0.88 N
    /// continuous, 0.055 mm resolution, 1 kHz servo, two buttons, 6-DOF sensing.
    pub fn phantom_omni(name: &str, backend: &str) -> Self {
        let half = Vec3::new(0.160, 0.120, 0.070) / 2.0;
        Self {
            name: name.to_owned(),
            model: DeviceModel::PhantomOmni,
            role: DeviceRole::Master,
            backend: backend.to_owned(),
            serial: String::new(),
            workspace_min_m: -half,
            workspace_max_m: half,
            peak_force_n: 3.3,
            continuous_force_n: 0.88,
            position_resolution_m: 0.055e-3,
            servo_rate_hz: 1000.0,
            max_stiffness_n_per_m: 1020.0,
            max_damping_ns_per_m: 5.0,
            buttons: 2,
            has_gimbal: true,
        }
    }

    /// Nominal figures of a PHANToM Premium 1.5A: workspace 381 × 267 × 191 mm, 8.5 N peak,
    /// 1.4 N continuous, 0.03 mm resolution, 1 kHz servo, 3 actuated DOF.
    pub fn phantom_premium_15a(name: &str, backend: &str) -> Self {
        let half = Vec3::new(0.381, 0.267, 0.191) / 2.0;
        Self {
            name: name.to_owned(),
            model: DeviceModel::PhantomPremium15A,
            role: DeviceRole::Slave,
            backend: backend.to_owned(),
            serial: String::new(),
            workspace_min_m: -half,
            workspace_max_m: half,
            peak_force_n: 8.5,
            continuous_force_n: 1.4,
            position_resolution_m: 0.03e-3,
            servo_rate_hz: 1000.0,
            max_stiffness_n_per_m: 3500.0,
            max_damping_ns_per_m: 30.0,
            buttons: 1,
            has_gimbal: false,
        }
    }

    /// Whether `p` lies inside the workspace box (edges included).
    pub fn in_workspace(&self, p: &Vec3) -> bool {
        (0..3).all(|i| p[i] >= self.workspace_min_m[i] && p[i] <= self.workspace_max_m[i])
    }

    /// The servo period, s.
    pub fn servo_period_s(&self) -> f64 {
        1.0 / self.servo_rate_hz
    }
}

/// Lifecycle state of a device.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum DeviceStatus {
    /// Not opened (or closed).
    Closed,
    /// Opened, not calibrated.
    Opened,
    /// Calibrated; forces off.
    Calibrated,
    /// Forces on: commands are accepted.
    Enabled,
    /// The device stopped on a fault; it must be disabled (and possibly recalibrated) to recover.
    Fault(ErrorKind),
}

/// Stylus buttons, one bit each: bit 0 the front (primary) button, bit 1 the rear one.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Buttons(pub u8);

impl Buttons {
    /// The front (primary) stylus button.
    pub const PRIMARY: u8 = 1;
    /// The rear (secondary) stylus button.
    pub const SECONDARY: u8 = 2;
    /// Whether the button with mask `mask` is pressed.
    pub fn pressed(self, mask: u8) -> bool {
        self.0 & mask != 0
    }
    /// Whether the primary button is pressed.
    pub fn primary(self) -> bool {
        self.pressed(Self::PRIMARY)
    }
    /// Whether the secondary button is pressed.
    pub fn secondary(self) -> bool {
        self.pressed(Self::SECONDARY)
    }
}

/// What the master senses, in the master base frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MasterState {
    /// When.
    pub stamp: Stamp,
    /// Stylus tip position, m.
    pub position_m: Vec3,
    /// Stylus tip velocity, m/s.
    pub velocity_mps: Vec3,
    /// Gimbal orientation of the stylus.
    pub orientation: nalgebra::UnitQuaternion<f64>,
    /// Buttons pressed.
    pub buttons: Buttons,
    /// Whether the stylus sits in the inkwell (calibration switch).
    pub in_inkwell: bool,
    /// Force actually rendered at the tip after device limits, N.
    pub force_n: Vec3,
}

impl Default for MasterState {
    fn default() -> Self {
        Self {
            stamp: Stamp::default(),
            position_m: Vec3::zeros(),
            velocity_mps: Vec3::zeros(),
            orientation: nalgebra::UnitQuaternion::identity(),
            buttons: Buttons::default(),
            in_inkwell: false,
            force_n: Vec3::zeros(),
        }
    }
}

/// What the slave senses, in the slave base frame.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct SlaveState {
    /// When.
    pub stamp: Stamp,
    /// End-effector (peg tip) position, m.
    pub position_m: Vec3,
    /// End-effector velocity, m/s.
    pub velocity_mps: Vec3,
    /// Joint angles (base yaw, shoulder, elbow), rad.
    pub joint_rad: [f64; 3],
    /// Joint velocities, rad/s.
    pub joint_velocity_radps: [f64; 3],
    /// Force the environment exerts on the end effector (contact), N. Zero in free space.
    pub contact_force_n: Vec3,
    /// Force the motors apply at the tip after saturation, N.
    pub applied_force_n: Vec3,
    /// Whether a motor saturated (peak or thermal limit) during the last servo period.
    pub saturated: bool,
}

/// The contact force estimated from the force an impedance-controlled slave rendered, N:
///
/// ```text
/// F̂_contact = −F_applied,    F_applied = sat(K (x_d − x) + D (v_d − v) + F_ff)
/// ```
///
/// A slave without a force sensor (the Premium 1.5A) knows only what its motors push. At rest in
/// contact the environment balances that push, so its reaction is the opposite of the rendered
/// force; in free motion the estimate also carries the force that accelerates the arm and
/// overcomes friction, so it **over**states contact (never understates it while the arm is held
/// still against an obstacle). The OpenHaptics slave reports it, and the simulated slave reports
/// it by default so that simulated runs see what the hardware sees.
pub fn contact_estimate_n(applied_force_n: &Vec3) -> Vec3 {
    -applied_force_n
}

/// The force the master renders, master base frame.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct MasterCommand {
    /// Force at the stylus tip, N.
    pub force_n: Vec3,
}

impl MasterCommand {
    /// No force.
    pub fn zero() -> Self {
        Self::default()
    }

    /// Check the command against the device: finite and within the peak force.
    pub fn validate(&self, info: &DeviceInfo) -> Result<(), DeviceError> {
        if !self.force_n.iter().all(|v| v.is_finite()) {
            return Err(DeviceError::new(
                ErrorKind::InvalidCommand,
                "master force is not finite",
            ));
        }
        if self.force_n.norm() > info.peak_force_n * (1.0 + 1e-9) {
            return Err(DeviceError::new(
                ErrorKind::LimitExceeded,
                "master force above the peak force",
            ));
        }
        Ok(())
    }
}

/// An impedance command for the slave, slave base frame. The device closes
/// `F = K (x_d − x) + D (v_d − v) + F_ff` at its servo rate with its freshest state; `K` and `D`
/// are diagonal (per axis). A pure force command has `K = D = 0`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ImpedanceCommand {
    /// Setpoint position `x_d`, m.
    pub position_m: Vec3,
    /// Setpoint velocity `v_d`, m/s.
    pub velocity_mps: Vec3,
    /// Diagonal stiffness `K`, N/m.
    pub stiffness_n_per_m: Vec3,
    /// Diagonal damping `D`, N·s/m.
    pub damping_ns_per_m: Vec3,
    /// Feed-forward force `F_ff`, N.
    pub feedforward_n: Vec3,
}

impl ImpedanceCommand {
    /// Hold `position_m` at rest with stiffness `k` and damping `d`.
    pub fn hold(position_m: Vec3, k: Vec3, d: Vec3) -> Self {
        Self {
            position_m,
            velocity_mps: Vec3::zeros(),
            stiffness_n_per_m: k,
            damping_ns_per_m: d,
            feedforward_n: Vec3::zeros(),
        }
    }

    /// A pure force command (`K = D = 0`).
    pub fn force(force_n: Vec3) -> Self {
        Self {
            position_m: Vec3::zeros(),
            velocity_mps: Vec3::zeros(),
            stiffness_n_per_m: Vec3::zeros(),
            damping_ns_per_m: Vec3::zeros(),
            feedforward_n: force_n,
        }
    }

    /// The force this command asks for at state (`x`, `v`), before device limits, N.
    pub fn force_at(&self, x: &Vec3, v: &Vec3) -> Vec3 {
        self.stiffness_n_per_m.component_mul(&(self.position_m - x))
            + self
                .damping_ns_per_m
                .component_mul(&(self.velocity_mps - v))
            + self.feedforward_n
    }
}

/// What the slave is told each tick.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum SlaveCommand {
    /// Motors apply no force.
    Idle,
    /// Track an impedance setpoint.
    Impedance(ImpedanceCommand),
}

impl SlaveCommand {
    /// Check the command against the device: every value finite, gains non-negative and within
    /// the device's stable range, feed-forward within the peak force, setpoint (when stiffness is
    /// non-zero) inside the workspace box.
    pub fn validate(&self, info: &DeviceInfo) -> Result<(), DeviceError> {
        let SlaveCommand::Impedance(c) = self else {
            return Ok(());
        };
        let vs = [
            &c.position_m,
            &c.velocity_mps,
            &c.stiffness_n_per_m,
            &c.damping_ns_per_m,
            &c.feedforward_n,
        ];
        if !vs.iter().all(|v| v.iter().all(|x| x.is_finite())) {
            return Err(DeviceError::new(
                ErrorKind::InvalidCommand,
                "slave command is not finite",
            ));
        }
        if c.stiffness_n_per_m
            .iter()
            .chain(c.damping_ns_per_m.iter())
            .any(|&g| g < 0.0)
        {
            return Err(DeviceError::new(
                ErrorKind::InvalidCommand,
                "negative stiffness or damping",
            ));
        }
        if c.stiffness_n_per_m.max() > info.max_stiffness_n_per_m {
            return Err(DeviceError::new(
                ErrorKind::LimitExceeded,
                "stiffness above the device's maximum",
            ));
        }
        if c.damping_ns_per_m.max() > info.max_damping_ns_per_m {
            return Err(DeviceError::new(
                ErrorKind::LimitExceeded,
                "damping above the device's maximum",
            ));
        }
        if c.feedforward_n.norm() > info.peak_force_n * (1.0 + 1e-9) {
            return Err(DeviceError::new(
                ErrorKind::LimitExceeded,
                "feed-forward force above the peak force",
            ));
        }
        if c.stiffness_n_per_m.max() > 0.0 && !info.in_workspace(&c.position_m) {
            return Err(DeviceError::new(
                ErrorKind::LimitExceeded,
                "setpoint outside the workspace",
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nan_and_oversized_commands_are_refused_with_the_right_kind() {
        let info = DeviceInfo::phantom_premium_15a("slave", "test");
        let mut c = ImpedanceCommand::hold(Vec3::zeros(), Vec3::repeat(100.0), Vec3::repeat(1.0));
        assert!(SlaveCommand::Impedance(c).validate(&info).is_ok());
        c.position_m.x = f64::NAN;
        assert_eq!(
            SlaveCommand::Impedance(c)
                .validate(&info)
                .map_err(|e| e.kind),
            Err(ErrorKind::InvalidCommand)
        );
        let c = ImpedanceCommand::force(Vec3::new(0.0, 9.0, 0.0));
        assert_eq!(
            SlaveCommand::Impedance(c)
                .validate(&info)
                .map_err(|e| e.kind),
            Err(ErrorKind::LimitExceeded)
        );
        let c =
            ImpedanceCommand::hold(Vec3::new(1.0, 0.0, 0.0), Vec3::repeat(100.0), Vec3::zeros());
        assert_eq!(
            SlaveCommand::Impedance(c)
                .validate(&info)
                .map_err(|e| e.kind),
            Err(ErrorKind::LimitExceeded)
        );
        let m = MasterCommand {
            force_n: Vec3::new(3.4, 0.0, 0.0),
        };
        let omni = DeviceInfo::phantom_omni("m", "test");
        assert_eq!(
            m.validate(&omni).map_err(|e| e.kind),
            Err(ErrorKind::LimitExceeded)
        );
    }

    #[test]
    fn impedance_force_is_spring_plus_damper_plus_feedforward() {
        let c = ImpedanceCommand {
            position_m: Vec3::new(0.01, 0.0, 0.0),
            velocity_mps: Vec3::zeros(),
            stiffness_n_per_m: Vec3::repeat(200.0),
            damping_ns_per_m: Vec3::repeat(2.0),
            feedforward_n: Vec3::new(0.0, 0.5, 0.0),
        };
        let f = c.force_at(&Vec3::zeros(), &Vec3::new(0.0, 0.0, 0.1));
        assert!((f - Vec3::new(2.0, 0.5, -0.2)).norm() < 1e-12);
    }
}
