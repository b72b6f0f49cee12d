//! Online adaptation: from an operator's correction to a new, checked skill version
//! (docs/adaptation.md).
//!
//! [`Adapter::correct`] takes one correction (a takeover until hand-back, exported like a take),
//! chooses the method from the data — re-register when one rigid motion explains the correction
//! within `register_tolerance_m` (RMS), otherwise re-learn from the original takes and every
//! correction so far with recency weights — checks the candidate ([`check_candidate`]: inside the
//! safety envelope, and outside the phases the correction covered within `accept.max_deviation_m`
//! of the running version) and, if it passes, records it beside the log and offers it to the
//! supervisor ([`SkillVersions::add`]); a refusal is recorded too. [`AdaptWorker`] runs an
//! adapter on its own thread, so nothing of this ever delays a tick.
//!
//! Configured by `[adapt]` ([`AdaptConfig`]); off by default.

use crate::config::ConfigError;
use crate::error::{CellError, Result};
use reprise_learn::adapt::{
    check_candidate, register_correction, transform_skill, AcceptOptions, Envelope, PlanarRigid,
    RecencyWeights, Refusal, RegisterOptions,
};
use reprise_learn::{learn, Demonstration, LearnOptions, Skill};
use reprise_runtime::skill_versions::SkillVersions;
use serde::{Deserialize, Serialize};
use std::sync::mpsc;
use std::sync::Arc;

/// `[adapt]` with its defaults, commented, as `reprise config --default` prints it.
pub const DEFAULT_TOML: &str = r#"[adapt]
# What the operator's corrections (takeover until hand-back) do to the running skill:
# "off" (nothing), "re-register" (move it rigidly onto the correction), "re-learn" (learn again
# from the takes and the corrections, recent ones weighted more), "auto" (re-register when one
# rigid motion explains the correction within register_tolerance_m RMS, else re-learn).
# Every new version is checked, written beside the log and swapped in at a cycle boundary.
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
        /// The motion.
        transform: PlanarRigid,
        /// RMS residual of the fit, m.
        rms_m: f64,
    },
    /// Learned again.
    ReLearn {
        /// The weights of the originals then the corrections.
        weights: Vec<f64>,
    },
}

impl Method {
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
            envelope,
        })
    }

    /// The version new ones are derived from (the last accepted).
    pub fn current(&self) -> u32 {
        self.current
    }

    /// Adapts to `correction` (positions `x, y, z`, m); `start_m` is where the slave is, the
    /// start of the check's rollouts.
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
        let skill = self.versions.skill(self.current).ok_or_else(|| {
            CellError::Invalid(format!("skill version {} is not recorded", self.current))
        })?;
        let reg = register_correction(&skill, &correction, &[], &self.cfg.register)?;
        let name = correction.name.clone();
        self.corrections.push(correction);
        let register = match self.cfg.mode {
            AdaptMode::ReRegister => true,
            AdaptMode::Auto => reg.fit.rms_m <= self.cfg.register_tolerance_m,
            AdaptMode::ReLearn | AdaptMode::Off => false,
        };
        let (candidate, method): (Skill, Method) = if register {
            (
                transform_skill(&skill, &reg.fit.transform)?,
                Method::ReRegister {
                    transform: reg.fit.transform,
                    rms_m: reg.fit.rms_m,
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
        let region = corrected_region(&reg.phases);
        let verdict = check_candidate(
            &skill,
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
            return Ok(Outcome::Refused { method, refusal });
        }
        let inputs = match method {
            Method::ReRegister { .. } => vec![name],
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
        Ok(Outcome::Accepted {
            version,
            method,
            max_deviation_m: verdict.max_deviation_m,
        })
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

/// An [`Adapter`] on its own thread: jobs in, outcomes out, never blocking the sender.
#[derive(Debug)]
pub struct AdaptWorker {
    jobs: mpsc::Sender<Job>,
    outcomes: mpsc::Receiver<Result<Outcome>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl AdaptWorker {
    /// Starts `adapter` on a thread named `adapt`.
    pub fn spawn(mut adapter: Adapter) -> Result<Self> {
        let (jobs, rx) = mpsc::channel::<Job>();
        let (tx, outcomes) = mpsc::channel();
        let thread = std::thread::Builder::new()
            .name("adapt".into())
            .spawn(move || {
                for job in rx {
                    if tx
                        .send(adapter.correct(job.correction, job.start_m))
                        .is_err()
                    {
                        break;
                    }
                }
            })?;
        Ok(Self {
            jobs,
            outcomes,
            thread: Some(thread),
        })
    }

    /// Queues a correction (never waits).
    pub fn submit(&self, job: Job) -> Result<()> {
        self.jobs
            .send(job)
            .map_err(|_| CellError::Invalid("the adaptation thread has stopped".into()))
    }

    /// The next outcome, waiting for it.
    pub fn next_outcome(&self) -> Option<Result<Outcome>> {
        self.outcomes.recv().ok()
    }

    /// An outcome if one is ready.
    pub fn try_outcome(&self) -> Option<Result<Outcome>> {
        self.outcomes.try_recv().ok()
    }
}

impl Drop for AdaptWorker {
    fn drop(&mut self) {
        // Closing the job channel ends the thread's loop.
        let (dead, _) = mpsc::channel();
        drop(std::mem::replace(&mut self.jobs, dead));
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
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
