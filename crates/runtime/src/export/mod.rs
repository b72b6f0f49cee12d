//! Export of logs: a take to the demonstration CSV that `reprise learn` reads ([`csv`]) and a
//! whole log to MCAP for robotics viewers such as Foxglove ([`mcap`]); every take and operator
//! correction of a log at once, with a manifest ([`takes`]).

pub mod csv;
pub mod mcap;
pub mod takes;

/// Errors exporting.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// Writing the output failed.
    #[error("cannot write the export: {0}")]
    Io(#[from] std::io::Error),
    /// The log could not be read.
    #[error(transparent)]
    Log(#[from] crate::log::LogError),
    /// An unknown signal name.
    #[error("unknown signal `{0}` (known: {known})", known = csv::Signal::NAMES.join(", "))]
    UnknownSignal(String),
    /// The take has no usable row.
    #[error("take {0} has no frame with the signal `{1}`")]
    Empty(usize, &'static str),
    /// Frame times do not increase (the log is damaged).
    #[error("frame times do not increase at tick {0}")]
    NonMonotone(u64),
    /// An output file exists and overwriting was not asked for.
    #[error("{} exists (overwrite it explicitly)", .0.display())]
    Exists(std::path::PathBuf),
    /// Encoding a message or writing the MCAP container failed.
    #[error("cannot encode a message: {0}")]
    Encode(String),
    /// The viewer's messages could not be built.
    #[error(transparent)]
    Viz(#[from] crate::viz::VizError),
}
