//! Canonical systems: the one clock that drives every DOF of a DMP (paper III-A).
//!
//! - discrete: `ds/dt = -τ α_s s`, `s(0) = 1`, decaying towards 0;
//! - rhythmic: `ds/dt = τ ω`, `s(0) = 0`, one cycle per `2π/(τ ω)` seconds, stored in `[0, 2π)`.
//!
//! We fix the constants so that one reference duration `T` is one unit of DMP time: `τ = 1/T`,
//! `ω = 2π` (one cycle per reference period) and `α_s = ln(1/s_end)` (the discrete phase reaches
//! `s_end` at `t = T`).

use crate::circular::wrap_2pi;
use serde::{Deserialize, Serialize};
use std::f64::consts::TAU;

/// Whether a skill is a point-to-point movement or a cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum SkillKind {
    /// Point-to-point: the phase decays from 1 towards 0 and the DMP converges to its goal.
    Discrete,
    /// Periodic: the phase runs round `[0, 2π)` and the DMP oscillates about its anchor.
    Rhythmic,
}

impl SkillKind {
    /// `"discrete"` or `"rhythmic"`.
    pub fn as_str(self) -> &'static str {
        match self {
            SkillKind::Discrete => "discrete",
            SkillKind::Rhythmic => "rhythmic",
        }
    }
}

/// A canonical system.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum CanonicalSystem {
    /// `ds/dt = -τ α_s s`.
    Discrete {
        /// Decay rate `α_s` (per unit of DMP time).
        alpha_s: f64,
    },
    /// `ds/dt = τ ω`.
    Rhythmic {
        /// Phase rate `ω`, rad per unit of DMP time.
        omega: f64,
    },
}

impl CanonicalSystem {
    /// Discrete clock whose phase falls from 1 to `s_end` in one unit of DMP time:
    /// `α_s = ln(1/s_end)`.
    pub fn discrete(s_end: f64) -> Self {
        CanonicalSystem::Discrete {
            alpha_s: (1.0 / s_end.clamp(1e-12, 0.999_999)).ln(),
        }
    }

    /// Rhythmic clock with one cycle per unit of DMP time: `ω = 2π`.
    pub fn rhythmic() -> Self {
        CanonicalSystem::Rhythmic { omega: TAU }
    }

    /// The kind this clock belongs to.
    pub fn kind(&self) -> SkillKind {
        match self {
            CanonicalSystem::Discrete { .. } => SkillKind::Discrete,
            CanonicalSystem::Rhythmic { .. } => SkillKind::Rhythmic,
        }
    }

    /// Phase at the start of a movement: 1 (discrete) or 0 (rhythmic).
    pub fn initial_phase(&self) -> f64 {
        match self {
            CanonicalSystem::Discrete { .. } => 1.0,
            CanonicalSystem::Rhythmic { .. } => 0.0,
        }
    }

    /// `ds/dt` at phase `s` with temporal scaling `tau` (1/s).
    pub fn rate(&self, s: f64, tau: f64) -> f64 {
        match *self {
            CanonicalSystem::Discrete { alpha_s } => -tau * alpha_s * s,
            CanonicalSystem::Rhythmic { omega } => tau * omega,
        }
    }

    /// Advances the phase by `dt` seconds with the exact solution of the clock's ODE:
    /// discrete `s·exp(-τ α_s dt)`; rhythmic `s + τ ω dt`, **not** wrapped (the caller counts
    /// cycles on the unwrapped phase).
    pub fn advance(&self, s: f64, tau: f64, dt: f64) -> f64 {
        match *self {
            CanonicalSystem::Discrete { alpha_s } => s * (-tau * alpha_s * dt).exp(),
            CanonicalSystem::Rhythmic { omega } => s + tau * omega * dt,
        }
    }

    /// Phase `t` seconds after the start: discrete `exp(-τ α_s t)`; rhythmic `wrap(τ ω t)`.
    pub fn phase_at(&self, t_s: f64, tau: f64) -> f64 {
        match *self {
            CanonicalSystem::Discrete { alpha_s } => (-tau * alpha_s * t_s).exp(),
            CanonicalSystem::Rhythmic { omega } => wrap_2pi(tau * omega * t_s),
        }
    }

    /// Progress `u` of a phase, in units of DMP time since the start (inverse of
    /// [`CanonicalSystem::phase_at`] with `τ = 1`): discrete `-ln(s)/α_s`; rhythmic `s/ω`.
    pub fn progress(&self, s: f64) -> f64 {
        match *self {
            CanonicalSystem::Discrete { alpha_s } => -(s.max(1e-300)).ln() / alpha_s,
            CanonicalSystem::Rhythmic { omega } => s / omega,
        }
    }

    /// Phase after progress `u` (units of DMP time): discrete `exp(-α_s u)`; rhythmic `ω u`
    /// (unwrapped).
    pub fn phase_of_progress(&self, u: f64) -> f64 {
        match *self {
            CanonicalSystem::Discrete { alpha_s } => (-alpha_s * u).exp(),
            CanonicalSystem::Rhythmic { omega } => omega * u,
        }
    }

    /// Whether the phase is an angle (wrapped dimension).
    pub fn is_circular(&self) -> bool {
        matches!(self, CanonicalSystem::Rhythmic { .. })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn discrete_phase_reaches_s_end_after_one_reference_duration() {
        let c = CanonicalSystem::discrete(0.01);
        let tau = 1.0 / 4.0; // T = 4 s
        assert!((c.phase_at(4.0, tau) - 0.01).abs() < 1e-12);
        // Stepping with the exact update gives the closed form.
        let mut s = c.initial_phase();
        for _ in 0..4000 {
            s = c.advance(s, tau, 1e-3);
        }
        assert!((s - 0.01).abs() < 1e-9);
        assert!((c.progress(c.phase_of_progress(0.3)) - 0.3).abs() < 1e-12);
    }

    #[test]
    fn rhythmic_phase_makes_one_cycle_per_reference_period() {
        let c = CanonicalSystem::rhythmic();
        let tau = 1.0 / 8.0;
        assert!((c.advance(0.0, tau, 8.0) - TAU).abs() < 1e-12);
        assert!(c.phase_at(8.0, tau).abs() < 1e-9 || (c.phase_at(8.0, tau) - TAU).abs() < 1e-9);
        assert!((c.rate(1.0, tau) - TAU / 8.0).abs() < 1e-15);
    }
}
