//! The lifecycle both simulated devices share: `open → calibrate → enable ⇄ disable → close`,
//! plus an injectable fault (HAL `Device` docs).

use reprise_hal::{DeviceError, DeviceStatus, ErrorKind};

/// Lifecycle state machine.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Lifecycle {
    status: DeviceStatus,
}

impl Lifecycle {
    pub(crate) fn new() -> Self {
        Self {
            status: DeviceStatus::Closed,
        }
    }

    pub(crate) fn status(&self) -> DeviceStatus {
        self.status
    }

    pub(crate) fn is_enabled(&self) -> bool {
        self.status == DeviceStatus::Enabled
    }

    pub(crate) fn open(&mut self) -> Result<(), DeviceError> {
        if self.status == DeviceStatus::Closed {
            self.status = DeviceStatus::Opened;
        }
        Ok(())
    }

    pub(crate) fn calibrate(&mut self) -> Result<(), DeviceError> {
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

    pub(crate) fn enable(&mut self) -> Result<(), DeviceError> {
        match self.status {
            DeviceStatus::Closed => Err(DeviceError::new(
                ErrorKind::InvalidState,
                "enable before open",
            )),
            DeviceStatus::Opened => Err(DeviceError::new(
                ErrorKind::NotCalibrated,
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

    pub(crate) fn disable(&mut self) {
        if matches!(self.status, DeviceStatus::Enabled | DeviceStatus::Fault(_)) {
            self.status = DeviceStatus::Calibrated;
        }
    }

    pub(crate) fn close(&mut self) {
        self.status = DeviceStatus::Closed;
    }

    pub(crate) fn fault(&mut self, kind: ErrorKind) {
        if self.status != DeviceStatus::Closed {
            self.status = DeviceStatus::Fault(kind);
        }
    }

    /// The error a command gets when the device is not enabled, `None` when it is.
    pub(crate) fn command_refusal(&self) -> Option<DeviceError> {
        match self.status {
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

    /// Admit a command: refused unless the device is enabled (that refusal first) and the
    /// command passed `validation`; the outcome is counted in `accepted` or `refused`.
    pub(crate) fn admit(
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

    /// The error a read gets on a closed device.
    pub(crate) fn read_refusal(&self) -> Option<DeviceError> {
        (self.status == DeviceStatus::Closed).then_some(DeviceError::new(
            ErrorKind::InvalidState,
            "read before open",
        ))
    }
}
