//! The paper's comparison (section IV, Table I) on the simulator: `reprise experiment`.
//!
//! For each experiment and seed:
//! 1. **Record**: the simulated operator performs the takes by teleoperation through the runtime
//!    ([`session::record_takes`]: loop, supervisor, recorder on virtual time); the takes are read
//!    back from the log as the demonstration CSV `reprise export` writes.
//!    - Experiment 1 — temporal and spatial variation: `takes` one-cycle takes starting and ending
//!      above hole 0, each at its own drawn speed with within-take speed variation and wander; the
//!      operator's learning curve makes the early takes worse.
//!    - Experiment 2 — different initial and final conditions: take `j` starts and ends above
//!      hole `j mod 4`.
//!    - Experiment 3 — incomplete takes: the takes of experiment 1 (same seed), every one but the
//!      reference clipped at a fraction drawn uniformly from `[0.4, 0.7]` of its duration (as the
//!      paper builds its experiment 3 from the data of experiment 1).
//!    - Experiment 4 — realistic mix ([`MixPlan`]): 4–6 takes, each starting above a hole drawn
//!      at random, by an operator who times every segment independently (±40 %), holds each
//!      insertion 0.25–1 s, hovers and pauses unevenly and wanders 2–5 mm; 1–3 takes clipped
//!      to 30–80 %; timestamps with ±0.3 ms jitter. The reference is the last take (full).
//! 2. **Learn**: every method learns from the same takes with the same reference (the last take:
//!    a full take by the most practised operator).
//! 3. **Run**: every skill runs on the simulated slave through the supervisor's autonomous mode
//!    ([`session::run_skill`]: the operator brings the slave to rest above hole 0 at the hover
//!    height, lets go, and the skill is started for `run_cycles` cycles) — same start for all.
//! 4. **Score** ([`reprise_sim::score_trajectory`]): the distinct holes entered while the skill
//!    commanded the slave; the smallest entry margin.
//!
//! Beside the count:
//! - **Phase-recovery error**: RMS over every sample of the non-reference takes of
//!   `wrap(2π u_j(t) − ψ(φ_j(t)))`, where `u_j` is the method's estimated progress of take `j`
//!   (the learn report), `φ_j` the operator's true phase (the log's aux channel), and `ψ` maps a
//!   true phase to the reference's phase, the only phase a method can recover: `ψ(φ) = 2π u_r(t_r)`
//!   with `t_r` the time at which the reference take's true phase was `φ` (the middle of the
//!   interval when the operator paused there), `u_r` the method's progress of the reference.
//!   The per-DOF paper form contributes every DOF's estimate.
//! - **Dip-bottom (landmark) error** ([`landmark_rms`]): every complete dip of every
//!   non-reference take against the reference's dip at the same hole, in estimated phase; a
//!   dip's bottom is midway (in phase) between its half-depth crossings.
//! - **Reproduction fidelity** ([`fidelity`], [`reprise_learn::synth::reproduction_fidelity`]):
//!   the learned skill rolled out (pure DMP integration, from the reference's start, two
//!   cycles after the first) against the takes' phase-aligned median, RMS; and each reproduced
//!   dip's lowest point against the median of the takes' dip bottoms at that hole (the worst
//!   over the dips).
//! - **Trajectory error** of the first reproduced cycle (the slave's measured positions over one
//!   reference period from the start) against [`reprise_sim::nominal_cycle`], both resampled to
//!   [`TRAJ_SAMPLES`] uniform samples: *time-indexed RMSE* after the best circular shift of the
//!   nominal cycle (the reproduction's phase origin is its own), and the *DTW RMS* — the square
//!   root of the mean squared distance along the DTW path against the same shifted cycle — which
//!   forgives timing and measures shape only.
//!
//! Everything is seeded: the same options give the same numbers.

use crate::error::{bail, Context, Result};
use crate::plot;
use crate::session::{self, RecordedTake, SimCell, SkillRun};
use reprise_hal::Vec3;
use reprise_learn::dtw::{DtwOptions, DtwWorkspace, Series};
use reprise_learn::preprocess::resample_linear;
use reprise_learn::{
    learn, Demonstration, LearnOptions, LearnReport, Learned, Method, RolloutLength, SkillKind,
};
use reprise_sim::{
    jitter_timestamps, nominal_cycle, score_trajectory, Action, CyclePath, MixPlan, ScoreConfig,
    TakeSpec,
};
use serde::{Deserialize, Serialize};
use std::f64::consts::TAU;
use std::path::{Path, PathBuf};

/// Samples of one cycle in the trajectory-error metrics.
pub const TRAJ_SAMPLES: usize = 400;

/// The methods compared, in table order.
pub const ALL_METHODS: [Method; 4] = [
    Method::EmDmp,
    Method::EmDmpPaper,
    Method::DtwGmr,
    Method::DtwDmp,
];

/// What to run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExperimentOptions {
    /// Experiments (1, 2, 3, 4).
    pub experiments: Vec<u8>,
    /// Methods.
    pub methods: Vec<Method>,
    /// Seeds `first_seed .. first_seed + seeds`.
    pub seeds: u64,
    /// First seed.
    pub first_seed: u64,
    /// Takes per experiment (default 4, as in the paper).
    pub takes: usize,
    /// The operator's nominal cycle period, s (default 8; tests use shorter).
    pub cycle_period_s: f64,
    /// Cycles each skill runs (default 1: Table I counts the holes of one cycle).
    pub run_cycles: u32,
    /// Where logs, JSON and figures go.
    pub out_dir: PathBuf,
    /// Write figures (for the first seed of each experiment).
    pub figures: bool,
    /// Keep the run logs (they are large); by default they are deleted once read.
    pub keep_logs: bool,
}

impl Default for ExperimentOptions {
    fn default() -> Self {
        Self {
            experiments: vec![1, 2, 3, 4],
            methods: ALL_METHODS.to_vec(),
            seeds: 5,
            first_seed: 0,
            takes: 4,
            cycle_period_s: 8.0,
            run_cycles: 1,
            out_dir: PathBuf::from("experiment"),
            figures: true,
            keep_logs: false,
        }
    }
}

/// One take as recorded.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TakeInfo {
    /// Duration, s.
    pub duration_s: f64,
    /// The operator's true phase at the first sample, rad.
    pub start_phase_rad: f64,
    /// True phase travelled, rad.
    pub span_rad: f64,
    /// Fraction kept (experiment 3; 1 for a full take).
    pub kept_fraction: f64,
}

/// One method on one experiment and seed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MethodResult {
    /// Method name.
    pub method: String,
    /// Distinct holes entered while the skill ran (0 when it failed).
    pub holes: usize,
    /// Holes in the order entered.
    pub order: Vec<usize>,
    /// Smallest margin among the entered holes, m.
    pub smallest_margin_m: Option<f64>,
    /// Best margin per hole, m (negative: how far it stayed from entering).
    pub hole_margin_m: [f64; 4],
    /// Of the entered holes, the shallowest one's depth beyond the insertion threshold, m.
    #[serde(default)]
    pub shallowest_depth_margin_m: Option<f64>,
    /// Phase-recovery RMS error over the non-reference takes, rad.
    pub phase_rms_rad: Option<f64>,
    /// Landmark error: RMS over the non-reference takes' dips of the estimated phase of each
    /// dip's bottom against the reference's dip at the same hole, rad
    /// ([`reprise_learn::synth::landmark_phase_error`]).
    #[serde(default)]
    pub landmark_rms_rad: Option<f64>,
    /// Reproduction fidelity: RMS of the rollout against the takes' phase-aligned median, m
    /// ([`fidelity`]).
    #[serde(default)]
    pub fidelity_rms_m: Option<f64>,
    /// Reproduction fidelity: the largest distance of a reproduced dip's lowest point from the
    /// takes' median dip bottom at that hole, m ([`fidelity`]).
    #[serde(default)]
    pub fidelity_worst_dip_m: Option<f64>,
    /// Time-indexed RMSE of the first reproduced cycle against the nominal one, m.
    pub traj_rmse_m: Option<f64>,
    /// DTW RMS of the first reproduced cycle against the nominal one, m.
    pub traj_dtw_m: Option<f64>,
    /// Components per model group.
    pub components: Vec<usize>,
    /// Whether the skill ran its cycles to the end under the supervisor.
    pub completed: bool,
    /// Why the method failed, if it did (learning or running).
    pub error: Option<String>,
}

/// One experiment and seed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trial {
    /// Experiment number.
    pub experiment: u8,
    /// Seed.
    pub seed: u64,
    /// The takes.
    pub takes: Vec<TakeInfo>,
    /// Per method.
    pub methods: Vec<MethodResult>,
}

/// Median and range of one figure over seeds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Spread {
    /// Median.
    pub median: f64,
    /// Smallest.
    pub min: f64,
    /// Largest.
    pub max: f64,
    /// Seeds that had a value.
    pub n: usize,
}

impl Spread {
    /// The spread of `v` (`None` for no values).
    pub fn of(v: &[f64]) -> Option<Self> {
        let mut s: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
        if s.is_empty() {
            return None;
        }
        s.sort_by(f64::total_cmp);
        let n = s.len();
        let median = if n % 2 == 1 {
            s[n / 2]
        } else {
            0.5 * (s[n / 2 - 1] + s[n / 2])
        };
        Some(Self {
            median,
            min: s[0],
            max: s[n - 1],
            n,
        })
    }
}

/// One cell of Table I.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Cell {
    /// Experiment.
    pub experiment: u8,
    /// Method.
    pub method: String,
    /// Holes entered.
    pub holes: Option<Spread>,
    /// Trials in which the method entered all four holes, and trials.
    #[serde(default)]
    pub all_four: (usize, usize),
    /// Of each trial's entered holes, the shallowest one's depth beyond the insertion
    /// threshold, m.
    #[serde(default)]
    pub shallowest_depth_margin_m: Option<Spread>,
    /// Phase-recovery RMS error, rad.
    pub phase_rms_rad: Option<Spread>,
    /// Landmark (dip-bottom) phase RMS error, rad.
    #[serde(default)]
    pub landmark_rms_rad: Option<Spread>,
    /// Reproduction against the takes' median, RMS, m.
    #[serde(default)]
    pub fidelity_rms_m: Option<Spread>,
    /// Worst reproduced dip against the takes' median depth, m.
    #[serde(default)]
    pub fidelity_worst_dip_m: Option<Spread>,
    /// Time-indexed RMSE, m.
    pub traj_rmse_m: Option<Spread>,
    /// DTW RMS, m.
    pub traj_dtw_m: Option<Spread>,
    /// Seeds on which the method failed to learn or run.
    pub failures: usize,
}

/// Everything an experiment run produced.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExperimentReport {
    /// The options.
    pub options: ExperimentOptions,
    /// Every trial.
    pub trials: Vec<Trial>,
    /// Table I.
    pub table: Vec<Cell>,
}

/// Progress of a run.
#[derive(Debug, Clone, PartialEq)]
pub enum Progress {
    /// Total steps (recordings + learn-and-run of every method).
    Total(u64),
    /// One step done, with a message.
    Step(String),
}

/// Seeded uniform numbers in `[0, 1)` (splitmix64), for the few draws the harness makes itself.
fn unit(seed: u64, stream: u64) -> f64 {
    let mut z = seed
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(stream.wrapping_mul(0xBF58_476D_1CE4_E5B9))
        .wrapping_add(0x94D0_49BB_1331_11EB);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 53) as f64
}

/// The operator's script for experiment `e` (3 records experiment 1's script).
pub fn script(experiment: u8, takes: usize) -> Vec<Action> {
    // Hold still first: teleoperation engages once the master has been still (align-then-engage).
    let mut s = vec![Action::Idle(3.0)];
    for j in 0..takes {
        let start_hole = if experiment == 2 { j % 4 } else { 0 };
        s.push(Action::Take(TakeSpec {
            start_hole,
            cycles: 1,
            abort_at: None,
            speed: None,
        }));
        s.push(Action::Idle(1.0));
    }
    s
}

/// The simulated cell of a trial: default runtime and world, the operator at `cycle_period_s`,
/// seeded from the experiment and seed.
pub fn cell(opts: &ExperimentOptions, recording_experiment: u8, seed: u64) -> SimCell {
    let mut c = SimCell::default();
    c.operator.cycle_period_s = opts.cycle_period_s;
    c.seed = seed
        .wrapping_mul(1000)
        .wrapping_add(u64::from(recording_experiment));
    c
}

/// Cuts `take` to its first `fraction` of duration.
fn clip(take: &RecordedTake, fraction: f64) -> Result<RecordedTake> {
    let d = &take.demo;
    let t_end = d.t_s.first().copied().unwrap_or(0.0) + fraction * d.duration_s();
    let n = d
        .t_s
        .iter()
        .take_while(|t| **t <= t_end)
        .count()
        .max(2)
        .min(d.len());
    let demo = Demonstration::new(
        format!("{}-clipped", d.name),
        d.dof_names.clone(),
        d.t_s[..n].to_vec(),
        d.columns.iter().map(|c| c[..n].to_vec()).collect(),
    )?;
    Ok(RecordedTake {
        index: take.index,
        demo,
        truth_phase_rad: take.truth_phase_rad[..n.min(take.truth_phase_rad.len())].to_vec(),
        truth_progress_rad: take.truth_progress_rad[..n.min(take.truth_progress_rad.len())]
            .to_vec(),
    })
}

/// The learning options of `method` for `kind` with the reference `reference`.
pub fn learn_options(method: Method, reference: usize) -> LearnOptions {
    let mut o = match method {
        Method::EmDmpPaper => LearnOptions::paper(),
        _ => LearnOptions::new(SkillKind::Rhythmic),
    };
    o.method = method;
    o.reference = reference;
    o
}

/// `(xs, ys)` linearly interpolated at `x` (clamped at the ends; `xs` strictly increasing): the
/// learner's resampler asked for the one point. NaN when the series are empty or of unequal
/// lengths.
fn interp(xs: &[f64], ys: &[f64], x: f64) -> f64 {
    if xs.is_empty() || xs.len() != ys.len() {
        return f64::NAN;
    }
    resample_linear(xs, ys, x, 0.0, 1)
        .first()
        .copied()
        .unwrap_or(f64::NAN)
}

/// The time at which the non-decreasing `progress` (over `t`) reaches `v`: the middle of the
/// interval where it equals `v` when the operator paused there.
fn time_of_progress(t: &[f64], progress: &[f64], v: f64) -> f64 {
    let n = t.len().min(progress.len());
    if n == 0 {
        return 0.0;
    }
    let lo = progress[..n].partition_point(|p| *p < v);
    let hi = progress[..n].partition_point(|p| *p <= v);
    let at = |i: usize| -> f64 {
        if i == 0 {
            return t[0];
        }
        if i >= n {
            return t[n - 1];
        }
        let (p0, p1) = (progress[i - 1], progress[i]);
        let w = if p1 > p0 {
            ((v - p0) / (p1 - p0)).clamp(0.0, 1.0)
        } else {
            0.0
        };
        t[i - 1] + w * (t[i] - t[i - 1])
    };
    if hi > lo {
        // Samples exactly at v: the middle of that run.
        0.5 * (t[lo.min(n - 1)] + t[(hi - 1).min(n - 1)])
    } else {
        at(lo)
    }
}

/// Phase-recovery RMS error of a learn report against the takes' ground truth (module docs), rad.
pub fn phase_recovery_rms(
    report: &LearnReport,
    takes: &[RecordedTake],
    reference: usize,
) -> Option<f64> {
    let rt = takes.get(reference)?;
    let rrep = report.takes.get(reference)?;
    let r_t = &rt.demo.t_s;
    let r_t0 = r_t.first().copied().unwrap_or(0.0);
    let r_time: Vec<f64> = r_t.iter().map(|t| t - r_t0).collect();
    let phi_r0 = rt.truth_phase_rad.first().copied()?;
    let times: Vec<Vec<f64>> = takes
        .iter()
        .map(|take| {
            let t0 = take.demo.t_s.first().copied().unwrap_or(0.0);
            take.demo.t_s.iter().map(|t| t - t0).collect()
        })
        .collect();
    let (mut sum, mut count) = (0.0, 0usize);
    reprise_learn::synth::visit_phase_errors(
        report,
        reference,
        |j, g, t| {
            let take = takes.get(j)?;
            let rprog = rrep.progress.get(g).or_else(|| rrep.progress.first())?;
            let phi = interp(times.get(j)?, &take.truth_phase_rad, t);
            let v = (phi - phi_r0).rem_euclid(TAU);
            let t_r = time_of_progress(&r_time, &rt.truth_progress_rad, v);
            Some(TAU * interp(&rrep.t_s, rprog, t_r))
        },
        |_, e| {
            sum += e * e;
            count += 1;
        },
    )?;
    (count > 0).then(|| (sum / count as f64).sqrt())
}

/// Time-indexed RMSE (best circular shift) and DTW RMS of one cycle `x` (uniform in time) against
/// the nominal cycle `nominal`, both of [`TRAJ_SAMPLES`] samples (module docs), m.
pub fn trajectory_errors(x: &[[f64; 3]], nominal: &[[f64; 3]]) -> Result<(f64, f64)> {
    let n = x.len();
    if n == 0 || nominal.len() != n {
        bail!(
            "trajectory of {n} samples against a nominal cycle of {}",
            nominal.len()
        );
    }
    let d2 = |a: &[f64; 3], b: &[f64; 3]| (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>();
    let mut best = (f64::INFINITY, 0usize);
    for s in 0..n {
        let e: f64 = x
            .iter()
            .enumerate()
            .map(|(i, p)| d2(p, &nominal[(i + s) % n]))
            .sum();
        if e < best.0 {
            best = (e, s);
        }
    }
    let rmse = (best.0 / n as f64).sqrt();
    let shifted: Vec<f64> = (0..n).flat_map(|i| nominal[(i + best.1) % n]).collect();
    let flat: Vec<f64> = x.iter().flatten().copied().collect();
    let mut ws = DtwWorkspace::new();
    let al = ws.align(
        Series::new(&flat, 3)?,
        Series::new(&shifted, 3)?,
        &DtwOptions::default(),
    )?;
    let dtw = (al.distance / al.path.len().max(1) as f64).sqrt();
    Ok((rmse, dtw))
}

/// The first `period_s` of a run's skill part, resampled to [`TRAJ_SAMPLES`] uniform samples.
fn first_cycle(run: &SkillRun, period_s: f64) -> Option<Vec<[f64; 3]>> {
    let (t, p) = run.skill_part();
    let t0 = *t.first()?;
    if t.last().copied().unwrap_or(t0) - t0 < 0.9 * period_s {
        return None;
    }
    let rel: Vec<f64> = t.iter().map(|v| v - t0).collect();
    let axis = |k: usize| p.iter().map(|v| v[k]).collect::<Vec<f64>>();
    let (xs, ys, zs) = (axis(0), axis(1), axis(2));
    Some(
        (0..TRAJ_SAMPLES)
            .map(|i| {
                let ti = period_s * i as f64 / TRAJ_SAMPLES as f64;
                [
                    interp(&rel, &xs, ti),
                    interp(&rel, &ys, ti),
                    interp(&rel, &zs, ti),
                ]
            })
            .collect(),
    )
}

/// Learns `method` from `takes`, runs it, scores it.
fn evaluate_method(
    cell: &SimCell,
    method: Method,
    takes: &[RecordedTake],
    reference: usize,
    start_m: Vec3,
    opts: &ExperimentOptions,
    log_path: &Path,
) -> (MethodResult, Option<(Learned, SkillRun)>) {
    let mut res = MethodResult {
        method: method.as_str().to_string(),
        holes: 0,
        order: Vec::new(),
        smallest_margin_m: None,
        hole_margin_m: [f64::NEG_INFINITY; 4],
        shallowest_depth_margin_m: None,
        phase_rms_rad: None,
        landmark_rms_rad: None,
        fidelity_rms_m: None,
        fidelity_worst_dip_m: None,
        traj_rmse_m: None,
        traj_dtw_m: None,
        components: Vec::new(),
        completed: false,
        error: None,
    };
    let demos: Vec<Demonstration> = takes.iter().map(|t| t.demo.clone()).collect();
    let learned = match learn(&demos, &learn_options(method, reference), &mut |_| {}) {
        Ok(l) => l,
        Err(e) => {
            res.error = Some(format!("learn: {e}"));
            return (res, None);
        }
    };
    res.components = learned.skill.summary.components.clone();
    res.phase_rms_rad = phase_recovery_rms(&learned.report, takes, reference);
    res.landmark_rms_rad = landmark_rms(&learned.report, &demos, reference);
    if let Some((rms, dip)) = fidelity(&learned, &demos) {
        res.fidelity_rms_m = Some(rms);
        res.fidelity_worst_dip_m = dip;
    }
    let run = match session::run_skill(cell, &learned.skill, start_m, opts.run_cycles, log_path) {
        Ok(r) => r,
        Err(e) => {
            res.error = Some(format!("run: {e:#}"));
            return (res, None);
        }
    };
    if !opts.keep_logs {
        let _ = std::fs::remove_file(log_path);
    }
    res.completed = run.completed;
    let (t, p) = run.skill_part();
    match score_trajectory(&t, &p, &cell.world, &ScoreConfig::default()) {
        Ok(s) => {
            res.holes = s.distinct_holes;
            res.order = s.order;
            res.smallest_margin_m = s.smallest_entry_margin_m;
            res.hole_margin_m = s.hole_margin_m;
            res.shallowest_depth_margin_m = s
                .hole_depth_margin_m
                .iter()
                .filter(|d| d.is_finite())
                .copied()
                .reduce(f64::min);
        }
        Err(e) => res.error = Some(format!("score: {e}")),
    }
    let nominal: Vec<[f64; 3]> = nominal_cycle(&cell.world, TRAJ_SAMPLES)
        .iter()
        .map(|c| [c.position_m.x, c.position_m.y, c.position_m.z])
        .collect();
    if let Some(cyc) = first_cycle(&run, learned.skill.reference_period_s) {
        if let Ok((rmse, dtw)) = trajectory_errors(&cyc, &nominal) {
            res.traj_rmse_m = Some(rmse);
            res.traj_dtw_m = Some(dtw);
        }
    }
    (res, Some((learned, run)))
}

fn take_info(t: &RecordedTake, kept_fraction: f64) -> TakeInfo {
    TakeInfo {
        duration_s: t.demo.duration_s(),
        start_phase_rad: t.truth_phase_rad.first().copied().unwrap_or(f64::NAN),
        span_rad: t.truth_progress_rad.last().copied().unwrap_or(0.0)
            - t.truth_progress_rad.first().copied().unwrap_or(0.0),
        kept_fraction,
    }
}

/// Runs the experiments of `opts` (module docs). `progress` hears of every step.
pub fn run(
    opts: &ExperimentOptions,
    progress: &mut dyn FnMut(Progress),
) -> Result<ExperimentReport> {
    if opts.takes < 2 {
        bail!(
            "--takes must be at least 2 (a reference and one more), got {}",
            opts.takes
        );
    }
    if let Some(e) = opts.experiments.iter().find(|e| !(1..=4).contains(*e)) {
        bail!("experiment {e} does not exist (1, 2, 3, 4)");
    }
    if opts.methods.is_empty() || opts.seeds == 0 {
        bail!("nothing to run: give at least one method and one seed");
    }
    let logs = opts.out_dir.join("logs");
    std::fs::create_dir_all(&logs).with_context(|| format!("cannot create {}", logs.display()))?;
    let fig_dir = opts.out_dir.join("figures");
    if opts.figures {
        std::fs::create_dir_all(&fig_dir)
            .with_context(|| format!("cannot create {}", fig_dir.display()))?;
    }
    let recordings_per_seed = opts
        .experiments
        .iter()
        .map(|e| if *e == 2 { 2 } else { 1 })
        .max()
        .unwrap_or(1) as u64;
    let per_seed = recordings_per_seed + opts.experiments.len() as u64 * opts.methods.len() as u64;
    progress(Progress::Total(per_seed * opts.seeds));
    let reference = opts.takes - 1;
    let mut trials = Vec::new();
    for seed in opts.first_seed..opts.first_seed + opts.seeds {
        let mut exp1: Option<Vec<RecordedTake>> = None;
        for &e in &opts.experiments {
            let rec_exp = if e == 3 { 1 } else { e };
            let mix = (e == 4).then(|| MixPlan::draw(seed));
            let reference = mix.as_ref().map_or(reference, |p| p.reference);
            let recorded = match (rec_exp, &exp1) {
                (4, _) => record_mix(opts, seed, mix.as_ref(), &logs)?,
                (1, Some(t)) => t.clone(),
                _ => {
                    let c = cell(opts, rec_exp, seed);
                    let path = logs.join(format!("exp{rec_exp}-seed{seed}-takes.rlog"));
                    let _ = std::fs::remove_file(&path);
                    let rec = session::record_takes(&c, script(rec_exp, opts.takes), &path)?;
                    if !opts.keep_logs {
                        let _ = std::fs::remove_file(&path);
                    }
                    if rec.takes.len() != opts.takes {
                        bail!(
                            "experiment {rec_exp} seed {seed}: {} takes recorded, {} expected",
                            rec.takes.len(),
                            opts.takes
                        );
                    }
                    progress(Progress::Step(format!(
                        "recorded experiment {rec_exp}, seed {seed}"
                    )));
                    if rec_exp == 1 {
                        exp1 = Some(rec.takes.clone());
                    }
                    rec.takes
                }
            };
            let (takes, kept): (Vec<RecordedTake>, Vec<f64>) = if let Some(plan) = &mix {
                clip_mix(&recorded, plan)?
            } else if e == 3 {
                let mut out = Vec::new();
                let mut kept = Vec::new();
                for (j, t) in recorded.iter().enumerate() {
                    let f = if j == reference {
                        1.0
                    } else {
                        0.4 + 0.3 * unit(seed, 17 + j as u64)
                    };
                    out.push(if f < 1.0 { clip(t, f)? } else { t.clone() });
                    kept.push(f);
                }
                (out, kept)
            } else {
                (recorded.clone(), vec![1.0; recorded.len()])
            };
            let c = cell(opts, e, seed);
            let start_m = CyclePath::new(c.world, c.operator.cycle).position_at(0.0);
            let mut methods = Vec::new();
            let mut fig_runs = Vec::new();
            for &m in &opts.methods {
                let path = logs.join(format!("exp{e}-seed{seed}-{}.rlog", m.as_str()));
                let _ = std::fs::remove_file(&path);
                let (res, out) = evaluate_method(&c, m, &takes, reference, start_m, opts, &path);
                progress(Progress::Step(format!(
                    "experiment {e}, seed {seed}, {}: {} hole(s)",
                    m.as_str(),
                    res.holes
                )));
                methods.push(res);
                if let Some(o) = out {
                    fig_runs.push((m, o));
                }
            }
            if opts.figures && seed == opts.first_seed {
                write_figures(&fig_dir, e, &takes, &fig_runs, &c)?;
            }
            trials.push(Trial {
                experiment: e,
                seed,
                takes: takes
                    .iter()
                    .zip(&kept)
                    .map(|(t, k)| take_info(t, *k))
                    .collect(),
                methods,
            });
        }
    }
    let table = summarise(opts, &trials);
    Ok(ExperimentReport {
        options: opts.clone(),
        trials,
        table,
    })
}

/// The takes of experiment 4 (the realistic mix of `plan`, [`MixPlan`]): the operator with the
/// plan's timing habits plays the plan's script; every take's timestamps get the plan's jitter.
fn record_mix(
    opts: &ExperimentOptions,
    seed: u64,
    plan: Option<&MixPlan>,
    logs: &Path,
) -> Result<Vec<RecordedTake>> {
    let Some(plan) = plan else {
        bail!("experiment 4 without a plan");
    };
    let mut c = cell(opts, 4, seed);
    c.operator.habits = plan.habits;
    let path = logs.join(format!("exp4-seed{seed}-takes.rlog"));
    let _ = std::fs::remove_file(&path);
    let rec = session::record_takes(&c, plan.script(), &path)?;
    if !opts.keep_logs {
        let _ = std::fs::remove_file(&path);
    }
    if rec.takes.len() != plan.takes.len() {
        bail!(
            "experiment 4 seed {seed}: {} takes recorded, {} planned",
            rec.takes.len(),
            plan.takes.len()
        );
    }
    rec.takes
        .into_iter()
        .enumerate()
        .map(|(j, mut t)| {
            let mut ts = t.demo.t_s.clone();
            jitter_timestamps(
                &mut ts,
                plan.jitter_s,
                seed.wrapping_mul(31).wrapping_add(j as u64),
            );
            t.demo = Demonstration::new(
                t.demo.name.clone(),
                t.demo.dof_names.clone(),
                ts,
                t.demo.columns.clone(),
            )?;
            Ok(t)
        })
        .collect()
}

/// The takes of `plan` clipped to their kept fractions, with the fractions.
fn clip_mix(recorded: &[RecordedTake], plan: &MixPlan) -> Result<(Vec<RecordedTake>, Vec<f64>)> {
    let mut out = Vec::new();
    let mut kept = Vec::new();
    for (j, t) in recorded.iter().enumerate() {
        let f = plan.kept_fraction.get(j).copied().unwrap_or(1.0);
        out.push(if f < 1.0 { clip(t, f)? } else { t.clone() });
        kept.push(f);
    }
    Ok((out, kept))
}

/// The dip-bottom landmark error of a learn report (rad; module docs): dips deeper than 5 mm on
/// the vertical axis, matched within 15 mm across.
pub fn landmark_rms(
    report: &LearnReport,
    demos: &[Demonstration],
    reference: usize,
) -> Option<f64> {
    reprise_learn::synth::landmark_phase_error(demos, report, reference, 1, 0.005, 0.015)
        .map(|e| e.bottom_rms_rad)
}

/// Reproduction fidelity of a learned rhythmic skill against its takes (module docs;
/// [`reprise_learn::synth::cycle_fidelity`]): the RMS against the takes' phase-aligned median
/// and the worst dip against the takes' median dip bottom (dips deeper than 5 mm, matched
/// within 15 mm across, as for [`landmark_rms`]), m; `None` when it cannot be computed (a
/// discrete skill, no phase bin in common), the worst dip `None` when no dip was reproduced.
pub fn fidelity(learned: &Learned, demos: &[Demonstration]) -> Option<(f64, Option<f64>)> {
    if learned.skill.kind != SkillKind::Rhythmic {
        return None;
    }
    let f = reprise_learn::synth::cycle_fidelity(demos, learned, 1, 0.005, 0.015).ok()?;
    let dip = (!f.dip_errors.is_empty()).then(|| f.worst_dip());
    Some((f.rms, dip))
}

/// Table I's cells from the trials.
pub fn summarise(opts: &ExperimentOptions, trials: &[Trial]) -> Vec<Cell> {
    let mut cells = Vec::new();
    for &e in &opts.experiments {
        for &m in &opts.methods {
            let rs: Vec<&MethodResult> = trials
                .iter()
                .filter(|t| t.experiment == e)
                .flat_map(|t| t.methods.iter().filter(|r| r.method == m.as_str()))
                .collect();
            let col = |f: &dyn Fn(&MethodResult) -> Option<f64>| {
                Spread::of(&rs.iter().filter_map(|r| f(r)).collect::<Vec<f64>>())
            };
            cells.push(Cell {
                experiment: e,
                method: m.as_str().to_string(),
                holes: col(&|r| Some(r.holes as f64)),
                all_four: (rs.iter().filter(|r| r.holes == 4).count(), rs.len()),
                shallowest_depth_margin_m: col(&|r| r.shallowest_depth_margin_m),
                phase_rms_rad: col(&|r| r.phase_rms_rad),
                landmark_rms_rad: col(&|r| r.landmark_rms_rad),
                fidelity_rms_m: col(&|r| r.fidelity_rms_m),
                fidelity_worst_dip_m: col(&|r| r.fidelity_worst_dip_m),
                traj_rmse_m: col(&|r| r.traj_rmse_m),
                traj_dtw_m: col(&|r| r.traj_dtw_m),
                failures: rs.iter().filter(|r| r.error.is_some()).count(),
            });
        }
    }
    cells
}

fn fmt_spread(s: &Option<Spread>, scale: f64, digits: usize) -> String {
    match s {
        None => "–".into(),
        Some(s) if s.min == s.max => format!("{:.*}", digits, s.median * scale),
        Some(s) => format!(
            "{:.*} [{:.*}–{:.*}]",
            digits,
            s.median * scale,
            digits,
            s.min * scale,
            digits,
            s.max * scale
        ),
    }
}

/// Table I as Markdown: holes entered (median [range] over seeds) per experiment and method, then
/// the phase-recovery, dip-bottom, reproduction-fidelity and trajectory errors beside it.
pub fn table_markdown(report: &ExperimentReport) -> String {
    let o = &report.options;
    let cell = |e: u8, m: Method| {
        report
            .table
            .iter()
            .find(|c| c.experiment == e && c.method == m.as_str())
    };
    let mut s = String::new();
    let header = |s: &mut String, title: &str| {
        s.push_str(&format!("| {title} |"));
        for m in &o.methods {
            s.push_str(&format!(" {} |", m.as_str()));
        }
        s.push_str("\n|---|");
        for _ in &o.methods {
            s.push_str("---|");
        }
        s.push('\n');
    };
    let section = |s: &mut String, title: &str, f: &dyn Fn(&Cell) -> String| {
        header(s, title);
        for &e in &o.experiments {
            s.push_str(&format!("| Experiment {e} |"));
            for &m in &o.methods {
                s.push_str(&format!(
                    " {} |",
                    cell(e, m).map(f).unwrap_or_else(|| "–".into())
                ));
            }
            s.push('\n');
        }
        s.push('\n');
    };
    section(&mut s, "Holes entered (of 4)", &|c| {
        let mut v = fmt_spread(&c.holes, 1.0, 0);
        if c.failures > 0 {
            v.push_str(&format!(" ({} failed)", c.failures));
        }
        v
    });
    section(&mut s, "Trials entering all four holes", &|c| {
        format!("{}/{}", c.all_four.0, c.all_four.1)
    });
    section(
        &mut s,
        "Shallowest entered hole: depth beyond the insertion threshold (mm)",
        &|c| fmt_spread(&c.shallowest_depth_margin_m, 1e3, 1),
    );
    section(&mut s, "Phase-recovery RMS error (deg)", &|c| {
        fmt_spread(&c.phase_rms_rad, 180.0 / std::f64::consts::PI, 1)
    });
    section(&mut s, "Dip-bottom phase RMS error (rad)", &|c| {
        fmt_spread(&c.landmark_rms_rad, 1.0, 3)
    });
    section(
        &mut s,
        "Reproduction against the takes' phase-aligned median, RMS (mm)",
        &|c| fmt_spread(&c.fidelity_rms_m, 1e3, 2),
    );
    section(
        &mut s,
        "Worst reproduced dip against the takes' median depth (mm)",
        &|c| fmt_spread(&c.fidelity_worst_dip_m, 1e3, 1),
    );
    section(&mut s, "Trajectory RMSE, time-indexed (mm)", &|c| {
        fmt_spread(&c.traj_rmse_m, 1e3, 1)
    });
    section(&mut s, "Trajectory DTW RMS (mm)", &|c| {
        fmt_spread(&c.traj_dtw_m, 1e3, 1)
    });
    s.push_str(&format!(
        "Median [range] over seeds {}..{} ({} seed(s)); {} takes per experiment, operator period {} s, reference = take {}.\n",
        o.first_seed,
        o.first_seed + o.seeds - 1,
        o.seeds,
        o.takes,
        o.cycle_period_s,
        o.takes - 1
    ));
    if o.experiments.contains(&4) {
        s.push_str(
            "Experiment 4 draws its own 4–6 takes per seed (reference: the last, a full take).\n",
        );
    }
    s
}

fn tracks_of_takes(takes: &[RecordedTake]) -> Vec<plot::Track> {
    takes
        .iter()
        .enumerate()
        .map(|(j, t)| plot::Track::from_demo(&format!("take {j}"), &t.demo))
        .collect()
}

/// The figures of one trial: takes, the learned trajectory against phase per method, and every
/// method's reproduction.
fn write_figures(
    dir: &Path,
    e: u8,
    takes: &[RecordedTake],
    runs: &[(Method, (Learned, SkillRun))],
    cell: &SimCell,
) -> Result<()> {
    let tracks = tracks_of_takes(takes);
    plot::takes_figure(
        &dir.join(format!("exp{e}-takes.svg")),
        &format!("Experiment {e}: recorded takes"),
        &tracks,
        Some(&cell.world),
    )?;
    let demos: Vec<Demonstration> = takes.iter().map(|t| t.demo.clone()).collect();
    for (m, (learned, _)) in runs {
        let rollout = learned
            .skill
            .rollout(None, RolloutLength::Cycles(1.0), 100.0)?;
        plot::phase_figure(
            &dir.join(format!("exp{e}-phase-{}.svg", m.as_str())),
            &format!(
                "Experiment {e}, {}: y against the estimated phase",
                m.as_str()
            ),
            1,
            &demos,
            &learned.report,
            Some(&rollout),
        )?;
    }
    let mut rep_tracks = Vec::new();
    for (m, (_, run)) in runs {
        let (t, p) = run.skill_part();
        rep_tracks.push(plot::Track {
            label: m.as_str().to_string(),
            t_s: t,
            x_m: p.iter().map(|v| [v.x, v.y, v.z]).collect(),
        });
    }
    plot::reproductions_figure(
        &dir.join(format!("exp{e}-reproductions.svg")),
        &format!("Experiment {e}: reproductions on the simulated slave"),
        &rep_tracks,
        &cell.world,
    )?;
    Ok(())
}

/// Writes `report` as JSON and Table I as Markdown into `dir`.
pub fn write_outputs(report: &ExperimentReport, dir: &Path) -> Result<(PathBuf, PathBuf)> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let json = dir.join("results.json");
    std::fs::write(&json, serde_json::to_string_pretty(report)?)
        .with_context(|| format!("cannot write {}", json.display()))?;
    let md = dir.join("table.md");
    std::fs::write(&md, table_markdown(report))
        .with_context(|| format!("cannot write {}", md.display()))?;
    Ok((json, md))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cycle_against_itself_shifted_has_zero_error_after_the_best_shift() {
        let world = reprise_sim::WorldConfig::default();
        let nominal: Vec<[f64; 3]> = nominal_cycle(&world, TRAJ_SAMPLES)
            .iter()
            .map(|c| [c.position_m.x, c.position_m.y, c.position_m.z])
            .collect();
        let shifted: Vec<[f64; 3]> = (0..TRAJ_SAMPLES)
            .map(|i| nominal[(i + 37) % TRAJ_SAMPLES])
            .collect();
        let (rmse, dtw) = trajectory_errors(&shifted, &nominal).unwrap();
        assert!(rmse < 1e-12 && dtw < 1e-12, "{rmse} {dtw}");
        // A constant 2 mm offset: both metrics see exactly 2 mm.
        let off: Vec<[f64; 3]> = shifted.iter().map(|p| [p[0] + 0.002, p[1], p[2]]).collect();
        let (rmse, _) = trajectory_errors(&off, &nominal).unwrap();
        assert!((rmse - 0.002).abs() < 1e-9);
    }

    #[test]
    fn the_time_of_a_progress_is_the_middle_of_a_pause() {
        let t = [0.0, 1.0, 2.0, 3.0, 4.0];
        let p = [0.0, 1.0, 1.0, 1.0, 2.0];
        assert!((time_of_progress(&t, &p, 1.0) - 2.0).abs() < 1e-12);
        assert!((time_of_progress(&t, &p, 0.5) - 0.5).abs() < 1e-12);
        assert!((time_of_progress(&t, &p, 1.5) - 3.5).abs() < 1e-12);
    }

    #[test]
    fn spreads_are_median_and_range() {
        let s = Spread::of(&[4.0, 1.0, 3.0, 2.0]).unwrap();
        assert_eq!((s.median, s.min, s.max, s.n), (2.5, 1.0, 4.0, 4));
        assert!(Spread::of(&[]).is_none());
    }
}
