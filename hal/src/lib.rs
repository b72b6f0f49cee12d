//! # reprise-hal — the device contract
//!
//! Everything in Reprise meets hardware through the traits of this crate: a haptic **master**
//! (PHANToM Omni: 6-DOF pose sensed, 3-DOF force rendered, stylus buttons, inkwell) and an
//! impedance-controlled **slave** (PHANToM Premium 1.5A: 3 actuated DOF). Simulated devices
//! (`reprise-sim`), the network backend and the OpenHaptics backend all implement them, so the
//! runtime swaps one for another by configuration alone.
//!
//! Shape, borrowed from embedded-hal: small traits, every method fallible and `&mut self`, and a
//! backend-specific error type that exposes a backend-independent [`ErrorKind`] through
//! [`Error::kind`]. Units are SI everywhere (m, s, N, rad); each backend converts in one place.
//!
//! ## For users
//! ```
//! use reprise_hal::{Device, Slave, SlaveCommand, ImpedanceCommand, Vec3, ErrorKind, Error};
//! fn hold_here<S: Slave>(slave: &mut S) -> Result<(), S::Error> {
//!     let state = slave.read()?;
//!     let cmd = ImpedanceCommand::hold(state.position_m, Vec3::repeat(300.0), Vec3::repeat(5.0));
//!     match slave.command(&SlaveCommand::Impedance(cmd)) {
//!         Err(e) if e.kind() == ErrorKind::LimitExceeded => Ok(()), // rejected, nothing applied
//!         other => other,
//!     }
//! }
//! ```
//!
//! ## For implementers
//! - `read` returns the freshest state and never blocks longer than one servo period; it stamps the
//!   state with the device time and a sequence number that increases by one per new sample.
//! - `command` validates with [`SlaveCommand::validate`] / [`MasterCommand::validate`] against the
//!   device's [`DeviceInfo`] before anything reaches an actuator, and refuses commands unless the
//!   device is [`DeviceStatus::Enabled`].
//! - The slave closes the impedance loop itself, at its servo rate, with its freshest measurement.
//! - Lifecycle: `open → calibrate → enable ⇄ disable → close`; `status` is cheap and never fails.
//!   The rules (what is refused, with which kind) are in [`lifecycle`]; keep a
//!   [`lifecycle::Lifecycle`] rather than writing them again.
//! - Steady-state `read`/`command` must not allocate: the 1 kHz loop calls them every tick.
//! - Run the shared conformance suite in [`conformance`] against the backend.

pub mod conformance;
mod device;
mod error;
pub mod frames;
pub mod lifecycle;
pub mod net;
pub mod openhaptics;
pub mod thermal;
mod time;
mod types;

pub use device::{Device, Master, Slave};
pub use error::{DeviceError, Error, ErrorKind};
pub use frames::MasterToSlave;
pub use thermal::ThermalBudget;
pub use time::{MonotonicTime, SharedTime, TimeSource, VirtualTime};
pub use types::*;
