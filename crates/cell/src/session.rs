//! One session runner for every verb: [`Session`] runs the one [`ControlLoop`] on its own thread
//! over the devices of a cell, with the [`Supervisor`] of the configuration and a [`Recorder`]
//! writing the log, and hands every tick to a [`Driver`] — the part that differs between
//! recording takes ([`Idle`]: the operator does everything), handing the slave over to a skill
//! and taking it back ([`HandOver`]), or anything a lab writes itself. A simulated operator's
//! script ends the session when it is done.
//!
//! On top of it, the two simulated sessions the experiment and the tests use: a recording
//! session ([`record_takes`], as `reprise record` does) and a skill run ([`run_skill`], as
//! `reprise run` does). What they return is read back from the log they wrote (takes exported as
//! the demonstration CSV that `reprise export` writes), so the pipeline is exactly the one a user
//! drives by hand: `reprise record` → `reprise export` → `reprise learn` → `reprise run`.
//!
//! With a simulated operator the session records its ground truth in the log's `aux` channel:
//! `[phase (rad), take in progress (0/1), phase travelled since the take started (rad), script
//! action index]` ([`AUX_NAMES`]).
//!
//! ```no_run
//! use reprise_cell::session::{SimCell, record_takes, run_skill};
//! use reprise_sim::{Action, TakeSpec};
//! # fn main() -> reprise_cell::Result<()> {
//! let cell = SimCell::default();
//! let script = vec![Action::Idle(1.0), Action::Take(TakeSpec::default()), Action::Idle(1.0)];
//! let rec = record_takes(&cell, script, std::path::Path::new("rec.rlog"))?;
//! println!("{} take(s)", rec.takes.len());
//! # Ok(()) }
//! ```

use crate::adapt::{envelope_of, AdaptConfig, Adapter, Decision, Online, OnlineWait};
use crate::config::Config;
use crate::devices::{self, AnyMaster, AnySlave, Devices, NetMode, NetStats};
use crate::error::{bail, CellError, Context, Result};
use reprise_hal::net::{NetLink, ServerHandle};
use reprise_hal::{Device, Vec3};
use reprise_learn::{Demonstration, Skill};
use reprise_runtime::config::LoopConfig;
use reprise_runtime::executor::LearnedSkill;
use reprise_runtime::export::csv::{write_take_csv, Signal};
use reprise_runtime::log::{read_log, Frame, LogHeader};
use reprise_runtime::skill_versions::SkillVersions;
use reprise_runtime::stats::StatsSummary;
use reprise_runtime::supervisor::SkillSlot;
use reprise_runtime::supervisor::{Command, CommandSender, StatusBoard, Supervisor};
use reprise_runtime::viz::LiveTap;
use reprise_runtime::{
    Clock, ControlLoop, LoopControl, Mode, Recorder, RecorderConfig, RecorderSink, RunLimit,
    TickInput, TickOutput, VirtualClock,
};
use reprise_sim::{Action, OperatorConfig, OperatorTruth, SimMaster, SimSlave, WorldConfig};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Names of the `aux` channel the session probes write.
pub const AUX_NAMES: [&str; 4] = [
    "operator-phase-rad",
    "operator-take-in-progress",
    "operator-take-progress-rad",
    "operator-action-index",
];

/// A simulated cell reached directly (no network): configuration, world, operator habits and
/// the seed of everything random in it.
#[derive(Debug, Clone, Default)]
pub struct SimCell {
    /// The cell's configuration; its runtime sections (`[teleop]`, `[safety]`, `[supervisor]`,
    /// `[loop]`, `[recording]`) are used, the loop always runs on virtual time here, and the
    /// devices are the simulated ones of `world`, `operator` and `seed`.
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

/// What a driver may do from inside the loop: command the supervisor, end the session.
pub struct DriverControl {
    sender: CommandSender,
    control: Arc<LoopControl>,
}

impl DriverControl {
    /// Send `cmd` to the supervisor; `false` when its inbox is full (retry at a later tick).
    pub fn send(&self, cmd: Command) -> bool {
        self.sender.send(cmd).is_ok()
    }
    /// End the session at the end of this tick.
    pub fn stop(&self) {
        self.control.stop();
    }
}

/// The part of a session that differs between verbs: called at every tick, inside the loop,
/// with what the supervisor did and the simulated operator's ground truth (when the operator is
/// simulated). It must not allocate, lock or block.
pub trait Driver: Send + 'static {
    /// One tick.
    fn tick(&mut self, out: &TickOutput, operator: Option<&OperatorTruth>, ctl: &DriverControl);
}

/// The driver of a session the operator runs alone (recording takes, teleoperation): it does
/// nothing; the session ends when the simulated operator's script is done, at its time limit or
/// when stopped.
#[derive(Debug, Clone, Copy, Default)]
pub struct Idle;

impl Driver for Idle {
    fn tick(&mut self, _: &TickOutput, _: Option<&OperatorTruth>, _: &DriverControl) {}
}

/// Hands the slave over to the loaded skill, once per entry of `cycles`: whenever the operator
/// has let go of the stylus in engaged teleoperation, `Command::Start { cycles }` (as the command
/// socket sends it); the operator takes the slave back by moving the stylus (a takeover, in the
/// operator's script) or the skill finishes; the session ends when the last hand-over has ended.
/// A hand-over that ends in a trip ends there unless [`HandOver::engaging_from_hold`] is set.
#[derive(Debug, Clone)]
pub struct HandOver {
    cycles: Vec<u32>,
    next: usize,
    stage: HandOverStage,
    engage_when_disabled: bool,
    engage_from_hold: bool,
    /// Ticks until the next `engage` may be sent from Hold.
    engage_wait: u32,
    /// In Hold, or aligning out of it.
    after_hold: bool,
}

/// Ticks between two `engage` commands sent from Hold while the operator grips the stylus
/// (one is refused while the trip's condition lasts).
const ENGAGE_RETRY_TICKS: u32 = 500;

#[derive(Debug, Clone, Copy, PartialEq)]
enum HandOverStage {
    /// Waiting for the operator to let go in teleoperation.
    Waiting,
    /// `start` sent; waiting for the autonomous modes.
    Started,
    /// The skill has the slave.
    Autonomous,
}

impl HandOver {
    /// Hand-overs of `cycles[i]` cycles each (at least one cycle each).
    pub fn new(cycles: &[u32]) -> Self {
        Self {
            cycles: cycles.iter().map(|c| (*c).max(1)).collect(),
            next: 0,
            stage: HandOverStage::Waiting,
            engage_when_disabled: false,
            engage_from_hold: false,
            engage_wait: 0,
            after_hold: false,
        }
    }

    /// Also send `engage` when the supervisor is in Hold and the operator grips the stylus: the
    /// operator, having seen the skill trip, takes the slave back from Hold (as they would press
    /// the console's engage). The teleoperation that follows is a correction
    /// ([`reprise_runtime::log::corrections`]), and the next hand-over starts when they let go.
    /// Meanwhile the console tells a simulated operator that the slave waits
    /// ([`OperatorTruth::set_slave_waits`]) until teleoperation has engaged.
    pub fn engaging_from_hold(mut self) -> Self {
        self.engage_from_hold = true;
        self
    }

    /// Also send `engage` whenever the supervisor waits in Disabled (a configuration whose
    /// startup is not teleoperation).
    pub fn engaging_when_disabled(mut self) -> Self {
        self.engage_when_disabled = true;
        self
    }
}

impl Driver for HandOver {
    fn tick(&mut self, out: &TickOutput, operator: Option<&OperatorTruth>, ctl: &DriverControl) {
        let auto = out.mode.is_autonomous();
        if self.engage_from_hold {
            self.after_hold =
                out.mode == Mode::Hold || (self.after_hold && out.mode == Mode::TeleopAligning);
            if let Some(op) = operator {
                if op.slave_waits() != self.after_hold {
                    op.set_slave_waits(self.after_hold);
                }
            }
        }
        match self.stage {
            HandOverStage::Waiting => {
                let let_go = operator.is_some_and(|t| !t.gripping());
                if let_go && out.mode == Mode::TeleopEngaged {
                    let Some(&n) = self.cycles.get(self.next) else {
                        return;
                    };
                    // A full inbox is retried at the next tick.
                    if ctl.send(Command::Start { cycles: Some(n) }) {
                        self.stage = HandOverStage::Started;
                    }
                } else if self.engage_when_disabled && out.mode == Mode::Disabled {
                    let _ = ctl.send(Command::Engage);
                } else if self.engage_from_hold
                    && out.mode == Mode::Hold
                    && operator.is_some_and(OperatorTruth::gripping)
                    && self.engage_wait == 0
                    && ctl.send(Command::Engage)
                {
                    self.engage_wait = ENGAGE_RETRY_TICKS;
                }
                self.engage_wait = self.engage_wait.saturating_sub(1);
            }
            HandOverStage::Started if auto => self.stage = HandOverStage::Autonomous,
            HandOverStage::Autonomous if !auto => {
                self.next += 1;
                self.stage = HandOverStage::Waiting;
                if self.next >= self.cycles.len() {
                    ctl.stop();
                }
            }
            _ => {}
        }
    }
}

/// What a session produced besides its log.
#[derive(Debug, Clone)]
pub struct SessionOut {
    /// The log written.
    pub log: PathBuf,
    /// Loop statistics.
    pub stats: StatsSummary,
    /// Frames written to the log.
    pub frames_written: u64,
    /// Frames the recorder dropped (0 on virtual time).
    pub frames_dropped: u64,
    /// The network path's counters, when a device is remote.
    pub link: Option<NetStats>,
    /// The online adaptation's decisions, in order (empty without [`Session::adapt_online`]).
    pub adaptation: Vec<Decision>,
    /// Times a virtual loop stopped waiting for the adaptation after
    /// [`OnlineWait::MAX_WAIT`] (0: every decision came at its reproducible tick).
    pub adapt_waits_given_up: u64,
}

/// A session of the loop over a cell's devices, built and ready to run ([`Session::run`]).
pub struct Session {
    master: AnyMaster,
    slave: AnySlave,
    supervisor: Supervisor,
    truth: Option<OperatorTruth>,
    links: Vec<NetLink>,
    server: Option<ServerHandle<SimMaster, SimSlave>>,
    lockstep: Option<devices::SharedServer>,
    clock: Box<dyn Clock>,
    loop_cfg: LoopConfig,
    recorder: Recorder,
    sink: RecorderSink,
    live: Option<LiveTap>,
    control: Arc<LoopControl>,
    log: PathBuf,
    safety: reprise_runtime::safety::SafetyConfig,
    online: Option<Online>,
}

impl Session {
    /// A session over `devices` (started) on `clock` (whose time source the devices use), with
    /// the supervisor of `cfg`, recording into `log` (which must not exist) under a header that
    /// records `cfg` and `notes`.
    pub fn new(
        cfg: &Config,
        devices: Devices,
        clock: Box<dyn Clock>,
        log: &Path,
        notes: &str,
    ) -> Result<Self> {
        let Devices {
            master,
            slave,
            truth,
            links,
            server,
            lockstep,
        } = devices;
        let supervisor = Supervisor::new(cfg.sections(), master.info(), slave.info())?;
        let mut h = LogHeader::new(
            master.info().clone(),
            slave.info().clone(),
            cfg.control_loop.rate_hz,
            clock.name(),
        );
        // Virtual runs leave the wall-clock start out so that the same seed gives the same bytes.
        h.start_time_unix_ns = if clock.is_virtual() {
            None
        } else {
            LogHeader::now_unix_ns()
        };
        h.config = serde_json::to_value(cfg)?;
        h.notes = notes.to_string();
        if truth.is_some() {
            h.aux_names = AUX_NAMES.map(String::from);
        }
        let (recorder, sink) = Recorder::create(log, &h, &RecorderConfig::from(&cfg.recording))
            .with_context(|| format!("cannot create the log {}", log.display()))?;
        Ok(Self {
            master,
            slave,
            supervisor,
            truth,
            links,
            server,
            lockstep,
            clock,
            loop_cfg: cfg.control_loop.clone(),
            recorder,
            sink,
            live: None,
            control: LoopControl::new(),
            log: log.to_path_buf(),
            safety: cfg.safety.clone(),
            online: None,
        })
    }

    /// The supervisor's skill slot (where new versions are offered).
    pub fn skill_slot(&self) -> Arc<SkillSlot> {
        self.supervisor.skill_slot()
    }

    /// Adapt the loaded `skill` (learned from `originals` with `learn_options`) to the
    /// operator's corrections while this session runs, as `cfg` says (docs/adaptation.md):
    /// `skill` becomes version 1 beside the log; every takeover until the supervisor leaves
    /// teleoperation, and every take marked with the stylus button in teleoperation, is
    /// written beside the log as it closes (read from the recorder's output, on its writer
    /// thread) and handed to the adaptation thread; an accepted version is recorded and
    /// offered to the supervisor, which swaps it in at the next cycle boundary, and every
    /// decision is logged as an `Adapted` event. On a virtual clock the loop waits for each
    /// decision (two ticks after a mode change or a stylus-button change), so a simulated run
    /// is reproducible; on a real clock it never waits. Call after [`Session::set_skill`].
    pub fn adapt_online(
        &mut self,
        cfg: &AdaptConfig,
        skill: &Skill,
        originals: Vec<Demonstration>,
        learn_options: reprise_learn::LearnOptions,
    ) -> Result<Arc<SkillVersions>> {
        let slot = self.supervisor.skill_slot();
        let inputs = if originals.is_empty() {
            skill
                .provenance
                .inputs
                .iter()
                .map(|i| i.name.clone())
                .collect()
        } else {
            originals.iter().map(|d| d.name.clone()).collect()
        };
        let versions = Arc::new(
            SkillVersions::new(&self.log, slot.clone(), skill, inputs).map_err(CellError::other)?,
        );
        self.supervisor.set_skill_version(1);
        let safety = reprise_runtime::safety::Safety::new(
            &self.safety,
            self.slave.info(),
            self.master.info(),
        )
        .map_err(CellError::other)?;
        let adapter = Adapter::new(
            *cfg,
            originals,
            learn_options,
            versions.clone(),
            1,
            envelope_of(&safety, &self.safety),
        )?;
        let (online, collector) = Online::start(adapter, versions.clone(), slot, &self.log)?;
        let mut collector = collector;
        self.recorder
            .set_observer(Box::new(move |f: &Frame| collector.push(f)));
        self.online = Some(online);
        Ok(versions)
    }

    /// Load `skill` for the supervisor to run on `start` (and for the live view to follow).
    pub fn set_skill(&mut self, skill: &Skill) -> Result<()> {
        self.supervisor
            .set_skill(Box::new(LearnedSkill::new(skill)?))?;
        if let Some(t) = &self.live {
            t.set_skill(Some(skill));
        }
        Ok(())
    }

    /// Stream this session's ticks to a live view ([`crate::viewing::start_live`]); the loop
    /// never waits for it. Call before [`Session::set_skill`] so the view follows the skill.
    pub fn set_live(&mut self, tap: LiveTap) {
        tap.set_skill(None);
        self.live = Some(tap);
    }

    /// A sender of supervisor commands (for a command socket).
    pub fn command_sender(&self) -> CommandSender {
        self.supervisor.command_sender()
    }

    /// The supervisor's status board (for a command socket).
    pub fn status_board(&self) -> Arc<StatusBoard> {
        self.supervisor.status_board()
    }

    /// The loop's control block: stop it from another thread (Ctrl-C), read live statistics.
    pub fn control(&self) -> Arc<LoopControl> {
        self.control.clone()
    }

    /// The simulated operator's ground truth, when the operator is simulated.
    pub fn operator(&self) -> Option<&OperatorTruth> {
        self.truth.as_ref()
    }

    /// Runs the loop on its own thread until `driver` or the simulated operator's script ends
    /// the session, `limit` is reached or the session is stopped; `progress` hears, every
    /// 10 ms of wall time, how many actions of the simulated operator's script are done. Then disables
    /// the devices and closes the log.
    pub fn run(
        self,
        mut driver: impl Driver,
        limit: RunLimit,
        progress: &mut dyn FnMut(u64),
    ) -> Result<SessionOut> {
        let ctl = DriverControl {
            sender: self.supervisor.command_sender(),
            control: self.control.clone(),
        };
        let truth = self.truth.clone();
        let mut online_wait = self
            .online
            .as_ref()
            .map(|o| OnlineWait::new(o.gate.clone(), self.clock.is_virtual()));
        let lp = ControlLoop::new(
            self.master,
            self.slave,
            self.supervisor,
            self.clock,
            self.loop_cfg,
        )
        .with_recorder(self.sink)
        .with_control(self.control)
        .with_probe(move |input: &TickInput, out: &TickOutput| {
            if let Some(w) = online_wait.as_mut() {
                w.tick(out.mode, input.master.buttons);
            }
            driver.tick(out, truth.as_ref(), &ctl);
            match &truth {
                Some(t) => {
                    if t.finished() {
                        ctl.stop();
                    }
                    truth_aux(t)
                }
                None => [0.0; 4],
            }
        });
        let lp = match &self.live {
            Some(t) => lp.with_live(t.sink()),
            None => lp,
        };
        let thread = lp.spawn(limit)?;
        while !thread.is_finished() {
            std::thread::sleep(std::time::Duration::from_millis(10));
            if let Some(t) = &self.truth {
                progress(t.action_index());
            }
        }
        let (lp, stats) = thread.join().map_err(CellError::other)?;
        let (mut master, mut slave, _, _) = lp.into_parts();
        let link = devices::net_stats(&self.links, self.server.as_ref(), self.lockstep.as_ref());
        let _ = slave.disable();
        let _ = master.disable();
        drop(self.server);
        let summary = stats.summary();
        let report = self.recorder.finish(Some(summary.clone()))?;
        // The recorder's observer is gone with it: the worker finishes the queued corrections.
        let (adaptation, adapt_waits_given_up) = match self.online {
            Some(o) => {
                let given_up = o.gate.waits_given_up();
                (o.worker.finish(), given_up)
            }
            None => (Vec::new(), 0),
        };
        Ok(SessionOut {
            adaptation,
            adapt_waits_given_up,
            log: self.log,
            stats: summary,
            frames_written: report.frames_written,
            frames_dropped: report.frames_dropped,
            link,
        })
    }
}

/// The simulated devices of `cell` on `clock`'s time, reached directly, started, the operator
/// playing `script`: a session ready to run, recording into `log_path`.
fn sim_session(
    cell: &SimCell,
    script: Vec<Action>,
    log_path: &Path,
    notes: &str,
) -> Result<Session> {
    let clock = VirtualClock::new();
    let devices = devices::sim_cell(
        cell.world,
        cell.operator,
        script,
        cell.seed,
        clock.time_source(),
        NetMode::Direct,
    )?;
    Session::new(&cell.config, devices, Box::new(clock), log_path, notes)
}

/// The simulator's ground truth recorded in each frame's `aux` channel (see `AUX_NAMES`).
fn truth_aux(t: &OperatorTruth) -> [f64; 4] {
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
            Action::WatchForMiss {
                timeout_s, push_s, ..
            } => {
                // The watch, then at most one guided cycle.
                timeout_s.max(0.0)
                    + push_s.max(0.0)
                    + op.cycle_period_s
                    + 4.0 * op.align_timeout_s
                    + 3.0 * op.arrive_timeout_s
                    + 5.0
            }
        })
        .sum::<f64>()
        + 10.0
}

/// Records a teleoperation session: the simulated operator plays `script` through the loop and
/// supervisor (teleoperation), the recorder writes `log_path` (which must not exist), and the
/// takes are read back from it. Ends when the script is done.
pub fn record_takes(cell: &SimCell, script: Vec<Action>, log_path: &Path) -> Result<Recording> {
    let bound_s = script_bound_s(&script, &cell.operator);
    let session = sim_session(
        cell,
        script,
        log_path,
        "reprise experiment: recording session",
    )?;
    let out = session.run(Idle, RunLimit::duration_s(bound_s), &mut |_| {})?;
    let log = read_log(log_path)?;
    let mut takes = Vec::with_capacity(log.takes.len());
    for t in &log.takes {
        let frames = log.take_frames(t.index)?;
        takes.push(take_from_frames(frames, t.index, log_path)?);
    }
    Ok(Recording {
        log: log_path.to_path_buf(),
        ticks: out.stats.ticks,
        frames_dropped: out.frames_dropped,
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
/// cycles (one [`HandOver`], as `reprise run` would start it); the executor ([`LearnedSkill`])
/// infers its start phase from the measured state and runs. The run ends when the supervisor has
/// left autonomous mode (or at a time bound). The log is written to `log_path`.
pub fn run_skill(
    cell: &SimCell,
    skill: &Skill,
    start_m: Vec3,
    cycles: u32,
    log_path: &Path,
) -> Result<SkillRun> {
    let run_s = skill.reference_period_s * f64::from(cycles.max(1));
    let script = vec![
        Action::Idle(3.0),
        Action::MoveTo(start_m),
        Action::Idle(1.0),
        Action::Release,
        Action::Idle(run_s * 3.0 + 20.0),
    ];
    let bound_s = script_bound_s(&script, &cell.operator);
    let mut session = sim_session(cell, script, log_path, "reprise experiment: skill run")?;
    session.set_skill(skill)?;
    session.run(
        HandOver::new(&[cycles]),
        RunLimit::duration_s(bound_s),
        &mut |_| {},
    )?;
    let log = read_log(log_path)?;
    let auto: Vec<&Frame> = log
        .frames
        .iter()
        .filter(|f| f.mode.is_autonomous())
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
