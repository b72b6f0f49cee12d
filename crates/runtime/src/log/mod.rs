//! The log file: header, append-only checksummed frames, trailer (byte layout in
//! `docs/log-format.md`), and its reader.
//!
//! ```no_run
//! use reprise_runtime::log::read_log;
//! let log = read_log(std::path::Path::new("run.rlog")).unwrap();
//! for take in &log.takes {
//!     println!("take {}: ticks {}..={}, {:.2} s", take.index, take.start_tick, take.end_tick, take.duration_s());
//! }
//! println!("{} bytes dropped", log.recovery.bytes_dropped);
//! ```

pub mod codec;
pub mod corrections;
mod error;
mod frame;
mod header;
mod reader;
pub mod takes;
mod trailer;

pub use corrections::{find_corrections, Correction, CorrectionEnd, CorrectionStarts};
pub use error::LogError;
pub use frame::Frame;
pub use header::{software_version, LogHeader};
pub use reader::{read_log, Log, LogReader, Record, Recovery, SkippedRange, StopReason};
pub use trailer::Trailer;
