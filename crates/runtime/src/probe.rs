//! The probe: an optional function the loop calls every tick to fill a frame's `aux` channel,
//! e.g. the simulator's ground truth (the simulated operator's intended phase, whether it is
//! performing a take). It runs on the loop thread, so it must not allocate, block or do I/O.

use crate::tick::{TickInput, TickOutput};

/// Fills the four `aux` values of each frame.
pub trait Probe {
    /// The aux values for this tick, given what the handler saw and did.
    fn sample(&mut self, input: &TickInput, output: &TickOutput) -> [f64; 4];
}

/// No probe: `aux` is zeros.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoProbe;

impl Probe for NoProbe {
    fn sample(&mut self, _: &TickInput, _: &TickOutput) -> [f64; 4] {
        [0.0; 4]
    }
}

impl<F: FnMut(&TickInput, &TickOutput) -> [f64; 4]> Probe for F {
    fn sample(&mut self, input: &TickInput, output: &TickOutput) -> [f64; 4] {
        self(input, output)
    }
}
