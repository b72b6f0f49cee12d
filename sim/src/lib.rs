//! # reprise-sim — simulated devices, world and operator (placeholder docs, see below)
#![cfg_attr(test, allow(clippy::unwrap_used, clippy::expect_used))]

pub mod arm;
pub mod camera;
pub mod contact;
pub mod cycle;
pub mod encoder;
pub mod kinematics;
mod lifecycle;
pub mod master;
pub mod noise;
pub mod slave;
pub mod thermal;
pub mod world;

pub use camera::{Camera, CameraConfig, SlaveView};
pub use cycle::{nominal_cycle, CyclePath, CycleSample, CycleShape};
pub use master::{HandCommand, HandDriver, SimMaster, SimMasterConfig, StylusSense};
pub use slave::{SimSlave, SimSlaveConfig};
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
