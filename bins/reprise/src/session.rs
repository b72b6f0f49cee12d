//! Simulated sessions through the real runtime: a recording session (the simulated operator
//! teleoperates, the loop records, as `reprise record` does) and a skill run (the operator hands
//! the slave to a learned skill through the supervisor's autonomous mode, the loop records).
//!
//! Both build the simulated Omni and Premium 1.5A on a [`VirtualClock`], the [`Supervisor`] of the
//! configuration, a [`Recorder`] writing a log file, and run the one [`ControlLoop`] on its own
//! thread; what they return is read back from the log they wrote (takes exported as the
//! demonstration CSV that `reprise export` writes), so the pipeline is exactly the one a user
//! drives by hand: `reprise record` → `reprise export` → `reprise learn` → `reprise run`.
//!
//! The probe records the operator's ground truth in the log's `aux` channel (as `reprise record`
//! does): `[phase (rad), take in progress (0/1), phase travelled since the take started (rad),
//! script action index]`.
//!
//! ```no_run
//! use reprise::session::{SimCell, record_takes, run_skill};
//! use reprise_sim::{Action, TakeSpec};
//! # fn main() -> anyhow::Result<()> {
//! let cell = SimCell::default();
//! let script = vec![Action::Idle(1.0), Action::Take(TakeSpec::default()), Action::Idle(1.0)];
//! let rec = record_takes(&cell, script, std::path::Path::new("rec.rlog"))?;
//! println!("{} take(s)", rec.takes.len());
//! # Ok(()) }
//! ```

use anyhow::{bail, Context, Result};
use reprise_hal::{Device, Vec3};
use reprise_learn::{Demonstration, Skill};
use reprise_runtime::executor::LearnedSkill;
use reprise_runtime::export::csv::{write_take_csv, Signal};
use reprise_runtime::log::{read_log, Frame, LogHeader};
use reprise_runtime::supervisor::{Command, Supervisor};
use reprise_runtime::{
    Clock, Config, ControlLoop, Mode, Recorder, RecorderConfig, RunLimit, TickInput, TickOutput,
    VirtualClock,
};
use reprise_sim::{
    Action, OperatorConfig, OperatorTruth, SimMaster, SimMasterConfig, SimOperator, SimSlave,
    SimSlaveConfig, WorldConfig,
};
use std::path::{Path, PathBuf};

/// Names of the `aux` channel the session probes write.
pub const AUX_NAMES: [&str; 4] = [
    "operator-phase-rad",
    "operator-take-in-progress",
    "operator-take-progress-rad",
    "operator-action-index",
];

/// A simulated cell: runtime configuration, world, operator habits and the seed of everything
/// random in it.
#[derive(Debug, Clone, Default)]
pub struct SimCell {
    /// Runtime configuration (`[teleop]`, `[safety]`, `[supervisor]`, `[loop]`, `[recording]`);
    /// the loop always runs on virtual time here.
    pub config: Config,
    /// The peg-in-hole world.
    pub world: WorldConfig,
    /// The simulated operator's habits.
    pub operator: OperatorConfig,
    /// Seed of the operator (and the camera it watches through).
    pub seed: u64,
}

/// One demonstration take read back from a recording.
#[derive(Debug, Clone)]
pub struct RecordedTake {
    /// Take number in the log.
    pub index: usize,
    /// The take as `reprise export` writes it: slave tip position `t,x,y,z`, m.
    pub demo: Demonstration,
    /// The operator's intended phase at each row, rad in `[0, 2π)` (0: above hole 0).
    pub truth_phase_rad: Vec<f64>,
    /// Phase the operator had travelled since the take started, at each row, rad.
    pub truth_progress_rad: Vec<f64>,
}

/// What a recording session produced.
#[derive(Debug, Clone)]
pub struct Recording {
    /// The log written.
    pub log: PathBuf,
    /// Loop ticks run.
    pub ticks: u64,
    /// Frames the recorder could not queue (0 on virtual time).
    pub frames_dropped: u64,
    /// The takes, in order.
    pub takes: Vec<RecordedTake>,
}

/// What a skill run produced (the autonomous part of the log).
#[derive(Debug, Clone)]
pub struct SkillRun {
    /// The log written.
    pub log: PathBuf,
    /// Time of each autonomous frame from the first one, s.
    pub t_s: Vec<f64>,
    /// Measured slave tip position of each autonomous frame, m.
    pub position_m: Vec<Vec3>,
    /// Mode of each autonomous frame (starting, running, finishing).
    pub mode: Vec<Mode>,
    /// Where the slave was when the skill was started, m.
    pub start_m: Vec3,
    /// Whether the skill ran its cycles to the end (back in teleoperation afterwards) rather than
    /// being cut short (hold, takeover, time limit).
    pub completed: bool,
    /// The mode the run ended in.
    pub final_mode: Mode,
}

impl SkillRun {
    /// Times and positions of the frames in which the skill itself commanded the slave
    /// (starting and running; not the approach to the rest point).
    pub fn skill_part(&self) -> (Vec<f64>, Vec<Vec3>) {
        self.t_s
            .iter()
            .zip(&self.position_m)
            .zip(&self.mode)
            .filter(|(_, m)| matches!(m, Mode::AutoStarting | Mode::AutoRunning))
            .map(|((t, p), _)| (*t, *p))
            .unzip()
    }
}

/// The simulated devices of `cell` on `clock`'s time, started, the operator playing `script`.
fn devices(
    cell: &SimCell,
    clock: &VirtualClock,
    script: Vec<Action>,
) -> Result<(SimMaster, SimSlave, OperatorTruth)> {
    let slave_cfg = SimSlaveConfig::default();
    // The stylus starts where the operator's map puts the slave's start, not in the inkwell: the
    // supervisor captures the master-to-slave offset when teleoperation engages, and from the
    // inkwell that offset leaves two of the holes beyond the Omni's stops.
    let master_cfg = SimMasterConfig {
        initial_position_m: Some(
            cell.operator
                .map
                .inverse_position(&slave_cfg.initial_position_m),
        ),
        ..SimMasterConfig::default()
    };
    let mut slave = SimSlave::new(slave_cfg, cell.world, clock.time_source())
        .context("cannot build the simulated slave")?;
    let operator = SimOperator::new(cell.operator, cell.world, slave.view(), script, cell.seed);
    let truth = operator.truth();
    let mut master = SimMaster::new(master_cfg, clock.time_source())
        .context("cannot build the simulated master")?
        .with_driver(Box::new(operator));
    master
        .start()
        .context("cannot start the simulated master")?;
    slave.start().context("cannot start the simulated slave")?;
    Ok((master, slave, truth))
}

/// The loop of a simulated session on `clock`, recording into `log_path` (which must not exist)
/// under a header that names the cell and `notes`.
fn recorded_loop(
    cell: &SimCell,
    (master, slave, supervisor, clock): (SimMaster, SimSlave, Supervisor, VirtualClock),
    log_path: &Path,
    notes: &str,
) -> Result<(ControlLoop<SimMaster, SimSlave, Supervisor>, Recorder)> {
    let hdr = header(cell, &master, &slave, notes)?;
    let (recorder, sink) = Recorder::create(
        log_path,
        &hdr,
        &RecorderConfig::from(&cell.config.recording),
    )
    .with_context(|| format!("cannot create the log {}", log_path.display()))?;
    let lp = ControlLoop::new(
        master,
        slave,
        supervisor,
        Box::new(clock),
        cell.config.control_loop.clone(),
    )
    .with_recorder(sink);
    Ok((lp, recorder))
}

fn header(cell: &SimCell, master: &SimMaster, slave: &SimSlave, notes: &str) -> Result<LogHeader> {
    let mut h = LogHeader::new(
        master.info().clone(),
        slave.info().clone(),
        cell.config.control_loop.rate_hz,
        "virtual",
    );
    h.start_time_unix_ns = None; // virtual runs: same seed, same bytes
    h.config = serde_json::to_value(&cell.config)?;
    h.notes = notes.to_string();
    h.aux_names = AUX_NAMES.map(String::from);
    Ok(h)
}

/// The simulator's ground truth recorded in each frame's `aux` channel (see `AUX_NAMES`).
pub(crate) fn truth_aux(t: &OperatorTruth) -> [f64; 4] {
    [
        t.phase_rad(),
        f64::from(u8::from(t.take_in_progress())),
        t.take_progress_rad(),
        t.action_index() as f64,
    ]
}

/// Longest a script can take, s: a generous bound from the cycles and moves it asks for, so that a
/// stuck operator cannot hang a session.
pub(crate) fn script_bound_s(script: &[Action], op: &OperatorConfig) -> f64 {
    script
        .iter()
        .map(|a| match a {
            Action::Take(t) => {
                let speed = t.speed.unwrap_or(0.5).max(0.2);
                f64::from(t.cycles.max(1))
                    * (op.cycle_period_s / speed
                        + op.habits.max_extra_per_cycle_s(op.cycle_period_s) / speed.min(1.0))
                    + 4.0 * op.align_timeout_s
                    + 3.0 * op.arrive_timeout_s
                    + 5.0
            }
            Action::Idle(s) => s.max(0.0),
            Action::PressButton { duration_s, .. } => duration_s.max(0.0) + 1.0,
            Action::Grab { push_s, .. } => push_s.max(0.0) + 1.0,
            Action::Release => 1.0,
            Action::MoveTo(_) => op.arrive_timeout_s + 5.0,
        })
        .sum::<f64>()
        + 10.0
}

/// Records a teleoperation session: the simulated operator plays `script` through the loop and
/// supervisor (teleoperation), the recorder writes `log_path` (which must not exist), and the
/// takes are read back from it. Ends when the script is done.
pub fn record_takes(cell: &SimCell, script: Vec<Action>, log_path: &Path) -> Result<Recording> {
    let bound_s = script_bound_s(&script, &cell.operator);
    let clock = VirtualClock::new();
    let (master, slave, truth) = devices(cell, &clock, script)?;
    let supervisor = Supervisor::new(&cell.config, master.info(), slave.info())?;
    let (lp, recorder) = recorded_loop(
        cell,
        (master, slave, supervisor, clock),
        log_path,
        "reprise experiment: recording session",
    )?;
    let stop = lp.control();
    let lp = lp.with_probe(move |_: &TickInput, _: &TickOutput| {
        if truth.finished() {
            stop.stop();
        }
        truth_aux(&truth)
    });
    let (lp, stats) = lp
        .spawn(RunLimit::duration_s(bound_s))?
        .join()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let (mut master, mut slave, _, _) = lp.into_parts();
    let _ = slave.disable();
    let _ = master.disable();
    let report = recorder.finish(Some(stats.summary()))?;
    let log = read_log(log_path)?;
    let mut takes = Vec::with_capacity(log.takes.len());
    for t in &log.takes {
        let frames = log.take_frames(t.index)?;
        takes.push(take_from_frames(frames, t.index, log_path)?);
    }
    Ok(Recording {
        log: log_path.to_path_buf(),
        ticks: stats.ticks,
        frames_dropped: report.frames_dropped,
        takes,
    })
}

/// A take's frames as the exported demonstration plus the ground truth of each row.
fn take_from_frames(frames: &[Frame], index: usize, log_path: &Path) -> Result<RecordedTake> {
    let mut csv = Vec::new();
    write_take_csv(frames, index, Signal::SlavePosition, &mut csv)?;
    let stem = log_path
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("take");
    take_from_csv(frames, index, &format!("{stem}-take{index}.csv"), &csv)
}

/// A take as its exported CSV bytes `csv` (named `name` in errors) read back as a
/// demonstration, with the ground truth of each row from `frames`.
pub fn take_from_csv(
    frames: &[Frame],
    index: usize,
    name: &str,
    csv: &[u8],
) -> Result<RecordedTake> {
    let demo = Demonstration::from_csv_bytes(name, csv)?;
    if demo.len() != frames.len() {
        bail!(
            "take {index}: {} rows exported from {} frames",
            demo.len(),
            frames.len()
        );
    }
    Ok(RecordedTake {
        index,
        demo,
        truth_phase_rad: frames.iter().map(|f| f.aux[0]).collect(),
        truth_progress_rad: frames.iter().map(|f| f.aux[2]).collect(),
    })
}

/// Runs `skill` on the simulated slave through the supervisor: the operator moves the slave (by
/// teleoperation) to `start_m`, lets go of the stylus, and the skill is started for `cycles`
/// cycles (`Command::Start`, as `reprise run` would send it); the executor ([`LearnedSkill`])
/// infers its start phase from the measured state and runs. The run ends when the supervisor has
/// left autonomous mode (or at a time bound). The log is written to `log_path`.
pub fn run_skill(
    cell: &SimCell,
    skill: &Skill,
    start_m: Vec3,
    cycles: u32,
    log_path: &Path,
) -> Result<SkillRun> {
    let primitive = LearnedSkill::new(skill)?;
    let run_s = skill.reference_period_s * f64::from(cycles.max(1));
    let script = vec![
        Action::Idle(3.0),
        Action::MoveTo(start_m),
        Action::Idle(1.0),
        Action::Release,
        Action::Idle(run_s * 3.0 + 20.0),
    ];
    let bound_s = script_bound_s(&script, &cell.operator);
    let clock = VirtualClock::new();
    let (master, slave, truth) = devices(cell, &clock, script)?;
    let mut supervisor = Supervisor::new(&cell.config, master.info(), slave.info())?;
    supervisor.set_skill(Box::new(primitive))?;
    let sender = supervisor.command_sender();
    let (lp, recorder) = recorded_loop(
        cell,
        (master, slave, supervisor, clock),
        log_path,
        "reprise experiment: skill run",
    )?;
    let stop = lp.control();
    let mut started = false;
    let mut seen_auto = false;
    let lp = lp.with_probe(move |_: &TickInput, out: &TickOutput| {
        let auto = matches!(
            out.mode,
            Mode::AutoStarting | Mode::AutoRunning | Mode::AutoFinishing
        );
        if !started && !truth.gripping() && out.mode == Mode::TeleopEngaged {
            // A full inbox would be retried at the next tick.
            started = sender
                .send(Command::Start {
                    cycles: Some(cycles.max(1)),
                })
                .is_ok();
        }
        if auto {
            seen_auto = true;
        } else if seen_auto {
            stop.stop();
        }
        if truth.finished() {
            stop.stop();
        }
        truth_aux(&truth)
    });
    let (lp, stats) = lp
        .spawn(RunLimit::duration_s(bound_s))?
        .join()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let (mut master, mut slave, _, _) = lp.into_parts();
    let _ = slave.disable();
    let _ = master.disable();
    recorder.finish(Some(stats.summary()))?;
    let log = read_log(log_path)?;
    let auto: Vec<&Frame> = log
        .frames
        .iter()
        .filter(|f| {
            matches!(
                f.mode,
                Mode::AutoStarting | Mode::AutoRunning | Mode::AutoFinishing
            )
        })
        .collect();
    let Some(first) = auto.first() else {
        bail!(
            "the skill never started (the run ended in {}); is the supervisor's startup `teleop`?",
            log.frames
                .last()
                .map(|f| f.mode.as_str())
                .unwrap_or("no frame")
        );
    };
    let t0 = first.time_ns;
    let final_mode = log.frames.last().map(|f| f.mode).unwrap_or(Mode::Disabled);
    Ok(SkillRun {
        log: log_path.to_path_buf(),
        t_s: auto
            .iter()
            .map(|f| f.time_ns.saturating_sub(t0) as f64 * 1e-9)
            .collect(),
        position_m: auto.iter().map(|f| f.slave.position_m).collect(),
        mode: auto.iter().map(|f| f.mode).collect(),
        start_m: first.slave.position_m,
        // Finishing hands back to teleoperation (aligning); a takeover goes straight to engaged.
        completed: final_mode == Mode::TeleopAligning
            && auto.last().is_some_and(|f| f.mode == Mode::AutoFinishing),
        final_mode,
    })
}
