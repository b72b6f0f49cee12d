//! Online adaptation: from an operator's correction to a new, checked skill version
//! (docs/adaptation.md).
//!
//! [`Adapter::correct`] takes one correction (a takeover until hand-back, exported like a take),
//! chooses the method from the data — re-register when one rigid motion, fitted jointly to every
//! correction since the registration base, explains the correction within
//! `register_tolerance_m` (RMS), otherwise re-learn from the original takes and every
//! correction so far with recency weights (falling back to the re-registration when the
//! re-learned candidate is refused) — checks the candidate ([`check_candidate`]: inside the
//! safety envelope, and outside the phases the correction covered within `accept.max_deviation_m`
//! of the running version) and, if it passes, records it beside the log and offers it to the
//! supervisor ([`SkillVersions::add`]); a refusal is recorded too. [`AdaptWorker`] runs an
//! adapter on its own thread, so nothing of this ever delays a tick. [`Online`] and
//! [`CorrectionCollector`] feed it while a session runs, from the recorder's output
//! ([`crate::session::Session::adapt_online`]).
//!
//! Configured by `[adapt]` ([`AdaptConfig`]); off by default.

use crate::config::ConfigError;
use crate::error::{CellError, Result};
use reprise_hal::Buttons;
use reprise_learn::adapt::{
    check_candidate, register_corrections, transform_skill, AcceptOptions, Envelope, PlanarRigid,
    RecencyWeights, Refusal, RegisterOptions,
};
use reprise_learn::{learn, Demonstration, LearnOptions};
use reprise_runtime::export::csv::{write_take_csv, Signal};
use reprise_runtime::log::CorrectionStarts;
use reprise_runtime::log::Frame;
use reprise_runtime::skill_versions::SkillVersions;
use reprise_runtime::supervisor::SkillSlot;
use reprise_runtime::tick::{AdaptVerdict, Event, SkillMethod};
use reprise_runtime::Mode;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc;
use std::sync::Arc;

/// `[adapt]` with its defaults, commented, as `reprise config --default` prints it.
pub const DEFAULT_TOML: &str = r#"[adapt]
# What the operator's corrections (takeover until hand-back) do to the running skill:
# "off" (nothing), "re-register" (move it rigidly onto the correction), "re-learn" (learn again
# from the takes and the corrections, recent ones weighted more), "auto" (re-register when one
# rigid motion, fitted jointly to every correction since the last re-learn, explains the new
# correction within register_tolerance_m RMS, else re-learn, falling back to the
# re-registration if the re-learned version is refused). With `reprise run` the corrections are
# adapted to while it runs; re-learning needs `--takes`. Every new version is checked, written
# beside the log and swapped in at the next start or cycle boundary.
mode = "off"
register_tolerance_m = 0.003
min_correction_s = 1.0

[adapt.weights]
# Re-learn weights: original takes `original`; the newest correction `newest_correction`,
# halved every `half_life` newer corrections.
original = 1.0
newest_correction = 8.0
half_life = 2.0

[adapt.register]
up_axis = 1            # the vertical axis of the rotation (slave base frame: y)
grid = 512             # phase grid of the alignment, points per cycle
iterations = 20
clip_nats = 8.0
max_speed = 3.0
tolerance_m = 1e-6
tolerance_rad = 1e-6
huber_m = 0.0005       # residuals beyond this weigh less (0: plain least squares)

[adapt.accept]
# A new version must stay in the safety envelope and, outside the corrected phases, within
# max_deviation_m of the running version's path.
max_deviation_m = 0.01
cycles = 2.0
rate_hz = 200.0
bins = 720
settle_cycles = 0.5    # the start's transient is left out of the comparison
"#;

/// Which adaptation runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AdaptMode {
    /// Corrections change nothing (the default: a skill on real devices changes only by hand).
    #[default]
    Off,
    /// Always re-register.
    ReRegister,
    /// Always re-learn.
    ReLearn,
    /// Re-register when one rigid motion explains the correction, else re-learn.
    Auto,
}

impl AdaptMode {
    /// The name as written in the file.
    pub fn as_str(self) -> &'static str {
        match self {
            AdaptMode::Off => "off",
            AdaptMode::ReRegister => "re-register",
            AdaptMode::ReLearn => "re-learn",
            AdaptMode::Auto => "auto",
        }
    }
}

/// `[adapt]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AdaptConfig {
    /// `off` (default), `re-register`, `re-learn` or `auto`.
    pub mode: AdaptMode,
    /// `auto`: re-register when the fitted motion leaves an RMS residual of at most this, m
    /// (default 0.003: a hand-guided correction of a moved set-up leaves 1.4–2.2 mm, measured on
    /// the simulator).
    pub register_tolerance_m: f64,
    /// Corrections shorter than this are ignored, s (default 1.0).
    pub min_correction_s: f64,
    /// Weights of the re-learn.
    pub weights: RecencyWeights,
    /// The re-registration.
    pub register: RegisterOptions,
    /// The acceptance check of a new version.
    pub accept: AcceptOptions,
}

impl Default for AdaptConfig {
    fn default() -> Self {
        Self {
            mode: AdaptMode::Off,
            register_tolerance_m: 0.003,
            min_correction_s: 1.0,
            weights: RecencyWeights::default(),
            register: RegisterOptions::default(),
            accept: AcceptOptions::default(),
        }
    }
}

impl AdaptConfig {
    /// Checks every value, naming the key that is wrong.
    pub fn validate(&self) -> std::result::Result<(), ConfigError> {
        let bad = |key: &str, v: f64, want: &str| {
            Err(ConfigError::Invalid(format!(
                "adapt.{key} = {v:e} is out of range: {want}"
            )))
        };
        let t = self.register_tolerance_m;
        if !(t.is_finite() && t > 0.0 && t <= 0.1) {
            return bad("register_tolerance_m", t, "in (0, 0.1] m");
        }
        let m = self.min_correction_s;
        if !(m.is_finite() && (0.0..=600.0).contains(&m)) {
            return bad("min_correction_s", m, "in [0, 600] s");
        }
        self.weights
            .validate()
            .map_err(|e| ConfigError::Invalid(format!("adapt.weights: {e}")))?;
        let r = &self.register;
        if r.up_axis > 2 {
            return bad("register.up_axis", r.up_axis as f64, "0, 1 or 2");
        }
        if !(r.huber_m.is_finite() && r.huber_m >= 0.0) {
            return bad("register.huber_m", r.huber_m, "finite, ≥ 0 m");
        }
        let a = &self.accept;
        if !(a.max_deviation_m.is_finite() && a.max_deviation_m > 0.0 && a.max_deviation_m <= 1.0) {
            return bad("accept.max_deviation_m", a.max_deviation_m, "in (0, 1] m");
        }
        if !(a.rate_hz.is_finite() && a.rate_hz >= 10.0 && a.rate_hz <= 10_000.0) {
            return bad("accept.rate_hz", a.rate_hz, "in [10, 10000] Hz");
        }
        Ok(())
    }
}

/// The envelope a new version must stay in: the safety layer's box (the slave's workspace
/// shrunk by the margin, intersected with the configured box) and its speed limit.
pub fn envelope_of(
    safety: &reprise_runtime::safety::Safety,
    cfg: &reprise_runtime::safety::SafetyConfig,
) -> Envelope {
    let (lo, hi) = safety.safety_box_m();
    Envelope {
        min_m: [lo.x, lo.y, lo.z],
        max_m: [hi.x, hi.y, hi.z],
        max_speed_mps: cfg.max_speed_mps,
    }
}

/// How a candidate was made.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "method")]
pub enum Method {
    /// Moved by a rigid motion.
    ReRegister {
        /// The motion, applied to version `from_version`.
        transform: PlanarRigid,
        /// RMS residual of the newest correction under it, m.
        rms_m: f64,
        /// The registration base the motion moves (the last version not re-registered).
        from_version: u32,
        /// Corrections registered jointly (every one since that base).
        corrections: usize,
    },
    /// Learned again.
    ReLearn {
        /// The weights of the originals then the corrections.
        weights: Vec<f64>,
    },
}

impl Method {
    /// The log's code of it.
    pub fn skill_method(&self) -> SkillMethod {
        match self {
            Method::ReRegister { .. } => SkillMethod::ReRegister,
            Method::ReLearn { .. } => SkillMethod::ReLearn,
        }
    }

    /// `re-register` or `re-learn`.
    pub fn as_str(&self) -> &'static str {
        match self {
            Method::ReRegister { .. } => "re-register",
            Method::ReLearn { .. } => "re-learn",
        }
    }
}

/// What one correction led to.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "outcome")]
pub enum Outcome {
    /// A new version was recorded and offered to the supervisor.
    Accepted {
        /// Its number.
        version: u32,
        /// How it was made.
        method: Method,
        /// Largest distance from the previous version's path outside the corrected phases, m.
        max_deviation_m: f64,
    },
    /// The candidate failed the check; the running version stays.
    Refused {
        /// How it was made.
        method: Method,
        /// Why it was refused.
        refusal: Refusal,
    },
    /// Nothing was done.
    Ignored {
        /// Why.
        reason: String,
    },
}

/// The adaptation of one run's skill.
pub struct Adapter {
    cfg: AdaptConfig,
    learn_options: LearnOptions,
    originals: Vec<Demonstration>,
    corrections: Vec<Demonstration>,
    versions: Arc<SkillVersions>,
    current: u32,
    base: u32,
    since_base: Vec<Demonstration>,
    envelope: Envelope,
}

impl std::fmt::Debug for Adapter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Adapter")
            .field("cfg", &self.cfg)
            .field("current", &self.current)
            .field("corrections", &self.corrections.len())
            .finish_non_exhaustive()
    }
}

impl Adapter {
    /// An adapter of the skill recorded as version `current` in `versions`, learned from
    /// `originals` with `learn_options`, whose new versions must stay inside `envelope`.
    pub fn new(
        cfg: AdaptConfig,
        originals: Vec<Demonstration>,
        learn_options: LearnOptions,
        versions: Arc<SkillVersions>,
        current: u32,
        envelope: Envelope,
    ) -> Result<Self> {
        cfg.validate()?;
        Ok(Self {
            cfg,
            learn_options,
            originals,
            corrections: Vec::new(),
            versions,
            current,
            base: current,
            since_base: Vec::new(),
            envelope,
        })
    }

    /// The version new ones are derived from (the last accepted).
    pub fn current(&self) -> u32 {
        self.current
    }

    /// Adapts to `correction` (positions `x, y, z`, m); `start_m` is where the slave is, the
    /// start of the check's rollouts.
    ///
    /// The correction is registered jointly with every correction since the registration base
    /// (the last version not made by re-registration: the loaded skill or the last re-learn),
    /// against that base, the newer ones weighing more (`weights.half_life`): one rigid motion
    /// of the set-up explains them all, and an angle poorly determined by one short correction
    /// is pinned down by the others. `auto` re-registers when that motion explains the new
    /// correction within `register_tolerance_m`; otherwise it re-learns, and falls back to the
    /// re-registration when the re-learned candidate fails the check (both refusals are
    /// recorded). Every candidate is checked against the running version.
    pub fn correct(&mut self, correction: Demonstration, start_m: [f64; 3]) -> Result<Outcome> {
        if self.cfg.mode == AdaptMode::Off {
            return Ok(Outcome::Ignored {
                reason: "adaptation is off".into(),
            });
        }
        if correction.duration_s() < self.cfg.min_correction_s {
            return Ok(Outcome::Ignored {
                reason: format!(
                    "correction `{}` lasts {:.2} s, less than adapt.min_correction_s",
                    correction.name,
                    correction.duration_s()
                ),
            });
        }
        let recorded = |v: u32| {
            self.versions
                .skill(v)
                .ok_or_else(|| CellError::Invalid(format!("skill version {v} is not recorded")))
        };
        let running = recorded(self.current)?;
        let base = recorded(self.base)?;
        self.since_base.push(correction.clone());
        self.corrections.push(correction);
        let n = self.since_base.len();
        let half_life = self.cfg.weights.half_life;
        let joint: Vec<(&Demonstration, &[f64], f64)> = self
            .since_base
            .iter()
            .enumerate()
            .map(|(j, d)| {
                let age = (n - 1 - j) as f64;
                (d, &[][..], (-age / half_life).exp2())
            })
            .collect();
        let reg = match register_corrections(&base, &joint, &self.cfg.register) {
            Ok(r) => r,
            Err(e) => {
                // A correction that cannot be registered is no evidence for the next ones.
                self.since_base.pop();
                return Err(e.into());
            }
        };
        let newest_rms_m = reg.rms_each_m.last().copied().unwrap_or(reg.fit.rms_m);
        let fits = newest_rms_m <= self.cfg.register_tolerance_m;
        let order: &[bool] = match self.cfg.mode {
            AdaptMode::ReRegister => &[true],
            AdaptMode::ReLearn => &[false],
            AdaptMode::Auto if fits || self.originals.is_empty() => &[true],
            AdaptMode::Auto => &[false, true],
            AdaptMode::Off => &[],
        };
        if order == [false] && self.originals.is_empty() {
            return Ok(Outcome::Ignored {
                reason: "re-learning needs the takes the skill was learned from (none were given)"
                    .into(),
            });
        }
        let region: Vec<(f64, f64)> = reg
            .phases_each
            .iter()
            .flat_map(|p| corrected_region(p))
            .collect();
        let mut last_refusal = None;
        for &register in order {
            let (candidate, method) = if register {
                (
                    transform_skill(&base, &reg.fit.transform)?,
                    Method::ReRegister {
                        transform: reg.fit.transform,
                        rms_m: newest_rms_m,
                        from_version: self.base,
                        corrections: n,
                    },
                )
            } else {
                let weights = self
                    .cfg
                    .weights
                    .weights(self.originals.len(), self.corrections.len());
                let demos: Vec<Demonstration> = self
                    .originals
                    .iter()
                    .chain(&self.corrections)
                    .cloned()
                    .collect();
                let opts = LearnOptions {
                    take_weights: weights.clone(),
                    ..self.learn_options.clone()
                };
                (
                    learn(&demos, &opts, &mut |_| {})?.skill,
                    Method::ReLearn { weights },
                )
            };
            let verdict = check_candidate(
                &running,
                &candidate,
                &start_m,
                &self.envelope,
                &region,
                &self.cfg.accept,
            )?;
            if let Some(refusal) = verdict.refusal {
                self.versions
                    .refused(
                        self.current,
                        format!("{}: {}", method.as_str(), serde_json::to_string(&refusal)?),
                    )
                    .map_err(CellError::other)?;
                last_refusal = Some(Outcome::Refused { method, refusal });
                continue;
            }
            let inputs = match method {
                Method::ReRegister { .. } => {
                    self.since_base.iter().map(|d| d.name.clone()).collect()
                }
                Method::ReLearn { .. } => self
                    .originals
                    .iter()
                    .chain(&self.corrections)
                    .map(|d| d.name.clone())
                    .collect(),
            };
            let note = serde_json::to_string(&method)?;
            let version = self
                .versions
                .add(
                    candidate,
                    self.current,
                    method.as_str(),
                    inputs,
                    note,
                    Some(serde_json::to_value(&verdict)?),
                )
                .map_err(CellError::other)?;
            self.current = version;
            if !register {
                // A re-learned version is the new base; its corrections are in it.
                self.base = version;
                self.since_base.clear();
            }
            return Ok(Outcome::Accepted {
                version,
                method,
                max_deviation_m: verdict.max_deviation_m,
            });
        }
        Ok(last_refusal.unwrap_or(Outcome::Ignored {
            reason: "no method to try".into(),
        }))
    }
}

/// The phase interval a correction covered, from the phases of its samples (rhythmic: from the
/// first to the last, counter-clockwise; the whole cycle when it went round).
fn corrected_region(phases: &[f64]) -> Vec<(f64, f64)> {
    match (phases.first(), phases.last()) {
        (Some(&a), Some(&b)) => vec![(a, b)],
        _ => Vec::new(),
    }
}

/// One job of an [`AdaptWorker`].
#[derive(Debug)]
pub struct Job {
    /// The correction.
    pub correction: Demonstration,
    /// Where the slave is, m.
    pub start_m: [f64; 3],
}

/// One decision of an [`AdaptWorker`]: which correction, and what became of it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Decision {
    /// The correction's name (its CSV file's name when it was exported).
    pub correction: String,
    /// Its duration, s.
    pub duration_s: f64,
    /// What it led to (an error: why the adaptation failed; the running version stays).
    pub outcome: std::result::Result<Outcome, String>,
}

impl Decision {
    /// The verdict and version as the log's [`Event::Adapted`] records them (`current`: the
    /// version the adapter derives from, for refusals and failures).
    pub fn event(&self, current: u32) -> Event {
        let (verdict, version, method) = match &self.outcome {
            Ok(Outcome::Accepted {
                version, method, ..
            }) => (AdaptVerdict::Accepted, *version, method.skill_method()),
            Ok(Outcome::Refused { method, refusal }) => (
                match refusal {
                    Refusal::OutsideEnvelope { .. } => AdaptVerdict::RefusedOutsideEnvelope,
                    Refusal::TooFast { .. } => AdaptVerdict::RefusedTooFast,
                    Refusal::TooFarFromLastGood { .. } => AdaptVerdict::RefusedTooFar,
                    Refusal::Rollout { .. } => AdaptVerdict::RefusedRollout,
                },
                current,
                method.skill_method(),
            ),
            Ok(Outcome::Ignored { .. }) => {
                (AdaptVerdict::Ignored, current, SkillMethod::Unrecorded)
            }
            Err(_) => (AdaptVerdict::Failed, current, SkillMethod::Unrecorded),
        };
        Event::Adapted {
            verdict,
            version,
            method,
        }
    }
}

/// One line for people: "run-001-correction0.csv (2.9 s): accepted, re-register → version 2".
pub fn describe(d: &Decision) -> String {
    let what = match &d.outcome {
        Ok(Outcome::Accepted {
            version, method, ..
        }) => format!("accepted, {} → version {version}", method.as_str()),
        Ok(Outcome::Refused { method, refusal }) => format!(
            "refused ({}): {}",
            method.as_str(),
            serde_json::to_string(refusal).unwrap_or_default()
        ),
        Ok(Outcome::Ignored { reason }) => format!("ignored: {reason}"),
        Err(e) => format!("failed: {e}"),
    };
    format!("{} ({:.1} s): {what}", d.correction, d.duration_s)
}

/// Called on the worker's thread after each decision (before the next job).
pub type OnDecision = Box<dyn FnMut(&Decision, u32) + Send>;

/// An [`Adapter`] on its own thread: jobs in, decisions out, never blocking the sender.
#[derive(Debug)]
pub struct AdaptWorker {
    jobs: Option<mpsc::Sender<Job>>,
    decisions: mpsc::Receiver<Decision>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl AdaptWorker {
    /// Starts `adapter` on a thread named `adapt`.
    pub fn spawn(adapter: Adapter) -> Result<Self> {
        Self::spawn_with(adapter, Box::new(|_, _| {}))
    }

    /// Starts `adapter` on a thread named `adapt`; `on_decision` hears every decision there,
    /// with the version the adapter derives from afterwards.
    pub fn spawn_with(mut adapter: Adapter, mut on_decision: OnDecision) -> Result<Self> {
        let (jobs, rx) = mpsc::channel::<Job>();
        let (tx, decisions) = mpsc::channel();
        let thread = std::thread::Builder::new()
            .name("adapt".into())
            .spawn(move || {
                for job in rx {
                    let correction = job.correction.name.clone();
                    let duration_s = job.correction.duration_s();
                    let d = Decision {
                        correction,
                        duration_s,
                        outcome: adapter
                            .correct(job.correction, job.start_m)
                            .map_err(|e| e.to_string()),
                    };
                    on_decision(&d, adapter.current());
                    if tx.send(d).is_err() {
                        break;
                    }
                }
            })?;
        Ok(Self {
            jobs: Some(jobs),
            decisions,
            thread: Some(thread),
        })
    }

    /// A sender of jobs for another thread (the worker stops once every sender is gone).
    pub fn sender(&self) -> Option<mpsc::Sender<Job>> {
        self.jobs.clone()
    }

    /// Queues a correction (never waits).
    pub fn submit(&self, job: Job) -> Result<()> {
        self.jobs
            .as_ref()
            .ok_or_else(|| CellError::Invalid("the adaptation thread has stopped".into()))?
            .send(job)
            .map_err(|_| CellError::Invalid("the adaptation thread has stopped".into()))
    }

    /// The next decision, waiting for it.
    pub fn next_decision(&self) -> Option<Decision> {
        self.decisions.recv().ok()
    }

    /// A decision if one is ready.
    pub fn try_decision(&self) -> Option<Decision> {
        self.decisions.try_recv().ok()
    }

    /// Stops taking jobs, waits for the queued ones (once every other sender is gone) and
    /// returns every decision not read yet.
    pub fn finish(mut self) -> Vec<Decision> {
        self.jobs = None;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        self.decisions.try_iter().collect()
    }
}

impl Drop for AdaptWorker {
    fn drop(&mut self) {
        // Closing the job channel ends the thread's loop.
        self.jobs = None;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Shared between the loop, the recorder's writer and the worker of an online adaptation: how
/// far the writer has read the run and how many corrections wait for a decision. On a virtual
/// clock the loop waits on it after a mode change or a stylus-button change until the
/// adaptation has caught up ([`OnlineWait`]), so a simulated run adapts at the same tick on
/// every machine; on a real clock the loop never looks at it.
#[derive(Debug, Default)]
pub struct OnlineGate {
    frames_seen: AtomicU64,
    jobs_pending: AtomicU64,
    waits_given_up: AtomicU64,
}

impl OnlineGate {
    /// Frames the collector has seen.
    pub fn frames_seen(&self) -> u64 {
        self.frames_seen.load(Ordering::Acquire)
    }

    /// Corrections submitted and not decided yet.
    pub fn jobs_pending(&self) -> u64 {
        self.jobs_pending.load(Ordering::Acquire)
    }

    /// Waits of a virtual loop that gave up after [`OnlineWait::MAX_WAIT`].
    pub fn waits_given_up(&self) -> u64 {
        self.waits_given_up.load(Ordering::Acquire)
    }

    /// The worker's half: a decision was taken.
    pub fn decided(&self) {
        let _ = self
            .jobs_pending
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |n| n.checked_sub(1));
    }
}

/// The loop's half of an [`OnlineGate`] (called from the session's probe, every tick).
#[derive(Debug)]
pub struct OnlineWait {
    gate: Arc<OnlineGate>,
    virtual_clock: bool,
    ticks: u64,
    last: Option<(Mode, Buttons)>,
    wait_ticks: u8,
}

impl OnlineWait {
    /// Longest a virtual loop waits for the adaptation, wall time (then it goes on, counted).
    pub const MAX_WAIT: std::time::Duration = std::time::Duration::from_secs(300);

    /// The loop's half of `gate`; it waits only when `virtual_clock`.
    pub fn new(gate: Arc<OnlineGate>, virtual_clock: bool) -> Self {
        Self {
            gate,
            virtual_clock,
            ticks: 0,
            last: None,
            wait_ticks: 0,
        }
    }

    /// One tick: `mode` the supervisor's, `buttons` the stylus's. On a virtual clock, during
    /// the two ticks after a change of either, first waits until the writer has seen every
    /// earlier frame and no correction waits for its decision. Never allocates; on a real
    /// clock it only counts.
    pub fn tick(&mut self, mode: Mode, buttons: Buttons) {
        let before = self.ticks;
        self.ticks += 1;
        if !self.virtual_clock {
            return;
        }
        if self.wait_ticks > 0 {
            self.wait_ticks -= 1;
            let t0 = std::time::Instant::now();
            while self.gate.frames_seen() < before || self.gate.jobs_pending() > 0 {
                if t0.elapsed() > Self::MAX_WAIT {
                    self.gate.waits_given_up.fetch_add(1, Ordering::AcqRel);
                    break;
                }
                std::thread::sleep(std::time::Duration::from_micros(200));
            }
        }
        if self.last.is_some_and(|l| l != (mode, buttons)) {
            self.wait_ticks = 2;
        }
        self.last = Some((mode, buttons));
    }
}

/// The recorder's observer of an online adaptation: it follows the run frame by frame (on the
/// writer thread), collects every correction — a takeover (or an engage from a Hold the skill
/// tripped into) until the supervisor leaves teleoperation, as
/// [`reprise_runtime::log::corrections`] defines it, and every take marked
/// with the stylus button in teleoperation outside a takeover — and, as each closes, writes
/// it as `DIR/STEM-correctionN.csv` or `DIR/STEM-takeN.csv` (the names and bytes
/// `reprise export --takes` gives the same log) and submits it to the worker.
pub struct CorrectionCollector {
    jobs: mpsc::Sender<Job>,
    gate: Arc<OnlineGate>,
    dir: PathBuf,
    stem: String,
    correction: Option<Vec<Frame>>,
    take: Option<Vec<Frame>>,
    starts: CorrectionStarts,
    corrections: usize,
    takes: usize,
    errors: Vec<String>,
}

impl std::fmt::Debug for CorrectionCollector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CorrectionCollector")
            .field("dir", &self.dir)
            .field("corrections", &self.corrections)
            .field("takes", &self.takes)
            .finish_non_exhaustive()
    }
}

impl CorrectionCollector {
    /// A collector submitting to `jobs`, writing beside the log `log_path`.
    pub fn new(jobs: mpsc::Sender<Job>, gate: Arc<OnlineGate>, log_path: &Path) -> Self {
        Self {
            jobs,
            gate,
            dir: log_path.parent().map(Path::to_path_buf).unwrap_or_default(),
            stem: log_path
                .file_stem()
                .and_then(|s| s.to_str())
                .unwrap_or("log")
                .to_owned(),
            correction: None,
            take: None,
            starts: CorrectionStarts::default(),
            corrections: 0,
            takes: 0,
            errors: Vec::new(),
        }
    }

    /// One frame of the run, in order.
    pub fn push(&mut self, f: &Frame) {
        if self.starts.starts_at(f) {
            if let Some(frames) = self.correction.take() {
                // A takeover inside a correction closes it and opens the next.
                self.close("correction", frames);
            }
            self.correction = Some(vec![f.clone()]);
            // A take marked inside a takeover is part of the correction.
            self.take = None;
        } else if let Some(frames) = self.correction.as_mut() {
            if f.mode.is_teleop() {
                frames.push(f.clone());
            } else if let Some(frames) = self.correction.take() {
                self.close("correction", frames);
            }
        }
        match (&mut self.take, f.in_take) {
            (None, true) => {
                self.take =
                    (self.correction.is_none() && f.mode.is_teleop()).then(|| vec![f.clone()]);
                self.takes += 1;
            }
            (Some(frames), true) => {
                if f.mode.is_teleop() {
                    frames.push(f.clone());
                }
            }
            (Some(_), false) => {
                if let Some(frames) = self.take.take() {
                    self.close("take", frames);
                }
            }
            (None, false) => {}
        }
        self.gate.frames_seen.fetch_add(1, Ordering::AcqRel);
    }

    /// Problems met so far (a correction that could not be written or read back).
    pub fn errors(&self) -> &[String] {
        &self.errors
    }

    fn close(&mut self, kind: &str, frames: Vec<Frame>) {
        let index = if kind == "correction" {
            self.corrections += 1;
            self.corrections - 1
        } else {
            self.takes.saturating_sub(1)
        };
        if let Err(e) = self.submit(kind, index, &frames) {
            self.errors.push(format!("{kind} {index}: {e}"));
        }
    }

    fn submit(&mut self, kind: &str, index: usize, frames: &[Frame]) -> Result<()> {
        let Some(last) = frames.last() else {
            return Ok(());
        };
        let mut csv = Vec::new();
        write_take_csv(frames, index, Signal::SlavePosition, &mut csv)?;
        let name = format!("{}-{kind}{index}.csv", self.stem);
        let path = self.dir.join(&name);
        std::fs::write(&path, &csv)
            .map_err(|e| CellError::Invalid(format!("cannot write {}: {e}", path.display())))?;
        let correction = Demonstration::from_csv_bytes(&name, &csv)?;
        self.gate.jobs_pending.fetch_add(1, Ordering::AcqRel);
        let job = Job {
            correction,
            start_m: last.slave.position_m.into(),
        };
        if self.jobs.send(job).is_err() {
            self.gate.decided();
            return Err(CellError::Invalid(
                "the adaptation thread has stopped".into(),
            ));
        }
        Ok(())
    }
}

/// What a session needs to adapt online ([`crate::session::Session::adapt_online`]).
#[derive(Debug, Clone)]
pub struct OnlineAdapt<'a> {
    /// `[adapt]`.
    pub cfg: &'a AdaptConfig,
    /// The takes the skill was learned from.
    pub originals: &'a [Demonstration],
    /// The options it was learned with.
    pub learn_options: LearnOptions,
}

/// An online adaptation of one run: the worker, the gate the loop waits on (virtual clocks),
/// the versions beside the log.
#[derive(Debug)]
pub struct Online {
    /// The adaptation thread.
    pub worker: AdaptWorker,
    /// Shared with the loop and the collector.
    pub gate: Arc<OnlineGate>,
    /// The run's skill versions.
    pub versions: Arc<SkillVersions>,
}

impl Online {
    /// Starts adapting the run logged at `log_path`: `adapter` (deriving from version 1 of
    /// `versions`) on its thread, reporting each decision into `slot` (the supervisor logs it
    /// as an [`Event::Adapted`]); returns it with the collector to install as the recorder's
    /// observer.
    pub fn start(
        adapter: Adapter,
        versions: Arc<SkillVersions>,
        slot: Arc<SkillSlot>,
        log_path: &Path,
    ) -> Result<(Self, CorrectionCollector)> {
        let gate = Arc::new(OnlineGate::default());
        let g = gate.clone();
        let on_decision: OnDecision = Box::new(move |d: &Decision, current: u32| {
            // A full buffer (16 decisions not yet logged) loses the event; the decision itself
            // is still returned by the worker and, when a candidate was made, in the manifest.
            let _ = slot.report(d.event(current));
            g.decided();
        });
        let worker = AdaptWorker::spawn_with(adapter, on_decision)?;
        let jobs = worker
            .sender()
            .ok_or_else(|| CellError::Invalid("the adaptation thread has stopped".into()))?;
        let collector = CorrectionCollector::new(jobs, gate.clone(), log_path);
        Ok((
            Self {
                worker,
                gate,
                versions,
            },
            collector,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_bad_value_is_named() {
        let mut c = AdaptConfig::default();
        assert!(c.validate().is_ok());
        c.register_tolerance_m = -1.0;
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains("adapt.register_tolerance_m"), "{e}");
        let c = AdaptConfig {
            accept: AcceptOptions {
                max_deviation_m: f64::NAN,
                ..AcceptOptions::default()
            },
            ..AdaptConfig::default()
        };
        assert!(c
            .validate()
            .unwrap_err()
            .to_string()
            .contains("accept.max_deviation_m"));
    }

    fn frame(tick: u64, mode: Mode, takeover: bool, in_take: bool) -> Frame {
        let mut f = Frame {
            tick,
            time_ns: tick * 1_000_000,
            mode,
            in_take,
            ..Frame::default()
        };
        f.slave.position_m = reprise_hal::Vec3::new(tick as f64 * 1e-4, 0.1, 0.0);
        if takeover {
            f.events.push(Event::ModeChanged {
                from: Mode::AutoRunning,
                to: mode,
                cause: reprise_runtime::tick::Cause::Takeover,
            });
        }
        f
    }

    #[test]
    fn a_takeover_and_a_marked_take_are_submitted_as_they_close_with_the_exported_names() {
        use Mode::*;
        let dir = tempfile::tempdir().unwrap();
        let (tx, rx) = mpsc::channel();
        let gate = Arc::new(OnlineGate::default());
        let mut c = CorrectionCollector::new(tx, gate.clone(), &dir.path().join("run-007.rlog"));
        let mut tick = 0;
        let mut feed = |c: &mut CorrectionCollector, mode, takeover, in_take, n: u64| {
            for k in 0..n {
                c.push(&frame(tick, mode, takeover && k == 0, in_take));
                tick += 1;
            }
        };
        feed(&mut c, AutoRunning, false, false, 50);
        feed(&mut c, TeleopEngaged, true, false, 40);
        assert!(rx.try_recv().is_err(), "still open while in teleoperation");
        feed(&mut c, AutoStarting, false, false, 1);
        let job = rx.try_recv().unwrap();
        assert_eq!(job.correction.name, "run-007-correction0.csv");
        assert_eq!(job.correction.len(), 40);
        assert!((job.start_m[0] - 89e-4).abs() < 1e-12, "{:?}", job.start_m);
        assert!(dir.path().join("run-007-correction0.csv").exists());
        assert_eq!(gate.jobs_pending(), 1);
        gate.decided();
        // A take marked with the button in teleoperation closes when the button stops it.
        feed(&mut c, TeleopEngaged, false, false, 5);
        feed(&mut c, TeleopEngaged, false, true, 30);
        feed(&mut c, TeleopEngaged, false, false, 1);
        let job = rx.try_recv().unwrap();
        assert_eq!(job.correction.name, "run-007-take0.csv");
        assert_eq!(job.correction.len(), 30);
        assert_eq!(gate.frames_seen(), tick);
        assert!(c.errors().is_empty());
    }

    #[test]
    fn the_section_reads_from_toml_and_defaults_to_off() {
        let c: AdaptConfig = toml::from_str(
            "mode = \"auto\"\nregister_tolerance_m = 0.002\n[weights]\nnewest_correction = 4.0\n",
        )
        .unwrap();
        assert_eq!(c.mode, AdaptMode::Auto);
        assert_eq!(c.weights.newest_correction, 4.0);
        assert_eq!(AdaptConfig::default().mode, AdaptMode::Off);
    }
}
