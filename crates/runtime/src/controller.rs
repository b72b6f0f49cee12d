//! The controller interface: what every controller that may command the slave implements.
//!
//! **One commander.** At any tick exactly one controller commands the slave — hold, teleop
//! coupling, replay or the skill executor (docs/architecture.md, "One commander"). The supervisor owns them and
//! keeps a single *active* one; it switches only at a tick boundary, before the tick's command is
//! computed.
//!
//! **Bumpless engagement.** The incoming controller is seeded from the *measured* state
//! ([`Controller::engage`]), like dVRK's align-then-engage teleoperation and libfranka's motion
//! start: it never continues from a stale internal state. Whatever difference is left between the
//! outgoing controller's last command and the incoming controller's first one (the outgoing
//! controller's tracking error) is faded out by the supervisor's transfer blend
//! ([`crate::supervisor::TransferBlend`]), so controllers need not know what ran before them.
//!
//! ## For implementers
//! - `engage` is called once when the controller becomes active, at the tick it first commands;
//!   `tick` follows in the same tick with the same input. `engage` may be called again later
//!   (a controller is engaged as many times as the supervisor chooses it).
//! - Neither may allocate, lock, block or do I/O: they run in the 1 kHz loop.
//! - Output in the slave base frame (slave) and master base frame (master). Limits are not the
//!   controller's business: the safety layer clamps every command against the device
//!   descriptions. A controller never reads limits from constants.
//! - Set [`ControllerOutput::finished`] when the controller has nothing left to do (a replay at
//!   the end of its take, the skill executor at its rest point); the supervisor then chooses the
//!   next controller.
//!
//! ## For users
//! ```
//! use reprise_runtime::controller::{Controller, ControllerOutput};
//! use reprise_runtime::{Events, TickInput};
//! use reprise_hal::{ImpedanceCommand, MasterCommand, SlaveCommand, Vec3};
//!
//! /// Holds the slave 1 cm above where it was engaged.
//! struct Above { target_m: Vec3 }
//! impl Controller for Above {
//!     fn engage(&mut self, input: &TickInput) {
//!         self.target_m = input.slave.position_m + Vec3::new(0.0, 0.01, 0.0);
//!     }
//!     fn tick(&mut self, _input: &TickInput, _events: &mut Events) -> ControllerOutput {
//!         let k = Vec3::repeat(500.0);
//!         let d = Vec3::repeat(5.0);
//!         ControllerOutput::slave_only(SlaveCommand::Impedance(ImpedanceCommand::hold(self.target_m, k, d)))
//!     }
//! }
//! ```

use crate::tick::{Events, TickInput};
use reprise_hal::{MasterCommand, SlaveCommand};

/// What a controller commands at one tick, before the safety layer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControllerOutput {
    /// Command for the slave (slave base frame).
    pub slave: SlaveCommand,
    /// Force for the master (master base frame), before the master's limits.
    pub master: MasterCommand,
    /// The controller has finished its work (end of a take, rest point reached).
    pub finished: bool,
}

impl ControllerOutput {
    /// `slave`, no master force, not finished.
    pub fn slave_only(slave: SlaveCommand) -> Self {
        Self {
            slave,
            master: MasterCommand::zero(),
            finished: false,
        }
    }
}

/// A controller that can command the slave (and render a force to the master).
pub trait Controller {
    /// Become the active controller: seed the internal state from the measured state in `input`
    /// (bumpless). Called at the tick boundary, before the first [`Controller::tick`].
    fn engage(&mut self, input: &TickInput);

    /// This tick's commands. Must not allocate, block or do I/O.
    fn tick(&mut self, input: &TickInput, events: &mut Events) -> ControllerOutput;
}

impl<C: Controller + ?Sized> Controller for Box<C> {
    fn engage(&mut self, input: &TickInput) {
        (**self).engage(input)
    }
    fn tick(&mut self, input: &TickInput, events: &mut Events) -> ControllerOutput {
        (**self).tick(input, events)
    }
}
