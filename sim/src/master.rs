//! The simulated PHANToM Omni: a stylus the simulated operator's hand moves, rendering the
//! commanded force to that hand.
//!
//! **Mechanics** (master base frame, per physics substep). The stylus is a point mass `m_s` with
//! viscous and Coulomb friction and stiff walls just outside the nominal workspace (the arm's
//! mechanical stops). A gripping hand adds its mass `m_h` and pulls the stylus towards the
//! operator's intended position `x_h` through the arm's muscle stiffness and damping:
//!
//! ```text
//! (m_s + g m_h) ẍ = F_render + g (K_h (x_h − x) + D_h (ẋ_h − ẋ) + F_push) − b ẋ + F_walls
//! ```
//!
//! with `g = 1` while the hand grips, `0` once it lets go. Coulomb friction is applied implicitly
//! as in `arm.rs`. The rendered force acts on hand and stylus together, so the operator feels it
//! as a deflection `F / K_h` from where it meant to be.
//!
//! **Servo loop** (every `T`, 1 ms): the hand driver (the [`SimOperator`](crate::SimOperator) or
//! any [`HandDriver`]) is stepped, the rendered force is the last accepted command limited by the
//! peak force ramping to the continuous force (`reprise_hal::thermal`), then the physics runs `substeps` steps and
//! the sensors are sampled: position quantised per axis to the device resolution, velocity from the
//! filtered difference (`encoder.rs`), buttons from the hand, `in_inkwell` when the stylus is
//! within `inkwell_radius_m` of the inkwell. The gimbal reports the identity orientation (the task
//! is 3-DOF).
//!
//! **Time** as for the slave (`slave.rs`): `read`, `command` and `sync` integrate up to
//! `time.now_ns()`.

use crate::encoder::{quantise_vec, VelocityFilter};
use crate::SimError;
use reprise_hal::lifecycle::Lifecycle;
use reprise_hal::ThermalBudget;
use reprise_hal::{
    Buttons, Device, DeviceError, DeviceInfo, DeviceStatus, ErrorKind, Master, MasterCommand,
    MasterState, SharedTime, Stamp, Vec3,
};
use serde::{Deserialize, Serialize};

/// What the hand knows of the stylus at a servo tick (proprioception, not the device's sensors).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StylusSense {
    /// True stylus position, master base frame, m.
    pub position_m: Vec3,
    /// True stylus velocity, m/s.
    pub velocity_mps: Vec3,
    /// Force the device renders now, N.
    pub rendered_n: Vec3,
    /// Whether the hand grips the stylus.
    pub gripped: bool,
}

/// What the hand does until the next servo tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct HandCommand {
    /// Whether the hand grips the stylus (false: the stylus is free).
    pub grip: bool,
    /// Where the operator means the stylus tip to be, master base frame, m.
    pub target_m: Vec3,
    /// Extra force the hand pushes with, N (for take-over).
    pub push_n: Vec3,
    /// Buttons held down.
    pub buttons: Buttons,
}

/// Something that moves the simulated stylus: the simulated operator, or a test's script.
pub trait HandDriver: Send {
    /// Decide the hand's action at servo tick time `t_s` (seconds on the device's time source).
    fn step(&mut self, t_s: f64, stylus: &StylusSense) -> HandCommand;
}

/// Figures of the simulated master beyond its [`DeviceInfo`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimMasterConfig {
    /// Device description; default: the Omni's.
    pub info: DeviceInfo,
    /// Apparent mass of the stylus at the tip, kg (default 45 g).
    pub stylus_mass_kg: f64,
    /// Viscous friction of the mechanism, N·s/m (default 0.3).
    pub viscous_ns_per_m: f64,
    /// Coulomb friction of the mechanism, N (default 0.04).
    pub coulomb_n: f64,
    /// Effective mass of the operator's hand and forearm, kg (default 0.3).
    pub hand_mass_kg: f64,
    /// Stiffness of the operator's arm about the intended position, N/m (default 300).
    pub hand_stiffness_n_per_m: f64,
    /// Damping of the operator's arm, N·s/m (default 14: about 0.7 of critical with the masses).
    pub hand_damping_ns_per_m: f64,
    /// Stiffness of the mechanical stops beyond the workspace, N/m (default 3000).
    pub wall_stiffness_n_per_m: f64,
    /// How far beyond the workspace box the stops are, m (default 5 mm).
    pub wall_margin_m: f64,
    /// Where the inkwell holds the stylus tip, m.
    pub inkwell_m: Vec3,
    /// Distance from the inkwell within which the stylus counts as in it, m (default 3 mm).
    pub inkwell_radius_m: f64,
    /// Where the stylus starts (default: in the inkwell), m.
    pub initial_position_m: Option<Vec3>,
    /// Physics steps per servo period (default 2).
    pub substeps: u32,
    /// Cutoff of the velocity estimate, Hz (default 200).
    pub velocity_cutoff_hz: f64,
    /// How long the peak force lasts from cold before the limit has ramped to the continuous
    /// force, s: the `t_p` of the HAL's thermal model (default 2, as the hardware backend).
    pub thermal_peak_time_s: f64,
    /// Whether positions quantise to the resolution (default true).
    pub quantise: bool,
    /// Longest gap integrated in one call, s (default 10).
    pub max_catch_up_s: f64,
}

impl Default for SimMasterConfig {
    fn default() -> Self {
        Self {
            info: DeviceInfo::phantom_omni("sim-omni", "sim"),
            stylus_mass_kg: 0.045,
            viscous_ns_per_m: 0.3,
            coulomb_n: 0.04,
            hand_mass_kg: 0.3,
            hand_stiffness_n_per_m: 300.0,
            hand_damping_ns_per_m: 14.0,
            wall_stiffness_n_per_m: 3000.0,
            wall_margin_m: 0.005,
            inkwell_m: Vec3::new(0.0, -0.045, 0.025),
            inkwell_radius_m: 0.003,
            initial_position_m: None,
            substeps: 2,
            velocity_cutoff_hz: 200.0,
            thermal_peak_time_s: 2.0,
            quantise: true,
            max_catch_up_s: 10.0,
        }
    }
}

/// Counters a test can look at.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct MasterCounters {
    /// Servo periods run.
    pub ticks: u64,
    /// Commands accepted.
    pub accepted: u64,
    /// Commands refused.
    pub refused: u64,
    /// Servo periods in which the continuous budget scaled the force down.
    pub thermal_limited_ticks: u64,
    /// Servo periods skipped by a catch-up gap.
    pub skipped_ticks: u64,
}

/// The simulated Omni (module docs).
pub struct SimMaster {
    cfg: SimMasterConfig,
    time: SharedTime,
    life: Lifecycle,
    driver: Option<Box<dyn HandDriver>>,
    period_ns: u64,
    last_tick_ns: u64,
    x: Vec3,
    v: Vec3,
    hand: HandCommand,
    hand_target_velocity: Vec3,
    command: MasterCommand,
    rendered_n: Vec3,
    thermal: ThermalBudget,
    velocity: VelocityFilter,
    state: MasterState,
    counters: MasterCounters,
}

impl std::fmt::Debug for SimMaster {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimMaster")
            .field("status", &self.life.status())
            .field("state", &self.state)
            .field("counters", &self.counters)
            .finish_non_exhaustive()
    }
}

impl SimMaster {
    /// A closed master on `time`, stylus at rest in the inkwell (or at `initial_position_m`), no
    /// hand on it.
    pub fn new(cfg: SimMasterConfig, time: SharedTime) -> Result<Self, SimError> {
        let info = &cfg.info;
        if !(info.servo_rate_hz.is_finite() && info.servo_rate_hz > 0.0 && cfg.substeps > 0) {
            return Err(SimError::Config("servo rate and substeps must be positive"));
        }
        let masses = [
            cfg.stylus_mass_kg,
            cfg.hand_mass_kg,
            cfg.thermal_peak_time_s,
        ];
        if !masses.iter().all(|m| m.is_finite() && *m > 0.0) {
            return Err(SimError::Config(
                "masses and thermal peak time must be positive",
            ));
        }
        let period_s = 1.0 / info.servo_rate_hz;
        let x = cfg.initial_position_m.unwrap_or(cfg.inkwell_m);
        if !x.iter().all(|v| v.is_finite()) {
            return Err(SimError::Config("initial stylus position must be finite"));
        }
        let now = time.now_ns();
        let mut m = Self {
            life: Lifecycle::new(),
            driver: None,
            period_ns: (1e9 * period_s).round().max(1.0) as u64,
            last_tick_ns: now,
            x,
            v: Vec3::zeros(),
            hand: HandCommand {
                grip: false,
                target_m: x,
                ..HandCommand::default()
            },
            hand_target_velocity: Vec3::zeros(),
            command: MasterCommand::zero(),
            rendered_n: Vec3::zeros(),
            thermal: ThermalBudget::new(
                info.peak_force_n,
                info.continuous_force_n,
                cfg.thermal_peak_time_s,
            ),
            velocity: VelocityFilter::new(period_s, cfg.velocity_cutoff_hz),
            state: MasterState::default(),
            counters: MasterCounters::default(),
            time,
            cfg,
        };
        m.sense();
        m.velocity.reset();
        Ok(m)
    }

    /// The same master with `driver` moving the hand.
    pub fn with_driver(mut self, driver: Box<dyn HandDriver>) -> Self {
        self.driver = Some(driver);
        self
    }

    /// Replace the hand driver (`None`: no hand, the stylus is free).
    pub fn set_driver(&mut self, driver: Option<Box<dyn HandDriver>>) {
        self.sync();
        self.driver = driver;
        if self.driver.is_none() {
            self.hand.grip = false;
            self.hand.buttons = Buttons::default();
        }
    }

    /// The configuration.
    pub fn config(&self) -> &SimMasterConfig {
        &self.cfg
    }

    /// Counters.
    pub fn counters(&self) -> MasterCounters {
        self.counters
    }

    /// The true stylus position, m.
    pub fn true_position_m(&self) -> Vec3 {
        self.x
    }

    /// The force rendered now, after limits, N.
    pub fn rendered_force_n(&self) -> Vec3 {
        self.rendered_n
    }

    /// The fraction of the thermal budget in use, 0 (cold) to 1 (derated to continuous).
    pub fn thermal_used_fraction(&self) -> f64 {
        self.thermal.used_fraction()
    }

    /// Make the device fault with `kind` (force off until `disable`).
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

    fn servo_period(&mut self) {
        let period_s = self.period_ns as f64 * 1e-9;
        let t_s = self.last_tick_ns as f64 * 1e-9;
        // Hand.
        if let Some(driver) = self.driver.as_mut() {
            let sense = StylusSense {
                position_m: self.x,
                velocity_mps: self.v,
                rendered_n: self.rendered_n,
                gripped: self.hand.grip,
            };
            let next = driver.step(t_s, &sense);
            let sane = next
                .target_m
                .iter()
                .chain(next.push_n.iter())
                .all(|v| v.is_finite());
            if sane {
                self.hand_target_velocity = if next.grip && self.hand.grip {
                    (next.target_m - self.hand.target_m) / period_s
                } else {
                    Vec3::zeros()
                };
                self.hand = next;
            }
        }
        // Rendered force for this period.
        self.rendered_n = if self.life.is_enabled() {
            let f = self.command.force_n;
            let allowed = self.cfg.info.peak_force_n.min(self.thermal.limit_n());
            let n = f.norm();
            if n > allowed {
                self.counters.thermal_limited_ticks += 1;
                f * (allowed / n)
            } else {
                f
            }
        } else {
            Vec3::zeros()
        };
        self.thermal.heat(self.rendered_n.norm(), period_s);
        // Physics.
        let n = self.cfg.substeps.max(1);
        let dt = period_s / f64::from(n);
        let c = &self.cfg;
        let grip = self.hand.grip;
        let mass = c.stylus_mass_kg + if grip { c.hand_mass_kg } else { 0.0 };
        let lo = c.info.workspace_min_m - Vec3::repeat(c.wall_margin_m);
        let hi = c.info.workspace_max_m + Vec3::repeat(c.wall_margin_m);
        for _ in 0..n {
            let mut f = self.rendered_n - c.viscous_ns_per_m * self.v;
            if grip {
                f += c.hand_stiffness_n_per_m * (self.hand.target_m - self.x)
                    + c.hand_damping_ns_per_m * (self.hand_target_velocity - self.v)
                    + self.hand.push_n;
            }
            for i in 0..3 {
                if self.x[i] < lo[i] {
                    f[i] += c.wall_stiffness_n_per_m * (lo[i] - self.x[i]);
                } else if self.x[i] > hi[i] {
                    f[i] -= c.wall_stiffness_n_per_m * (self.x[i] - hi[i]);
                }
            }
            let mut v = self.v + f * (dt / mass);
            let drop = c.coulomb_n * dt / mass;
            let speed = v.norm();
            v = if speed <= drop {
                Vec3::zeros()
            } else {
                v * (1.0 - drop / speed)
            };
            self.v = v;
            self.x += v * dt;
        }
        self.last_tick_ns += self.period_ns;
        self.counters.ticks += 1;
        self.sense();
    }

    fn sense(&mut self) {
        let res = if self.cfg.quantise {
            self.cfg.info.position_resolution_m
        } else {
            0.0
        };
        let x = quantise_vec(&self.x, res);
        let v = self.velocity.update(&x);
        let buttons = if self.hand.grip {
            self.hand.buttons
        } else {
            Buttons::default()
        };
        self.state = MasterState {
            stamp: Stamp {
                device_time_ns: self.last_tick_ns,
                seq: self.counters.ticks,
            },
            position_m: x,
            velocity_mps: v,
            orientation: nalgebra::UnitQuaternion::identity(),
            buttons,
            in_inkwell: (self.x - self.cfg.inkwell_m).norm() <= self.cfg.inkwell_radius_m,
            force_n: self.rendered_n,
        };
    }
}

impl Device for SimMaster {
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
            self.command = MasterCommand::zero();
        }
        Ok(())
    }

    fn disable(&mut self) -> Result<(), DeviceError> {
        self.sync();
        self.life.disable();
        self.command = MasterCommand::zero();
        self.rendered_n = Vec3::zeros();
        self.state.force_n = Vec3::zeros();
        Ok(())
    }

    fn close(&mut self) -> Result<(), DeviceError> {
        self.disable()?;
        self.life.close();
        Ok(())
    }
}

impl Master for SimMaster {
    fn read(&mut self) -> Result<MasterState, DeviceError> {
        if let Some(e) = self.life.read_refusal() {
            return Err(e);
        }
        self.sync();
        Ok(self.state)
    }

    fn command(&mut self, cmd: &MasterCommand) -> Result<(), DeviceError> {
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
