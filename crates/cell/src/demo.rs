//! `reprise demo`: the whole pipeline on the simulator in one call.
//!
//! 1. **Record**: the simulated operator teleoperates the simulated Premium 1.5A through the
//!    simulated Omni (by default behind the network backend on loopback,
//!    [`devices::NetMode::Loopback`]) and records takes of the kind the paper describes — uneven
//!    in speed, one starting above another hole, one aborted part-way — the last a full take
//!    from hole 0, the reference. The takes are read back from the log and written as the
//!    demonstration CSV `reprise export` writes.
//! 2. **Learn** the skill with the default method (em-dmp), saved as a skill file and its JSON
//!    form.
//! 3. **Run** through the supervisor: the operator brings the slave above hole 0, lets go, and
//!    the skill is started (`Command::Start`, as the command socket sends it) for the cycles of
//!    the first hand-over; part-way through cycle `k = ⌈cycles / 2⌉` (between holes 2 and 3) the
//!    operator grabs the
//!    stylus and pushes (takeover → teleoperation, bumpless), holds, lets go again, and the skill
//!    is restarted from wherever the operator left the slave for the remaining
//!    `cycles − k + 1` cycles. So `cycles` complete autonomous cycles are run in all.
//! 4. **Score and report**: the holes each take and each complete autonomous cycle entered
//!    ([`reprise_sim::score_trajectory`] over consecutive windows of one skill period), the phase
//!    span learning recovered for each take beside the operator's true one, the commanded-position
//!    jump at every supervisor switch, loop and link statistics; figures, MCAP export and
//!    `summary.json` in the output directory.
//!
//! Everything is seeded; on the virtual clock the same options give the same summary.

use crate::analysis::{self, autonomous_runs, switches, SwitchCounts, SwitchSummary};
use crate::config::Config;
use crate::devices::{self, NetMode};
use crate::error::{bail, Context, Result};
use crate::moved_plate::{AdaptationSummary, MovedPlate};
use crate::plot;
use crate::session::{Driver, HandOver, Idle, RecordedTake, Session, SessionOut};
use reprise_hal::net::Impairment;
use reprise_hal::Vec3;
use reprise_learn::{learn, Demonstration, Format, Learned, Method, RolloutLength, Skill};
use reprise_runtime::clock::clock_for;
use reprise_runtime::config::Pacing;
use reprise_runtime::export::csv::{write_take_csv, Signal};
use reprise_runtime::log::{read_log, Frame};
use reprise_runtime::stats::StatsSummary;
use reprise_runtime::viz::LiveTap;
use reprise_runtime::{Clock, RunLimit, VirtualClock};
use reprise_sim::{
    score_trajectory, Action, CyclePath, OperatorConfig, ScoreConfig, TakeSpec, WorldConfig,
};
use serde::{Deserialize, Serialize};
use std::f64::consts::TAU;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Where in its cycle the skill is when the operator takes over, cycles from the start above
/// hole 0: between holes 2 and 3.
pub const TAKEOVER_PHASE: f64 = 0.6875;

/// What to run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DemoOptions {
    /// Seed of the operator (and everything random in the cell).
    pub seed: u64,
    /// Takes to record (at least 2; default 4, as in the paper).
    pub takes: usize,
    /// Complete autonomous cycles over the two hand-overs (at least 1; default 3).
    pub cycles: u32,
    /// Output directory.
    pub out_dir: PathBuf,
    /// Behind the network backend on loopback (default true).
    pub network: bool,
    /// Wall-clock pacing instead of the virtual clock.
    pub realtime: bool,
    /// The operator's nominal cycle period, s (default 8; tests use shorter).
    pub cycle_period_s: f64,
    /// Impairment of the loopback link, both directions (`None`: none; ignored with
    /// `network: false`). In the summary as its spec string.
    #[serde(default, with = "impairment_spec")]
    pub impairment: Option<Impairment>,
    /// Stream every session to this live view (`reprise demo --live`; not part of the summary).
    #[serde(skip)]
    pub live: Option<LiveTap>,
    /// What runs after the plain demo (default: nothing more).
    #[serde(default)]
    pub scenario: Scenario,
    /// The moved plate of [`Scenario::MovedPlate`].
    #[serde(default)]
    pub moved_plate: MovedPlate,
}

/// A scenario run after the plain demo.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Scenario {
    /// The plain demo only.
    #[default]
    Plain,
    /// Then the plate is moved and the cell adapts to the operator's corrections
    /// ([`crate::moved_plate`]).
    MovedPlate,
}

/// (De)serialise an optional [`Impairment`] as its spec string ("loss=0.05,delay=2ms").
mod impairment_spec {
    use reprise_hal::net::Impairment;
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &Option<Impairment>, s: S) -> Result<S::Ok, S::Error> {
        match v {
            Some(i) => s.serialize_some(&i.to_string()),
            None => s.serialize_none(),
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Impairment>, D::Error> {
        Option::<String>::deserialize(d)?
            .map(|t| t.parse().map_err(serde::de::Error::custom))
            .transpose()
    }
}

impl Default for DemoOptions {
    fn default() -> Self {
        Self {
            seed: 1,
            takes: 4,
            cycles: 3,
            out_dir: PathBuf::from("reprise-demo"),
            network: true,
            realtime: false,
            cycle_period_s: 8.0,
            impairment: None,
            live: None,
            scenario: Scenario::Plain,
            moved_plate: MovedPlate::default(),
        }
    }
}

/// A stage of the demo (named in errors and progress).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Stage {
    /// Recording the takes by teleoperation.
    Record,
    /// Learning the skill.
    Learn,
    /// Running the skill through the supervisor, with a takeover.
    Run,
    /// Scoring, exports and figures.
    Report,
}

impl Stage {
    /// A short name.
    pub fn as_str(self) -> &'static str {
        match self {
            Stage::Record => "record",
            Stage::Learn => "learn",
            Stage::Run => "run",
            Stage::Report => "report",
        }
    }
}

/// Progress of a demo.
#[derive(Debug, Clone, PartialEq)]
pub enum Progress {
    /// A stage begins; `steps` is the length of its progress scale.
    Begin {
        /// The stage.
        stage: Stage,
        /// What it does.
        what: String,
        /// Steps of the progress scale.
        steps: u64,
    },
    /// Steps done so far in the current stage.
    Advance(u64),
    /// The stage ended.
    End {
        /// The stage.
        stage: Stage,
        /// What it did.
        message: String,
    },
}

/// One recorded take.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TakeSummary {
    /// Take number.
    pub index: usize,
    /// The hole the operator started above.
    pub start_hole: usize,
    /// Whether the operator aborted it part-way.
    pub aborted: bool,
    /// Duration, s.
    pub duration_s: f64,
    /// Distinct holes the take entered.
    pub holes: usize,
    /// The phase span learning recovered for the take, cycles.
    pub recovered_span_cycles: Option<f64>,
    /// The phase the operator really travelled during the take, cycles.
    pub true_span_cycles: f64,
    /// The take's CSV.
    pub csv: PathBuf,
}

/// One hand-over to the skill.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SegmentSummary {
    /// Cycles asked for (`Command::Start`).
    pub cycles_asked: u32,
    /// Where the slave was when the skill started, m.
    pub start_m: [f64; 3],
    /// How the autonomous run ended ("finished", "takeover", "hold: ...", "time limit").
    pub ended_by: String,
    /// Duration of the skill's own part (starting, running), s.
    pub skill_s: f64,
    /// Distinct holes entered in each complete cycle (one skill period each from the start).
    pub holes_per_cycle: Vec<usize>,
}

/// Counters of the network path.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LinkSummary {
    /// Datagrams the client sent.
    pub sent: u64,
    /// Datagrams the client received.
    pub received: u64,
    /// Datagrams lost (sequence gaps) seen by the client.
    pub lost: u64,
    /// Datagrams that reached the client after a newer one (dropped: newest wins).
    #[serde(default)]
    pub late: u64,
    /// Datagrams rejected by the client.
    pub rejected: u64,
    /// States the client accepted.
    pub states: u64,
    /// Times the client declared the link lost.
    pub links_lost: u64,
    /// Commands the server applied.
    pub server_commands_applied: u64,
    /// Server watchdog trips.
    pub server_watchdog_trips: u64,
    /// Datagrams lost (sequence gaps) seen by the server.
    #[serde(default)]
    pub server_lost: u64,
    /// Datagrams that reached the server after a newer one (Commands among them are still
    /// applied when their device had nothing newer).
    #[serde(default)]
    pub server_late: u64,
    /// Late Commands the server dropped because their device already had a newer one.
    #[serde(default)]
    pub server_commands_superseded: u64,
    /// Datagrams the impairers of both ends dropped on purpose (loss, cut, overflow).
    #[serde(default)]
    pub impair_dropped: u64,
}

/// Loop statistics of one session.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LoopSummary {
    /// Ticks.
    pub ticks: u64,
    /// Overruns.
    pub overruns: u64,
    /// Period median / 99th percentile / max, µs.
    pub period_us: [f64; 3],
    /// Compute median / 99th percentile / max, µs.
    pub compute_us: [f64; 3],
    /// Device read/write errors (master + slave).
    pub device_errors: u64,
    /// Frames the recorder dropped.
    pub frames_dropped: u64,
}

impl LoopSummary {
    fn of(s: &StatsSummary) -> Self {
        let us = |v: u64| v as f64 * 1e-3;
        Self {
            ticks: s.ticks,
            overruns: s.overruns,
            period_us: [
                us(s.period.p50_ns),
                us(s.period.p99_ns),
                us(s.period.max_ns),
            ],
            compute_us: [
                us(s.compute.p50_ns),
                us(s.compute.p99_ns),
                us(s.compute.max_ns),
            ],
            device_errors: s.master.read_errors
                + s.master.write_errors
                + s.slave.read_errors
                + s.slave.write_errors,
            frames_dropped: s.frames_dropped,
        }
    }
}

/// Where the files are.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DemoFiles {
    /// The output directory.
    pub dir: PathBuf,
    /// The recording session's log.
    pub record_log: PathBuf,
    /// The run's log.
    pub run_log: PathBuf,
    /// The skill file (binary) and its JSON form.
    pub skill: PathBuf,
    /// The skill as JSON.
    pub skill_json: PathBuf,
    /// MCAP exports of the two logs.
    pub mcap: Vec<PathBuf>,
    /// Figures (SVG).
    pub figures: Vec<PathBuf>,
    /// This summary.
    pub summary: PathBuf,
}

/// What the demo did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DemoSummary {
    /// The options.
    pub options: DemoOptions,
    /// The takes recorded.
    pub takes: Vec<TakeSummary>,
    /// The learning method.
    pub method: String,
    /// The skill's period, s.
    pub skill_period_s: f64,
    /// Components of the skill's mixture(s).
    pub components: Vec<usize>,
    /// The hand-overs to the skill.
    pub segments: Vec<SegmentSummary>,
    /// Complete autonomous cycles and how many of them entered all four holes.
    pub autonomous_cycles: usize,
    /// Complete autonomous cycles that entered all four holes.
    pub cycles_with_all_four: usize,
    /// Every supervisor switch of the run.
    pub switches: Vec<SwitchSummary>,
    /// Operator takeovers.
    pub takeovers: usize,
    /// Worst commanded-position jump at a switch between controllers, m.
    pub worst_jump_m: f64,
    /// Worst commanded-velocity jump at a switch between controllers, m/s.
    #[serde(default)]
    pub worst_velocity_jump_mps: f64,
    /// Safety trips during the run.
    pub trips: usize,
    /// Ticks of the run on which the safety layer clamped, per limit: workspace, speed, force,
    /// master force.
    pub clamps: [u64; 4],
    /// Loop statistics of the recording and the run.
    pub record_loop: LoopSummary,
    /// Loop statistics of the run.
    pub run_loop: LoopSummary,
    /// The network path (recording and run), when used.
    pub link: Option<LinkSummary>,
    /// Wall time of the whole demo, s.
    pub wall_time_s: f64,
    /// Simulated time of the two sessions, s.
    pub sim_time_s: f64,
    /// Where the files are.
    pub files: DemoFiles,
    /// The moved-plate scenario's adaptation (only with that scenario).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adaptation: Option<AdaptationSummary>,
}

/// The operator's recording script: take `j` of `n`, the last a full take from hole 0 (the
/// reference): take 0 slow, take 1 fast from hole 2, take 2 aborted at 60 %, others drawn.
pub fn record_script(n: usize) -> Vec<(TakeSpec, Action)> {
    (0..n)
        .map(|j| {
            let spec = if j + 1 == n {
                TakeSpec::default()
            } else {
                match j {
                    0 => TakeSpec {
                        speed: Some(0.85),
                        ..TakeSpec::default()
                    },
                    1 => TakeSpec {
                        start_hole: 2,
                        speed: Some(1.15),
                        ..TakeSpec::default()
                    },
                    2 => TakeSpec {
                        abort_at: Some(0.6),
                        ..TakeSpec::default()
                    },
                    _ => TakeSpec {
                        start_hole: j % 4,
                        ..TakeSpec::default()
                    },
                }
            };
            (spec, Action::Take(spec))
        })
        .collect()
}

/// A simulated session's clock: virtual, or wall-clock with absolute-deadline sleeps.
fn make_clock(cfg: &Config, realtime: bool) -> Box<dyn Clock> {
    if realtime {
        let mut lc = cfg.control_loop.clone();
        lc.pacing = Pacing::Sleep;
        clock_for(&lc)
    } else {
        Box::new(VirtualClock::new())
    }
}

fn net_mode(opts: &DemoOptions) -> NetMode {
    if opts.network {
        NetMode::Loopback {
            lockstep: !opts.realtime,
            impairment: opts.impairment,
        }
    } else {
        NetMode::Direct
    }
}

/// Runs one session of the loop on the simulated cell (`opts`' network mode and clock), the
/// operator playing `script`, `driver` handing over to `skill` (when given), recording to `log`
/// (replaced). With `adapt`, the session adapts `skill` to the operator's corrections while it
/// runs ([`crate::session::Session::adapt_online`]).
#[allow(clippy::too_many_arguments)]
pub(crate) fn session(
    cfg: &Config,
    world: WorldConfig,
    operator: OperatorConfig,
    seed: u64,
    opts: &DemoOptions,
    script: Vec<Action>,
    skill: Option<&Skill>,
    adapt: Option<crate::adapt::OnlineAdapt<'_>>,
    driver: impl Driver,
    log: &Path,
    notes: &str,
    progress: &mut dyn FnMut(Progress),
) -> Result<SessionOut> {
    let bound_s = crate::session::script_bound_s(&script, &operator);
    let actions = script.len() as u64;
    let clock = make_clock(cfg, opts.realtime);
    let devs = devices::sim_cell(
        world,
        operator,
        script,
        seed,
        clock.time_source(),
        net_mode(opts),
    )?;
    let _ = std::fs::remove_file(log);
    let mut session = Session::new(cfg, devs, clock, log, notes)?;
    if let Some(t) = &opts.live {
        session.set_live(t.clone());
    }
    if let Some(s) = skill {
        session.set_skill(s)?;
    }
    if let (Some(a), Some(s)) = (adapt, skill) {
        session.adapt_online(a.cfg, s, a.originals.to_vec(), a.learn_options)?;
    }
    let out = session.run(driver, RunLimit::duration_s(bound_s), &mut |done| {
        progress(Progress::Advance(done.min(actions)))
    })?;
    progress(Progress::Advance(actions));
    Ok(out)
}

/// A take's frames as the exported demonstration plus the ground truth of each row.
fn take_from_frames(frames: &[Frame], index: usize, csv_path: &Path) -> Result<RecordedTake> {
    let mut csv = Vec::new();
    write_take_csv(frames, index, Signal::SlavePosition, &mut csv)?;
    std::fs::write(csv_path, &csv)
        .with_context(|| format!("cannot write {}", csv_path.display()))?;
    let name = csv_path
        .file_name()
        .and_then(|s| s.to_str())
        .unwrap_or("take.csv");
    crate::session::take_from_csv(frames, index, name, &csv)
}

/// The operator's script of a run with a takeover (module docs): bring the slave above hole 0,
/// let go, wait into cycle `k = ⌈cycles / 2⌉` of the skill (period `period_s`) until
/// [`TAKEOVER_PHASE`], grab the stylus
/// and push up for 0.4 s (a takeover), teleoperate the slave to the path's point between holes 2
/// and 3, let go, and wait for the second hand-over.
pub fn takeover_script(
    cfg: &Config,
    world: &WorldConfig,
    operator: &OperatorConfig,
    period_s: f64,
    cycles: u32,
) -> Vec<Action> {
    let k = cycles.max(1).div_ceil(2);
    let second = cycles.max(1) - k + 1;
    let start_m = CyclePath::new(*world, operator.cycle).position_at(0.0);
    // Part-way through cycle k, in the transit from hole 2 to hole 3 (a quarter per hole: half of
    // it in the hole, half in transit; 0.6875 = 2.75 quarters), so the operator does not grab
    // the peg while it is in a hole.
    let takeover_after_s =
        cfg.supervisor.executor.start_time_s + (f64::from(k) - 1.0 + TAKEOVER_PHASE) * period_s;
    vec![
        Action::Idle(3.0),
        Action::MoveTo(start_m),
        Action::Idle(1.0),
        Action::Release,
        Action::Idle(takeover_after_s),
        // Take hold and push up (master frame) against the haptic guidance: a takeover.
        Action::Grab {
            push_n: Vec3::new(0.0, 1.5, 0.0),
            push_s: 0.4,
        },
        Action::Idle(0.5),
        // Teleoperate the slave to a point of the path between holes 2 and 3 (mid-transit,
        // clear of the plate) and leave it there: the skill restarts from it. Restarting just
        // above a hole but off its axis makes the skill descend at once and land beside the
        // hole (the DMP corrects laterally only as it goes), whose violent drop into the hole
        // then reads as a takeover on the guided stylus.
        Action::MoveTo(CyclePath::new(*world, operator.cycle).position_at(TAU * TAKEOVER_PHASE)),
        Action::Idle(1.0),
        Action::Release,
        Action::Idle(period_s * f64::from(second) * 2.0 + 10.0),
    ]
}

/// Runs `skill` on the simulated cell through the supervisor with a takeover
/// ([`takeover_script`]): `Command::Start { cycles }` when the operator first lets go, then,
/// after the takeover, `Command::Start { cycles − ⌈cycles/2⌉ + 1 }` from where the operator left
/// the slave when they let go again; ends when that hand-over ends. The log goes to `log`
/// (replaced). `opts` gives the cycles, the network mode and the clock.
#[allow(clippy::too_many_arguments)]
pub fn handover_session(
    cfg: &Config,
    world: WorldConfig,
    operator: OperatorConfig,
    seed: u64,
    opts: &DemoOptions,
    skill: &Skill,
    log: &Path,
    progress: &mut dyn FnMut(Progress),
) -> Result<SessionOut> {
    let cycles = opts.cycles.max(1);
    let k = cycles.div_ceil(2);
    let script = takeover_script(cfg, &world, &operator, skill.reference_period_s, cycles);
    session(
        cfg,
        world,
        operator,
        seed,
        opts,
        script,
        Some(skill),
        None,
        HandOver::new(&[cycles, cycles - k + 1]),
        log,
        "reprise demo: skill run with a takeover",
        progress,
    )
}

fn span_of(progress: &[f64]) -> f64 {
    progress.last().copied().unwrap_or(0.0) - progress.first().copied().unwrap_or(0.0)
}

/// Runs the demo (module docs). `progress` hears of every stage.
pub fn run(opts: &DemoOptions, progress: &mut dyn FnMut(Progress)) -> Result<DemoSummary> {
    let wall = Instant::now();
    if opts.takes < 2 {
        bail!(
            "--takes must be at least 2 (a reference and one more), got {}",
            opts.takes
        );
    }
    if opts.cycles < 1 {
        bail!("--cycles must be at least 1");
    }
    if !(opts.cycle_period_s.is_finite() && opts.cycle_period_s > 0.5) {
        bail!(
            "the operator's cycle period must be above 0.5 s, got {}",
            opts.cycle_period_s
        );
    }
    let dir = &opts.out_dir;
    let logs = dir.join("logs");
    let takes_dir = dir.join("takes");
    let fig_dir = dir.join("figures");
    for d in [&logs, &takes_dir, &fig_dir] {
        std::fs::create_dir_all(d).with_context(|| format!("cannot create {}", d.display()))?;
    }
    let cfg = Config::default();
    let world = WorldConfig::default();
    let operator = OperatorConfig {
        cycle_period_s: opts.cycle_period_s,
        ..OperatorConfig::default()
    };
    let record_log = logs.join("record.rlog");
    let run_log = logs.join("run.rlog");

    // 1. Record.
    let specs = record_script(opts.takes);
    // Hold still first: teleoperation engages once the master has been still.
    let mut script = vec![Action::Idle(3.0)];
    for (_, a) in &specs {
        script.push(*a);
        script.push(Action::Idle(1.0));
    }
    progress(Progress::Begin {
        stage: Stage::Record,
        what: format!(
            "recording {} takes by teleoperation{}",
            opts.takes,
            if opts.network {
                " (network backend on loopback)"
            } else {
                ""
            }
        ),
        steps: script.len() as u64,
    });
    let rec = session(
        &cfg,
        world,
        operator,
        opts.seed,
        opts,
        script,
        None,
        None,
        Idle,
        &record_log,
        "reprise demo: recording session",
        progress,
    )
    .context("stage `record` failed")?;
    let (takes, log_frames_s) = (|| -> Result<(Vec<RecordedTake>, f64)> {
        let log = read_log(&record_log)?;
        let mut takes = Vec::new();
        for t in &log.takes {
            let frames = log.take_frames(t.index)?;
            let csv = takes_dir.join(format!("take{}.csv", t.index));
            takes.push(take_from_frames(frames, t.index, &csv)?);
        }
        let s = log.frames.last().map(|f| f.time_s()).unwrap_or(0.0);
        Ok((takes, s))
    })()
    .context("stage `record` failed: reading the takes back")?;
    if takes.len() != opts.takes {
        bail!(
            "stage `record` failed: {} takes recorded, {} expected",
            takes.len(),
            opts.takes
        );
    }
    progress(Progress::End {
        stage: Stage::Record,
        message: format!(
            "{} takes recorded ({:.1} s simulated)",
            takes.len(),
            log_frames_s
        ),
    });

    // 2. Learn.
    progress(Progress::Begin {
        stage: Stage::Learn,
        what: "learning the skill (em-dmp)".into(),
        steps: 0,
    });
    let reference = takes.len() - 1;
    let demos: Vec<Demonstration> = takes.iter().map(|t| t.demo.clone()).collect();
    let learned: Learned = learn(
        &demos,
        &crate::experiment::learn_options(Method::EmDmp, reference),
        &mut |_| {},
    )
    .context("stage `learn` failed")?;
    let skill_path = dir.join("skill.rskill");
    let skill_json = dir.join("skill.json");
    reprise_learn::skill_file::save(&learned.skill, &skill_path, Format::Binary)
        .and_then(|_| reprise_learn::skill_file::save(&learned.skill, &skill_json, Format::Json))
        .context("stage `learn` failed: saving the skill")?;
    // The run uses the skill as loaded back from its file, as `reprise run` would.
    let skill = reprise_learn::skill_file::load(&skill_path)
        .context("stage `learn` failed: loading the skill back")?;
    let period_s = skill.reference_period_s;
    progress(Progress::End {
        stage: Stage::Learn,
        message: format!(
            "skill learned: period {period_s:.2} s, {:?} component(s)",
            skill.summary.components
        ),
    });

    // 3. Run with a takeover.
    let k = opts.cycles.div_ceil(2);
    let second = opts.cycles - k + 1;
    progress(Progress::Begin {
        stage: Stage::Run,
        what: format!(
            "running the skill through the supervisor ({} + {} cycles, takeover in cycle {k})",
            opts.cycles, second
        ),
        steps: takeover_script(&cfg, &world, &operator, period_s, opts.cycles).len() as u64,
    });
    let run = handover_session(
        &cfg,
        world,
        operator,
        opts.seed.wrapping_add(1),
        opts,
        &skill,
        &run_log,
        progress,
    )
    .context("stage `run` failed")?;
    let log = read_log(&run_log).context("stage `run` failed: reading the log back")?;
    let sim_time_s = log_frames_s + log.frames.last().map(|f| f.time_s()).unwrap_or(0.0);
    let runs = autonomous_runs(&log.frames);
    let asked = [opts.cycles, second];
    let segments = analysis::segments(&log.frames, period_s, Some(&world))
        .context("stage `run` failed: scoring")?
        .into_iter()
        .enumerate()
        .map(|(i, s)| SegmentSummary {
            cycles_asked: asked.get(i).copied().unwrap_or(0),
            start_m: s.start_m,
            ended_by: s.ended_by,
            skill_s: s.skill_s,
            holes_per_cycle: s.holes_per_cycle.unwrap_or_default(),
        })
        .collect::<Vec<_>>();
    let sw = switches(&log.frames, cfg.supervisor.transfer_blend_s);
    let SwitchCounts {
        takeovers,
        trips,
        worst_jump_m,
        worst_velocity_jump_mps,
    } = analysis::switch_counts(&sw);
    let clamps = analysis::clamps(&log.frames);
    progress(Progress::End {
        stage: Stage::Run,
        message: format!(
            "{} hand-over(s), {} takeover(s), worst jump {:.3} mm, {:.1} mm/s",
            segments.len(),
            takeovers,
            worst_jump_m * 1e3,
            worst_velocity_jump_mps * 1e3
        ),
    });

    // 3b. The moved plate (scenario).
    let adaptation = match opts.scenario {
        Scenario::Plain => None,
        Scenario::MovedPlate => Some(
            crate::moved_plate::run(
                opts,
                &opts.moved_plate,
                &crate::moved_plate::Learned {
                    cfg: &cfg,
                    world,
                    operator,
                    demos: &demos,
                    learn_options: crate::experiment::learn_options(Method::EmDmp, reference),
                    skill: &skill,
                },
                progress,
            )
            .context("stage `run` failed: the moved plate")?,
        ),
    };

    // 4. Report: figures, MCAP, summary.
    progress(Progress::Begin {
        stage: Stage::Report,
        what: "figures, exports, summary".into(),
        steps: 0,
    });
    let files = (|| -> Result<DemoFiles> {
        let mut figures = Vec::new();
        let tracks: Vec<plot::Track> = takes
            .iter()
            .enumerate()
            .map(|(j, t)| plot::Track::from_demo(&format!("take {j}"), &t.demo))
            .collect();
        let f = fig_dir.join("takes.svg");
        plot::takes_figure(&f, "Recorded takes", &tracks, Some(&world))?;
        figures.push(f);
        let rollout = learned
            .skill
            .rollout(None, RolloutLength::Cycles(1.0), 100.0)?;
        let f = fig_dir.join("phase.svg");
        plot::phase_figure(
            &f,
            "y against the estimated phase (em-dmp)",
            1,
            &demos,
            &learned.report,
            Some(&rollout),
        )?;
        figures.push(f);
        let rep: Vec<plot::Track> = runs
            .iter()
            .enumerate()
            .map(|(i, run)| {
                let frames = &run.frames;
                let t0 = frames.first().map(|f| f.time_ns).unwrap_or(0);
                plot::Track {
                    label: format!("hand-over {}", i + 1),
                    t_s: frames
                        .iter()
                        .map(|f| f.time_ns.saturating_sub(t0) as f64 * 1e-9)
                        .collect(),
                    x_m: frames
                        .iter()
                        .map(|f| {
                            [
                                f.slave.position_m.x,
                                f.slave.position_m.y,
                                f.slave.position_m.z,
                            ]
                        })
                        .collect(),
                }
            })
            .collect();
        let f = fig_dir.join("autonomous.svg");
        plot::reproductions_figure(&f, "Autonomous cycles on the simulated slave", &rep, &world)?;
        figures.push(f);
        let mut mcap = Vec::new();
        for (l, skill) in [(&record_log, None), (&run_log, Some(&learned.skill))] {
            let out = l.with_extension("mcap");
            crate::viewing::export_mcap(l, &out, skill)?;
            mcap.push(out);
        }
        if let Some((_, f)) = &adaptation {
            figures.push(f.clone());
        }
        Ok(DemoFiles {
            dir: dir.clone(),
            record_log: record_log.clone(),
            run_log: run_log.clone(),
            skill: skill_path.clone(),
            skill_json: skill_json.clone(),
            mcap,
            figures,
            summary: dir.join("summary.json"),
        })
    })()
    .context("stage `report` failed")?;

    let take_summaries = (|| -> Result<Vec<TakeSummary>> {
        let mut v = Vec::new();
        for (j, t) in takes.iter().enumerate() {
            let spec = specs.get(j).map(|s| s.0).unwrap_or_default();
            let p: Vec<Vec3> = (0..t.demo.len())
                .map(|i| {
                    let c = |k: usize| {
                        t.demo
                            .columns
                            .get(k)
                            .and_then(|c| c.get(i))
                            .copied()
                            .unwrap_or(0.0)
                    };
                    Vec3::new(c(0), c(1), c(2))
                })
                .collect();
            let s = score_trajectory(&t.demo.t_s, &p, &world, &ScoreConfig::default())?;
            v.push(TakeSummary {
                index: t.index,
                start_hole: spec.start_hole,
                aborted: spec.abort_at.is_some(),
                duration_s: t.demo.duration_s(),
                holes: s.distinct_holes,
                recovered_span_cycles: learned
                    .report
                    .takes
                    .get(j)
                    .and_then(|r| r.spans.first())
                    .map(|s| s.span),
                true_span_cycles: span_of(&t.truth_progress_rad) / TAU,
                csv: takes_dir.join(format!("take{}.csv", t.index)),
            });
        }
        Ok(v)
    })()
    .context("stage `report` failed: scoring the takes")?;

    let autonomous_cycles = segments.iter().map(|s| s.holes_per_cycle.len()).sum();
    let cycles_with_all_four = segments
        .iter()
        .flat_map(|s| &s.holes_per_cycle)
        .filter(|h| **h == 4)
        .count();
    let link = merge_links(rec.link.as_ref(), run.link.as_ref());
    let summary = DemoSummary {
        options: opts.clone(),
        takes: take_summaries,
        method: Method::EmDmp.as_str().into(),
        skill_period_s: period_s,
        components: skill.summary.components.clone(),
        segments,
        autonomous_cycles,
        cycles_with_all_four,
        switches: sw,
        takeovers,
        worst_jump_m,
        worst_velocity_jump_mps,
        trips,
        clamps,
        record_loop: LoopSummary {
            frames_dropped: rec.frames_dropped,
            ..LoopSummary::of(&rec.stats)
        },
        run_loop: LoopSummary {
            frames_dropped: run.frames_dropped,
            ..LoopSummary::of(&run.stats)
        },
        link,
        wall_time_s: wall.elapsed().as_secs_f64(),
        sim_time_s,
        files,
        adaptation: adaptation.map(|a| a.0),
    };
    std::fs::write(
        &summary.files.summary,
        serde_json::to_string_pretty(&summary)?,
    )
    .with_context(|| {
        format!(
            "stage `report` failed: cannot write {}",
            summary.files.summary.display()
        )
    })?;
    progress(Progress::End {
        stage: Stage::Report,
        message: format!("files in {}", dir.display()),
    });
    Ok(summary)
}

fn merge_links(
    a: Option<&devices::NetStats>,
    b: Option<&devices::NetStats>,
) -> Option<LinkSummary> {
    if a.is_none() && b.is_none() {
        return None;
    }
    let mut s = LinkSummary {
        sent: 0,
        received: 0,
        lost: 0,
        late: 0,
        rejected: 0,
        states: 0,
        links_lost: 0,
        server_commands_applied: 0,
        server_watchdog_trips: 0,
        server_lost: 0,
        server_late: 0,
        server_commands_superseded: 0,
        impair_dropped: 0,
    };
    for n in [a, b].into_iter().flatten() {
        for c in &n.clients {
            s.sent += c.link.sent;
            s.received += c.link.received;
            s.lost += c.link.lost;
            s.late += c.link.late;
            s.rejected += c.link.rejected.total();
            s.states += c.states;
            s.links_lost += c.links_lost;
            s.impair_dropped +=
                c.impair.dropped_loss + c.impair.dropped_cut + c.impair.dropped_overflow;
        }
        if let Some(sv) = &n.server {
            s.server_commands_applied += sv.commands_applied;
            s.server_watchdog_trips += sv.watchdog_trips;
            s.server_lost += sv.link.lost;
            s.server_late += sv.link.late;
            s.server_commands_superseded += sv.commands_superseded;
            s.impair_dropped +=
                sv.impair.dropped_loss + sv.impair.dropped_cut + sv.impair.dropped_overflow;
        }
    }
    Some(s)
}
