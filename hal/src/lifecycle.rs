//! The device lifecycle every backend follows (the [`Device`](crate::Device) contract):
//! `open → calibrate → enable ⇄ disable → close`, plus a latched fault.
//!
//! - A step out of order (calibrate or enable before open, enable before calibrate, calibrate or
//!   enable while faulted) is refused with [`ErrorKind::InvalidState`]; a step called twice is
//!   not an error.
//! - `disable` clears a fault (back to calibrated); `close` is always allowed.
//! - A command is refused unless the device is enabled: with the fault's kind while faulted,
//!   else [`ErrorKind::NotEnabled`] ([`command_refusal`]); a read is refused on a closed device
//!   with [`ErrorKind::InvalidState`] ([`read_refusal`]).
//!
//! Backends that hold the state themselves (the simulated devices, test doubles) keep a
//! [`Lifecycle`]; backends that learn the state from elsewhere (the network client, from the
//! device server) apply the same refusal rules to the status they know.

use crate::{DeviceError, DeviceStatus, ErrorKind};

/// The lifecycle state machine of one device.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Lifecycle {
    status: DeviceStatus,
}

impl Default for Lifecycle {
    fn default() -> Self {
        Self::new()
    }
}

/// The error a command gets from a device in `status`; `None` when it is enabled.
pub fn command_refusal(status: DeviceStatus) -> Option<DeviceError> {
    match status {
        DeviceStatus::Enabled => None,
        DeviceStatus::Fault(kind) => {
            Some(DeviceError::new(kind, "device faulted: disable to recover"))
        }
        _ => Some(DeviceError::new(
            ErrorKind::NotEnabled,
            "command before enable",
        )),
    }
}

/// The error a read gets from a device in `status`; `None` unless it is closed.
pub fn read_refusal(status: DeviceStatus) -> Option<DeviceError> {
    (status == DeviceStatus::Closed).then_some(DeviceError::new(
        ErrorKind::InvalidState,
        "read before open",
    ))
}

impl Lifecycle {
    /// A closed device.
    pub fn new() -> Self {
        Self {
            status: DeviceStatus::Closed,
        }
    }

    /// Where the device is.
    pub fn status(&self) -> DeviceStatus {
        self.status
    }

    /// Whether commands are accepted.
    pub fn is_enabled(&self) -> bool {
        self.status == DeviceStatus::Enabled
    }

    /// `open`: closed → opened.
    pub fn open(&mut self) -> Result<(), DeviceError> {
        if self.status == DeviceStatus::Closed {
            self.status = DeviceStatus::Opened;
        }
        Ok(())
    }

    /// `calibrate`: opened → calibrated.
    pub fn calibrate(&mut self) -> Result<(), DeviceError> {
        match self.status {
            DeviceStatus::Closed => Err(DeviceError::new(
                ErrorKind::InvalidState,
                "calibrate before open",
            )),
            DeviceStatus::Opened => {
                self.status = DeviceStatus::Calibrated;
                Ok(())
            }
            DeviceStatus::Calibrated | DeviceStatus::Enabled => Ok(()),
            DeviceStatus::Fault(_) => Err(DeviceError::new(
                ErrorKind::InvalidState,
                "calibrate while faulted: disable first",
            )),
        }
    }

    /// `enable`: calibrated → enabled.
    pub fn enable(&mut self) -> Result<(), DeviceError> {
        match self.status {
            DeviceStatus::Closed => Err(DeviceError::new(
                ErrorKind::InvalidState,
                "enable before open",
            )),
            DeviceStatus::Opened => Err(DeviceError::new(
                ErrorKind::InvalidState,
                "enable before calibrate",
            )),
            DeviceStatus::Calibrated | DeviceStatus::Enabled => {
                self.status = DeviceStatus::Enabled;
                Ok(())
            }
            DeviceStatus::Fault(_) => Err(DeviceError::new(
                ErrorKind::InvalidState,
                "enable while faulted: disable first",
            )),
        }
    }

    /// `disable`: enabled or faulted → calibrated.
    pub fn disable(&mut self) {
        if matches!(self.status, DeviceStatus::Enabled | DeviceStatus::Fault(_)) {
            self.status = DeviceStatus::Calibrated;
        }
    }

    /// `close`: → closed.
    pub fn close(&mut self) {
        self.status = DeviceStatus::Closed;
    }

    /// Latch a fault of `kind` (not on a closed device).
    pub fn fault(&mut self, kind: ErrorKind) {
        if self.status != DeviceStatus::Closed {
            self.status = DeviceStatus::Fault(kind);
        }
    }

    /// The error a command gets now ([`command_refusal`]).
    pub fn command_refusal(&self) -> Option<DeviceError> {
        command_refusal(self.status)
    }

    /// Admit a command: refused unless the device is enabled (that refusal first) and the
    /// command passed `validation`; the outcome is counted in `accepted` or `refused`.
    pub fn admit(
        &self,
        validation: Result<(), DeviceError>,
        accepted: &mut u64,
        refused: &mut u64,
    ) -> Result<(), DeviceError> {
        let verdict = match self.command_refusal() {
            Some(e) => Err(e),
            None => validation,
        };
        match verdict {
            Ok(()) => *accepted += 1,
            Err(_) => *refused += 1,
        }
        verdict
    }

    /// The error a read gets now ([`read_refusal`]).
    pub fn read_refusal(&self) -> Option<DeviceError> {
        read_refusal(self.status)
    }

    /// Put the device in `status` whatever the rules say (test doubles setting up a case).
    pub fn force(&mut self, status: DeviceStatus) {
        self.status = status;
    }
}
