//! Hold: keep the slave where it is — the safe state.
//!
//! At engage the controller captures the measured slave position `x₀` and from then on commands
//! the impedance `F = K (x₀ − x) − D v` (setpoint at rest, no feed-forward). If the measured
//! position is not finite at engage (a broken sensor), it keeps the setpoint it had before, and
//! if it never had one it commands [`SlaveCommand::Idle`] (motors off; the PHANToMs are statically
//! balanced) rather than a spring towards a made-up point.

use crate::controller::{Controller, ControllerOutput};
use crate::tick::{Events, TickInput};
use reprise_hal::{ImpedanceCommand, SlaveCommand, Vec3};
use serde::{Deserialize, Serialize};

/// `[supervisor.hold]`: gains of the hold controller.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HoldConfig {
    /// Per-axis stiffness, N/m (default 800; must not exceed the slave's maximum).
    pub stiffness_n_per_m: [f64; 3],
    /// Per-axis damping, N·s/m (default 12; must not exceed the slave's maximum).
    pub damping_ns_per_m: [f64; 3],
}

impl Default for HoldConfig {
    fn default() -> Self {
        Self {
            stiffness_n_per_m: [800.0; 3],
            damping_ns_per_m: [12.0; 3],
        }
    }
}

/// The hold controller.
#[derive(Debug, Clone)]
pub struct Hold {
    stiffness_n_per_m: Vec3,
    damping_ns_per_m: Vec3,
    target_m: Option<Vec3>,
}

impl Hold {
    /// A hold controller with the gains of `cfg`.
    pub fn new(cfg: &HoldConfig) -> Self {
        Self {
            stiffness_n_per_m: Vec3::from(cfg.stiffness_n_per_m),
            damping_ns_per_m: Vec3::from(cfg.damping_ns_per_m),
            target_m: None,
        }
    }

    /// Where the slave is held, m (slave base frame); `None` before the first good engage.
    pub fn target_m(&self) -> Option<Vec3> {
        self.target_m
    }
}

impl Controller for Hold {
    fn engage(&mut self, input: &TickInput) {
        let p = input.slave.position_m;
        if p.iter().all(|v| v.is_finite()) {
            self.target_m = Some(p);
        }
    }

    fn tick(&mut self, _input: &TickInput, _events: &mut Events) -> ControllerOutput {
        let slave = match self.target_m {
            Some(p) => SlaveCommand::Impedance(ImpedanceCommand::hold(
                p,
                self.stiffness_n_per_m,
                self.damping_ns_per_m,
            )),
            None => SlaveCommand::Idle,
        };
        ControllerOutput::slave_only(slave)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use reprise_hal::{MasterState, SlaveState};

    fn input_at(p: Vec3) -> TickInput {
        TickInput {
            tick: 0,
            t_s: 0.0,
            dt_s: 1e-3,
            master: MasterState::default(),
            slave: SlaveState {
                position_m: p,
                ..SlaveState::default()
            },
            master_fresh: true,
            slave_fresh: true,
        }
    }

    #[test]
    fn hold_commands_a_spring_at_rest_on_the_position_measured_at_engage() {
        let mut h = Hold::new(&HoldConfig::default());
        let mut ev = Events::default();
        let p = Vec3::new(0.01, -0.02, 0.03);
        h.engage(&input_at(p));
        // The slave moves afterwards: the setpoint does not.
        let out = h.tick(&input_at(p + Vec3::repeat(0.005)), &mut ev);
        let SlaveCommand::Impedance(c) = out.slave else {
            panic!("hold must command an impedance");
        };
        assert_eq!(c.position_m, p);
        assert_eq!(c.velocity_mps, Vec3::zeros());
        assert_eq!(c.feedforward_n, Vec3::zeros());
    }

    #[test]
    fn hold_never_targets_a_non_finite_position() {
        let mut h = Hold::new(&HoldConfig::default());
        let mut ev = Events::default();
        h.engage(&input_at(Vec3::new(f64::NAN, 0.0, 0.0)));
        assert_eq!(
            h.tick(&input_at(Vec3::zeros()), &mut ev).slave,
            SlaveCommand::Idle
        );
        let p = Vec3::new(0.0, 0.01, 0.0);
        h.engage(&input_at(p));
        h.engage(&input_at(Vec3::new(0.0, f64::INFINITY, 0.0)));
        assert_eq!(h.target_m(), Some(p));
    }
}
