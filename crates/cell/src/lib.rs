//! The `reprise` library: what the command line is made of, for tests and other tools.
//!
//! - [`session`]: simulated sessions through the real runtime (record takes by teleoperation,
//!   run a learned skill through the supervisor).
//! - [`experiment`]: the paper's Table I on the simulator (`reprise experiment`).
//! - [`plot`]: the figures (`reprise plot`, and those `reprise experiment` writes).
//! - [`devices`]: the configured master and slave (sim, net, and the simulator behind the
//!   network backend on loopback).
//! - [`demo`]: the whole pipeline on the simulator (`reprise demo`).

#![cfg_attr(test, allow(clippy::unwrap_used, clippy::expect_used))]

pub mod demo;
pub mod devices;
pub mod experiment;
pub mod plot;
pub mod session;
