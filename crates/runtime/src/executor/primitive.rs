//! The movement primitive the skill executor steps: what it needs from a learned skill.
//!
//! A learned skill (a DMP whose forcing term is a GMR over the phase, `reprise-learn`) is
//! driven through this small trait so the executor does not depend on how the skill is
//! represented, and can be tested with an analytic primitive ([`super::Circle`]).
//!
//! ## For implementers
//! - [`Primitive::reset`] seeds the integrator with the measured state and infers the start
//!   phase (docs/method.md, "Reproduction": the phase of least summed |DMP acceleration| at that state,
//!   or of highest posterior `p(s | x)`); it returns that phase.
//! - [`Primitive::step`] integrates one period (`dt`) — canonical system, GMR of the forcing term
//!   at the phase, transformation system — and returns the new desired state.
//! - Neither may allocate (they run in the 1 kHz loop): pre-allocate in the constructor.

use reprise_hal::Vec3;

/// The desired state after one step, slave base frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PrimitiveSample {
    /// Position, m.
    pub position_m: Vec3,
    /// Velocity, m/s.
    pub velocity_mps: Vec3,
    /// Acceleration, m/s².
    pub acceleration_mps2: Vec3,
}

/// A steppable movement primitive (a learned skill).
pub trait Primitive {
    /// Seed the state with the measured `position_m`, `velocity_mps`; infer and return the start
    /// phase (rad for rhythmic skills, the canonical variable for discrete ones).
    fn reset(&mut self, position_m: &Vec3, velocity_mps: &Vec3) -> f64;

    /// Integrate one period of `dt_s` and return the desired state.
    fn step(&mut self, dt_s: f64) -> PrimitiveSample;

    /// Cycles completed since the last reset (fractional; a discrete skill counts 1 when done).
    fn cycles_completed(&self) -> f64;

    /// The current phase.
    fn phase(&self) -> f64;
}

impl<P: Primitive + ?Sized> Primitive for Box<P> {
    fn reset(&mut self, position_m: &Vec3, velocity_mps: &Vec3) -> f64 {
        (**self).reset(position_m, velocity_mps)
    }
    fn step(&mut self, dt_s: f64) -> PrimitiveSample {
        (**self).step(dt_s)
    }
    fn cycles_completed(&self) -> f64 {
        (**self).cycles_completed()
    }
    fn phase(&self) -> f64 {
        (**self).phase()
    }
}
