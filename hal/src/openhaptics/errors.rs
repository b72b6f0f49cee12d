//! HD error codes → HAL [`ErrorKind`]s, and the backend's error type.

use super::ffi::*;
use crate::error::{DeviceError, Error, ErrorKind};

/// The HAL kind of an HD error code. Every code of `hdDefines.h` is listed; an unknown code is
/// [`ErrorKind::Other`].
///
/// | HD code | kind | why |
/// |---|---|---|
/// | `HD_COMM_ERROR` | CommunicationLost | the USB/FireWire/parallel link dropped packets |
/// | `HD_COMM_CONFIG_ERROR` | Unavailable | no device answers under that configuration (name, port, driver) |
/// | `HD_DEVICE_FAULT`, `HD_FORCE_ERROR` | DeviceFault | amplifier or encoder fault |
/// | `HD_WARM_MOTORS` | DeviceFault | the device's own thermal protection cut in |
/// | `HD_EXCEEDED_MAX_FORCE`, `…_FORCE_IMPULSE`, `…_VELOCITY` | DeviceFault | a device safety trip: the motors were cut |
/// | `HD_TIMER_ERROR`, `HD_FRAME_ERROR`, `HD_SCHEDULER_FULL` | Timing | the servo scheduler overran or cannot run the loop |
/// | `HD_INVALID_OPERATION`, `HD_DEVICE_ALREADY_INITIATED`, `HD_BAD_HANDLE`, `HD_ILLEGAL_BEGIN`, `HD_ILLEGAL_END` | InvalidState | a call out of order for the device's state |
/// | `HD_INVALID_LICENSE` | Unavailable | the SDK refuses to run |
/// | `HD_INVALID_ENUM`, `HD_INVALID_VALUE`, `HD_INVALID_INPUT_TYPE`, `HD_INVALID_PRIORITY` | Other | a parameter this backend passed is not supported by the library |
pub fn kind_of(code: HdErrorCode) -> ErrorKind {
    match code {
        HD_COMM_ERROR => ErrorKind::CommunicationLost,
        HD_COMM_CONFIG_ERROR | HD_INVALID_LICENSE => ErrorKind::Unavailable,
        HD_DEVICE_FAULT
        | HD_FORCE_ERROR
        | HD_WARM_MOTORS
        | HD_EXCEEDED_MAX_FORCE
        | HD_EXCEEDED_MAX_FORCE_IMPULSE
        | HD_EXCEEDED_MAX_VELOCITY => ErrorKind::DeviceFault,
        HD_TIMER_ERROR | HD_FRAME_ERROR | HD_SCHEDULER_FULL => ErrorKind::Timing,
        HD_INVALID_OPERATION
        | HD_DEVICE_ALREADY_INITIATED
        | HD_BAD_HANDLE
        | HD_ILLEGAL_BEGIN
        | HD_ILLEGAL_END => ErrorKind::InvalidState,
        _ => ErrorKind::Other,
    }
}

/// The name of an HD error code as in `hdDefines.h`.
pub fn name_of(code: HdErrorCode) -> &'static str {
    match code {
        HD_SUCCESS => "HD_SUCCESS",
        HD_INVALID_ENUM => "HD_INVALID_ENUM",
        HD_INVALID_VALUE => "HD_INVALID_VALUE",
        HD_INVALID_OPERATION => "HD_INVALID_OPERATION",
        HD_INVALID_INPUT_TYPE => "HD_INVALID_INPUT_TYPE",
        HD_BAD_HANDLE => "HD_BAD_HANDLE",
        HD_WARM_MOTORS => "HD_WARM_MOTORS",
        HD_EXCEEDED_MAX_FORCE => "HD_EXCEEDED_MAX_FORCE",
        HD_EXCEEDED_MAX_FORCE_IMPULSE => "HD_EXCEEDED_MAX_FORCE_IMPULSE",
        HD_EXCEEDED_MAX_VELOCITY => "HD_EXCEEDED_MAX_VELOCITY",
        HD_FORCE_ERROR => "HD_FORCE_ERROR",
        HD_DEVICE_FAULT => "HD_DEVICE_FAULT",
        HD_DEVICE_ALREADY_INITIATED => "HD_DEVICE_ALREADY_INITIATED",
        HD_COMM_ERROR => "HD_COMM_ERROR",
        HD_COMM_CONFIG_ERROR => "HD_COMM_CONFIG_ERROR",
        HD_TIMER_ERROR => "HD_TIMER_ERROR",
        HD_ILLEGAL_BEGIN => "HD_ILLEGAL_BEGIN",
        HD_ILLEGAL_END => "HD_ILLEGAL_END",
        HD_FRAME_ERROR => "HD_FRAME_ERROR",
        HD_INVALID_PRIORITY => "HD_INVALID_PRIORITY",
        HD_SCHEDULER_FULL => "HD_SCHEDULER_FULL",
        HD_INVALID_LICENSE => "HD_INVALID_LICENSE",
        _ => "unknown HD error",
    }
}

/// What the operator can do about an HD error.
fn hint_of(code: HdErrorCode) -> &'static str {
    match code {
        HD_COMM_CONFIG_ERROR => {
            "no device answers under this name: check the name in Touch Setup / PHANToM Configuration, the cable, and the device's permissions (docs/openhaptics.md)"
        }
        HD_COMM_ERROR => "the link to the device dropped: check the cable, the port mode (EPP for the parallel port) and the driver",
        HD_WARM_MOTORS => "the motors are warm: let the device cool down",
        HD_DEVICE_FAULT | HD_FORCE_ERROR => "the device reported a fault: power-cycle it and recalibrate",
        HD_EXCEEDED_MAX_FORCE | HD_EXCEEDED_MAX_FORCE_IMPULSE | HD_EXCEEDED_MAX_VELOCITY => {
            "a safety limit of the device tripped: disable, hold the stylus or arm, and enable again"
        }
        HD_TIMER_ERROR | HD_FRAME_ERROR | HD_SCHEDULER_FULL => "the servo scheduler could not keep its rate",
        HD_INVALID_LICENSE => "the OpenHaptics licence is not valid on this machine",
        _ => "see the OpenHaptics reference for this code",
    }
}

/// The HD library's file name on this platform, for messages.
const HD_LIBRARY_FILE: &str = if cfg!(windows) { "hd.dll" } else { "libHD.so" };
/// The OpenHaptics edition to install on this platform, for messages.
const HD_PLATFORM: &str = if cfg!(windows) { "Windows" } else { "Linux" };

/// The OpenHaptics backend's error.
///
/// The variants returned by `read` and `command` at the servo rate ([`OhError::Fault`],
/// [`OhError::Device`]) carry only static data and never allocate.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum OhError {
    /// The HD library could not be loaded.
    #[error(
        "the OpenHaptics HD library ({HD_LIBRARY_FILE}) is not available: tried {tried}. Install \
         OpenHaptics for {HD_PLATFORM} (docs/openhaptics.md) or point {env} at {HD_LIBRARY_FILE}"
    )]
    LibraryNotFound {
        /// Each path tried, with the loader's reason.
        tried: String,
        /// The environment variable to set.
        env: &'static str,
    },
    /// The library loaded but lacks a function this backend needs.
    #[error("{library} is not a usable HD library: it lacks {symbol} ({reason})")]
    MissingSymbol {
        /// The library file.
        library: String,
        /// The missing function.
        symbol: &'static str,
        /// The loader's words.
        reason: String,
    },
    /// An HD call failed while opening, calibrating or closing.
    #[error("{call} on device \"{device}\" failed with {} (0x{code:04x}, device code {internal}): {}", name_of(*.code), hint_of(*.code))]
    Hd {
        /// The HD function.
        call: &'static str,
        /// The device name.
        device: String,
        /// The HD error code.
        code: HdErrorCode,
        /// The device's internal code.
        internal: i32,
    },
    /// The device is in a fault state (reported by the servo callback or the watchdog). Disable
    /// to clear it.
    #[error("device fault ({kind}): {}", fault_text(*.kind, *.code))]
    Fault {
        /// The category.
        kind: ErrorKind,
        /// The HD error code, or 0 when the backend itself detected the fault (watchdog).
        code: HdErrorCode,
    },
    /// Calibration needs the operator.
    #[error("device \"{device}\" is not calibrated: {what}")]
    NotCalibrated {
        /// The device name.
        device: String,
        /// What to do.
        what: &'static str,
    },
    /// The configuration cannot be used.
    #[error("invalid OpenHaptics configuration: {0}")]
    Config(String),
    /// A lifecycle or validation error.
    #[error(transparent)]
    Device(#[from] DeviceError),
}

fn fault_text(kind: ErrorKind, code: HdErrorCode) -> &'static str {
    if code != HD_SUCCESS {
        return name_of(code);
    }
    match kind {
        ErrorKind::Timing => "the servo callback stopped running (watchdog)",
        _ => "detected by the backend",
    }
}

impl Error for OhError {
    fn kind(&self) -> ErrorKind {
        match self {
            OhError::LibraryNotFound { .. } | OhError::MissingSymbol { .. } => {
                ErrorKind::Unavailable
            }
            OhError::Hd { code, .. } => kind_of(*code),
            OhError::Fault { kind, .. } => *kind,
            OhError::NotCalibrated { .. } => ErrorKind::NotCalibrated,
            OhError::Config(_) => ErrorKind::InvalidState,
            OhError::Device(e) => e.kind,
        }
    }
}

/// Fault word shared with the callback: 0 = none, else `kind index << 32 | HD code`.
pub(crate) fn encode_fault(kind: ErrorKind, code: HdErrorCode) -> u64 {
    ((kind_index(kind) as u64) << 32) | u64::from(code)
}

/// The fault a word stands for.
pub(crate) fn decode_fault(word: u64) -> Option<(ErrorKind, HdErrorCode)> {
    if word == 0 {
        return None;
    }
    let kind = KINDS
        .get((word >> 32) as usize)
        .copied()
        .unwrap_or(ErrorKind::Other);
    Some((kind, (word & 0xFFFF_FFFF) as HdErrorCode))
}

const KINDS: [ErrorKind; 11] = [
    ErrorKind::Other, // index 0 unused (0 means "no fault")
    ErrorKind::CommunicationLost,
    ErrorKind::DeviceFault,
    ErrorKind::NotCalibrated,
    ErrorKind::NotEnabled,
    ErrorKind::LimitExceeded,
    ErrorKind::InvalidCommand,
    ErrorKind::InvalidState,
    ErrorKind::Unavailable,
    ErrorKind::Timing,
    ErrorKind::Other,
];

fn kind_index(kind: ErrorKind) -> usize {
    KINDS
        .iter()
        .skip(1)
        .position(|k| *k == kind)
        .map_or(KINDS.len() - 1, |i| i + 1)
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn every_header_error_code_has_a_name_and_the_documented_kind() {
        let table = [
            (HD_INVALID_ENUM, ErrorKind::Other),
            (HD_INVALID_VALUE, ErrorKind::Other),
            (HD_INVALID_OPERATION, ErrorKind::InvalidState),
            (HD_INVALID_INPUT_TYPE, ErrorKind::Other),
            (HD_BAD_HANDLE, ErrorKind::InvalidState),
            (HD_WARM_MOTORS, ErrorKind::DeviceFault),
            (HD_EXCEEDED_MAX_FORCE, ErrorKind::DeviceFault),
            (HD_EXCEEDED_MAX_FORCE_IMPULSE, ErrorKind::DeviceFault),
            (HD_EXCEEDED_MAX_VELOCITY, ErrorKind::DeviceFault),
            (HD_FORCE_ERROR, ErrorKind::DeviceFault),
            (HD_DEVICE_FAULT, ErrorKind::DeviceFault),
            (HD_DEVICE_ALREADY_INITIATED, ErrorKind::InvalidState),
            (HD_COMM_ERROR, ErrorKind::CommunicationLost),
            (HD_COMM_CONFIG_ERROR, ErrorKind::Unavailable),
            (HD_TIMER_ERROR, ErrorKind::Timing),
            (HD_ILLEGAL_BEGIN, ErrorKind::InvalidState),
            (HD_ILLEGAL_END, ErrorKind::InvalidState),
            (HD_FRAME_ERROR, ErrorKind::Timing),
            (HD_INVALID_PRIORITY, ErrorKind::Other),
            (HD_SCHEDULER_FULL, ErrorKind::Timing),
            (HD_INVALID_LICENSE, ErrorKind::Unavailable),
        ];
        for (code, kind) in table {
            assert_eq!(kind_of(code), kind, "{}", name_of(code));
            assert!(name_of(code).starts_with("HD_"));
        }
        assert_eq!(kind_of(0x0777), ErrorKind::Other);
    }

    #[test]
    fn fault_words_round_trip_every_kind() {
        for kind in KINDS.iter().skip(1) {
            let w = encode_fault(*kind, HD_COMM_ERROR);
            assert_ne!(w, 0);
            assert_eq!(decode_fault(w), Some((*kind, HD_COMM_ERROR)));
        }
        assert_eq!(decode_fault(0), None);
    }
}
