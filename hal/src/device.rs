//! The device traits.

use crate::error::Error;
use crate::types::{
    DeviceInfo, DeviceStatus, MasterCommand, MasterState, SlaveCommand, SlaveState,
};

/// What every device has: identity, lifecycle and status.
///
/// Lifecycle: `open → calibrate → enable ⇄ disable → close`. Calling a step out of order is an
/// [`ErrorKind::InvalidState`](crate::ErrorKind::InvalidState) error; calling one twice is not
/// an error.
pub trait Device {
    /// The backend's error type.
    type Error: Error;

    /// What the device is; cheap, never fails.
    fn info(&self) -> &crate::DeviceInfo;

    /// Where the device is in its lifecycle; cheap, never fails.
    fn status(&self) -> DeviceStatus;

    /// Connect to the device.
    fn open(&mut self) -> Result<(), Self::Error>;

    /// Calibrate (inkwell for the Omni, encoder reset for the Premium).
    fn calibrate(&mut self) -> Result<(), Self::Error>;

    /// Turn force output on; commands are accepted from now on.
    fn enable(&mut self) -> Result<(), Self::Error>;

    /// Turn force output off (the device goes limp). Always safe to call.
    fn disable(&mut self) -> Result<(), Self::Error>;

    /// Disconnect. Disables first.
    fn close(&mut self) -> Result<(), Self::Error>;

    /// `open`, `calibrate` and `enable` in turn.
    fn start(&mut self) -> Result<(), Self::Error> {
        self.open()?;
        self.calibrate()?;
        self.enable()
    }
}

/// A haptic master: senses the operator's hand, renders a force to it.
pub trait Master: Device {
    /// The freshest state.
    fn read(&mut self) -> Result<MasterState, Self::Error>;
    /// Render `cmd` until the next command; validated first, refused unless enabled.
    fn command(&mut self, cmd: &MasterCommand) -> Result<(), Self::Error>;
}

/// An impedance-controlled slave arm.
pub trait Slave: Device {
    /// The freshest state.
    fn read(&mut self) -> Result<SlaveState, Self::Error>;
    /// Track `cmd` until the next command; validated first, refused unless enabled.
    fn command(&mut self, cmd: &SlaveCommand) -> Result<(), Self::Error>;
}

macro_rules! forward_device {
    ($t:ty) => {
        type Error = T::Error;
        fn info(&self) -> &DeviceInfo {
            (**self).info()
        }
        fn status(&self) -> DeviceStatus {
            (**self).status()
        }
        fn open(&mut self) -> Result<(), Self::Error> {
            (**self).open()
        }
        fn calibrate(&mut self) -> Result<(), Self::Error> {
            (**self).calibrate()
        }
        fn enable(&mut self) -> Result<(), Self::Error> {
            (**self).enable()
        }
        fn disable(&mut self) -> Result<(), Self::Error> {
            (**self).disable()
        }
        fn close(&mut self) -> Result<(), Self::Error> {
            (**self).close()
        }
    };
}

impl<T: Device + ?Sized> Device for Box<T> {
    forward_device!(Box<T>);
}
impl<T: Device + ?Sized> Device for &mut T {
    forward_device!(&mut T);
}
impl<T: Master + ?Sized> Master for Box<T> {
    fn read(&mut self) -> Result<MasterState, Self::Error> {
        (**self).read()
    }
    fn command(&mut self, cmd: &MasterCommand) -> Result<(), Self::Error> {
        (**self).command(cmd)
    }
}
impl<T: Master + ?Sized> Master for &mut T {
    fn read(&mut self) -> Result<MasterState, Self::Error> {
        (**self).read()
    }
    fn command(&mut self, cmd: &MasterCommand) -> Result<(), Self::Error> {
        (**self).command(cmd)
    }
}
impl<T: Slave + ?Sized> Slave for Box<T> {
    fn read(&mut self) -> Result<SlaveState, Self::Error> {
        (**self).read()
    }
    fn command(&mut self, cmd: &SlaveCommand) -> Result<(), Self::Error> {
        (**self).command(cmd)
    }
}
impl<T: Slave + ?Sized> Slave for &mut T {
    fn read(&mut self) -> Result<SlaveState, Self::Error> {
        (**self).read()
    }
    fn command(&mut self, cmd: &SlaveCommand) -> Result<(), Self::Error> {
        (**self).command(cmd)
    }
}
