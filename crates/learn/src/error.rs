//! Errors of the learning core. Every message says what was wrong and where.

use std::path::PathBuf;

/// Where in a demonstration file a problem was found.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Location {
    /// The file (or a caller-given name for in-memory data).
    pub file: PathBuf,
    /// 1-based line number; 0 when the problem concerns the whole file.
    pub line: usize,
}

impl std::fmt::Display for Location {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.line == 0 {
            write!(f, "{}", self.file.display())
        } else {
            write!(f, "{}:{}", self.file.display(), self.line)
        }
    }
}

/// Everything that can go wrong while reading demonstrations, learning, or using a skill.
#[non_exhaustive]
#[derive(Debug, thiserror::Error)]
pub enum LearnError {
    /// A demonstration file could not be read at all.
    #[error("{path}: cannot read: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// A demonstration file is malformed.
    #[error("{at}: {reason}")]
    Demo {
        /// File and line.
        at: Location,
        /// What is wrong, and what to do.
        reason: String,
    },
    /// Demonstrations do not agree with one another (DOF names, count).
    #[error("{0}")]
    Inconsistent(String),
    /// A learning option is out of range.
    #[error("invalid option: {0}")]
    InvalidOption(String),
    /// The numerics failed (e.g. a covariance that no regularisation makes positive definite).
    #[error("numerical failure: {0}")]
    Numerical(String),
    /// A skill file is corrupt, truncated, of a future version, or not a skill file.
    #[error("{path}: {reason}")]
    SkillFile {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A skill is asked for something it cannot do (wrong DOF count, bad duration, ...).
    #[error("{0}")]
    Usage(String),
}

/// Result alias of this crate.
pub type Result<T> = std::result::Result<T, LearnError>;
