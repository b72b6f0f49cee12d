//! Everything that configures learning and execution, and nothing else: a leaf module that
//! [`crate::learn()`], the baselines, [`crate::skill`] and [`crate::stepper`] all read, so none of
//! them has to import another for its settings.
//!
//! [`Method`] decides behaviour: [`LearnOptions::for_method`] gives each method's settings, and
//! [`LearnOptions::validate`] (run by [`crate::learn()`]) refuses options that a method does not
//! allow, so a skill cannot record one method while it was learned with another.

use crate::canonical::SkillKind;
use crate::error::{LearnError, Result};
use crate::phase_em::{AlignOn, PhaseEmOptions};
use crate::preprocess::{SmoothOptions, TimeBase};
use crate::transform::Gains;
use serde::{Deserialize, Serialize};

/// The learning method.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Method {
    /// DMP + GMM with phase-EM alignment, our defaults (docs/method.md).
    EmDmp,
    /// DMP + GMM with phase-EM, the paper's form as written ([`LearnOptions::paper_for`]).
    EmDmpPaper,
    /// Baseline: DTW alignment + GMM/GMR over `[s, x]` (Calinon 2007), in `baselines.rs`.
    DtwGmr,
    /// Baseline: DTW alignment of forcing terms + GMM over `[s, F]` (Alizadeh 2014), in
    /// `baselines.rs`.
    DtwDmp,
}

impl Method {
    /// Every method, in the order of the comparison tables.
    pub const ALL: [Method; 4] = [
        Method::EmDmp,
        Method::EmDmpPaper,
        Method::DtwGmr,
        Method::DtwDmp,
    ];

    /// The command-line name.
    pub fn as_str(self) -> &'static str {
        match self {
            Method::EmDmp => "em-dmp",
            Method::EmDmpPaper => "em-dmp-paper",
            Method::DtwGmr => "dtw-gmr",
            Method::DtwDmp => "dtw-dmp",
        }
    }
}

impl std::str::FromStr for Method {
    type Err = LearnError;
    fn from_str(s: &str) -> Result<Self> {
        Method::ALL
            .into_iter()
            .find(|m| m.as_str() == s)
            .ok_or_else(|| {
                LearnError::InvalidOption(format!(
                    "unknown method `{}` (em-dmp, em-dmp-paper, dtw-gmr, dtw-dmp)",
                    crate::demo::truncated(s)
                ))
            })
    }
}

/// How the forcing term follows the movement's start and goal (the spatial scaling of the DMP).
///
/// With `A` the matrix this gives, the transformation system is driven by `A F(s)`; forcing-term
/// targets are computed with the reference's `A` (docs/method.md, "Discrete skills").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Amplitude {
    /// `A = I`: the forcing term is the same whatever the start and goal (the paper's
    /// peg-in-hole setting; a new goal translates the movement).
    One,
    /// `A = diag(g − x₀)`, per DOF (Ijspeert et al. 2013): each axis scales on its own, and a
    /// DOF whose reference displacement is ~0 keeps `a = 1`.
    GoalMinusStart,
    /// `A = (|g − x₀| / |g_ref − x₀,ref|) R`, `R` the smallest rotation taking the reference's
    /// `g − x₀` onto the new one: the shape scales and rotates with `g − x₀` (frame-independent
    /// spatial scaling, Koutras & Doulgeri 2020).
    Similarity,
    /// `One` for rhythmic, `Similarity` for discrete.
    Auto,
}

impl Amplitude {
    /// The concrete choice for `kind` (resolves [`Amplitude::Auto`]).
    pub fn resolve(self, kind: SkillKind) -> Amplitude {
        match (self, kind) {
            (Amplitude::Auto, SkillKind::Rhythmic) => Amplitude::One,
            (Amplitude::Auto, SkillKind::Discrete) => Amplitude::Similarity,
            (m, _) => m,
        }
    }
}

/// How to find the phase of an arbitrary start state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum StartPhaseMethod {
    /// Paper IV-A: the sampled phase with the least `Σ_d |ẍ_d|` at the state.
    LeastAcceleration,
    /// The phase of highest `p(s | x)` under the position–phase marginal of the model.
    Posterior,
}

/// Where the forcing-term targets the model encodes come from (docs/method.md, "Mean-path
/// forcing terms").
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum ForcingTargets {
    /// Each sample's own derivatives with the reference's `τ` (the paper): a take performed at
    /// another tempo brings forcing terms scaled by the square of its speed ratio.
    EachTake,
    /// After alignment, the forcing term of the takes' phase-indexed mean path at the
    /// reference's tempo, at every sample's phase: the term whose rollout is that mean path.
    MeanPath {
        /// Standard deviation of the kernel that averages the takes along the phase, in seconds
        /// of the reference's time; in (0, 1].
        bandwidth_s: f64,
        /// The model that encodes the mean path's forcing term gets one component per this
        /// many seconds of the reference's cycle (20 to 200 components), unless the number of
        /// components is fixed (`PhaseEmOptions::components`); in [0.01, 10].
        component_spacing_s: f64,
        /// Fit a local parabola under the kernel (`true`) rather than a local line: a line
        /// cuts a dip's bottom by about half its curvature times the squared kernel width
        /// (docs/method.md, "Mean-path forcing terms"). Settings recorded before this field
        /// existed read back as `false`, what they were learned with.
        #[serde(default)]
        local_quadratic: bool,
        /// Encode the forcing term from every take's own path at even phases of the cycle
        /// (`true`) rather than at the take's samples: samples even in time crowd where a take
        /// pauses and thin out on its fast movements, where the forcing term changes fastest
        /// (docs/method.md, "Rows even in phase"). Settings recorded before this field existed
        /// read back as `false`, what they were learned with.
        #[serde(default)]
        even_phase_rows: bool,
        /// After the model is fitted, refit its regression of the forcing term on the phase
        /// to the mean path's forcing term by least squares (`true`): maximum likelihood leaves
        /// a short movement's forcing peak attenuated (docs/method.md, "Fitting the regression
        /// to the mean path"). Settings recorded before this field existed read back as
        /// `false`, what they were learned with.
        #[serde(default)]
        least_squares_forcing: bool,
        /// `Some(c)`: the path is the takes' robust average rather than their mean, a
        /// pseudo-Huber estimate whose scale is `c` times the takes' typical spread about
        /// their mean, so one take that lies apart (a shallower dip, a hand that wandered)
        /// pulls the path by about that scale rather than by its share of its whole distance
        /// (docs/method.md, "A robust average of the takes"); in (0, 10]. Only the skill's path
        /// and only for takes of equal weight: the realignment's template and a re-learn that
        /// weighs a correction more are the weighted mean. Settings recorded before this field
        /// existed read back as `None`, the mean.
        #[serde(default)]
        robust_scale: Option<f64>,
    },
}

impl Default for ForcingTargets {
    /// [`ForcingTargets::EachTake`]: what a skill recorded without this setting was learned with.
    fn default() -> Self {
        ForcingTargets::EachTake
    }
}

impl ForcingTargets {
    /// Our default for rhythmic skills: the mean path, a local parabola under a 30 ms kernel,
    /// one component per 0.1 s.
    pub const MEAN_PATH: ForcingTargets = ForcingTargets::MeanPath {
        bandwidth_s: 0.03,
        component_spacing_s: 0.1,
        local_quadratic: true,
        even_phase_rows: true,
        least_squares_forcing: true,
        robust_scale: Some(ROBUST_SCALE),
    };

    /// Components of the model that encodes a mean path's forcing term for a reference period
    /// of `period_s` (for [`ForcingTargets::MeanPath`]; `None` for `EachTake`).
    pub fn encoding_components(&self, period_s: f64) -> Option<usize> {
        match *self {
            ForcingTargets::EachTake => None,
            ForcingTargets::MeanPath {
                component_spacing_s,
                ..
            } => {
                let k = (period_s / component_spacing_s).round();
                Some(if k.is_finite() {
                    k.clamp(20.0, 200.0) as usize
                } else {
                    20
                })
            }
        }
    }
}

/// Everything that configures learning.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LearnOptions {
    /// Discrete or rhythmic.
    pub kind: SkillKind,
    /// Method (recorded in the skill). Set it with [`LearnOptions::for_method`]:
    /// [`LearnOptions::validate`] refuses settings the method does not allow.
    pub method: Method,
    /// Index of the reference ("complete") demonstration.
    pub reference: usize,
    /// Common time base.
    pub time_base: TimeBase,
    /// Smoothing before differentiation.
    pub smooth: SmoothOptions,
    /// DMP gains.
    pub gains: Gains,
    /// Spatial scaling of the forcing term.
    pub amplitude: Amplitude,
    /// Discrete phase at the end of the reference (`α_s = ln(1/s_end)`).
    pub discrete_s_end: f64,
    /// Phase-EM (the EM methods; the DTW baselines use only `components`, `reg_relative` and
    /// `seed`).
    pub em: PhaseEmOptions,
    /// Unit of every DOF, recorded in the skill.
    pub units: String,
    /// Start-phase inference recorded as the skill's default.
    pub start_phase: StartPhaseMethod,
    /// After phase-EM, re-time every take's forcing terms to the reference's phase rate and refit
    /// (ours; the paper keeps each take's own timing).
    pub retime_forcing: bool,
    /// Where the encoded forcing-term targets come from (EM methods; the paper: each take's
    /// own).
    #[serde(default)]
    pub forcing: ForcingTargets,
    /// Weight of each demonstration in the EM's M-steps, in the order given (empty: equal
    /// weights). Only the ratios matter; a re-learn from corrections gives recent corrections
    /// more weight ([`crate::adapt::RecencyWeights`]). EM-DMP only.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub take_weights: Vec<f64>,
    /// Rounds of realigning the takes against their own mean path after phase-EM (rhythmic
    /// skills with mean-path forcing terms; docs/method.md, "Realigning on the mean path"); in
    /// the first, the reference weighs as three takes. 0: phase-EM's alignment stands
    /// (the paper; what settings written before it read back as).
    #[serde(default)]
    pub realign_passes: usize,
    /// Fastest a take may run against the reference in the realignment, in [1, 100]; `None`:
    /// phase-EM's bound (`PhaseUpdate::MonotonePath::max_speed`), what settings written before
    /// this field read back as. Ours: 4 (docs/method.md, "Realigning on the mean path").
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub realign_max_speed: Option<f64>,
}

impl Default for LearnOptions {
    /// Our defaults, rhythmic.
    fn default() -> Self {
        Self::new(SkillKind::Rhythmic)
    }
}

/// Our [`LearnOptions::realign_max_speed`]: a take may run up to 4× as fast as the reference
/// in the realignment (phase-EM keeps 3×).
pub const REALIGN_MAX_SPEED: f64 = 4.0;

/// Our robust scale of the mean path ([`ForcingTargets::MeanPath`]'s `robust_scale`): half
/// the takes' typical spread about their mean.
pub const ROBUST_SCALE: f64 = 0.5;

/// Our [`PhaseEmOptions::path_smooth`] for rhythmic skills, samples (±0.1 s at 50 Hz).
pub const RHYTHMIC_PATH_SMOOTH: usize = 5;

impl LearnOptions {
    /// Our defaults for `kind` (docs/method.md).
    pub fn new(kind: SkillKind) -> Self {
        Self {
            kind,
            method: Method::EmDmp,
            reference: 0,
            time_base: TimeBase::CommonRate { rate_hz: 50.0 },
            smooth: SmoothOptions::default(),
            gains: Gains::default(),
            amplitude: Amplitude::Auto,
            discrete_s_end: 0.01,
            // Rhythmic takes align on position and direction of motion, which do not scale
            // with a movement's speed as the forcing term does (docs/method.md).
            em: PhaseEmOptions {
                align_on: match kind {
                    SkillKind::Rhythmic => AlignOn::PositionsAndDirection,
                    SkillKind::Discrete => AlignOn::Everything,
                },
                // ±0.1 s on the 50 Hz grid: the path search squeezes short movements of the
                // takes onto a fraction of the reference's span of them, and the squeezed dips
                // come out shallow in the mean path (docs/method.md, "Smoothing the found
                // path").
                path_smooth: match kind {
                    SkillKind::Rhythmic => RHYTHMIC_PATH_SMOOTH,
                    SkillKind::Discrete => PhaseEmOptions::default().path_smooth,
                },
                ..PhaseEmOptions::default()
            },
            units: "m".into(),
            start_phase: StartPhaseMethod::Posterior,
            retime_forcing: false,
            // A discrete stroke has no repeated landmarks to average onto one phase, and the
            // mean of takes that start apart is not the reference's path: each take's own
            // forcing terms stay closer to it there (docs/method.md).
            forcing: match kind {
                SkillKind::Rhythmic => ForcingTargets::MEAN_PATH,
                SkillKind::Discrete => ForcingTargets::EachTake,
            },
            take_weights: Vec::new(),
            realign_passes: match kind {
                SkillKind::Rhythmic => 2,
                SkillKind::Discrete => 0,
            },
            realign_max_speed: Some(REALIGN_MAX_SPEED),
        }
    }

    /// The settings of `method` for `kind`: [`LearnOptions::paper_for`] for
    /// [`Method::EmDmpPaper`], our defaults with `method` recorded otherwise.
    pub fn for_method(method: Method, kind: SkillKind) -> Self {
        match method {
            Method::EmDmpPaper => Self::paper_for(kind),
            m => Self {
                method: m,
                ..Self::new(kind)
            },
        }
    }

    /// The paper's form (rhythmic): per-DOF GMMs with `K = 20`, per-sample phase update, no
    /// global alignment, every take resampled to `n = 500` samples, `a = 1`, least-acceleration
    /// start phase, the conventional `α_x = 25` (the paper gives no gains).
    pub fn paper() -> Self {
        Self::paper_for(SkillKind::Rhythmic)
    }

    /// The paper's form for `kind`.
    pub fn paper_for(kind: SkillKind) -> Self {
        Self {
            method: Method::EmDmpPaper,
            time_base: TimeBase::FixedSamples { n: 500 },
            amplitude: Amplitude::One,
            em: PhaseEmOptions::paper(),
            start_phase: StartPhaseMethod::LeastAcceleration,
            retime_forcing: false,
            forcing: ForcingTargets::EachTake,
            realign_passes: 0,
            realign_max_speed: None,
            gains: Gains::critically_damped(25.0),
            ..Self::new(kind)
        }
    }

    /// Checks the options: numeric ranges, and that the settings that define
    /// [`Method::EmDmpPaper`] (model form, global alignment, phase update, time base, amplitude,
    /// gains, start phase, no re-timing) are the paper's. Free for every method: the reference,
    /// the number of components, the seed, the smoothing, `discrete_s_end` and the units.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(LearnError::InvalidOption(m));
        let g = self.gains;
        if !(g.alpha_x > 0.0 && g.alpha_x <= 1e4 && g.beta_x > 0.0 && g.beta_x <= 1e4) {
            return bad(format!(
                "gains alpha_x {} / beta_x {} must be in (0, 1e4]",
                g.alpha_x, g.beta_x
            ));
        }
        if !(self.discrete_s_end > 0.0 && self.discrete_s_end < 1.0) {
            return bad(format!(
                "discrete_s_end {} must be in (0, 1)",
                self.discrete_s_end
            ));
        }
        if self.em.path_smooth > crate::phase_em::MAX_PATH_SMOOTH {
            return bad(format!(
                "em.path_smooth {} samples must be at most {}",
                self.em.path_smooth,
                crate::phase_em::MAX_PATH_SMOOTH
            ));
        }
        if let Some(v) = self.realign_max_speed {
            if !(1.0..=100.0).contains(&v) {
                return bad(format!("realign_max_speed {v} must be in [1, 100]"));
            }
        }
        if !self.take_weights.is_empty() && self.method != Method::EmDmp {
            return bad(format!(
                "take weights need the em-dmp method, not {}",
                self.method.as_str()
            ));
        }
        if let ForcingTargets::MeanPath {
            bandwidth_s,
            component_spacing_s,
            robust_scale,
            ..
        } = self.forcing
        {
            if !(bandwidth_s > 0.0 && bandwidth_s <= 1.0) {
                return bad(format!(
                    "mean-path bandwidth {bandwidth_s} s must be in (0, 1]"
                ));
            }
            if !(0.01..=10.0).contains(&component_spacing_s) {
                return bad(format!(
                    "mean-path component spacing {component_spacing_s} s must be in [0.01, 10]"
                ));
            }
            if let Some(c) = robust_scale {
                if !(c > 0.0 && c <= 10.0) {
                    return bad(format!("mean-path robust scale {c} must be in (0, 10]"));
                }
            }
        }
        if let Some((j, w)) = self
            .take_weights
            .iter()
            .enumerate()
            .find(|(_, w)| !(w.is_finite() && **w >= 0.0))
        {
            return bad(format!("take_weights[{j}] = {w} must be finite and ≥ 0"));
        }
        if self.method == Method::EmDmpPaper {
            let p = Self::paper_for(self.kind);
            let fixed = [
                ("model form", self.em.model == p.em.model),
                ("global alignment", self.em.alignment == p.em.alignment),
                ("phase update", self.em.update == p.em.update),
                ("alignment features", self.em.align_on == p.em.align_on),
                ("time base", self.time_base == p.time_base),
                ("amplitude", self.amplitude == p.amplitude),
                ("gains", self.gains == p.gains),
                ("start-phase method", self.start_phase == p.start_phase),
                ("re-timing", self.retime_forcing == p.retime_forcing),
                ("forcing targets", self.forcing == p.forcing),
                ("realignment", self.realign_passes == p.realign_passes),
            ];
            if let Some((what, _)) = fixed.iter().find(|(_, same)| !same) {
                return bad(format!(
                    "em-dmp-paper fixes the {what} to the paper's; learn with em-dmp to change it"
                ));
            }
        }
        Ok(())
    }
}
