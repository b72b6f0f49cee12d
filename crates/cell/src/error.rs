//! The cell's error: what failed, in the words of the stage that failed, with the cause kept as
//! the [`std::error::Error::source`] chain.
//!
//! Every fallible function of the crate returns [`Result`]. Errors of the crates below (device
//! backends, configuration, supervisor, log, learning) are wrapped with the step that met them
//! through [`Context`]; a value the cell itself finds wrong is a [`CellError::Invalid`].

use std::error::Error as StdError;

/// The crate's result type.
pub type Result<T, E = CellError> = std::result::Result<T, E>;

/// An error of the cell.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CellError {
    /// A step failed because of an error of a crate below; `what` says which step.
    #[error("{what}: {source}")]
    Step {
        /// The step, e.g. "cannot start the simulated slave".
        what: String,
        /// The cause.
        #[source]
        source: Box<dyn StdError + Send + Sync + 'static>,
    },
    /// A value, a file's content or a result of a stage is not what the cell needs.
    #[error("{0}")]
    Invalid(String),
    /// Something the configuration asks for is absent from this machine or this build (e.g. the
    /// OpenHaptics library); `what` says what and how to do without it.
    #[error("{0}")]
    Unavailable(String),
    /// Any other error of a crate below, as it is.
    #[error(transparent)]
    Other(Box<dyn StdError + Send + Sync + 'static>),
}

impl CellError {
    /// An error of a crate below, as it is.
    pub fn other(e: impl StdError + Send + Sync + 'static) -> Self {
        CellError::Other(Box::new(e))
    }
}

macro_rules! from_below {
    ($($t:ty),* $(,)?) => {
        $(impl From<$t> for CellError {
            fn from(e: $t) -> Self {
                CellError::Other(Box::new(e))
            }
        })*
    };
}

from_below!(
    std::io::Error,
    serde_json::Error,
    toml::de::Error,
    crate::config::ConfigError,
    reprise_hal::DeviceError,
    reprise_hal::net::NetError,
    reprise_learn::LearnError,
    reprise_learn::dtw::DtwError,
    reprise_runtime::supervisor::SupervisorError,
    reprise_runtime::log::LogError,
    reprise_runtime::export::ExportError,
    reprise_runtime::viz::VizError,
    reprise_runtime::executor::LearnedSkillError,
    reprise_runtime::control_loop::LoopPanicked,
    reprise_sim::ScoreError,
);

impl<E: StdError + Send + Sync + 'static> From<plotters::drawing::DrawingAreaErrorKind<E>>
    for CellError
{
    fn from(e: plotters::drawing::DrawingAreaErrorKind<E>) -> Self {
        CellError::Other(Box::new(e))
    }
}

/// Adds the step that failed to an error or to a missing value (`None`).
pub trait Context<T> {
    /// Wrap the error with `what`.
    fn context(self, what: impl Into<String>) -> Result<T>;
    /// Wrap the error with the step `what()` names (built only on failure).
    fn with_context<S: Into<String>>(self, what: impl FnOnce() -> S) -> Result<T>;
}

impl<T, E: StdError + Send + Sync + 'static> Context<T> for std::result::Result<T, E> {
    fn context(self, what: impl Into<String>) -> Result<T> {
        self.map_err(|e| CellError::Step {
            what: what.into(),
            source: Box::new(e),
        })
    }
    fn with_context<S: Into<String>>(self, what: impl FnOnce() -> S) -> Result<T> {
        self.map_err(|e| CellError::Step {
            what: what().into(),
            source: Box::new(e),
        })
    }
}

impl<T> Context<T> for Option<T> {
    fn context(self, what: impl Into<String>) -> Result<T> {
        self.ok_or_else(|| CellError::Invalid(what.into()))
    }
    fn with_context<S: Into<String>>(self, what: impl FnOnce() -> S) -> Result<T> {
        self.ok_or_else(|| CellError::Invalid(what().into()))
    }
}

/// Return early with a [`CellError::Invalid`] built like `format!`.
macro_rules! bail {
    ($($arg:tt)*) => {
        return Err($crate::error::CellError::Invalid(format!($($arg)*)))
    };
}
pub(crate) use bail;
