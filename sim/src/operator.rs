//! The simulated operator: a person at the teleoperation console doing the peg-in-hole cycle,
//! moving the simulated Omni's stylus in closed loop with a delayed, noisy view of the slave.
//!
//! It is a [`HandDriver`]: the [`SimMaster`](crate::SimMaster) steps it every servo period and the
//! operator answers with where its hand means the stylus to be.
//!
//! ## Model
//! Each tick the operator has an intended slave position `s*(t)`: a point of the nominal cycle
//! (`cycle.rs`) at its intended phase `φ(t)` during a take, or a hold/approach point otherwise,
//! plus spatial wander `w(t)`. It knows the nominal master-to-slave map `M` but corrects what it
//! sees, like a person watching a screen:
//!
//! ```text
//! ŝ(t)   = camera: slave position (t − delay) + noise, low-passed with τ_obs
//! L      = delay + τ_obs + 1/(2 · frame rate)             (how old ŝ is on average)
//! Δ̇      = k_c / (1 + |ṡ*(t − L)| / v_c) · (s*(t − L) − ŝ(t))   (clamped to ±Δ_max per axis)
//! x_h(t) = M⁻¹(s*(t) + Δ(t)) + tremor(t)                 (where the hand pulls the stylus)
//! ```
//!
//! Comparing the intention as old as the view with the view keeps the loop stable under the camera
//! latency, and the gain falls with the intended speed (people correct by sight mostly when slow,
//! near their targets, so the lags of a fast movement do not wind the correction up); the integral `Δ` absorbs map errors, clutch offsets and sustained forces. The vertical
//! part of `Δ` does not integrate while the peg is held up by the plate top with the intention below
//! it (no wind-up when a peg lands beside a hole).
//!
//! **Phase**: `φ̇ = (2π / T) · a_take · max(0.3, 1 + σ_w g n_s(t))` where `a_take = exp(σ_t g ξ)`,
//! `ξ ~ N(0, 1)` drawn per take (or given), `n_s` smooth unit noise (0.05–0.4 Hz). At the start of
//! each descent the operator waits (`φ̇ = 0`) until it sees the peg within `align_tolerance_m` of the
//! hole axis, or `align_timeout_s` passed.
//!
//! **Wander** `w(t) = g σ_wander e(φ) (n_x, ½ n_y, n_z)(t)`, smooth noise in 0.1–0.6 Hz, shaped by
//! the envelope `e(φ)` of `cycle.rs` (zero in and near the holes: a person is careful there).
//! **Tremor**: smooth noise in 8–12 Hz of RMS `σ_tremor` per axis at the stylus.
//!
//! **Learning curve**: take `n` (0-based) has `g = 1 + G exp(−n / N)`: early takes wander more and
//! vary their speed more.
//!
//! ## Corrections
//! [`Action::WatchForMiss`]: while the skill has the slave the operator watches the peg through
//! the camera (its delay, noise and the smoothing above). A miss is the seen peg within
//! `miss_height_m` above the plate top while horizontally farther than the clearance plus
//! `miss_margin_m` from the nearest hole's axis, for `miss_confirm_s` without a break (a peg
//! resting on the plate beside a hole). The operator then takes over and guides the peg into
//! the hole nearest to where it landed (the one the skill went for), knowing where the plate is.
//! When the cell's console says the slave waits ([`OperatorTruth::set_slave_waits`]: the cell
//! holds after a trip, or aligns before engaging), the operator holding the stylus keeps still,
//! their script's clock stands and they do not correct by sight (nothing they do moves the
//! slave); once it follows again they take the slave's seen position afresh as where their
//! hand's point is, and re-plan a move that was under way.
//!
//! ## Script
//! The operator plays a list of [`Action`]s. A [`TakeSpec`] take: reach the start point above the
//! start hole (minimum-jerk, `move_speed_mps`), settle, press the primary button (the runtime starts
//! recording on it), run `cycles` cycles counter-clockwise (or stop at `abort_at` of the way),
//! press the primary button again. The [`OperatorTruth`] handle exposes the intended phase and
//! whether a take is in progress, lock-free, for experiments. After the script the operator holds
//! still.

use crate::camera::{Camera, CameraConfig, SlaveView};
use crate::cycle::{min_jerk, CyclePath, CycleShape, Segment};
use crate::master::{HandCommand, HandDriver, StylusSense};
use crate::noise::SmoothNoise;
use crate::world::WorldConfig;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use reprise_hal::{Buttons, MasterToSlave, Vec3};
use serde::{Deserialize, Serialize};
use std::f64::consts::{FRAC_PI_2, TAU};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;

/// One demonstration take.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TakeSpec {
    /// Hole the take starts and ends above (0–3, counter-clockwise from the operator's right).
    pub start_hole: usize,
    /// Full cycles in the take.
    pub cycles: u32,
    /// Stop after this fraction (0–1) of the take, `None` for the whole take.
    pub abort_at: Option<f64>,
    /// Speed factor `a_take` (1 = nominal cycle period); `None` draws it (module docs).
    pub speed: Option<f64>,
}

impl Default for TakeSpec {
    fn default() -> Self {
        Self {
            start_hole: 0,
            cycles: 1,
            abort_at: None,
            speed: None,
        }
    }
}

/// What the operator does next.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Action {
    /// Perform a demonstration take (grabbing the stylus first if needed).
    Take(TakeSpec),
    /// Hold still for a while, s.
    Idle(f64),
    /// Let go of the stylus.
    Release,
    /// Take hold of the stylus where it is, pushing with `push_n` (master frame) for `push_s` s.
    Grab {
        /// Push force, N.
        push_n: Vec3,
        /// How long to push, s.
        push_s: f64,
    },
    /// Hold buttons `mask` down for `duration_s` s.
    PressButton {
        /// Button mask ([`Buttons::PRIMARY`], [`Buttons::SECONDARY`]).
        mask: u8,
        /// How long, s.
        duration_s: f64,
    },
    /// Move the slave (by sight) to a point of the slave frame, m.
    MoveTo(Vec3),
    /// Watch the skill run the slave (not holding the stylus) for up to `timeout_s` s. At the
    /// first miss seen — the peg resting on the plate top beside the hole it went for (module
    /// docs, "Corrections") — take over (grab the stylus pushing with `push_n`, master frame, for
    /// `push_s` s) and guide the peg through the `quarters` quarters of the cycle from above the
    /// missed hole (1: into that hole and on to above the next), as a take.
    WatchForMiss {
        /// Longest watch, s.
        timeout_s: f64,
        /// Push of the takeover, N.
        push_n: Vec3,
        /// How long to push, s.
        push_s: f64,
        /// Quarters of the cycle to guide (at least 1).
        quarters: u32,
    },
}

/// The operator's habits. Every figure is a documented, seeded parameter.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OperatorConfig {
    /// The master-to-slave map the operator believes in.
    pub map: MasterToSlave,
    /// The operator's view of the slave.
    pub camera: CameraConfig,
    /// The cycle's shape.
    pub cycle: CycleShape,
    /// Nominal cycle period `T`, s (default 8).
    pub cycle_period_s: f64,
    /// `σ_t`: log-normal spread of the per-take speed (default 0.15).
    pub take_speed_sigma: f64,
    /// `σ_w`: relative speed variation within a take (default 0.2).
    pub within_take_speed_sigma: f64,
    /// `σ_wander`: RMS spatial wander during traverses, slave frame, m (default 3 mm).
    pub wander_m: f64,
    /// `σ_tremor`: RMS tremor per axis at the stylus, m (default 0.05 mm).
    pub tremor_m: f64,
    /// `G`: how much worse the first take is (default 1: twice the wander and speed variation).
    pub learning_gain: f64,
    /// `N`: takes over which the operator improves by a factor e (default 2).
    pub learning_takes: f64,
    /// `k_c`: visual correction gain, 1/s (default 3).
    pub correction_gain_per_s: f64,
    /// `v_c`: intended speed at which the correction gain halves, m/s (default 0.02): people
    /// correct by sight mostly when slow, near their targets.
    pub correction_speed_mps: f64,
    /// `Δ_max`: largest correction per axis, m (default 60 mm).
    pub max_correction_m: f64,
    /// `τ_obs`: smoothing of what the operator sees, s (default 0.04).
    pub observation_smoothing_s: f64,
    /// Horizontal distance to the hole axis under which the operator starts a descent, m
    /// (default 0.5 mm; the default clearance is 1 mm).
    pub align_tolerance_m: f64,
    /// Longest wait for alignment before descending anyway, s (default 2).
    pub align_timeout_s: f64,
    /// Mean speed of approach moves, m/s (default 0.08).
    pub move_speed_mps: f64,
    /// Distance under which a move counts as arrived, m (default 1.5 mm).
    pub arrive_tolerance_m: f64,
    /// Longest wait to arrive after a move, s (default 3).
    pub arrive_timeout_s: f64,
    /// Pause before pressing the button to start a take, s (default 0.3).
    pub settle_s: f64,
    /// How long a button press lasts, s (default 0.12).
    pub button_press_s: f64,
    /// Whether the hand holds the stylus at the start (default true).
    pub initially_gripping: bool,
    /// Height above the plate top under which a peg beside a hole is a miss, m (default 2 mm).
    pub miss_height_m: f64,
    /// Horizontal distance beyond the clearance from the nearest hole axis that makes a miss, m
    /// (default 0.5 mm).
    pub miss_margin_m: f64,
    /// How long a miss must be seen before the operator takes over, s (default 0.2).
    pub miss_confirm_s: f64,
    /// Uneven timing of the cycle's segments, holds and pauses (default: none).
    pub habits: TimingHabits,
}

/// How unevenly a person times the cycle (module docs, "Timing habits"). The default is none of
/// it: every segment at the take's speed, no extra holds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TimingHabits {
    /// Each segment's (descent, dwell, ascent, traverse) duration is multiplied by a factor drawn
    /// uniformly from `[1 − spread, 1 + spread]`, independently per segment (0 = off).
    pub segment_spread: f64,
    /// Extra hold at the insertion depth of every dip, s, uniform in `[lo, hi]`.
    pub insertion_s: (f64, f64),
    /// Extra hover above each hole before its descent, s, uniform in `[lo, hi]` (besides the
    /// wait for alignment).
    pub hover_s: (f64, f64),
    /// Probability of a pause somewhere in each traverse.
    pub pause_probability: f64,
    /// Length of such a pause, s, uniform in `[lo, hi]`.
    pub pause_s: (f64, f64),
    /// Spatial wander of each take drawn uniformly from `[lo, hi]`, m, instead of
    /// [`OperatorConfig::wander_m`] (`None`: the configured value).
    pub wander_range_m: Option<(f64, f64)>,
}

impl Default for TimingHabits {
    fn default() -> Self {
        Self {
            segment_spread: 0.0,
            insertion_s: (0.0, 0.0),
            hover_s: (0.0, 0.0),
            pause_probability: 0.0,
            pause_s: (0.0, 0.0),
            wander_range_m: None,
        }
    }
}

impl TimingHabits {
    /// A realistic operator: segments ±40 %, insertions held 0.25–1 s, hovers of 0–0.8 s, a
    /// pause of 0.2–1.2 s in a third of the traverses, wander 2–5 mm.
    pub fn realistic() -> Self {
        Self {
            segment_spread: 0.4,
            insertion_s: (0.25, 1.0),
            hover_s: (0.0, 0.8),
            pause_probability: 0.35,
            pause_s: (0.2, 1.2),
            wander_range_m: Some((0.002, 0.005)),
        }
    }

    /// Whether any habit is on.
    pub fn is_active(&self) -> bool {
        *self != Self::default()
    }

    /// The longest extra time these habits can add to one cycle, s (four holes).
    pub fn max_extra_per_cycle_s(&self, cycle_period_s: f64) -> f64 {
        4.0 * (self.insertion_s.1.max(0.0) + self.hover_s.1.max(0.0) + self.pause_s.1.max(0.0))
            + cycle_period_s * self.segment_spread.max(0.0) / 0.3
    }
}

impl Default for OperatorConfig {
    fn default() -> Self {
        Self {
            map: MasterToSlave::default(),
            camera: CameraConfig::default(),
            cycle: CycleShape::default(),
            cycle_period_s: 8.0,
            take_speed_sigma: 0.15,
            within_take_speed_sigma: 0.2,
            wander_m: 0.003,
            tremor_m: 0.000_05,
            learning_gain: 1.0,
            learning_takes: 2.0,
            correction_gain_per_s: 3.0,
            correction_speed_mps: 0.02,
            max_correction_m: 0.06,
            observation_smoothing_s: 0.04,
            align_tolerance_m: 0.0005,
            align_timeout_s: 2.0,
            move_speed_mps: 0.08,
            arrive_tolerance_m: 0.0015,
            arrive_timeout_s: 3.0,
            settle_s: 0.3,
            button_press_s: 0.12,
            initially_gripping: true,
            miss_height_m: 0.002,
            miss_margin_m: 0.0005,
            miss_confirm_s: 0.2,
            habits: TimingHabits::default(),
        }
    }
}

#[derive(Debug, Default)]
struct TruthInner {
    phase_bits: AtomicU64,
    progress_bits: AtomicU64,
    take_active: AtomicBool,
    takes_started: AtomicU64,
    action: AtomicU64,
    gripping: AtomicBool,
    finished: AtomicBool,
    intended: [AtomicU64; 3],
    slave_waits: AtomicBool,
}

/// Lock-free ground truth of what the operator means to do (for experiments and tests).
#[derive(Debug, Clone, Default)]
pub struct OperatorTruth {
    inner: Arc<TruthInner>,
}

impl OperatorTruth {
    /// Intended cycle phase, rad, in `[0, 2π)`; 0 is above hole 0 ready to descend. Holds its last
    /// value between takes.
    pub fn phase_rad(&self) -> f64 {
        f64::from_bits(self.inner.phase_bits.load(Ordering::Acquire))
    }
    /// Phase travelled since the current (or last) take started, rad.
    pub fn take_progress_rad(&self) -> f64 {
        f64::from_bits(self.inner.progress_bits.load(Ordering::Acquire))
    }
    /// Whether a take is in progress (between the two primary-button presses).
    pub fn take_in_progress(&self) -> bool {
        self.inner.take_active.load(Ordering::Acquire)
    }
    /// Takes started so far.
    pub fn takes_started(&self) -> u64 {
        self.inner.takes_started.load(Ordering::Acquire)
    }
    /// Index of the script action being performed (= script length when finished).
    pub fn action_index(&self) -> u64 {
        self.inner.action.load(Ordering::Acquire)
    }
    /// Whether the hand holds the stylus.
    pub fn gripping(&self) -> bool {
        self.inner.gripping.load(Ordering::Acquire)
    }
    /// Whether the whole script has been played.
    pub fn finished(&self) -> bool {
        self.inner.finished.load(Ordering::Acquire)
    }
    /// What the cell's console shows the operator: `true` while the slave does not follow the
    /// stylus although they hold it (the cell holds, or aligns before engaging). Holding the
    /// stylus meanwhile, the operator keeps still and does not correct by sight; when the slave
    /// follows again they take its position afresh (module docs, "Corrections"). Default
    /// `false`: a cell that shows nothing.
    pub fn set_slave_waits(&self, waits: bool) {
        self.inner.slave_waits.store(waits, Ordering::Release);
    }
    /// The last [`OperatorTruth::set_slave_waits`].
    pub fn slave_waits(&self) -> bool {
        self.inner.slave_waits.load(Ordering::Acquire)
    }
    /// The intended slave position `s*`, slave frame, m (components read separately).
    pub fn intended_slave_m(&self) -> Vec3 {
        let a = &self.inner.intended;
        Vec3::new(
            f64::from_bits(a[0].load(Ordering::Acquire)),
            f64::from_bits(a[1].load(Ordering::Acquire)),
            f64::from_bits(a[2].load(Ordering::Acquire)),
        )
    }
}

const HISTORY: usize = 512;

/// Uniform in `[lo, hi]` (`lo` when the interval is empty).
fn uniform(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    if hi > lo {
        rng.random_range(lo..hi)
    } else {
        lo
    }
}

/// Where a take is.
#[derive(Debug, Clone, Copy, PartialEq)]
struct TakeRun {
    phi: f64,
    phi_start: f64,
    phi_end: f64,
    next_gate: f64,
    gate_since_s: Option<f64>,
    speed: f64,
    gain: f64,
    /// Wander of this take, m.
    wander_m: f64,
    /// Segment the phase is in (cycle · 16 + hole · 4 + segment), for the timing habits.
    segment: i64,
    /// Duration factor of that segment.
    segment_factor: f64,
    /// A hold scheduled at a phase: `(phase, duration s)`.
    hold: Option<(f64, f64)>,
    hold_since_s: Option<f64>,
}

/// The simulated operator (module docs).
#[derive(Debug, Clone)]
pub struct SimOperator {
    cfg: OperatorConfig,
    world: WorldConfig,
    path: CyclePath,
    camera: Camera,
    script: Vec<Action>,
    rng: ChaCha8Rng,
    habit_rng: ChaCha8Rng,
    wander: SmoothNoise,
    speed_noise: SmoothNoise,
    tremor: SmoothNoise,
    truth: OperatorTruth,
    started: bool,
    last_t_s: f64,
    action: usize,
    stage: u8,
    stage_t0_s: f64,
    move_from: Vec3,
    move_to: Vec3,
    move_dur_s: f64,
    take: Option<TakeRun>,
    takes_done: u32,
    grip: bool,
    buttons: u8,
    push_n: Vec3,
    push_until_s: f64,
    /// The slave waited (`OperatorTruth::set_slave_waits`) while the operator held the stylus.
    waited: bool,
    target_s: Vec3,
    wander_now: Vec3,
    correction: Vec3,
    seen: Option<Vec3>,
    history: [(f64, Vec3); HISTORY],
    history_head: usize,
    /// Since when a miss has been seen ([`Action::WatchForMiss`]).
    miss_since_s: Option<f64>,
    /// The guidance after a takeover at a miss.
    guide: Option<TakeSpec>,
}

impl SimOperator {
    /// An operator in `world` watching `view` (the slave's), playing `script`, all randomness from
    /// `seed`.
    pub fn new(
        cfg: OperatorConfig,
        world: WorldConfig,
        view: SlaveView,
        script: Vec<Action>,
        seed: u64,
    ) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let wander = SmoothNoise::new(&mut rng, 0.1, 0.6);
        let speed_noise = SmoothNoise::new(&mut rng, 0.05, 0.4);
        let tremor = SmoothNoise::new(&mut rng, 8.0, 12.0);
        let camera = Camera::new(view, cfg.camera, seed ^ 0x5eed_ca3e_7a11_0001);
        Self {
            path: CyclePath::new(world, cfg.cycle),
            cfg,
            world,
            camera,
            script,
            rng,
            habit_rng: ChaCha8Rng::seed_from_u64(seed ^ 0x4ab1_75ee_d000_0004),
            wander,
            speed_noise,
            tremor,
            truth: OperatorTruth::default(),
            started: false,
            last_t_s: 0.0,
            action: 0,
            stage: 0,
            stage_t0_s: 0.0,
            move_from: Vec3::zeros(),
            move_to: Vec3::zeros(),
            move_dur_s: 0.0,
            take: None,
            takes_done: 0,
            grip: cfg.initially_gripping,
            buttons: 0,
            push_n: Vec3::zeros(),
            push_until_s: 0.0,
            waited: false,
            target_s: Vec3::zeros(),
            wander_now: Vec3::zeros(),
            correction: Vec3::zeros(),
            seen: None,
            history: [(f64::NEG_INFINITY, Vec3::zeros()); HISTORY],
            history_head: 0,
            miss_since_s: None,
            guide: None,
        }
    }

    /// The ground-truth handle (clones share it).
    pub fn truth(&self) -> OperatorTruth {
        self.truth.clone()
    }

    /// The configuration.
    pub fn config(&self) -> &OperatorConfig {
        &self.cfg
    }

    /// The cycle the operator performs.
    pub fn path(&self) -> &CyclePath {
        &self.path
    }

    /// The world the operator works in.
    pub fn world(&self) -> &WorldConfig {
        &self.world
    }

    fn next_action(&mut self, t_s: f64) {
        self.action += 1;
        self.stage = 0;
        self.stage_t0_s = t_s;
        self.take = None;
        self.miss_since_s = None;
        self.guide = None;
    }

    fn stage_to(&mut self, stage: u8, t_s: f64) {
        self.stage = stage;
        self.stage_t0_s = t_s;
    }

    /// Start a minimum-jerk move of the intention to `to`.
    fn begin_move(&mut self, to: Vec3) {
        self.move_from = self.target_s;
        self.move_to = to;
        self.move_dur_s =
            ((to - self.target_s).norm() / self.cfg.move_speed_mps.max(1e-3)).max(0.4);
    }

    /// Follow the current move; true when its time is up.
    fn follow_move(&mut self, t_s: f64) -> bool {
        let tau = (t_s - self.stage_t0_s) / self.move_dur_s.max(1e-9);
        self.target_s = self.move_from + (self.move_to - self.move_from) * min_jerk(tau);
        tau >= 1.0
    }

    fn arrived(&self, t_s: f64, to: &Vec3) -> bool {
        let close = self
            .seen
            .is_some_and(|s| (s - to).norm() <= self.cfg.arrive_tolerance_m);
        close || t_s - self.stage_t0_s >= self.cfg.arrive_timeout_s
    }

    /// Advance the script; sets `target_s`, `buttons`, `grip`, the take's phase.
    fn run_script(&mut self, t_s: f64, dt_s: f64, stylus: &StylusSense) {
        self.buttons = 0;
        let Some(action) = self.script.get(self.action).copied() else {
            self.truth.inner.finished.store(true, Ordering::Release);
            return;
        };
        let since = t_s - self.stage_t0_s;
        match action {
            Action::Idle(d) => {
                if since >= d {
                    self.next_action(t_s);
                }
            }
            Action::Release => {
                self.grip = false;
                self.next_action(t_s);
            }
            Action::Grab { push_n, push_s } => {
                self.grab(stylus);
                self.push_n = push_n;
                self.push_until_s = t_s + push_s;
                self.next_action(t_s);
            }
            Action::PressButton { mask, duration_s } => {
                if since < duration_s {
                    self.buttons = mask;
                } else {
                    self.next_action(t_s);
                }
            }
            Action::MoveTo(p) => match self.stage {
                0 => {
                    self.begin_move(p);
                    self.stage_to(1, t_s);
                    self.follow_move(t_s);
                }
                1 => {
                    if self.follow_move(t_s) {
                        self.stage_to(2, t_s);
                    }
                }
                _ => {
                    if self.arrived(t_s, &p) {
                        self.next_action(t_s);
                    }
                }
            },
            Action::Take(spec) => self.run_take(&spec, t_s, dt_s, stylus),
            Action::WatchForMiss {
                timeout_s,
                push_n,
                push_s,
                quarters,
            } => {
                if let Some(spec) = self.guide {
                    self.run_take(&spec, t_s, dt_s, stylus);
                } else if let Some(hole) = self.miss_seen(t_s) {
                    self.grab(stylus);
                    self.push_n = push_n;
                    self.push_until_s = t_s + push_s;
                    self.guide = Some(TakeSpec {
                        start_hole: hole,
                        cycles: 1,
                        abort_at: Some((f64::from(quarters.max(1)) / 4.0).min(1.0)),
                        speed: Some(1.0),
                    });
                    self.stage_to(0, t_s);
                } else if since >= timeout_s {
                    self.next_action(t_s);
                }
            }
        }
    }

    /// The hole the peg was seen to miss, once the miss has lasted `miss_confirm_s` (module
    /// docs, "Corrections"); only while the operator does not hold the stylus.
    fn miss_seen(&mut self, t_s: f64) -> Option<usize> {
        let seen = self.seen.filter(|_| !self.grip)?;
        let (hole, rho) = self.world.nearest_hole(&seen);
        let low = seen.y <= self.world.plate_top_y_m() + self.cfg.miss_height_m;
        if low && rho > self.world.clearance_m() + self.cfg.miss_margin_m {
            let since = *self.miss_since_s.get_or_insert(t_s);
            (t_s - since >= self.cfg.miss_confirm_s).then_some(hole)
        } else {
            self.miss_since_s = None;
            None
        }
    }

    fn grab(&mut self, stylus: &StylusSense) {
        if !self.grip {
            self.grip = true;
            self.take_seen_position(stylus);
        }
    }

    /// Take the slave's seen position (where the stylus maps to, before anything is seen) as
    /// where the hand's point is: the intention starts there, and the correction is what
    /// separates it from where the stylus maps to.
    fn take_seen_position(&mut self, stylus: &StylusSense) {
        let here = self.cfg.map.map_position(&stylus.position_m);
        self.target_s = self.seen.unwrap_or(here);
        self.correction = self.clamp_correction(here - self.target_s);
    }

    fn clamp_correction(&self, c: Vec3) -> Vec3 {
        let m = self.cfg.max_correction_m.max(0.0);
        c.map(|v| v.clamp(-m, m))
    }

    fn run_take(&mut self, spec: &TakeSpec, t_s: f64, dt_s: f64, stylus: &StylusSense) {
        let since = t_s - self.stage_t0_s;
        let phi_start = CyclePath::hole_phase_rad(spec.start_hole);
        match self.stage {
            // Reach the start point.
            0 => {
                self.grab(stylus);
                self.begin_move(self.path.position_at(phi_start));
                self.stage_to(1, t_s);
                self.follow_move(t_s);
                self.publish_phase(phi_start, 0.0);
            }
            1 => {
                if self.follow_move(t_s) {
                    self.stage_to(2, t_s);
                }
            }
            // Settle, then press the button.
            2 => {
                let to = self.move_to;
                if since >= self.cfg.settle_s && self.arrived(t_s, &to) {
                    let n = f64::from(self.takes_done);
                    let gain = 1.0
                        + self.cfg.learning_gain * (-n / self.cfg.learning_takes.max(1e-9)).exp();
                    let xi: f64 = StandardNormal.sample(&mut self.rng);
                    let speed = spec
                        .speed
                        .unwrap_or_else(|| (self.cfg.take_speed_sigma * gain * xi).exp());
                    let fraction = spec.abort_at.unwrap_or(1.0).clamp(0.0, 1.0);
                    let wander_m = match self.cfg.habits.wander_range_m {
                        Some((lo, hi)) => uniform(&mut self.habit_rng, lo, hi),
                        None => self.cfg.wander_m,
                    };
                    self.take = Some(TakeRun {
                        phi: phi_start,
                        phi_start,
                        phi_end: phi_start + TAU * f64::from(spec.cycles) * fraction,
                        next_gate: phi_start,
                        gate_since_s: None,
                        speed: speed.max(0.05),
                        gain,
                        wander_m,
                        segment: i64::MIN,
                        segment_factor: 1.0,
                        hold: None,
                        hold_since_s: None,
                    });
                    self.takes_done += 1;
                    self.truth
                        .inner
                        .takes_started
                        .fetch_add(1, Ordering::AcqRel);
                    self.truth.inner.take_active.store(true, Ordering::Release);
                    self.stage_to(3, t_s);
                    self.buttons = Buttons::PRIMARY;
                }
            }
            3 => {
                if since < self.cfg.button_press_s {
                    self.buttons = Buttons::PRIMARY;
                } else {
                    self.stage_to(4, t_s);
                }
            }
            // The cycles.
            4 => {
                if self.advance_phase(t_s, dt_s) {
                    self.truth.inner.take_active.store(false, Ordering::Release);
                    self.buttons = Buttons::PRIMARY;
                    self.stage_to(5, t_s);
                }
            }
            // Press the button again to stop.
            _ => {
                if since < self.cfg.button_press_s {
                    self.buttons = Buttons::PRIMARY;
                } else {
                    self.next_action(t_s);
                }
            }
        }
    }

    /// Move the intended phase on (module docs); true when the take's end is reached.
    fn advance_phase(&mut self, t_s: f64, dt_s: f64) -> bool {
        let Some(mut run) = self.take else {
            return true;
        };
        let variation =
            1.0 + self.cfg.within_take_speed_sigma * run.gain * self.speed_noise.scalar_at(t_s);
        let mut rate = TAU / self.cfg.cycle_period_s.max(1e-3) * run.speed * variation.max(0.3);
        if self.cfg.habits.is_active() {
            self.enter_segment(&mut run);
            rate /= run.segment_factor.max(0.05);
        }
        let mut holding = false;
        if let Some((at, duration_s)) = run.hold {
            if run.phi >= at {
                let since = *run.hold_since_s.get_or_insert(t_s);
                if t_s - since >= duration_s {
                    run.hold = None;
                    run.hold_since_s = None;
                } else {
                    holding = true;
                }
            }
        }
        let mut done = false;
        if run.phi >= run.phi_end {
            done = true;
        } else if holding {
            // Holding still (timing habits): the phase waits.
        } else if run.phi >= run.next_gate {
            // At the top of a descent: wait until the peg is seen over the hole.
            let (hole, _, _) = self.path.locate(run.next_gate);
            let aligned = self.seen.is_some_and(|s| {
                self.world.horizontal_distance_m(&s, hole) <= self.cfg.align_tolerance_m
            });
            let since = *run.gate_since_s.get_or_insert(t_s);
            if aligned || t_s - since >= self.cfg.align_timeout_s {
                run.next_gate += FRAC_PI_2;
                run.gate_since_s = None;
            }
        } else {
            let hold_at = run.hold.map_or(f64::INFINITY, |h| h.0);
            run.phi = (run.phi + rate * dt_s)
                .min(run.next_gate)
                .min(run.phi_end)
                .min(hold_at);
        }
        self.target_s = self.path.position_at(run.phi);
        let envelope = self.path.wander_envelope(run.phi);
        let w = self.wander.at(t_s) * (run.wander_m * run.gain * envelope);
        self.wander_now = Vec3::new(w.x, 0.5 * w.y, w.z);
        self.publish_phase(run.phi, run.phi - run.phi_start);
        self.take = Some(run);
        done
    }

    /// On entering a new segment of the cycle: draw its duration factor and schedule its hold
    /// (timing habits, module docs).
    fn enter_segment(&mut self, run: &mut TakeRun) {
        let (hole, segment, _) = self.path.locate(run.phi);
        let kind = match segment {
            Segment::Descend => 0,
            Segment::Dwell => 1,
            Segment::Ascend => 2,
            Segment::Traverse => 3,
        };
        let id = (run.phi / TAU).floor() as i64 * 16 + hole as i64 * 4 + kind;
        if id == run.segment {
            return;
        }
        run.segment = id;
        let h = self.cfg.habits;
        let r = &mut self.habit_rng;
        run.segment_factor = uniform(r, 1.0 - h.segment_spread, 1.0 + h.segment_spread);
        let (lo, hi) = match segment {
            Segment::Descend => h.hover_s,
            Segment::Dwell => h.insertion_s,
            Segment::Ascend => (0.0, 0.0),
            Segment::Traverse => {
                if uniform(r, 0.0, 1.0) < h.pause_probability {
                    h.pause_s
                } else {
                    (0.0, 0.0)
                }
            }
        };
        let duration_s = uniform(r, lo, hi);
        if duration_s > 0.0 {
            let s = self.path.shape;
            let at = match segment {
                Segment::Traverse => {
                    run.phi
                        + uniform(r, 0.2, 0.8)
                            * (1.0 - 2.0 * s.descend_fraction - s.dwell_fraction)
                            * FRAC_PI_2
                }
                _ => run.phi,
            };
            run.hold = Some((at, duration_s));
            run.hold_since_s = None;
        }
    }

    fn publish_phase(&self, phi: f64, progress: f64) {
        let t = &self.truth.inner;
        t.phase_bits
            .store(phi.rem_euclid(TAU).to_bits(), Ordering::Release);
        t.progress_bits.store(progress.to_bits(), Ordering::Release);
    }

    /// How old what the operator sees is, on average: camera delay + smoothing + half a frame.
    fn perception_lag_s(&self) -> f64 {
        let c = &self.cfg.camera;
        c.delay_s + self.cfg.observation_smoothing_s + 0.5 / c.frame_rate_hz.max(1e-3)
    }

    /// The intention `d` seconds ago (the oldest remembered if older).
    fn intended_ago(&self, t_s: f64) -> Option<Vec3> {
        let mut found = None;
        for k in 0..HISTORY {
            let idx = (self.history_head + HISTORY - 1 - k) % HISTORY;
            let (t, p) = self.history.get(idx).copied()?;
            if t == f64::NEG_INFINITY {
                break;
            }
            found = Some(p);
            if t <= t_s {
                break;
            }
        }
        found
    }
}

impl HandDriver for SimOperator {
    fn step(&mut self, t_s: f64, stylus: &StylusSense) -> HandCommand {
        let dt_s = if self.started {
            (t_s - self.last_t_s).clamp(0.0, 0.05)
        } else {
            0.0
        };
        self.last_t_s = t_s;
        // What the operator sees.
        if let Some(obs) = self.camera.observe(t_s) {
            let a = 1.0 - (-dt_s / self.cfg.observation_smoothing_s.max(1e-6)).exp();
            self.seen = Some(match self.seen {
                Some(s) if self.started => s + (obs - s) * a,
                _ => obs,
            });
        }
        if !self.started {
            self.started = true;
            if self.grip {
                self.take_seen_position(stylus);
            } else {
                self.target_s = self.cfg.map.map_position(&stylus.position_m);
            }
        }
        self.wander_now = Vec3::zeros();
        let waiting = self.grip && self.truth.slave_waits();
        if waiting {
            // Hold still; the script's clock stands.
            self.stage_t0_s += dt_s;
            self.waited = true;
        } else {
            if std::mem::take(&mut self.waited) && self.grip {
                // The slave follows again: take its position afresh, and re-plan a move that
                // was under way.
                self.take_seen_position(stylus);
                if self.stage == 1 {
                    self.stage = 0;
                }
            }
            self.run_script(t_s, dt_s, stylus);
        }
        let intended = self.target_s + self.wander_now;
        if let Some(slot) = self.history.get_mut(self.history_head) {
            *slot = (t_s, intended);
        }
        self.history_head = (self.history_head + 1) % HISTORY;
        // Visual correction, against the intention as old as what is seen.
        let lag_s = self.perception_lag_s();
        if self.grip && !waiting {
            if let (Some(seen), Some(then), Some(before)) = (
                self.seen,
                self.intended_ago(t_s - lag_s),
                self.intended_ago(t_s - lag_s - 0.01),
            ) {
                let mut e = then - seen;
                let top = self.world.plate_top_y_m();
                if then.y < top && seen.y > top - 0.001 && e.y < 0.0 {
                    e.y = 0.0;
                }
                let speed = (then - before).norm() / 0.01;
                let gain = self.cfg.correction_gain_per_s
                    / (1.0 + speed / self.cfg.correction_speed_mps.max(1e-6));
                let c = self.correction + e * (gain * dt_s);
                self.correction = self.clamp_correction(c);
            }
        }
        let tremor = self.tremor.at(t_s) * self.cfg.tremor_m;
        let target_m = self.cfg.map.inverse_position(&(intended + self.correction)) + tremor;
        let truth = &self.truth.inner;
        truth.action.store(self.action as u64, Ordering::Release);
        truth.gripping.store(self.grip, Ordering::Release);
        for (a, v) in truth.intended.iter().zip(intended.iter()) {
            a.store(v.to_bits(), Ordering::Release);
        }
        HandCommand {
            grip: self.grip,
            target_m,
            push_n: if t_s < self.push_until_s {
                self.push_n
            } else {
                Vec3::zeros()
            },
            buttons: Buttons(self.buttons),
        }
    }
}
