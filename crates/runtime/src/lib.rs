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
// The controllers, the supervisor that chooses among them, its commands and status, and the
// command socket that carries them.
pub mod command;
pub mod command_socket;
pub mod controller;
pub mod executor;
pub mod hold;
pub mod status;

pub use config::Config;

// The loop, its clocks and statistics, the recorder and the log.
pub mod clock;
pub mod control_loop;
pub mod export;
pub mod fake;
pub mod frame_queue;
pub mod histogram;
pub mod log;
pub mod probe;
pub mod profile;
pub mod realtime;
pub mod recorder;
pub mod replay;
pub mod skill_versions;
pub mod stats;
pub mod viz;

pub use clock::{clock_for, Clock, MonotonicClock, VirtualClock};
pub use control_loop::{ControlLoop, LoopControl, LoopThread, RunLimit};
pub use probe::{NoProbe, Probe};
pub use recorder::{Recorder, RecorderConfig, RecorderSink};
pub use stats::{LoopStats, StatsSummary};
