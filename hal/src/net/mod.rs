#![cfg_attr(test, allow(clippy::unwrap_used, clippy::expect_used))]
//! # The network backend
//!
//! A **device server** ([`DeviceServer`]) sits next to the devices and serves them over UDP; a
//! **client** ([`NetLink`], split into [`NetMaster`] and [`NetSlave`]) implements the same HAL
//! traits, so the runtime drives a remote slave or reads a remote master with no change but
//! configuration. The wire protocol — byte layouts, handshake, timers, error handling — is
//! specified in `docs/protocol.md`, well enough to write a server for other hardware from it.
//!
//! In short: every datagram is `header (48 B) ‖ bincode payload ‖ tag (16 B)`, the tag a keyed
//! BLAKE3 over header and payload with a pre-shared 32-byte key ([`Key`]). The newest sequence
//! number wins; stale, duplicated, replayed, unauthenticated, wrong-session, malformed and
//! foreign datagrams are dropped and counted by [`RejectReason`]. A watchdog at each end
//! (default 20 ms) puts the slave in hold (server) or reports the link lost (client).
//!
//! ## For users
//! ```
//! use reprise_hal::net::{ClientConfig, DeviceServer, Key, NetLink, NoDevice, Roles, ServerConfig};
//! use reprise_hal::{Device, Slave};
//! # use reprise_hal::*;
//! # struct Arm { info: DeviceInfo, status: DeviceStatus }
//! # impl Device for Arm { type Error = DeviceError;
//! #   fn info(&self) -> &DeviceInfo { &self.info } fn status(&self) -> DeviceStatus { self.status }
//! #   fn open(&mut self) -> Result<(), DeviceError> { self.status = DeviceStatus::Opened; Ok(()) }
//! #   fn calibrate(&mut self) -> Result<(), DeviceError> { self.status = DeviceStatus::Calibrated; Ok(()) }
//! #   fn enable(&mut self) -> Result<(), DeviceError> { self.status = DeviceStatus::Enabled; Ok(()) }
//! #   fn disable(&mut self) -> Result<(), DeviceError> { self.status = DeviceStatus::Calibrated; Ok(()) }
//! #   fn close(&mut self) -> Result<(), DeviceError> { self.status = DeviceStatus::Closed; Ok(()) } }
//! # impl Slave for Arm { fn read(&mut self) -> Result<SlaveState, DeviceError> { Ok(SlaveState::default()) }
//! #   fn command(&mut self, _: &SlaveCommand) -> Result<(), DeviceError> { Ok(()) } }
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! # let arm = Arm { info: DeviceInfo::phantom_premium_15a("arm", "sim"), status: DeviceStatus::Closed };
//! let key = Key::generate()?; // or Key::from_file(path)
//! // Next to the device: serve it on loopback, any free port, at 1 kHz on its own thread.
//! let server = DeviceServer::<NoDevice, _>::slave_only(ServerConfig::new(key.clone()), arm)?.spawn()?;
//! // Elsewhere: a HAL slave that is the remote arm.
//! let link = NetLink::connect(ClientConfig::new(server.local_addr(), key, Roles::Slave))?;
//! let mut slave = link.slave()?;
//! slave.start()?;
//! let state = slave.read()?;
//! # let _ = state; drop(slave); drop(link); server.stop()?;
//! # Ok(()) }
//! ```
//!
//! ## For implementers of a server for other hardware
//! Read `docs/protocol.md`; the modules [`header`], [`auth`], [`codec`] and [`message`] are the
//! reference implementation of each piece, and the attack and fuzz tests in `hal/tests/net_*.rs`
//! are the checks a new server should pass.

pub mod auth;
pub mod client;
pub mod codec;
pub mod envelope;
mod error;
pub mod header;
pub mod impair;
pub mod key;
pub mod message;
pub mod sequence;
pub mod server;
pub mod stats;
mod transport;
pub mod watchdog;

pub use client::{ClientConfig, ClientStats, NetLink, NetMaster, NetSlave, Waiter};
pub use envelope::EnvelopeConfig;
pub use error::NetError;
pub use header::{MessageKind, PROTOCOL_VERSION};
pub use impair::{Impairment, JitterDist};
pub use key::{Key, KeyError};
pub use message::{Roles, Target};
pub use server::{DeviceServer, NoDevice, ServerConfig, ServerHandle, ServerStats};
pub use stats::{LinkStats, RejectReason, RttHistogram};
pub use transport::{bind_udp, DEFAULT_SOCKET_BUFFER};
pub use watchdog::DEFAULT_WATCHDOG_NS;
