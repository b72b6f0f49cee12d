//! The device server's own envelope: what it lets through to a device whatever an authenticated
//! client commands, so a buggy or compromised client cannot exceed the device's ratings.
//!
//! Slave, applied to every impedance command after `SlaveCommand::validate` (finite, gains
//! within the device's maxima, feed-forward within the peak force, setpoint inside the workspace
//! box):
//!
//! - **speed**: the setpoint velocity `|v_d| ≤ v_max`, and the setpoint moves at most
//!   `v_max · Δt` from the last one applied (`Δt` the time since, at most 5 ms): a jump becomes a
//!   ramp;
//! - **force**: the force the command asks for at the last measured state,
//!   `F = K (x_d − x) + D (v_d − v) + F_ff`, is limited to the thermal limit of the slave
//!   ([`ThermalBudget`]: its peak force from cold, derating to its continuous force under a
//!   sustained demand) by scaling `K`, `D` and `F_ff`;
//! - **damping**: with stiffness `K` on an axis, the damping on it is at least
//!   `min_damping_ratio · 2 √(K m)` (`m = envelope_mass_kg`, the moving mass): an undamped
//!   spring (`D = 0`) would oscillate at the device's peak force.
//!
//! Master: its force through the same thermal budget (peak → continuous).
//!
//! Every command changed by the envelope is counted (`ServerStats::commands_limited`).

use crate::thermal::ThermalBudget;
use crate::types::{DeviceInfo, ImpedanceCommand, MasterCommand, SlaveState, Vec3};

/// The longest time a setpoint step is scaled by, s.
const MAX_STEP_DT_S: f64 = 0.005;

/// Settings of the envelope (part of the server's configuration).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnvelopeConfig {
    /// Setpoint speed limit, m/s (default 1.0).
    pub max_speed_mps: f64,
    /// Time from cold the device may render its peak force, s (default 2).
    pub peak_time_s: f64,
    /// Smallest damping ratio allowed with a non-zero stiffness (default 0.1).
    pub min_damping_ratio: f64,
    /// Moving mass used for the damping floor, kg (default 0.1).
    pub mass_kg: f64,
}

impl Default for EnvelopeConfig {
    fn default() -> Self {
        Self {
            max_speed_mps: 1.0,
            peak_time_s: 2.0,
            min_damping_ratio: 0.1,
            mass_kg: 0.1,
        }
    }
}

/// The slave's envelope state.
#[derive(Debug, Clone, Copy)]
pub struct SlaveEnvelope {
    cfg: EnvelopeConfig,
    max_damping: f64,
    thermal: ThermalBudget,
    last: Option<(Vec3, u64)>,
}

impl SlaveEnvelope {
    /// A cold envelope for the slave `info`.
    pub fn new(info: &DeviceInfo, cfg: EnvelopeConfig) -> Self {
        Self {
            cfg,
            max_damping: info.max_damping_ns_per_m.max(0.0),
            thermal: ThermalBudget::new(
                info.peak_force_n,
                info.continuous_force_n,
                cfg.peak_time_s,
            ),
            last: None,
        }
    }

    /// Limit `c` at `now_ns` given the last `measured` state; returns it and whether it changed.
    /// The result is the setpoint the next step is measured from.
    pub fn limit(
        &mut self,
        mut c: ImpedanceCommand,
        measured: Option<&SlaveState>,
        now_ns: u64,
    ) -> (ImpedanceCommand, bool) {
        let before = c;
        let v_max = self.cfg.max_speed_mps.max(0.0);
        let speed = c.velocity_mps.norm();
        if speed > v_max {
            c.velocity_mps *= v_max / speed;
        }
        let mut dt_s = MAX_STEP_DT_S;
        if let Some((p, at_ns)) = self.last {
            dt_s = (now_ns.saturating_sub(at_ns) as f64 * 1e-9).min(MAX_STEP_DT_S);
            let step = c.position_m - p;
            let n = step.norm();
            let step_max = v_max * dt_s;
            if n > step_max {
                c.position_m = p + step * (step_max / n);
            }
        }
        let floor = self.cfg.min_damping_ratio.max(0.0);
        let m = self.cfg.mass_kg.max(0.0);
        for i in 0..3 {
            let k = c.stiffness_n_per_m[i].max(0.0);
            let d_min = (floor * 2.0 * (k * m).sqrt()).min(self.max_damping);
            if c.damping_ns_per_m[i] < d_min {
                c.damping_ns_per_m[i] = d_min;
            }
        }
        let f_max = self.thermal.limit_n();
        let ff = c.feedforward_n.norm();
        if ff > f_max {
            c.feedforward_n *= f_max / ff;
        }
        let mut rendered = c.feedforward_n.norm();
        if let Some(s) = measured {
            let f = c.force_at(&s.position_m, &s.velocity_mps).norm();
            if f.is_finite() {
                if f > f_max {
                    let a = f_max / f;
                    c.stiffness_n_per_m *= a;
                    c.damping_ns_per_m *= a;
                    c.feedforward_n *= a;
                }
                rendered = f.min(f_max);
            }
        }
        self.thermal.heat(rendered, dt_s);
        self.last = Some((c.position_m, now_ns));
        (c, c != before)
    }

    /// A command that bypassed the envelope went out (the server's own hold): measure the next
    /// step from its setpoint.
    pub fn note(&mut self, setpoint: Option<Vec3>, now_ns: u64) {
        self.last = setpoint.map(|p| (p, now_ns));
    }

    /// The thermal budget.
    pub fn thermal(&self) -> &ThermalBudget {
        &self.thermal
    }
}

/// The master's envelope: its force through its thermal budget.
#[derive(Debug, Clone, Copy)]
pub struct MasterEnvelope {
    thermal: ThermalBudget,
    last_ns: Option<u64>,
}

impl MasterEnvelope {
    /// A cold envelope for the master `info`.
    pub fn new(info: &DeviceInfo, cfg: EnvelopeConfig) -> Self {
        Self {
            thermal: ThermalBudget::new(
                info.peak_force_n,
                info.continuous_force_n,
                cfg.peak_time_s,
            ),
            last_ns: None,
        }
    }

    /// Limit `c` at `now_ns`; returns it and whether it changed.
    pub fn limit(&mut self, c: MasterCommand, now_ns: u64) -> (MasterCommand, bool) {
        let dt_s = self.last_ns.map_or(0.001, |l| {
            (now_ns.saturating_sub(l) as f64 * 1e-9).min(MAX_STEP_DT_S)
        });
        self.last_ns = Some(now_ns);
        let (f, clamped) = self.thermal.apply(c.force_n, dt_s);
        (MasterCommand { force_n: f }, clamped)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn jump(p: Vec3, k: f64, d: f64) -> ImpedanceCommand {
        ImpedanceCommand::hold(p, Vec3::repeat(k), Vec3::repeat(d))
    }

    /// A 112 mm jump with K = 3 500 N/m and D = 0 (what a buggy client sent): a ramp at the
    /// speed limit, damped, within the peak force.
    #[test]
    fn a_setpoint_jump_becomes_a_damped_ramp_within_the_force_rating() {
        let info = DeviceInfo::phantom_premium_15a("s", "test");
        let mut env = SlaveEnvelope::new(&info, EnvelopeConfig::default());
        let start = Vec3::new(0.0, -0.03, 0.0);
        env.note(Some(start), 0);
        let mut x = SlaveState {
            position_m: start,
            ..SlaveState::default()
        };
        let target = start + Vec3::new(0.112, 0.0, 0.0);
        let mut prev = start;
        for k in 1..=200u64 {
            let (c, _) = env.limit(jump(target, 3500.0, 0.0), Some(&x), k * 1_000_000);
            assert!(
                (c.position_m - prev).norm() <= 1.0 * 1e-3 + 1e-12,
                "tick {k}"
            );
            assert!(c.force_at(&x.position_m, &x.velocity_mps).norm() <= info.peak_force_n + 1e-9);
            assert!(c.damping_ns_per_m.x > 0.0);
            prev = c.position_m;
            x.position_m = c.position_m;
        }
        assert!((prev - start).norm() <= 0.2 + 1e-9);
    }
}
