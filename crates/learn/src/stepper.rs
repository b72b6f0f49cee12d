//! Executing a skill one tick at a time, for the 1 kHz loop, and inferring where in the skill an
//! arbitrary state is (start phase).
//!
//! Build a [`SkillStepper`] once, outside the loop (it allocates all it needs), then call
//! [`SkillStepper::reset`] and [`SkillStepper::step`] every tick: neither allocates, locks or
//! does I/O (checked by an allocation-counting test).
//!
//! **Integrator**: semi-implicit (symplectic) Euler at the caller's `dt`, with the forcing term
//! held over the step: `ẍ = τ²(α_x(β_x(g − x) − ẋ/τ) + a F(s))`, `ẋ ← ẋ + ẍ dt`, `x ← x + ẋ dt`;
//! the phase advances by the exact solution of the canonical system. Stable for
//! `τ α_x dt < 2`; at 1 kHz with `α_x = 25` and a period of a second or more the error in the
//! spring is below 10⁻³ per step. Given a measured state the step starts from it (closed loop);
//! without, from its own integrated state (open loop).
//!
//! **Start phase** ([`StartPhaseMethod`]): the paper's (IV-A) least summed absolute DMP
//! acceleration over sampled phases, or the phase of highest posterior `p(s | x)` under the
//! model's position–phase marginal. The posterior is the default: see docs/method.md for the
//! measurement.

use crate::canonical::{CanonicalSystem, SkillKind};
use crate::cholesky::{cholesky, forward_solve, log_det, LN_2PI};
use crate::circular::{wrap_2pi, wrap_pi};
use crate::error::{LearnError, Result};
use crate::gmr::GmrQuery;
use crate::options::Amplitude;
pub use crate::options::StartPhaseMethod;
use crate::skill::{ForcingGate, Reproduction, Skill};
use crate::transform::{acceleration, Gains};
use std::f64::consts::TAU;

/// Phase samples searched by start-phase inference.
pub const START_PHASE_GRID: usize = 720;
/// Discrete posterior start phase: phases whose log-posterior is within this of the best count
/// as equally likely, and the earliest is taken, nats.
pub const START_TIE_NATS: f64 = 1.0;

/// What one step commands.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepOutput<'a> {
    /// Desired position per DOF after the step.
    pub x: &'a [f64],
    /// Desired velocity per DOF after the step, units/s.
    pub xdot: &'a [f64],
    /// Acceleration per DOF used in the step, units/s².
    pub xddot: &'a [f64],
    /// Phase after the step (wrapped into `[0, 2π)` for rhythmic).
    pub phase: f64,
    /// False once a step would have produced a non-finite sample: the stepper then holds its
    /// last finite position at rest until the next reset ([`SkillStepper::is_faulted`]).
    pub valid: bool,
}

struct Query {
    gmr: GmrQuery,
    dofs: Vec<usize>,
}

/// Position–phase marginal of one group, factored for `ln p(x, s)` on a grid.
struct Posterior {
    dm: usize,
    pos_dofs: Vec<usize>,
    mu: Vec<f64>,
    chol: Vec<f64>,
    lognorm: Vec<f64>,
    circular: bool,
    z: Vec<f64>,
    terms: Vec<f64>,
}

impl Posterior {
    fn log_joint(&mut self, x: &[f64], s: f64) -> f64 {
        let dm = self.dm;
        let k = self.lognorm.len();
        let mut m = f64::NEG_INFINITY;
        for c in 0..k {
            let mu = &self.mu[c * dm..(c + 1) * dm];
            for (a, &dof) in self.pos_dofs.iter().enumerate() {
                self.z[a] = x[dof] - mu[a];
            }
            let ds = s - mu[dm - 1];
            self.z[dm - 1] = if self.circular { wrap_pi(ds) } else { ds };
            forward_solve(&self.chol[c * dm * dm..(c + 1) * dm * dm], dm, &mut self.z);
            let v = self.lognorm[c] - 0.5 * self.z.iter().map(|v| v * v).sum::<f64>();
            self.terms[c] = v;
            if v > m {
                m = v;
            }
        }
        if !m.is_finite() {
            return f64::NEG_INFINITY;
        }
        m + self.terms.iter().map(|v| (v - m).exp()).sum::<f64>().ln()
    }
}

/// Steps a skill tick by tick without allocating.
pub struct SkillStepper {
    kind: SkillKind,
    reproduction: Reproduction,
    canonical: CanonicalSystem,
    gains: Gains,
    tau: f64,
    goal: Vec<f64>,
    amplitude: Vec<f64>,
    queries: Vec<Query>,
    posterior: Vec<Posterior>,
    x: Vec<f64>,
    xd: Vec<f64>,
    xdd: Vec<f64>,
    f: Vec<f64>,
    out: Vec<f64>,
    p_plus: Vec<f64>,
    p_minus: Vec<f64>,
    /// The phase: for rhythmic kept wrapped in `[0, 2π)`, with the wraps counted in `turns`.
    phase: f64,
    /// Rhythmic: times the phase has wrapped since the last reset.
    turns: u64,
    start_phase: f64,
    s_end: f64,
    /// The `dt` that `advance` was computed for (NaN: none yet).
    advance_dt: f64,
    /// The canonical system's step for `advance_dt`: the phase increment (rhythmic) or the
    /// decay factor (discrete).
    advance: f64,
    gate: ForcingGate,
    scaling: Amplitude,
    /// The reference's goal (anchor) and start: the frame the forcing terms were learned in.
    ref_goal: Vec<f64>,
    ref_start: Vec<f64>,
    /// The start the spatial scaling is computed for ([`SkillStepper::set_goal`]).
    start: Vec<f64>,
    /// `D × D`, row-major: the executed forcing term is `map · F(s)` (the scaling matrix `A`).
    map: Vec<f64>,
    /// Whether `map` is diagonal (then `A F` is computed per DOF, exactly as `a_d F_d`).
    map_diagonal: bool,
    /// `D × D`: takes a displacement of the current movement back to the reference's frame.
    unmap: Vec<f64>,
    /// Whether the goal or start differ from the reference's.
    retargeted: bool,
    /// Scratch: `A F`, and a state mapped into the reference's frame.
    fa: Vec<f64>,
    xr: Vec<f64>,
    vr: Vec<f64>,
    /// State before the current step, restored when the step is not finite.
    x_prev: Vec<f64>,
    xd_prev: Vec<f64>,
    faulted: bool,
    /// Scratch: the score of every start-phase grid sample.
    scores: Vec<f64>,
}

/// A goal and start that coincide to this fraction of their magnitude (plus 1e-12) define no
/// direction: the similarity scaling then leaves the forcing term as learned.
const DEGENERATE_DISPLACEMENT: f64 = 1e-9;

impl SkillStepper {
    /// Prepares a stepper for `skill` (allocates; call outside the loop). Refuses a skill whose
    /// kind and canonical system disagree.
    pub fn new(skill: &Skill) -> Result<Self> {
        skill.validate()?;
        if skill.kind != skill.dmp.canonical.kind() {
            return Err(LearnError::Usage(format!(
                "a {} skill with a {} canonical system",
                skill.kind.as_str(),
                skill.dmp.canonical.kind().as_str()
            )));
        }
        let d = skill.dof();
        let mut queries = Vec::new();
        let mut posterior = Vec::new();
        let mut max_out = 0;
        for g in &skill.model.groups {
            let outs = match skill.model.reproduction {
                Reproduction::Dmp => g.forcing_dims.as_ref(),
                Reproduction::PositionGmr => g.position_dims.as_ref(),
            }
            .ok_or_else(|| LearnError::Usage("model group without outputs".into()))?;
            max_out = max_out.max(outs.len());
            queries.push(Query {
                gmr: GmrQuery::new(&g.gmm, g.phase_dim, outs)?,
                dofs: g.dofs.clone(),
            });
            if let Some(pd) = &g.position_dims {
                let mut idx = pd.clone();
                idx.push(g.phase_dim);
                let m = g.gmm.marginal(&idx)?;
                let dm = idx.len();
                let k = m.k();
                let mut chol = vec![0.0; k * dm * dm];
                let mut lognorm = vec![0.0; k];
                let mut mu = Vec::with_capacity(k * dm);
                for c in 0..k {
                    let l = &mut chol[c * dm * dm..(c + 1) * dm * dm];
                    if !cholesky(m.cov(c), dm, l) {
                        return Err(LearnError::Numerical(format!(
                            "component {c}: position marginal not PD"
                        )));
                    }
                    lognorm[c] = m.weights()[c].max(1e-300).ln()
                        - 0.5 * (dm as f64 * LN_2PI + log_det(l, dm));
                    mu.extend_from_slice(m.mean(c));
                }
                posterior.push(Posterior {
                    dm,
                    pos_dofs: g.dofs.clone(),
                    mu,
                    chol,
                    lognorm,
                    circular: skill.dmp.canonical.is_circular(),
                    z: vec![0.0; dm],
                    terms: vec![0.0; k],
                });
            }
        }
        let canonical = skill.dmp.canonical;
        Ok(Self {
            kind: skill.kind,
            reproduction: skill.model.reproduction,
            canonical,
            gains: skill.dmp.gains,
            tau: skill.dmp.tau,
            goal: skill.dmp.goal.clone(),
            amplitude: skill.dmp.amplitude.clone(),
            queries,
            posterior,
            x: skill.reference_start.clone(),
            xd: vec![0.0; d],
            xdd: vec![0.0; d],
            f: vec![0.0; d],
            out: vec![0.0; max_out],
            p_plus: vec![0.0; d],
            p_minus: vec![0.0; d],
            phase: canonical.initial_phase(),
            turns: 0,
            start_phase: canonical.initial_phase(),
            s_end: canonical.phase_of_progress(1.0),
            advance_dt: f64::NAN,
            advance: 0.0,
            gate: skill.dmp.gate,
            scaling: skill.dmp.scaling,
            ref_goal: skill.dmp.goal.clone(),
            ref_start: skill.reference_start.clone(),
            start: skill.reference_start.clone(),
            map: (0..d * d)
                .map(|i| {
                    if i % (d + 1) == 0 {
                        skill.dmp.amplitude[i / d]
                    } else {
                        0.0
                    }
                })
                .collect(),
            map_diagonal: true,
            unmap: (0..d * d)
                .map(|i| if i % (d + 1) == 0 { 1.0 } else { 0.0 })
                .collect(),
            retargeted: false,
            fa: vec![0.0; d],
            xr: vec![0.0; d],
            vr: vec![0.0; d],
            x_prev: vec![0.0; d],
            xd_prev: vec![0.0; d],
            faulted: false,
            scores: vec![0.0; START_PHASE_GRID],
        })
    }

    /// Moves the goal (discrete) or the centre of the cycle (rhythmic) to `goal`; for a discrete
    /// skill the movement is taken to start at `start` (default: the reference's start). Until
    /// called, the stepper executes the skill as learned.
    ///
    /// The forcing term follows the skill's spatial scaling `A` ([`Amplitude`], docs/method.md):
    /// `One` translates; `GoalMinusStart` scales each DOF by `(g − x₀)_d / (g − x₀)_ref,d`;
    /// `Similarity` rotates and scales by the smallest rotation `R` and the ratio of lengths that
    /// take the reference's `g − x₀` onto the new one. For a rhythmic skill the whole cycle is
    /// translated (its start moves with its centre). A DMP whose `A` maps `g − x₀` exactly
    /// reproduces the similarity-transformed movement `x₀' + A (x(t) − x₀)`. Does not allocate.
    pub fn set_goal(&mut self, goal: &[f64], start: Option<&[f64]>) -> Result<()> {
        let d = self.dof();
        let limit = crate::skill::MAX_POSITION;
        let ok = |v: &[f64]| v.len() == d && v.iter().all(|x| x.is_finite() && x.abs() <= limit);
        if !ok(goal) || !start.map(ok).unwrap_or(true) {
            return Err(LearnError::Usage(format!(
                "a goal and start need {d} finite values within ±{limit} each"
            )));
        }
        self.goal.copy_from_slice(goal);
        match (self.kind, start) {
            (SkillKind::Discrete, Some(x0)) => self.start.copy_from_slice(x0),
            (SkillKind::Discrete, None) => self.start.copy_from_slice(&self.ref_start),
            (SkillKind::Rhythmic, _) => {
                for i in 0..d {
                    self.start[i] = self.ref_start[i] + (goal[i] - self.ref_goal[i]);
                }
            }
        }
        self.retargeted = self.goal != self.ref_goal || self.start != self.ref_start;
        self.compute_map();
        Ok(())
    }

    /// `map` and `unmap` for the current goal and start (see [`SkillStepper::set_goal`]).
    fn compute_map(&mut self) {
        let d = self.dof();
        for r in 0..d {
            for c in 0..d {
                self.map[r * d + c] = if r == c { self.amplitude[r] } else { 0.0 };
                self.unmap[r * d + c] = if r == c { 1.0 } else { 0.0 };
            }
        }
        self.map_diagonal = true;
        if !self.retargeted || self.kind == SkillKind::Rhythmic {
            return;
        }
        match self.scaling {
            Amplitude::One | Amplitude::Auto => {}
            Amplitude::GoalMinusStart => {
                for i in 0..d {
                    let dr = self.ref_goal[i] - self.ref_start[i];
                    // The learned `a` is `g − x₀` of the reference unless that was ~0 (then 1).
                    if dr != 0.0 && self.amplitude[i] == dr {
                        let dn = self.goal[i] - self.start[i];
                        self.map[i * d + i] = dn;
                        self.unmap[i * d + i] = if dn != 0.0 { dr / dn } else { 1.0 };
                    }
                }
            }
            Amplitude::Similarity => {
                let (mut nr, mut nn, mut mag) = (0.0f64, 0.0f64, 0.0f64);
                for i in 0..d {
                    self.xr[i] = self.ref_goal[i] - self.ref_start[i];
                    self.vr[i] = self.goal[i] - self.start[i];
                    nr += self.xr[i] * self.xr[i];
                    nn += self.vr[i] * self.vr[i];
                    mag = mag.max(self.ref_goal[i].abs()).max(self.ref_start[i].abs());
                }
                let (nr, nn) = (nr.sqrt(), nn.sqrt());
                if nr <= DEGENERATE_DISPLACEMENT * mag + 1e-12 {
                    return;
                }
                let scale = nn / nr;
                if d == 1 {
                    let m = self.vr[0] / self.xr[0];
                    self.map[0] = m * self.amplitude[0];
                    self.unmap[0] = if m != 0.0 { 1.0 / m } else { 1.0 };
                    return;
                }
                self.map_diagonal = false;
                if nn == 0.0 {
                    self.map.iter_mut().for_each(|v| *v = 0.0);
                    return;
                }
                // a = unit reference displacement (in xr), b = unit new one (in vr).
                for i in 0..d {
                    self.xr[i] /= nr;
                    self.vr[i] /= nn;
                }
                let c: f64 = (0..d).map(|i| self.xr[i] * self.vr[i]).sum();
                // R = I + K + K²/(1 + c), K = b aᵀ − a bᵀ (the rotation in the plane of a and b),
                // K² = c (b aᵀ + a bᵀ) − b bᵀ − a aᵀ. Antiparallel: a half turn in the plane of
                // a and the axis least aligned with it.
                let antiparallel = c < -1.0 + 1e-12;
                if antiparallel {
                    let k = (0..d)
                        .min_by(|&i, &j| self.xr[i].abs().total_cmp(&self.xr[j].abs()))
                        .unwrap_or(0);
                    let ak = self.xr[k];
                    let mut nw = 0.0;
                    for i in 0..d {
                        self.fa[i] = f64::from(u8::from(i == k)) - ak * self.xr[i];
                        nw += self.fa[i] * self.fa[i];
                    }
                    let nw = nw.sqrt();
                    self.fa.iter_mut().for_each(|v| *v /= nw);
                }
                for r in 0..d {
                    for col in 0..d {
                        let (a, b) = (&self.xr, &self.vr);
                        let id = if r == col { 1.0 } else { 0.0 };
                        let rot = if antiparallel {
                            id - 2.0 * a[r] * a[col] - 2.0 * self.fa[r] * self.fa[col]
                        } else {
                            id + b[r] * a[col] - a[r] * b[col]
                                + (c * (b[r] * a[col] + a[r] * b[col])
                                    - b[r] * b[col]
                                    - a[r] * a[col])
                                    / (1.0 + c)
                        };
                        self.map[r * d + col] = scale * rot * self.amplitude[col];
                        // R⁻¹ = Rᵀ.
                        self.unmap[col * d + r] = rot / scale;
                    }
                }
            }
        }
    }

    /// The goal (discrete) or centre (rhythmic) being executed.
    pub fn goal(&self) -> &[f64] {
        &self.goal
    }

    /// Whether a step has been refused for producing a non-finite sample since the last reset.
    pub fn is_faulted(&self) -> bool {
        self.faulted
    }

    /// Number of DOF.
    pub fn dof(&self) -> usize {
        self.x.len()
    }

    /// Restarts at `phase` (wrapped for rhythmic, clamped into `(0, 1]` for discrete) from state
    /// `(x, ẋ)`. Does not allocate.
    pub fn reset(&mut self, phase: f64, x: &[f64], xdot: &[f64]) -> Result<()> {
        let d = self.dof();
        if x.len() != d || xdot.len() != d {
            return Err(LearnError::Usage(format!(
                "reset with {} positions and {} velocities for {d} DOF",
                x.len(),
                xdot.len()
            )));
        }
        if !phase.is_finite() || x.iter().chain(xdot).any(|v| !v.is_finite()) {
            return Err(LearnError::Usage(
                "reset with a non-finite phase or state".into(),
            ));
        }
        self.x.copy_from_slice(x);
        self.xd.copy_from_slice(xdot);
        self.xdd.iter_mut().for_each(|v| *v = 0.0);
        self.phase = match self.kind {
            SkillKind::Rhythmic => wrap_2pi(phase),
            SkillKind::Discrete => phase.clamp(1e-300, 1.0),
        };
        self.turns = 0;
        self.start_phase = self.phase;
        self.faulted = false;
        Ok(())
    }

    /// Advances the phase by `dt` (finite, non-negative) with the canonical system's exact
    /// solution ([`CanonicalSystem::advance`], whose step is computed once per distinct `dt`).
    /// A rhythmic phase stays wrapped in `[0, 2π)` and each wrap is counted, instead of letting
    /// the phase grow (which costs a floating-point remainder per tick and loses precision).
    fn advance_phase(&mut self, dt: f64) {
        if dt != self.advance_dt {
            self.advance_dt = dt;
            self.advance = match self.kind {
                // `advance(0, …)` is exactly the increment `τ ω dt`, `advance(1, …)` exactly
                // the factor `exp(−τ α_s dt)`: the same step as advancing the phase directly.
                SkillKind::Rhythmic => self.canonical.advance(0.0, self.tau, dt),
                SkillKind::Discrete => self.canonical.advance(1.0, self.tau, dt),
            };
        }
        match self.kind {
            SkillKind::Rhythmic => {
                let p = self.phase + self.advance;
                if p < TAU {
                    self.phase = p;
                } else if p < 2.0 * TAU {
                    // Exact (Sterbenz), and in [0, 2π).
                    self.phase = p - TAU;
                    self.turns += 1;
                } else {
                    // A step of more than a cycle.
                    let w = wrap_2pi(p);
                    self.turns = self.turns.saturating_add(((p - w) / TAU).round() as u64);
                    self.phase = w;
                }
            }
            SkillKind::Discrete => self.phase *= self.advance,
        }
    }

    /// One tick of `dt` seconds. With `measured = Some((x, ẋ))` the step starts from the
    /// measured state (ignored if its length is wrong or it is not finite), else from the
    /// stepper's own state. A non-positive or non-finite `dt` advances nothing. A step whose
    /// result is not finite is refused: the stepper holds its last finite position at rest,
    /// stops its phase and reports `valid: false` until the next reset. Never allocates.
    ///
    /// DMP: `ẍ = τ²(α_x(β_x(g − x) − ẋ/τ) + γ(s) [A F(s)])`, `γ` the skill's [`ForcingGate`],
    /// `A` its spatial scaling ([`SkillStepper::set_goal`]).
    pub fn step(&mut self, dt: f64, measured: Option<(&[f64], &[f64])>) -> StepOutput<'_> {
        let dt = if dt.is_finite() && dt > 0.0 { dt } else { 0.0 };
        if self.faulted {
            return self.output();
        }
        if let Some((xm, vm)) = measured {
            let d = self.dof();
            if xm.len() == d && vm.len() == d && xm.iter().chain(vm).all(|v| v.is_finite()) {
                self.x.copy_from_slice(xm);
                self.xd.copy_from_slice(vm);
            }
        }
        self.x_prev.copy_from_slice(&self.x);
        self.xd_prev.copy_from_slice(&self.xd);
        match self.reproduction {
            Reproduction::Dmp => {
                let s = self.phase();
                self.forcing_at(s);
                let gamma = self.gate.at(s, self.s_end);
                let d = self.x.len();
                if !self.map_diagonal {
                    for r in 0..d {
                        let row = &self.map[r * d..(r + 1) * d];
                        self.fa[r] =
                            gamma * row.iter().zip(&self.f).map(|(m, f)| m * f).sum::<f64>();
                    }
                }
                for i in 0..d {
                    let (amp, f) = if self.map_diagonal {
                        (self.map[i * d + i], gamma * self.f[i])
                    } else {
                        (1.0, self.fa[i])
                    };
                    let a = acceleration(
                        self.gains,
                        self.tau,
                        self.goal[i],
                        amp,
                        self.x[i],
                        self.xd[i],
                        f,
                    );
                    self.xdd[i] = a;
                    self.xd[i] += a * dt;
                    self.x[i] += self.xd[i] * dt;
                }
                if self.state_is_finite() {
                    self.advance_phase(dt);
                }
            }
            Reproduction::PositionGmr => {
                let s_before = (self.phase, self.turns);
                self.advance_phase(dt);
                let s = self.phase();
                let h = 1e-3;
                let rate = self.canonical.rate(s, self.tau);
                self.position_at(s + h, true);
                self.position_at(s - h, false);
                self.forcing_at(s); // positions at s into f
                let d = self.x.len();
                for i in 0..d {
                    // A moved centre translates the trajectory.
                    let shift = self.goal[i] - self.ref_goal[i];
                    let dxds = (self.p_plus[i] - self.p_minus[i]) / (2.0 * h);
                    let d2 = (self.p_plus[i] - 2.0 * self.f[i] + self.p_minus[i]) / (h * h);
                    self.x[i] = self.f[i] + shift;
                    self.xd[i] = dxds * rate;
                    self.xdd[i] = d2 * rate * rate;
                }
                if !self.state_is_finite() {
                    (self.phase, self.turns) = s_before;
                }
            }
        }
        if !self.state_is_finite() {
            self.x.copy_from_slice(&self.x_prev);
            if !self.x.iter().all(|v| v.is_finite()) {
                // Unreachable from a reset (which refuses a non-finite state); kept so that a
                // non-finite sample can never leave the stepper.
                self.x.copy_from_slice(&self.ref_start);
            }
            self.xd.iter_mut().for_each(|v| *v = 0.0);
            self.xdd.iter_mut().for_each(|v| *v = 0.0);
            self.faulted = true;
        }
        self.output()
    }

    fn state_is_finite(&self) -> bool {
        self.x
            .iter()
            .chain(&self.xd)
            .chain(&self.xdd)
            .all(|v| v.is_finite())
    }

    fn output(&self) -> StepOutput<'_> {
        StepOutput {
            x: &self.x,
            xdot: &self.xd,
            xddot: &self.xdd,
            phase: self.phase(),
            valid: !self.faulted,
        }
    }

    /// GMR outputs at phase `s` into `self.f` (per DOF).
    fn forcing_at(&mut self, s: f64) {
        for q in &self.queries {
            q.gmr.query(s, &mut self.out);
            for (o, &dof) in q.dofs.iter().enumerate() {
                self.f[dof] = self.out[o];
            }
        }
    }

    fn position_at(&mut self, s: f64, plus: bool) {
        for q in &self.queries {
            q.gmr.query(s, &mut self.out);
            for (o, &dof) in q.dofs.iter().enumerate() {
                if plus {
                    self.p_plus[dof] = self.out[o];
                } else {
                    self.p_minus[dof] = self.out[o];
                }
            }
        }
    }

    /// Current phase (wrapped into `[0, 2π)` for rhythmic).
    #[inline]
    pub fn phase(&self) -> f64 {
        self.phase
    }

    /// Full cycles completed since the last reset (rhythmic); for discrete, 1 once the phase has
    /// reached its end value (progress 1), else 0.
    pub fn cycles_completed(&self) -> u64 {
        match self.kind {
            SkillKind::Rhythmic => ((self.turns as f64 * TAU + self.phase - self.start_phase) / TAU
                + 1e-9)
                .floor()
                .max(0.0) as u64,
            SkillKind::Discrete => u64::from(self.phase <= self.s_end * (1.0 + 1e-9)),
        }
    }

    /// Current position per DOF.
    pub fn position(&self) -> &[f64] {
        &self.x
    }
    /// Current velocity per DOF, units/s.
    pub fn velocity(&self) -> &[f64] {
        &self.xd
    }
    /// Forcing terms (or GMR positions) of the last step.
    pub fn forcing(&self) -> &[f64] {
        &self.f
    }

    /// Phase of grid sample `i` of [`START_PHASE_GRID`].
    fn grid_phase(&self, i: usize) -> f64 {
        match self.kind {
            SkillKind::Rhythmic => TAU * i as f64 / START_PHASE_GRID as f64,
            SkillKind::Discrete => self
                .canonical
                .phase_of_progress(i as f64 / (START_PHASE_GRID - 1) as f64),
        }
    }

    /// The start phase for state `(x, ẋ)` (`ẋ = 0` if `None`), by `method`. Falls back to the
    /// other method when the chosen one is unavailable (no position model for the posterior; no
    /// DMP for least acceleration). Does not allocate. `x` must have [`SkillStepper::dof`]
    /// entries; otherwise the initial phase is returned.
    pub fn infer_start_phase(
        &mut self,
        x: &[f64],
        xdot: Option<&[f64]>,
        method: StartPhaseMethod,
    ) -> f64 {
        let d = self.dof();
        if x.len() != d || xdot.map(|v| v.len() != d).unwrap_or(false) {
            return self.canonical.initial_phase();
        }
        let method = match method {
            StartPhaseMethod::Posterior if self.posterior.is_empty() => {
                StartPhaseMethod::LeastAcceleration
            }
            StartPhaseMethod::LeastAcceleration if self.reproduction != Reproduction::Dmp => {
                StartPhaseMethod::Posterior
            }
            m => m,
        };
        if method == StartPhaseMethod::Posterior && self.posterior.is_empty() {
            return self.canonical.initial_phase();
        }
        // The state in the reference's frame: `o_ref + U (x − o)`, `o` the start (discrete) or
        // centre (rhythmic) of the current movement, `U` the inverse of its spatial scaling.
        for i in 0..d {
            let v = xdot.map(|v| v[i]).unwrap_or(0.0);
            if self.retargeted {
                let o_ref = match self.kind {
                    SkillKind::Discrete => self.ref_start[i],
                    SkillKind::Rhythmic => self.ref_goal[i],
                };
                let row = &self.unmap[i * d..(i + 1) * d];
                let mut dx = 0.0;
                let mut dv = 0.0;
                for j in 0..d {
                    let oj = match self.kind {
                        SkillKind::Discrete => self.start[j],
                        SkillKind::Rhythmic => self.goal[j],
                    };
                    dx += row[j] * (x[j] - oj);
                    dv += row[j] * xdot.map(|v| v[j]).unwrap_or(0.0);
                }
                self.xr[i] = o_ref + dx;
                self.vr[i] = dv;
            } else {
                self.xr[i] = x[i];
                self.vr[i] = v;
            }
        }
        let mut best = (f64::NEG_INFINITY, self.canonical.initial_phase());
        for i in 0..START_PHASE_GRID {
            let s = self.grid_phase(i);
            let score = match method {
                StartPhaseMethod::Posterior => {
                    let xr = &self.xr;
                    self.posterior
                        .iter_mut()
                        .map(|p| p.log_joint(xr, s))
                        .sum::<f64>()
                }
                StartPhaseMethod::LeastAcceleration => {
                    self.forcing_at(s);
                    -(0..d)
                        .map(|j| {
                            acceleration(
                                self.gains,
                                self.tau,
                                self.ref_goal[j],
                                self.amplitude[j],
                                self.xr[j],
                                self.vr[j],
                                self.f[j],
                            )
                            .abs()
                        })
                        .sum::<f64>()
                }
            };
            self.scores[i] = score;
            if score > best.0 {
                best = (score, s);
            }
        }
        if self.kind == SkillKind::Discrete && method == StartPhaseMethod::Posterior {
            // A state the model cannot place in time (at rest before the movement, where the
            // posterior is flat) is the start of the movement: the earliest phase whose
            // posterior is within START_TIE_NATS of the best.
            if let Some(i) = self
                .scores
                .iter()
                .position(|&v| v >= best.0 - START_TIE_NATS)
            {
                return self.grid_phase(i);
            }
        }
        best.1
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use crate::gmm::Gmm;
    use crate::options::{Amplitude, Method};
    use crate::skill::{DmpParams, InputRecord, LearnSummary, ModelGroup, Provenance, SkillModel};

    /// One DOF, one component, constant forcing term: the phase is all that matters here.
    fn skill(kind: SkillKind, canonical: CanonicalSystem) -> Skill {
        let gmm = Gmm::new(
            3,
            vec![1.0],
            vec![5.0, 0.1, 1.0],
            vec![1.0, 0.0, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 1.0],
            vec![false, false, kind == SkillKind::Rhythmic],
        )
        .unwrap();
        Skill {
            kind,
            method: Method::EmDmp,
            dof_names: vec!["x".into()],
            units: vec!["m".into()],
            dmp: DmpParams {
                canonical,
                gains: Gains::default(),
                tau: 0.7,
                goal: vec![0.1],
                amplitude: vec![1.0],
                scaling: Amplitude::One,
                gate: ForcingGate::None,
            },
            model: SkillModel {
                reproduction: Reproduction::Dmp,
                groups: vec![ModelGroup {
                    gmm,
                    phase_dim: 2,
                    dofs: vec![0],
                    forcing_dims: Some(vec![0]),
                    position_dims: Some(vec![1]),
                }],
            },
            reference_period_s: 1.0 / 0.7,
            reference_start: vec![0.2],
            reference_start_velocity: vec![0.0],
            reference_start_phase: canonical.initial_phase(),
            start_phase_method: StartPhaseMethod::Posterior,
            learn_settings: String::new(),
            provenance: Provenance {
                software_version: "test".into(),
                inputs: vec![InputRecord {
                    name: "none".into(),
                    blake3: String::new(),
                    samples: 0,
                    duration_s: 0.0,
                }],
                reference: 0,
            },
            summary: LearnSummary {
                components: vec![1],
                iterations: vec![0],
                log_likelihood: vec![0.0],
                spans: vec![],
            },
        }
    }

    #[test]
    fn the_rhythmic_phase_stays_wrapped_and_counts_its_cycles() {
        let sk = skill(SkillKind::Rhythmic, CanonicalSystem::rhythmic());
        let mut st = SkillStepper::new(&sk).unwrap();
        st.reset(5.0, &[0.2], &[0.0]).unwrap();
        let c = sk.dmp.canonical;
        // The unwrapped reference: the canonical system's own advance from the start.
        let mut unwrapped = 5.0;
        for i in 1..=20_000 {
            let dt = if i % 7 == 0 { 2e-3 } else { 1e-3 };
            let out = st.step(dt, None);
            unwrapped = c.advance(unwrapped, sk.dmp.tau, dt);
            assert!((0.0..TAU).contains(&out.phase), "{}", out.phase);
            assert!((out.phase - wrap_2pi(unwrapped)).abs() < 1e-9 || i % 1000 != 0);
        }
        let expect = ((unwrapped - 5.0) / TAU + 1e-9).floor() as u64;
        assert_eq!(st.cycles_completed(), expect);
        assert!(expect >= 2);
        // A step of several cycles at once (3.5 cycles).
        let out = st.step(3.5 / 0.7, None);
        unwrapped = c.advance(unwrapped, sk.dmp.tau, 3.5 / 0.7);
        assert!((0.0..TAU).contains(&out.phase));
        assert!((out.phase - wrap_2pi(unwrapped)).abs() < 1e-9);
        let expect = ((unwrapped - 5.0) / TAU + 1e-9).floor() as u64;
        assert_eq!(st.cycles_completed(), expect);
        // A reset restarts the count.
        st.reset(-0.5, &[0.2], &[0.0]).unwrap();
        assert_eq!(st.cycles_completed(), 0);
        assert!((st.phase() - (TAU - 0.5)).abs() < 1e-12);
    }

    #[test]
    fn the_discrete_phase_decays_exactly_as_the_canonical_system() {
        let sk = skill(SkillKind::Discrete, CanonicalSystem::discrete(0.01));
        let mut st = SkillStepper::new(&sk).unwrap();
        st.reset(1.0, &[0.2], &[0.0]).unwrap();
        let c = sk.dmp.canonical;
        let mut s = 1.0;
        for i in 0..3000 {
            let dt = if i % 5 == 0 { 3e-3 } else { 1e-3 };
            s = c.advance(s, sk.dmp.tau, dt);
            assert_eq!(st.step(dt, None).phase, s);
        }
    }

    #[test]
    fn a_skill_whose_kind_and_clock_disagree_is_refused() {
        let sk = skill(SkillKind::Rhythmic, CanonicalSystem::discrete(0.01));
        assert!(SkillStepper::new(&sk).is_err());
    }
}
