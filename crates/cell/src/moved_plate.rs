//! `reprise demo --scenario moved-plate`: the cell adapts to the operator's corrections.
//!
//! After the demo's skill is learned (on the plate where the takes were recorded), the simulated
//! plate is moved by [`MovedPlate::shift_m`] and turned by [`MovedPlate::yaw_deg`] about the
//! vertical through its top centre. Then [`MovedPlate::rounds`] rounds, one session each:
//!
//! 1. the operator brings the slave above hole 0 of the moved plate and lets go; the skill's
//!    current version is offered to the supervisor, which swaps it in before the start (the
//!    `SkillSwapped` event in the round's log names the version and how it was made);
//!    `Command::Start` runs [`MovedPlate::cycles_per_round`] cycles;
//! 2. the operator watches through the camera (its delay and noise,
//!    [`reprise_sim::Action::WatchForMiss`]); at the first miss — the peg resting on the plate
//!    beside a hole — they take over, guide the peg into the hole that was missed and through
//!    the next [`MovedPlate::guided_quarters`] − 1 holes, and let go;
//! 3. the round's corrections are extracted from its log and exported like takes
//!    ([`reprise_runtime::export::takes::export_takes`]) and each is given to the cell's
//!    [`Adapter`] (mode `auto`); an accepted version runs from the next round's start.
//!
//! Every autonomous cycle is scored against the moved plate: the complete ones, and the one the
//! takeover cut short (scored up to the takeover: the holes it entered before the miss).

use crate::adapt::{envelope_of, AdaptMode, Adapter, Outcome};
use crate::analysis::{autonomous_runs, holes_per_window};
use crate::config::Config;
use crate::demo::{session, DemoOptions, Progress, Stage};
use crate::error::{Context, Result};
use crate::plot;
use reprise_hal::{DeviceInfo, Vec3};
use reprise_learn::{Demonstration, LearnOptions, Skill};
use reprise_runtime::export::csv::Signal;
use reprise_runtime::export::takes::export_takes;
use reprise_runtime::log::{read_log, Frame};
use reprise_runtime::safety::Safety;
use reprise_runtime::skill_versions::SkillVersions;
use reprise_runtime::supervisor::SkillSlot;
use reprise_sim::{score_trajectory, Action, CyclePath, OperatorConfig, ScoreConfig, WorldConfig};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::sync::Arc;

/// How the plate is moved and how long the cell works on it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MovedPlate {
    /// Translation of the plate, slave base frame, m (default (3.2, 0, −2.4) mm: 4 mm).
    pub shift_m: [f64; 3],
    /// Turn of the plate about the vertical through its top centre, degrees (default 3).
    pub yaw_deg: f64,
    /// Rounds (sessions) on the moved plate (default 4).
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
    /// The round (0-based).
    pub round: u32,
    /// Whether the operator's takeover cut it short.
    pub cut_by_takeover: bool,
}

/// What became of one correction.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CorrectionSummary {
    /// The round it was made in.
    pub round: u32,
    /// Its CSV (exported from the round's log).
    pub csv: PathBuf,
    /// Duration, s.
    pub duration_s: f64,
    /// The adapter's outcome.
    pub outcome: Outcome,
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
    /// The round logs.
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

/// The operator's script of one round: bring the slave above hole 0 of `world`, let go, watch
/// for a miss over the cycles (taking over and guiding the peg into the missed hole), let go.
fn round_script(
    cfg: &Config,
    world: &WorldConfig,
    operator: &OperatorConfig,
    period_s: f64,
    cycles: u32,
    quarters: u32,
) -> Vec<Action> {
    let start_m = CyclePath::new(*world, operator.cycle).position_at(0.0);
    vec![
        Action::Idle(3.0),
        Action::MoveTo(start_m),
        Action::Idle(1.0),
        Action::Release,
        Action::WatchForMiss {
            timeout_s: cfg.supervisor.executor.start_time_s + f64::from(cycles) * period_s + 2.0,
            push_n: Vec3::new(0.0, 1.5, 0.0),
            push_s: 0.4,
            quarters,
        },
        Action::Idle(0.5),
        Action::Release,
        Action::Idle(1.0),
    ]
}

/// Hands the slave to the skill once, when the operator first lets go in teleoperation; the
/// session then ends with the operator's script.
#[derive(Debug, Clone, Copy)]
struct StartOnce {
    cycles: u32,
    sent: bool,
}

impl crate::session::Driver for StartOnce {
    fn tick(
        &mut self,
        out: &reprise_runtime::TickOutput,
        operator: Option<&reprise_sim::OperatorTruth>,
        ctl: &crate::session::DriverControl,
    ) {
        let let_go = operator.is_some_and(|t| !t.gripping());
        if !self.sent
            && let_go
            && out.mode == reprise_runtime::Mode::TeleopEngaged
            && ctl.send(reprise_runtime::supervisor::Command::Start {
                cycles: Some(self.cycles),
            })
        {
            self.sent = true;
        }
    }
}

/// Holes per cycle of the first autonomous run of `frames`: the complete cycles of `period_s`,
/// then, when a takeover ended the run, the cycle it cut short; and whether the last was cut.
fn round_cycles(
    frames: &[Frame],
    period_s: f64,
    world: &WorldConfig,
) -> Result<Vec<(usize, bool)>> {
    let Some(run) = autonomous_runs(frames).into_iter().next() else {
        return Ok(Vec::new());
    };
    let full = holes_per_window(&run.frames, period_s, world)?;
    let mut out: Vec<(usize, bool)> = full.iter().map(|h| (*h, false)).collect();
    if run.ended_by == "takeover" {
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
            out.push((s.distinct_holes, true));
        }
    }
    Ok(out)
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

/// Runs the moved-plate rounds (module docs) with the output in `opts.out_dir`; also draws the
/// figure of the first and last rounds' cycles against the moved plate.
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
    let versions_log = dir.join("moved-plate.rlog");
    let versions = Arc::new(
        SkillVersions::new(
            &versions_log,
            Arc::new(SkillSlot::new()),
            learned.skill,
            learned.demos.iter().map(|d| d.name.clone()).collect(),
        )
        .map_err(crate::error::CellError::other)?,
    );
    let safety = Safety::new(
        &cfg.safety,
        &DeviceInfo::phantom_premium_15a("slave", "sim"),
        &DeviceInfo::phantom_omni("master", "sim"),
    )
    .map_err(crate::error::CellError::other)?;
    let mut adapter = Adapter::new(
        crate::adapt::AdaptConfig {
            mode: AdaptMode::Auto,
            ..cfg.adapt
        },
        learned.demos.to_vec(),
        learned.learn_options.clone(),
        versions.clone(),
        1,
        envelope_of(&safety, &cfg.safety),
    )?;
    let mut methods: Vec<(u32, Option<String>)> = vec![(1, None)];
    let mut cycles_out = Vec::new();
    let mut outcomes = Vec::new();
    let mut logs = Vec::new();
    let mut tracks = Vec::new();
    progress(Progress::Begin {
        stage: Stage::Run,
        what: format!(
            "moved plate ({:.1} mm, {:.1}°): {} rounds of {cycles} cycles",
            plate.shift_norm_m() * 1e3,
            plate.yaw_deg,
            plate.rounds
        ),
        steps: 0,
    });
    for round in 0..plate.rounds {
        let version = adapter.current();
        let skill = versions.skill(version).ok_or_else(|| {
            crate::error::CellError::Invalid(format!("skill version {version} is not recorded"))
        })?;
        let adapted = methods
            .iter()
            .find(|(v, _)| *v == version)
            .and_then(|(_, m)| m.clone());
        let log_path = dir.join(format!("round{round}.rlog"));
        let script = round_script(
            cfg,
            &moved,
            &learned.operator,
            period_s,
            cycles,
            plate.guided_quarters,
        );
        session(
            cfg,
            moved,
            learned.operator,
            opts.seed.wrapping_add(100 + u64::from(round)),
            opts,
            script,
            Some(learned.skill),
            Some((version, &skill, adapted.as_deref())),
            StartOnce {
                cycles,
                sent: false,
            },
            &log_path,
            "reprise demo: moved plate",
            progress,
        )
        .with_context(|| format!("moved plate, round {round}"))?;
        let log = read_log(&log_path)?;
        for (holes, cut) in round_cycles(&log.frames, period_s, &moved)? {
            cycles_out.push(AdaptedCycle {
                holes,
                skill_version: version,
                adapted: adapted.clone(),
                round,
                cut_by_takeover: cut,
            });
        }
        if round == 0 || round + 1 == plate.rounds {
            if let Some(run) = autonomous_runs(&log.frames).first() {
                let t0 = run.frames.first().map(|f| f.time_ns).unwrap_or(0);
                tracks.push(plot::Track {
                    label: format!("round {} (skill v{version})", round + 1),
                    t_s: run
                        .frames
                        .iter()
                        .map(|f| f.time_ns.saturating_sub(t0) as f64 * 1e-9)
                        .collect(),
                    x_m: run
                        .frames
                        .iter()
                        .map(|f| f.slave.position_m.into())
                        .collect(),
                });
            }
        }
        let takes_dir = dir.join(format!("round{round}-takes"));
        let manifest = export_takes(&log, &log_path, Signal::SlavePosition, &takes_dir, true)?;
        let start = log
            .frames
            .last()
            .map(|f| f.slave.position_m.into())
            .unwrap_or_default();
        for seg in manifest
            .segments
            .iter()
            .filter(|s| s.kind == reprise_runtime::export::takes::SegmentKind::Correction)
        {
            let Some(file) = &seg.file else { continue };
            let csv = takes_dir.join(file);
            let demo = Demonstration::from_csv_path(&csv)?;
            let outcome = adapter.correct(demo, start)?;
            if let Outcome::Accepted {
                version, method, ..
            } = &outcome
            {
                methods.push((*version, Some(method.as_str().to_owned())));
            }
            outcomes.push(CorrectionSummary {
                round,
                csv,
                duration_s: seg.duration_s,
                outcome,
            });
        }
        logs.push(log_path);
        progress(Progress::Advance(u64::from(round + 1)));
    }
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
            logs,
            versions_manifest: dir.join("moved-plate.skills.json"),
        },
        figure,
    ))
}
