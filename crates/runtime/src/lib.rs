//! # reprise-runtime — the real-time side of Reprise
//!
//! The 1 kHz loop, its clocks, the recorder and replayer, the controllers (hold, teleoperation
//! coupling, replay, skill executor), the safety layer and the supervisor that chooses which
//! controller commands the slave. The runtime meets hardware only through `reprise-hal` traits.

pub mod tick;

pub use tick::{Cause, Event, Events, Mode, TickHandler, TickInput, TickOutput, TripReason};
pub mod config;
pub mod safety;
pub mod supervisor;
pub mod teleop;

pub use config::Config;
