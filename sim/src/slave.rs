//! The simulated PHANToM Premium 1.5A: the arm of `arm.rs` in the world of `world.rs`, with its
//! impedance loop closed at the servo rate.
//!
//! **Servo loop** (every `T = 1 / servo_rate`, 1 ms by default), at tick `k`:
//!
//! 1. sense: encoders `q̃ = round(q / Δq) Δq` with `Δq = resolution / l` (0.03 mm at the tip),
//!    `x̃ = FK(q̃)`, velocity `ṽ` from the filtered difference of `x̃` (`encoder.rs`);
//! 2. control: `F = K (x_d − x̃) + D (v_d − ṽ) + F_ff` from the last accepted command (zero when
//!    idle, disabled or faulted);
//! 3. saturate: `|F| ≤ F_lim(H)`, the HAL's thermal limit (`reprise_hal::thermal`: the peak
//!    from cold, ramping down to the continuous force as the motors heat), then
//!    joint torques `τ = J(q̃)ᵀ F` with `|τ_i| ≤ τ_max,i` (uniform scaling keeps the direction);
//!    `saturated` is set when any of these bit;
//! 4. hold `τ` for the period while the physics runs in `substeps` steps (8 kHz by default, for the
//!    stiff contact): `M(q) q̈ = τ + J(q)ᵀ F_contact(x, v) − friction` (`arm.rs`, `contact.rs`).
//!
//! **Time**: the device runs on a [`SharedTime`]. `read`, `command` and `sync` integrate every
//! servo period from the last one up to `time.now_ns()`, so the device follows a virtual clock
//! (deterministic, as fast as the CPU allows) or the wall clock alike. A gap longer than
//! [`SimSlaveConfig::max_catch_up_s`] is skipped with the arm frozen, so a stalled caller never
//! triggers an unbounded burst of work.
//!
//! **Safety of commands**: every command is validated against the [`DeviceInfo`] before it is
//! stored; a refused command leaves the previous one in force and never reaches the motors.

use crate::arm::{ArmConfig, ArmState};
use crate::camera::SlaveView;
use crate::contact::contact_force_n;
use crate::encoder::{quantise, VelocityFilter};
use crate::world::WorldConfig;
use crate::SimError;
use reprise_hal::lifecycle::Lifecycle;
use reprise_hal::{
    contact_estimate_n, Device, DeviceError, DeviceInfo, DeviceStatus, ErrorKind, SharedTime,
    Slave, SlaveCommand, SlaveState, Stamp, ThermalBudget, Vec3,
};
use serde::{Deserialize, Serialize};

/// Figures of the simulated slave beyond its [`DeviceInfo`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimSlaveConfig {
    /// Device description (limits, resolution, servo rate); default: the Premium 1.5A's.
    pub info: DeviceInfo,
    /// Masses, friction and link lengths.
    pub arm: ArmConfig,
    /// Physics steps per servo period (default 8: 8 kHz).
    pub substeps: u32,
    /// Cutoff of the velocity estimate, Hz (default 200).
    pub velocity_cutoff_hz: f64,
    /// How long the peak force lasts from cold before the limit has ramped to the continuous
    /// force, s: the `t_p` of the HAL's thermal model (default 2, as the hardware backend).
    pub thermal_peak_time_s: f64,
    /// What `contact_force_n` reports (default: the estimate the hardware makes).
    pub contact_sensing: ContactSensing,
    /// Joint torque limits, N·m; default `F_peak · l` per joint.
    pub joint_torque_limit_nm: Option<[f64; 3]>,
    /// Where the tip starts, slave base frame, m (default 20 mm above the plate centre).
    pub initial_position_m: Vec3,
    /// Whether encoders quantise (default true).
    pub quantise: bool,
    /// Samples the [`SlaveView`] keeps (default 512: half a second at 1 kHz).
    pub view_capacity: usize,
    /// Longest gap integrated in one call, s (default 10).
    pub max_catch_up_s: f64,
}

impl Default for SimSlaveConfig {
    fn default() -> Self {
        Self {
            info: DeviceInfo::phantom_premium_15a("sim-premium", "sim"),
            arm: ArmConfig::default(),
            substeps: 8,
            velocity_cutoff_hz: 200.0,
            thermal_peak_time_s: 2.0,
            contact_sensing: ContactSensing::Estimate,
            joint_torque_limit_nm: None,
            initial_position_m: Vec3::new(0.0, -0.03, 0.0),
            quantise: true,
            view_capacity: 512,
            max_catch_up_s: 10.0,
        }
    }
}

/// What the simulated slave reports as its contact force.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ContactSensing {
    /// What the Premium 1.5A can know without a force sensor: the estimate from the force it
    /// rendered ([`contact_estimate_n`]), so simulated runs trip and feed back as hardware does.
    #[default]
    Estimate,
    /// The world's true contact force (a force sensor the hardware does not have).
    Truth,
}

/// Counters a test can look at.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SlaveCounters {
    /// Servo periods run.
    pub ticks: u64,
    /// Commands accepted (validated and stored).
    pub accepted: u64,
    /// Commands refused.
    pub refused: u64,
    /// Servo periods in which a limit (peak, thermal, joint torque) scaled the force down.
    pub saturated_ticks: u64,
    /// Servo periods skipped by a catch-up gap longer than `max_catch_up_s`.
    pub skipped_ticks: u64,
}

/// The simulated Premium 1.5A (module docs).
pub struct SimSlave {
    cfg: SimSlaveConfig,
    world: WorldConfig,
    time: SharedTime,
    life: Lifecycle,
    arm: ArmState,
    period_ns: u64,
    last_tick_ns: u64,
    command: SlaveCommand,
    tau_nm: Vec3,
    applied_n: Vec3,
    saturated: bool,
    thermal: ThermalBudget,
    velocity: VelocityFilter,
    joint_velocity: VelocityFilter,
    joint_step_rad: [f64; 3],
    torque_limit_nm: [f64; 3],
    state: SlaveState,
    view: SlaveView,
    counters: SlaveCounters,
}

impl std::fmt::Debug for SimSlave {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimSlave")
            .field("status", &self.life.status())
            .field("state", &self.state)
            .field("counters", &self.counters)
            .finish_non_exhaustive()
    }
}

impl SimSlave {
    /// A closed slave in `world`, on `time`, with its tip at `cfg.initial_position_m`.
    pub fn new(
        cfg: SimSlaveConfig,
        world: WorldConfig,
        time: SharedTime,
    ) -> Result<Self, SimError> {
        world.validate()?;
        let info = &cfg.info;
        if !(info.servo_rate_hz.is_finite() && info.servo_rate_hz > 0.0 && cfg.substeps > 0) {
            return Err(SimError::Config("servo rate and substeps must be positive"));
        }
        if !(info.peak_force_n > 0.0
            && info.continuous_force_n > 0.0
            && cfg.thermal_peak_time_s > 0.0)
        {
            return Err(SimError::Config(
                "force limits and thermal time constant must be positive",
            ));
        }
        let q = cfg.arm.kinematics.inverse(&cfg.initial_position_m)?;
        let period_s = 1.0 / info.servo_rate_hz;
        let k = &cfg.arm.kinematics;
        let res = if cfg.quantise {
            info.position_resolution_m
        } else {
            0.0
        };
        let joint_step_rad = [res / k.l1_m, res / k.l1_m, res / k.l2_m];
        let torque_limit_nm = cfg.joint_torque_limit_nm.unwrap_or([
            info.peak_force_n * k.l1_m,
            info.peak_force_n * k.l1_m,
            info.peak_force_n * k.l2_m,
        ]);
        let now = time.now_ns();
        let mut s = Self {
            world,
            life: Lifecycle::new(),
            arm: ArmState { q, qd: [0.0; 3] },
            period_ns: (1e9 * period_s).round().max(1.0) as u64,
            last_tick_ns: now,
            command: SlaveCommand::Idle,
            tau_nm: Vec3::zeros(),
            applied_n: Vec3::zeros(),
            saturated: false,
            thermal: ThermalBudget::new(
                info.peak_force_n,
                info.continuous_force_n,
                cfg.thermal_peak_time_s,
            ),
            velocity: VelocityFilter::new(period_s, cfg.velocity_cutoff_hz),
            joint_velocity: VelocityFilter::new(period_s, cfg.velocity_cutoff_hz),
            joint_step_rad,
            torque_limit_nm,
            state: SlaveState::default(),
            view: SlaveView::new(cfg.view_capacity),
            counters: SlaveCounters::default(),
            time,
            cfg,
        };
        s.sense(Vec3::zeros());
        s.velocity.reset();
        s.joint_velocity.reset();
        s.view.publish(now, &s.true_position_m());
        Ok(s)
    }

    /// The lock-free view of the true tip position the simulated operator's camera looks at.
    pub fn view(&self) -> SlaveView {
        self.view.clone()
    }

    /// The world the slave moves in.
    pub fn world(&self) -> &WorldConfig {
        &self.world
    }

    /// The configuration.
    pub fn config(&self) -> &SimSlaveConfig {
        &self.cfg
    }

    /// Counters (ticks, accepted and refused commands, saturation).
    pub fn counters(&self) -> SlaveCounters {
        self.counters
    }

    /// The true (unquantised) tip position, m.
    pub fn true_position_m(&self) -> Vec3 {
        self.cfg.arm.kinematics.forward(&self.arm.q)
    }

    /// The true tip velocity, m/s.
    pub fn true_velocity_mps(&self) -> Vec3 {
        self.cfg.arm.kinematics.jacobian(&self.arm.q) * Vec3::from(self.arm.qd)
    }

    /// The true joint state.
    pub fn arm_state(&self) -> ArmState {
        self.arm
    }

    /// The continuous-force budget's mean square force, N².
    pub fn thermal_used_fraction(&self) -> f64 {
        self.thermal.used_fraction()
    }

    /// Put the tip at `p_m` at rest (for tests and scenario set-up).
    pub fn teleport(&mut self, p_m: &Vec3) -> Result<(), SimError> {
        self.sync();
        self.arm = ArmState {
            q: self.cfg.arm.kinematics.inverse(p_m)?,
            qd: [0.0; 3],
        };
        self.velocity.reset();
        self.joint_velocity.reset();
        self.sense(Vec3::zeros());
        Ok(())
    }

    /// Make the device fault with `kind` (motors off until `disable`).
    pub fn inject_fault(&mut self, kind: ErrorKind) {
        self.sync();
        self.life.fault(kind);
    }

    /// Integrate up to the time source's present.
    pub fn sync(&mut self) {
        let now = self.time.now_ns();
        let behind = now.saturating_sub(self.last_tick_ns);
        let max_ns = (self.cfg.max_catch_up_s.max(0.0) * 1e9) as u64;
        if behind > max_ns {
            let skip = (behind - max_ns) / self.period_ns;
            self.last_tick_ns += skip * self.period_ns;
            self.counters.skipped_ticks += skip;
        }
        while self.last_tick_ns + self.period_ns <= now {
            self.servo_period();
        }
    }

    /// One servo period: physics under the held torques, then sense and control at its end.
    fn servo_period(&mut self) {
        let n = self.cfg.substeps.max(1);
        let dt = self.period_ns as f64 * 1e-9 / f64::from(n);
        let k = self.cfg.arm.kinematics;
        let mut contact_sum = Vec3::zeros();
        for _ in 0..n {
            let x = k.forward(&self.arm.q);
            let j = k.jacobian(&self.arm.q);
            let v = j * Vec3::from(self.arm.qd);
            let fc = contact_force_n(&self.world, &x, &v);
            contact_sum += fc;
            let tau = self.tau_nm + j.transpose() * fc;
            self.cfg.arm.step(&mut self.arm, &tau, dt);
        }
        self.last_tick_ns += self.period_ns;
        self.counters.ticks += 1;
        self.sense(contact_sum / f64::from(n));
        self.control();
        self.view
            .publish(self.last_tick_ns, &k.forward(&self.arm.q));
    }

    fn sense(&mut self, contact_n: Vec3) {
        let k = self.cfg.arm.kinematics;
        let q = self.arm.q;
        let qm = [
            quantise(q[0], self.joint_step_rad[0]),
            quantise(q[1], self.joint_step_rad[1]),
            quantise(q[2], self.joint_step_rad[2]),
        ];
        let x = k.forward(&qm);
        let v = self.velocity.update(&x);
        let qd = self.joint_velocity.update(&Vec3::from(qm));
        self.state = SlaveState {
            stamp: Stamp {
                device_time_ns: self.last_tick_ns,
                seq: self.counters.ticks,
            },
            position_m: x,
            velocity_mps: v,
            joint_rad: qm,
            joint_velocity_radps: [qd.x, qd.y, qd.z],
            contact_force_n: match self.cfg.contact_sensing {
                ContactSensing::Estimate => contact_estimate_n(&self.applied_n),
                ContactSensing::Truth => contact_n,
            },
            applied_force_n: self.applied_n,
            saturated: self.saturated,
        };
    }

    /// Compute the torques for the next period from the freshest state (module docs, 2–3).
    fn control(&mut self) {
        let cmd = match (self.life.is_enabled(), &self.command) {
            (true, SlaveCommand::Impedance(c)) => *c,
            _ => {
                self.tau_nm = Vec3::zeros();
                self.applied_n = Vec3::zeros();
                self.saturated = false;
                self.thermal.heat(0.0, self.period_ns as f64 * 1e-9);
                return;
            }
        };
        let period_s = self.period_ns as f64 * 1e-9;
        let info = &self.cfg.info;
        let mut f = cmd.force_at(&self.state.position_m, &self.state.velocity_mps);
        let mut saturated = false;
        let norm = f.norm();
        let allowed = info.peak_force_n.min(self.thermal.limit_n());
        if norm > allowed {
            f *= allowed / norm;
            saturated = true;
        }
        let j = self.cfg.arm.kinematics.jacobian(&self.state.joint_rad);
        let mut tau = j.transpose() * f;
        let mut scale: f64 = 1.0;
        for (t, lim) in tau.iter().zip(self.torque_limit_nm.iter()) {
            if t.abs() > *lim {
                scale = scale.min(lim / t.abs());
            }
        }
        if scale < 1.0 {
            tau *= scale;
            f *= scale;
            saturated = true;
        }
        if !f.iter().all(|v| v.is_finite()) {
            tau = Vec3::zeros();
            f = Vec3::zeros();
        }
        self.thermal.heat(f.norm(), period_s);
        self.tau_nm = tau;
        self.applied_n = f;
        self.saturated = saturated;
        if saturated {
            self.counters.saturated_ticks += 1;
        }
    }
}

impl Device for SimSlave {
    type Error = DeviceError;

    fn info(&self) -> &DeviceInfo {
        &self.cfg.info
    }

    fn status(&self) -> DeviceStatus {
        self.life.status()
    }

    fn open(&mut self) -> Result<(), DeviceError> {
        self.sync();
        self.life.open()
    }

    fn calibrate(&mut self) -> Result<(), DeviceError> {
        self.sync();
        self.life.calibrate()
    }

    fn enable(&mut self) -> Result<(), DeviceError> {
        self.sync();
        let was = self.life.is_enabled();
        self.life.enable()?;
        if !was {
            self.command = SlaveCommand::Idle;
        }
        Ok(())
    }

    fn disable(&mut self) -> Result<(), DeviceError> {
        self.sync();
        self.life.disable();
        self.command = SlaveCommand::Idle;
        self.tau_nm = Vec3::zeros();
        Ok(())
    }

    fn close(&mut self) -> Result<(), DeviceError> {
        self.disable()?;
        self.life.close();
        Ok(())
    }
}

impl Slave for SimSlave {
    fn read(&mut self) -> Result<SlaveState, DeviceError> {
        if let Some(e) = self.life.read_refusal() {
            return Err(e);
        }
        self.sync();
        Ok(self.state)
    }

    fn command(&mut self, cmd: &SlaveCommand) -> Result<(), DeviceError> {
        self.sync();
        let c = &mut self.counters;
        self.life.admit(
            cmd.validate(&self.cfg.info),
            &mut c.accepted,
            &mut c.refused,
        )?;
        self.command = *cmd;
        Ok(())
    }
}
