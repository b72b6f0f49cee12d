//! # reprise-cell — a teleoperation cell as a library
//!
//! Everything between a configuration file and a finished session, for the command line and for
//! anyone embedding Reprise: the cell's configuration ([`Config`]: the runtime's sections plus
//! which backend serves each device), device assembly ([`devices::build`]: simulated, network,
//! OpenHaptics in this process), **one** session runner ([`session::Session`] with pluggable
//! [`session::Driver`]s: recording takes, handing the slave over to a skill and taking it back),
//! the analysis of a log ([`analysis`]: switches, autonomous runs, holes per cycle), and the two
//! programs built from them on the simulator: the paper's Table I ([`experiment`]) and the
//! whole pipeline ([`demo`]), with their figures ([`plot`]).
//!
//! ```no_run
//! use reprise_cell::session::{HandOver, Session};
//! use reprise_cell::{devices, Config};
//! use reprise_runtime::{clock_for, RunLimit};
//! use std::path::Path;
//! # fn main() -> reprise_cell::Result<()> {
//! let cfg = Config::load(Path::new("cell.toml"))?;
//! let skill = reprise_learn::skill_file::load(Path::new("peg.rskill"))?;
//! let clock = clock_for(&cfg.control_loop);
//! let mut devs = devices::build(&cfg, clock.time_source(), true)?;
//! devs.start()?;
//! let mut session = Session::new(&cfg, devs, clock, Path::new("run.rlog"), "a run")?;
//! session.set_skill(&skill)?;
//! let out = session.run(HandOver::new(&[2]), RunLimit::duration_s(120.0), &mut |_| {})?;
//! println!("{} ticks, log {}", out.stats.ticks, out.log.display());
//! # Ok(()) }
//! ```
//!
//! Every fallible function returns [`Result`] with a [`CellError`] that names the step that
//! failed and keeps its cause.

#![cfg_attr(test, allow(clippy::unwrap_used, clippy::expect_used))]

pub mod adapt;
pub mod analysis;
pub mod bringup;
pub mod config;
pub mod demo;
pub mod devices;
pub mod error;
pub mod experiment;
pub mod moved_plate;
pub mod plot;
pub mod session;
pub mod viewing;

pub use config::{Config, ConfigError, DeviceConfig};
pub use error::{CellError, Result};
