//! # reprise-sim — the simulated teleoperation cell
//!
//! Simulated PHANToM Omni ([`SimMaster`]) and PHANToM Premium 1.5A ([`SimSlave`]) implementing the
//! `reprise-hal` traits, the peg-in-hole world ([`WorldConfig`]), a simulated operator
//! ([`SimOperator`]) who performs the task through the master while watching the slave, and
//! scoring ([`score_trajectory`]). Everything is seeded and deterministic, and runs on the
//! runtime's clock ([`reprise_hal::SharedTime`]): on a [`reprise_hal::VirtualTime`] a minute of
//! operation takes a fraction of a second.
//!
//! ## Models and defaults (each file documents its equations)
//! - **Slave** (`slave.rs`, `arm.rs`, `kinematics.rs`): the PHANToM's 3-DOF chain (base yaw,
//!   shoulder, elbow driven from the base), `l1 = l2 = 0.2096 m`; point masses at tip (30 g) and
//!   elbow (25 g) plus reflected motor inertias, apparent tip mass 45–75 g; Coulomb (0.006 N·m)
//!   and viscous joint friction; no gravity (counterbalanced). The impedance loop
//!   `F = K(x_d − x̃) + D(v_d − ṽ) + F_ff` runs at 1 kHz on the quantised encoders (0.03 mm at the
//!   tip) and a 200 Hz filtered velocity, saturates at 8.5 N peak ramping down to 1.4 N continuous
//!   under the HAL's thermal model (`reprise_hal::thermal`, the one the hardware backend and the
//!   safety layer use; 2 s at the peak from cold), maps to joint torques by `Jᵀ` with joint torque
//!   limits, and holds the torques while the physics runs at 8 kHz. It reports the contact force
//!   the hardware can know, the estimate from its rendered force
//!   (`reprise_hal::contact_estimate_n`), unless `contact_sensing = "truth"` asks for the world's.
//! - **World** (`world.rs`, `contact.rs`): plate top at `y = −0.05 m`, four holes of radius 5 mm
//!   and depth 25 mm at the corners of a 60 mm square centred at `x = z = 0`, numbered
//!   counter-clockwise seen from above starting at the operator's right; peg radius 4 mm. Contact
//!   is a 20 kN/m, 15 N·s/m penalty along the direction of least penetration (bounded penetration:
//!   0.43 mm at the peak force), frictionless.
//! - **Master** (`master.rs`): a 45 g stylus with friction and stops beyond the workspace; the
//!   operator's hand (0.3 kg, 300 N/m, 14 N·s/m) pulls it towards the intended position and feels
//!   the rendered force (3.3 N peak, 0.88 N continuous budget); position quantised to 0.055 mm;
//!   two buttons; inkwell switch.
//! - **Camera** (`camera.rs`): the slave publishes its true tip position lock-free every servo
//!   period ([`SlaveView`]); the operator's [`Camera`] sees it 60 ms late at 60 frames/s with
//!   0.2 mm noise.
//! - **Operator** (`operator.rs`, `cycle.rs`, `noise.rs`): the cycle over the holes 0 → 1 → 2 → 3
//!   → 0 (period 8 s, minimum-jerk segments, 20 mm hover, 18 mm insertion), performed with per-take
//!   and within-take speed variation, smooth spatial wander away from the holes, 8–12 Hz tremor, a
//!   learning curve, alignment pauses over each hole, and a visual correction loop that copes with
//!   map errors and clutch offsets. Scripted by [`Action`]s; ground truth through [`OperatorTruth`].
//! - **Scoring** (`score.rs`): hole entries (horizontal distance ≤ clearance + 0.5 mm, depth ≥ 10 mm
//!   below the plate top), their margins, order and the distinct holes per cycle.
//!
//! ## Wiring a simulated cell
//! ```
//! use reprise_hal::{Device, Master, Slave, SlaveCommand, ImpedanceCommand, VirtualTime, Vec3};
//! use reprise_sim::*;
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let clock = VirtualTime::new();
//! let world = WorldConfig::default();
//! let mut slave = SimSlave::new(SimSlaveConfig::default(), world, clock.shared())?;
//! let script = vec![Action::Take(TakeSpec { start_hole: 0, cycles: 1, ..TakeSpec::default() })];
//! let operator = SimOperator::new(OperatorConfig::default(), world, slave.view(), script, 42);
//! let truth = operator.truth();
//! let mut master = SimMaster::new(SimMasterConfig::default(), clock.shared())?.with_driver(Box::new(operator));
//! master.start()?;
//! slave.start()?;
//! let map = reprise_hal::MasterToSlave::default();
//! for _ in 0..100 {
//!     clock.advance_by(1_000_000); // 1 ms
//!     let m = master.read()?;
//!     let _s = slave.read()?;
//!     let setpoint = map.map_position(&m.position_m);
//!     let cmd = ImpedanceCommand::hold(setpoint, Vec3::repeat(800.0), Vec3::repeat(8.0));
//!     slave.command(&SlaveCommand::Impedance(cmd))?;
//! }
//! assert!(!truth.finished());
//! # Ok(()) }
//! ```
#![cfg_attr(test, allow(clippy::unwrap_used, clippy::expect_used))]

pub mod arm;
pub mod camera;
pub mod contact;
pub mod cycle;
pub mod encoder;
pub mod kinematics;
pub mod master;
pub mod mix;
pub mod noise;
pub mod operator;
pub mod score;
pub mod slave;
pub mod world;

pub use camera::{Camera, CameraConfig, SlaveView};
pub use cycle::{nominal_cycle, CyclePath, CycleSample, CycleShape, Segment};
pub use master::{
    HandCommand, HandDriver, MasterCounters, SimMaster, SimMasterConfig, StylusSense,
};
pub use mix::{jitter_timestamps, MixPlan};
pub use operator::{Action, OperatorConfig, OperatorTruth, SimOperator, TakeSpec, TimingHabits};
pub use score::{score_trajectory, HoleEntry, Score, ScoreConfig, ScoreError};
pub use slave::{ContactSensing, SimSlave, SimSlaveConfig, SlaveCounters};
pub use world::{ContactConfig, PegConfig, PlateConfig, WorldConfig, WorldError};

/// Why a simulated device or scenario could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    /// The world's figures make no sense.
    #[error("invalid world: {0}")]
    World(#[from] WorldError),
    /// A position the arm cannot reach.
    #[error("unreachable position: {0}")]
    Reach(#[from] kinematics::IkError),
    /// Another configuration figure makes no sense.
    #[error("invalid simulator configuration: {0}")]
    Config(&'static str),
}
