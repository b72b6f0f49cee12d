//! Errors: every backend has its own error type; callers match on [`ErrorKind`].

use serde::{Deserialize, Serialize};

/// What went wrong, independent of the backend. Callers react to this; the backend's own error
/// type keeps the details.
#[non_exhaustive]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum ErrorKind {
    /// The link to the device (USB, FireWire, parallel port, network) is lost or timed out.
    CommunicationLost,
    /// The device reported a fault (amplifier, encoder, warm motors, exceeded velocity/impulse).
    DeviceFault,
    /// An operation needs a calibrated device.
    NotCalibrated,
    /// An operation needs an enabled device (commands before `enable`).
    NotEnabled,
    /// A command exceeds the device's limits (force, workspace, stiffness); nothing was applied.
    LimitExceeded,
    /// A command is malformed: non-finite values, negative gains.
    InvalidCommand,
    /// The operation is not valid in the device's current lifecycle state.
    InvalidState,
    /// The device, its library or its driver is not available on this machine.
    Unavailable,
    /// A timer or scheduler overran or stalled.
    Timing,
    /// Anything else.
    Other,
}

impl ErrorKind {
    /// A short, stable, lower-case name (for logs and the wire).
    pub fn as_str(self) -> &'static str {
        match self {
            ErrorKind::CommunicationLost => "communication-lost",
            ErrorKind::DeviceFault => "device-fault",
            ErrorKind::NotCalibrated => "not-calibrated",
            ErrorKind::NotEnabled => "not-enabled",
            ErrorKind::LimitExceeded => "limit-exceeded",
            ErrorKind::InvalidCommand => "invalid-command",
            ErrorKind::InvalidState => "invalid-state",
            ErrorKind::Unavailable => "unavailable",
            ErrorKind::Timing => "timing",
            ErrorKind::Other => "other",
        }
    }
}

impl core::fmt::Display for ErrorKind {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The bound on every backend's error type.
pub trait Error: std::error::Error + Send + Sync + 'static {
    /// The backend-independent category of this error.
    fn kind(&self) -> ErrorKind;
}

/// A plain error carrying a kind and a static explanation. Backends with nothing richer to say
/// use it directly (it does not allocate, so it may be returned on the 1 kHz path).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{kind}: {detail}")]
pub struct DeviceError {
    /// The category.
    pub kind: ErrorKind,
    /// What happened, in words.
    pub detail: &'static str,
}

impl DeviceError {
    /// A new error of `kind` explained by `detail`.
    pub const fn new(kind: ErrorKind, detail: &'static str) -> Self {
        Self { kind, detail }
    }
}

impl Error for DeviceError {
    fn kind(&self) -> ErrorKind {
        self.kind
    }
}
