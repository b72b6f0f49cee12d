//! Errors reading and writing logs.

use std::path::PathBuf;

/// What went wrong with a log file.
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    /// An I/O error.
    #[error("log I/O error: {0}")]
    Io(#[from] std::io::Error),
    /// An I/O error on a named file.
    #[error("{path}: {source}")]
    File {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The file is not a Reprise log.
    #[error("not a Reprise log ({0})")]
    NotALog(&'static str),
    /// Written by an incompatible format version.
    #[error("log format version {0} is not supported (this build reads version {v})", v = super::codec::FORMAT_VERSION)]
    Version(u16),
    /// The header is damaged or unreadable.
    #[error("log header: {0}")]
    Header(String),
    /// The output file already exists; logs are never overwritten.
    #[error("{0} already exists; logs are never overwritten (choose another name)")]
    Exists(PathBuf),
    /// The recorder's writer thread failed or could not start.
    #[error("log writer: {0}")]
    Writer(String),
    /// A take number that the log does not have.
    #[error("take {index} does not exist (the log has {count} take(s))")]
    NoSuchTake {
        /// Requested take (0-based).
        index: usize,
        /// Number of takes.
        count: usize,
    },
    /// A correction whose frames the log does not hold.
    #[error("correction {index} spans frames the log does not have")]
    NoSuchCorrection {
        /// The correction (0-based).
        index: usize,
    },
}
