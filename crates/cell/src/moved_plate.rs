//! `reprise demo --scenario moved-plate`: the cell adapts to the operator's corrections.
//!
//! After the demo's skill is learned (on the plate where the takes were recorded), the simulated
//! plate is moved by [`MovedPlate::shift_m`] and turned by [`MovedPlate::yaw_deg`] about the
//! vertical through its top centre. Then one session, with the online adaptation of
//! `reprise run` ([`crate::session::Session::adapt_online`], mode `auto`), for
//! [`MovedPlate::rounds`] rounds:
//!
//! 1. the operator brings the slave above hole 0 of the moved plate and lets go; the skill is
//!    started for [`MovedPlate::cycles_per_round`] cycles;
//! 2. the operator watches through the camera (its delay and noise,
//!    [`reprise_sim::Action::WatchForMiss`]); at the first miss — the peg resting on the plate
//!    beside a hole — they take over, guide the peg into the hole that was missed and through
//!    the next [`MovedPlate::guided_quarters`] − 1 holes, and let go; the skill is started
//!    again from there (the next round);
//! 3. as the supervisor leaves teleoperation the correction is written beside the log and
//!    adapted to; an accepted version is swapped in during that start's fade-in (the
//!    `SkillSwapped` event in the log names the version and how it was made) and the
//!    decision is logged as an `Adapted` event.
//!
//! When the skill trips the safety layer instead (the peg pressed on the moved plate beside a
//! hole harder than the force limit), the supervisor holds the slave; the operator, seeing the
//! miss, grips the stylus and engages from Hold, and once teleoperation has engaged guides the
//! peg as after a takeover. That guidance is a correction too
//! ([`reprise_runtime::log::corrections`]), and the round goes on as above.
//!
//! Every autonomous cycle is scored against the moved plate: the complete ones, and the one a
//! takeover or a trip cut short (scored up to there: the holes it entered before the miss).

use crate::adapt::{AdaptConfig, AdaptMode, OnlineAdapt, Outcome};
use crate::analysis::{autonomous_runs, holes_per_window, AutonomousRun};
use crate::config::Config;
use crate::demo::{session, DemoOptions, Progress, Stage};
use crate::error::{Context, Result};
use crate::plot;
use crate::session::HandOver;
use reprise_hal::Vec3;
use reprise_learn::{Demonstration, LearnOptions, Skill};
use reprise_runtime::log::{read_log, Frame};
use reprise_runtime::tick::{Event, SkillMethod};
use reprise_sim::{score_trajectory, Action, CyclePath, OperatorConfig, ScoreConfig, WorldConfig};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// How the plate is moved and how long the cell works on it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MovedPlate {
    /// Translation of the plate, slave base frame, m (default (3.2, 0, −2.4) mm: 4 mm).
    pub shift_m: [f64; 3],
    /// Turn of the plate about the vertical through its top centre, degrees (default 3).
    pub yaw_deg: f64,
    /// Rounds on the moved plate, all in one session (default 4): each is one start of the
    /// skill that the operator watches, taking over at a miss.
    pub rounds: u32,
    /// Cycles the skill is started for in each round (default 2).
    pub cycles_per_round: u32,
    /// Quarters of the cycle the operator guides from above the missed hole (default 2: into
    /// the missed hole and the next one; one hole alone leaves the turn poorly determined).
    pub guided_quarters: u32,
}

impl Default for MovedPlate {
    fn default() -> Self {
        Self {
            shift_m: [0.0032, 0.0, -0.0024],
            yaw_deg: 3.0,
            rounds: 4,
            cycles_per_round: 2,
            guided_quarters: 2,
        }
    }
}

impl MovedPlate {
    /// `world` with the plate moved.
    pub fn apply(&self, world: &WorldConfig) -> WorldConfig {
        let mut w = *world;
        w.plate.top_centre_m += Vec3::from(self.shift_m);
        w.plate.yaw_rad += self.yaw_deg.to_radians();
        w
    }

    /// Length of the translation, m.
    pub fn shift_norm_m(&self) -> f64 {
        Vec3::from(self.shift_m).norm()
    }
}

/// One autonomous cycle on the moved plate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AdaptedCycle {
    /// Distinct holes entered (0–4).
    pub holes: usize,
    /// The skill version that ran it.
    pub skill_version: u32,
    /// The adaptation that made that version (`re-register`, `re-learn`), `None` for the
    /// learned skill.
    pub adapted: Option<String>,
    /// The round: the start of the skill it belongs to (0-based).
    pub round: u32,
    /// Whether the operator's takeover cut it short.
    pub cut_by_takeover: bool,
    /// Whether a trip of the safety layer cut it short (summaries written before this field
    /// existed read back as `false`).
    #[serde(default)]
    pub cut_by_trip: bool,
}

/// What became of one correction.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CorrectionSummary {
    /// The round it was made in (the start of the skill it took over from).
    pub round: u32,
    /// Its CSV, written beside the log as it closed.
    pub csv: PathBuf,
    /// Duration, s.
    pub duration_s: f64,
    /// Loop time at which it began, s.
    pub start_s: f64,
    /// The adapter's outcome (an error message when the adaptation failed).
    pub outcome: std::result::Result<Outcome, String>,
}

/// The `adaptation` object of the moved-plate scenario's summary.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AdaptationSummary {
    /// How the plate was moved.
    pub plate: MovedPlate,
    /// Every autonomous cycle, in order.
    pub cycles: Vec<AdaptedCycle>,
    /// Corrections made by the operator.
    pub corrections: usize,
    /// What each correction led to.
    pub outcomes: Vec<CorrectionSummary>,
    /// Holes per cycle of the first round (the learned skill on the moved plate).
    pub holes_before: usize,
    /// Holes per cycle of the last cycle.
    pub holes_after: usize,
    /// Corrections made before the first cycle of the first run of 4/4 cycles that lasts to the
    /// end (`None`: the last cycle missed).
    pub corrections_until_recovered: Option<usize>,
    /// The session's log (one session for every round).
    pub logs: Vec<PathBuf>,
    /// The versions' manifest (`STEM.skills.json` beside the versions).
    pub versions_manifest: PathBuf,
}

impl AdaptationSummary {
    /// One line: "plate moved 4.0 mm, 3.0°: 0/4 holes → 4/4 after 2 corrections".
    pub fn line(&self) -> String {
        let after = match self.corrections_until_recovered {
            Some(n) => format!("4/4 after {n} correction{}", if n == 1 { "" } else { "s" }),
            None => format!(
                "{}/4 in the last cycle after {} correction{} (not recovered)",
                self.holes_after,
                self.corrections,
                if self.corrections == 1 { "" } else { "s" }
            ),
        };
        format!(
            "plate moved {:.1} mm, {:.1}°: {}/4 holes → {after}",
            self.plate.shift_norm_m() * 1e3,
            self.plate.yaw_deg,
            self.holes_before
        )
    }
}

/// The operator's script of the session: bring the slave above hole 0 of `world`, let go,
/// then `rounds` times: watch for a miss over a start of `cycles` cycles (taking over and
/// guiding the peg into the missed hole), let go.
fn script(
    cfg: &Config,
    world: &WorldConfig,
    operator: &OperatorConfig,
    period_s: f64,
    plate: &MovedPlate,
) -> Vec<Action> {
    let start_m = CyclePath::new(*world, operator.cycle).position_at(0.0);
    let cycles = plate.cycles_per_round.max(1);
    let mut s = vec![
        Action::Idle(3.0),
        Action::MoveTo(start_m),
        Action::Idle(1.0),
        Action::Release,
    ];
    for _ in 0..plate.rounds.max(1) {
        s.extend([
            Action::WatchForMiss {
                timeout_s: cfg.supervisor.executor.start_time_s
                    + f64::from(cycles) * period_s
                    + 2.0,
                push_n: Vec3::new(0.0, 1.5, 0.0),
                push_s: 0.4,
                quarters: plate.guided_quarters,
            },
            Action::Idle(0.5),
            Action::Release,
        ]);
    }
    s.push(Action::Idle(1.0));
    s
}

/// What cut an autonomous cycle short.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Cut {
    No,
    Takeover,
    Trip,
}

/// Holes per cycle of one autonomous run: the complete cycles of `period_s`, then, when a
/// takeover or a trip ended the run, the cycle it cut short; with the time of each cycle's
/// middle from the run's start, s, and what cut it ([`Cut`]).
fn run_cycles(
    run: &AutonomousRun<'_>,
    period_s: f64,
    world: &WorldConfig,
) -> Result<Vec<(usize, f64, Cut)>> {
    let full = holes_per_window(&run.frames, period_s, world)?;
    let mut out: Vec<(usize, f64, Cut)> = full
        .iter()
        .enumerate()
        .map(|(i, h)| (*h, (i as f64 + 0.5) * period_s, Cut::No))
        .collect();
    let cut = if run.ended_by == "takeover" {
        Cut::Takeover
    } else if run.ended_by.starts_with("trip") {
        Cut::Trip
    } else {
        Cut::No
    };
    if cut != Cut::No {
        let t0 = run.frames.first().map(|f| f.time_ns).unwrap_or(0);
        let from_s = full.len() as f64 * period_s;
        let rest: Vec<&&Frame> = run
            .frames
            .iter()
            .filter(|f| f.time_ns.saturating_sub(t0) as f64 * 1e-9 >= from_s)
            .collect();
        if rest.len() > 1 {
            let t: Vec<f64> = rest.iter().map(|f| f.time_s()).collect();
            let p: Vec<Vec3> = rest.iter().map(|f| f.slave.position_m).collect();
            let s = score_trajectory(&t, &p, world, &ScoreConfig::default())?;
            let span_s = t.last().copied().unwrap_or(0.0) - t.first().copied().unwrap_or(0.0);
            let mid = from_s + span_s / 2.0;
            out.push((s.distinct_holes, mid, cut));
        }
    }
    Ok(out)
}

/// The skill version (and how it was made) commanding each frame of `frames`, from the
/// `SkillSwapped` events (version 1, the learned skill, until the first).
fn versions_by_frame(frames: &[Frame]) -> Vec<(u32, SkillMethod)> {
    let mut cur = (1, SkillMethod::Loaded);
    frames
        .iter()
        .map(|f| {
            for e in f.events.iter() {
                if let Event::SkillSwapped { version, method } = e {
                    cur = (*version, *method);
                }
            }
            cur
        })
        .collect()
}

/// Everything the scenario needs from the plain demo.
pub struct Learned<'a> {
    /// The cell's configuration.
    pub cfg: &'a Config,
    /// The world the takes were recorded in.
    pub world: WorldConfig,
    /// The operator.
    pub operator: OperatorConfig,
    /// The takes learned from.
    pub demos: &'a [Demonstration],
    /// The options they were learned with.
    pub learn_options: LearnOptions,
    /// The skill learned.
    pub skill: &'a Skill,
}

/// Runs the moved-plate session (module docs) with the output in `opts.out_dir`; also draws
/// the figure of the first and last rounds' cycles against the moved plate.
pub fn run(
    opts: &DemoOptions,
    plate: &MovedPlate,
    learned: &Learned<'_>,
    progress: &mut dyn FnMut(Progress),
) -> Result<(AdaptationSummary, PathBuf)> {
    let dir = opts.out_dir.join("moved-plate");
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let cfg = learned.cfg;
    let moved = plate.apply(&learned.world);
    moved.validate().map_err(crate::error::CellError::other)?;
    let period_s = learned.skill.reference_period_s;
    let cycles = plate.cycles_per_round.max(1);
    let rounds = plate.rounds.max(1);
    let log_path = dir.join("moved-plate.rlog");
    for stale in std::fs::read_dir(&dir).into_iter().flatten().flatten() {
        // A previous run's versions and corrections would be mistaken for this one's.
        let name = stale.file_name();
        if name.to_string_lossy().starts_with("moved-plate") {
            let _ = std::fs::remove_file(stale.path());
        }
    }
    progress(Progress::Begin {
        stage: Stage::Run,
        what: format!(
            "moved plate ({:.1} mm, {:.1}°): {rounds} rounds of {cycles} cycles, adapting online",
            plate.shift_norm_m() * 1e3,
            plate.yaw_deg
        ),
        steps: 0,
    });
    let adapt = AdaptConfig {
        mode: AdaptMode::Auto,
        ..cfg.adapt
    };
    let out = session(
        cfg,
        moved,
        learned.operator,
        opts.seed.wrapping_add(100),
        opts,
        script(cfg, &moved, &learned.operator, period_s, plate),
        Some(learned.skill),
        Some(OnlineAdapt {
            cfg: &adapt,
            originals: learned.demos,
            learn_options: learned.learn_options.clone(),
        }),
        HandOver::new(&vec![cycles; rounds as usize]).engaging_from_hold(),
        &log_path,
        "reprise demo: moved plate",
        progress,
    )
    .context("moved plate")?;
    let log = read_log(&log_path)?;
    let by_frame = versions_by_frame(&log.frames);
    let index_of = |f: &Frame| log.frames.iter().position(|g| g.tick == f.tick);
    let runs = autonomous_runs(&log.frames);
    let mut cycles_out = Vec::new();
    for (round, r) in runs.iter().enumerate() {
        let Some(first) = r.frames.first() else {
            continue;
        };
        let first_i = index_of(first).unwrap_or(0);
        for (holes, mid_s, cut) in run_cycles(r, period_s, &moved)? {
            let at = r
                .frames
                .iter()
                .position(|f| f.time_ns.saturating_sub(first.time_ns) as f64 * 1e-9 >= mid_s)
                .unwrap_or(r.frames.len().saturating_sub(1));
            let (version, method) = r
                .frames
                .get(at)
                .and_then(|f| index_of(f))
                .or(Some(first_i))
                .and_then(|i| by_frame.get(i).copied())
                .unwrap_or((1, SkillMethod::Loaded));
            cycles_out.push(AdaptedCycle {
                holes,
                skill_version: version,
                adapted: (version > 1).then(|| method.as_str().to_owned()),
                round: round as u32,
                cut_by_takeover: cut == Cut::Takeover,
                cut_by_trip: cut == Cut::Trip,
            });
        }
    }
    let tracks = [runs.first(), runs.last()]
        .into_iter()
        .flatten()
        .enumerate()
        .filter(|(k, _)| *k == 0 || runs.len() > 1)
        .map(|(k, r)| {
            let t0 = r.frames.first().map(|f| f.time_ns).unwrap_or(0);
            let v = r
                .frames
                .last()
                .and_then(|f| index_of(f))
                .and_then(|i| by_frame.get(i))
                .map_or(1, |v| v.0);
            plot::Track {
                label: format!("round {} (skill v{v})", if k == 0 { 1 } else { runs.len() }),
                t_s: r
                    .frames
                    .iter()
                    .map(|f| f.time_ns.saturating_sub(t0) as f64 * 1e-9)
                    .collect(),
                x_m: r.frames.iter().map(|f| f.slave.position_m.into()).collect(),
            }
        })
        .collect::<Vec<_>>();
    // Each decision with its correction's place in the log (same rule, same numbering).
    let corrections = log.corrections();
    let run_starts: Vec<u64> = runs
        .iter()
        .filter_map(|r| r.frames.first().map(|f| f.time_ns))
        .collect();
    let outcomes: Vec<CorrectionSummary> = out
        .adaptation
        .iter()
        .map(|d| {
            let span = d
                .correction
                .strip_suffix(".csv")
                .and_then(|n| n.rsplit_once("-correction"))
                .and_then(|(_, k)| k.parse::<usize>().ok())
                .and_then(|k| corrections.get(k));
            let start_ns = span.map_or(0, |c| c.span.start_time_ns);
            CorrectionSummary {
                round: run_starts
                    .iter()
                    .filter(|t| **t <= start_ns)
                    .count()
                    .saturating_sub(1) as u32,
                csv: dir.join(&d.correction),
                duration_s: d.duration_s,
                start_s: start_ns as f64 * 1e-9,
                outcome: d.outcome.clone(),
            }
        })
        .collect();
    let holes_before = cycles_out.first().map(|c| c.holes).unwrap_or(0);
    let holes_after = cycles_out.last().map(|c| c.holes).unwrap_or(0);
    // The last run of 4/4 cycles: corrections made before it began.
    let recovered_from = cycles_out
        .iter()
        .rposition(|c| c.holes < 4)
        .map_or(0, |i| i + 1);
    let corrections_until_recovered = cycles_out
        .get(recovered_from)
        .map(|c| outcomes.iter().filter(|o| o.round < c.round).count());
    let figure = opts.out_dir.join("figures").join("moved-plate.svg");
    plot::reproductions_figure(
        &figure,
        "Cycles on the moved plate: the learned skill (first round) and the adapted one (last)",
        &tracks,
        &moved,
    )?;
    progress(Progress::End {
        stage: Stage::Run,
        message: format!("{} corrections", outcomes.len()),
    });
    Ok((
        AdaptationSummary {
            plate: *plate,
            corrections: outcomes.len(),
            cycles: cycles_out,
            outcomes,
            holes_before,
            holes_after,
            corrections_until_recovered,
            logs: vec![log_path],
            versions_manifest: dir.join("moved-plate.skills.json"),
        },
        figure,
    ))
}
