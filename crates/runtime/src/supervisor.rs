//! The supervisor: chooses which controller commands the slave, every tick.
//!
//! It implements [`TickHandler`] for the loop. Its states are the [`Mode`]s of `tick.rs`:
//!
//! ```text
//!             engage                 aligned              start (skill loaded)
//! Disabled ───────────▶ TeleopAligning ─────▶ TeleopEngaged ─────────────▶ AutoStarting ─▶ AutoRunning
//!    ▲                       ▲   ▲          clutch ▲│  ▲ takeover (master moved / pushed) │   │ N cycles
//!    │ disengage             │   │          held   │▼  └───────────────────────────────────┤   ▼  or stop
//!    │                       │   │         TeleopClutched                                 AutoFinishing
//!    │                       │   └──────────── finished (on_finish = "teleop") ──────────────┘
//!  (any but Hold)          engage
//!                            │
//!                          Hold ◀── any trip, the `hold` command, finished (on_finish = "hold")
//! ```
//!
//! - **One commander**: the supervisor holds all controllers but exactly one is *active*
//!   ([`ActiveController`]); only that one is ticked. Switching happens at the tick boundary,
//!   before the tick's command is computed: the incoming controller is engaged (seeded from the
//!   measured state) and the [`TransferBlend`] fades the last command that went out into its own.
//! - **Safety**: the measured state is checked first ([`Safety::check_input`]); a trip sends the
//!   supervisor to Hold at once (no blend) and while the condition lasts an engage is refused.
//!   The active controller's command then goes through [`Safety::filter`]; a trip there replaces
//!   the command by the safe one and goes to Hold in the same tick.
//! - **Hold is left only by an explicit engage** ([`Command::Engage`]); `disengage` is refused in
//!   Hold. An engage that arrives while the measured state is stale or faulted (a trip condition
//!   that lasts, e.g. after a network cut: the link stays latched lost until a device is enabled
//!   again) asks the loop to re-enable the devices ([`TickHandler::take_enable_request`]) and
//!   waits up to [`ENGAGE_WAIT_S`] for the condition to clear; then it engages (cause: command),
//!   else it is refused.
//! - **Transitions** come from the stylus (primary button: start/stop a demonstration take,
//!   [`Event::TakeStarted`]/[`Event::TakeStopped`], in Teleop; secondary button held: clutch), from
//!   [`Command`]s (the allocation-free [`CommandInbox`], fed by the command socket), and from
//!   events: alignment done, operator takeover ([`TakeoverDetector`]), the skill finished
//!   (→ Teleop aligning or Hold, `on_finish`), trips (→ Hold). Each pushes
//!   [`Event::ModeChanged`] with its cause and is logged with `tracing` (static strings and `Copy`
//!   fields only).
//! - **Skill versions**: a new version offered in the [`SkillSlot`] (by a thread that adapts
//!   the skill) replaces the loaded one while no skill runs, during a start's fade-in
//!   (Starting), or at the next cycle boundary of the running skill; the new primitive is seeded from the measured state and faded in by the
//!   [`TransferBlend`] like any switch, and [`Event::SkillSwapped`] records the version. The
//!   adapting thread's decisions reach the log the same way ([`Event::Adapted`]).
//! - **Status** is published to a [`StatusBoard`] without ever waiting.
//!
//! The tick neither allocates, nor blocks, nor locks anything it could wait for.

mod blend;
mod skill_slot;
mod takeover;

pub use crate::command::{Command, CommandError, CommandInbox, CommandSender};
pub use crate::status::{Status, StatusBoard};
pub use blend::{smoothstep_weight, TransferBlend};
pub use skill_slot::{SkillOffer, SkillSlot};
pub use takeover::TakeoverDetector;

use crate::controller::{Controller, ControllerOutput};
use crate::executor::{ExecutorConfig, ExecutorError, ExecutorPhase, Primitive, SkillExecutor};
use crate::hold::{Hold, HoldConfig};
use crate::safety::{Safety, SafetyConfig, SafetyError, SafetyStats};
use crate::teleop::{TeleopConfig, TeleopCoupling, TeleopError, TeleopPhase};
use crate::tick::{Cause, Event, Events, Mode, TickHandler, TickInput, TickOutput};
use reprise_hal::{Buttons, DeviceInfo, MasterCommand, SlaveCommand, Vec3};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// Commands taken from the inbox per tick at most (the rest wait for the next tick).
const MAX_COMMANDS_PER_TICK: usize = 8;

/// How long an engage refused by a lasting trip condition waits, after asking the loop to
/// re-enable the devices, for the condition to clear, s.
pub const ENGAGE_WAIT_S: f64 = 0.5;

/// What the supervisor does when the loop starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Startup {
    /// Stay disabled until an `engage` (or `hold`) command.
    Disabled,
    /// Hold the slave where it is; an `engage` starts teleoperation.
    Hold,
    /// Start teleoperation (aligning: nothing moves until the master is still and the offset is
    /// captured).
    #[default]
    Teleop,
}

/// Where the supervisor goes when the skill (or a replay) has finished.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OnFinish {
    /// Back to teleoperation (aligning).
    #[default]
    Teleop,
    /// Hold at the rest point until an `engage`.
    Hold,
}

/// The sections a [`Supervisor`] is built from: its own (`[supervisor]`), the teleoperation
/// coupling's (`[teleop]`) and the safety layer's (`[safety]`). `crate::Config::sections` gives
/// them from a runtime configuration.
#[derive(Debug, Clone, Copy)]
pub struct Sections<'a> {
    /// `[supervisor]`.
    pub supervisor: &'a SupervisorConfig,
    /// `[teleop]`.
    pub teleop: &'a TeleopConfig,
    /// `[safety]`.
    pub safety: &'a SafetyConfig,
}

/// `[supervisor]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SupervisorConfig {
    /// What to do when the loop starts (default "teleop").
    pub startup: Startup,
    /// Where to go when the skill finishes its cycles (default "teleop").
    pub on_finish: OnFinish,
    /// Duration of the bumpless transfer blend at every switch, s (default 0.15).
    pub transfer_blend_s: f64,
    /// Takeover: the master further than this from its reference, master frame, m (default 0.012).
    pub takeover_distance_m: f64,
    /// Takeover: for this many consecutive ticks (default 3).
    pub takeover_ticks: u32,
    /// Commands the inbox holds (default 64).
    pub inbox_capacity: usize,
    /// Publish the status every this many ticks (and at every mode change; default 10).
    pub status_every_ticks: u64,
    /// The hold controller (`[supervisor.hold]`).
    pub hold: HoldConfig,
    /// The skill executor (`[supervisor.executor]`).
    pub executor: ExecutorConfig,
    /// The command socket (`[supervisor.socket]`).
    pub socket: crate::command_socket::CommandSocketConfig,
}

impl SupervisorConfig {
    /// Check every device-independent setting against its documented range, naming the key
    /// (the gains are checked again against the slave's maximum in [`Supervisor::new`]):
    /// `transfer_blend_s` [0, 10] s, `takeover_distance_m` (0, 1] m, `takeover_ticks`
    /// [1, 10 000], `inbox_capacity` [1, 65 536], `status_every_ticks` [1, 10⁶],
    /// `hold.stiffness_n_per_m` each in [0, 10⁵], `hold.damping_ns_per_m` each in [0, 10⁴].
    pub fn validate(&self) -> Result<(), crate::config::RangeError> {
        use crate::config::check_range as r;
        r(
            "supervisor.transfer_blend_s",
            self.transfer_blend_s,
            0.0,
            10.0,
            false,
            "[0, 10] s",
        )?;
        r(
            "supervisor.takeover_distance_m",
            self.takeover_distance_m,
            0.0,
            1.0,
            true,
            "(0, 1] m",
        )?;
        r(
            "supervisor.takeover_ticks",
            f64::from(self.takeover_ticks),
            1.0,
            1e4,
            false,
            "[1, 10000]",
        )?;
        r(
            "supervisor.inbox_capacity",
            self.inbox_capacity as f64,
            1.0,
            65_536.0,
            false,
            "[1, 65536]",
        )?;
        r(
            "supervisor.status_every_ticks",
            self.status_every_ticks as f64,
            1.0,
            1e6,
            false,
            "[1, 1e6]",
        )?;
        for v in self.hold.stiffness_n_per_m {
            r(
                "supervisor.hold.stiffness_n_per_m",
                v,
                0.0,
                1e5,
                false,
                "[0, 1e5] N/m per axis",
            )?;
        }
        for v in self.hold.damping_ns_per_m {
            r(
                "supervisor.hold.damping_ns_per_m",
                v,
                0.0,
                1e4,
                false,
                "[0, 1e4] N·s/m per axis",
            )?;
        }
        Ok(())
    }
}

impl Default for SupervisorConfig {
    fn default() -> Self {
        Self {
            startup: Startup::Teleop,
            on_finish: OnFinish::Teleop,
            transfer_blend_s: 0.15,
            takeover_distance_m: 0.012,
            takeover_ticks: 3,
            inbox_capacity: 64,
            status_every_ticks: 10,
            hold: HoldConfig::default(),
            executor: ExecutorConfig::default(),
            socket: crate::command_socket::CommandSocketConfig::default(),
        }
    }
}

/// A supervisor could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SupervisorError {
    /// `[teleop]` is not usable with these devices.
    #[error(transparent)]
    Teleop(#[from] TeleopError),
    /// `[safety]` is not usable with these devices.
    #[error(transparent)]
    Safety(#[from] SafetyError),
    /// `[supervisor.executor]` is not usable with these devices.
    #[error(transparent)]
    Executor(#[from] ExecutorError),
    /// Another `[supervisor]` value is out of range.
    #[error("supervisor.{field} = {value} is out of range: {expected}")]
    Value {
        /// Which key.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What is expected.
        expected: &'static str,
    },
}

/// Which controller commands the slave. There is exactly one at any tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum ActiveController {
    /// None: the slave is idle (Disabled).
    None,
    /// The hold controller.
    Hold,
    /// The teleoperation coupling.
    Teleop,
    /// The skill executor.
    Executor,
    /// The replay controller.
    Replay,
}

/// Where a switch goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Target {
    Disabled,
    Hold,
    TeleopAligning,
    TeleopCoupled,
    Autonomous,
    Replay,
}

/// The supervisor.
pub struct Supervisor {
    cfg: SupervisorConfig,
    slave_info: DeviceInfo,
    master_info: DeviceInfo,
    hold: Hold,
    teleop: TeleopCoupling,
    executor: Option<SkillExecutor>,
    replay: Option<Box<dyn Controller + Send>>,
    active: ActiveController,
    safety: Safety,
    blend: TransferBlend,
    takeover: TakeoverDetector,
    takeover_reference_m: Vec3,
    inbox: CommandInbox,
    board: Arc<StatusBoard>,
    status: Status,
    last_slave: Option<SlaveCommand>,
    prev_buttons: Buttons,
    started: bool,
    pending_finish: bool,
    mode_changed_this_tick: bool,
    /// An engage waiting for a trip condition to clear, until this time, s.
    engage_waiting_until_s: Option<f64>,
    /// The loop is asked to re-enable the devices (taken by `take_enable_request`).
    enable_requested: bool,
    /// Where new skill versions are handed over ([`SkillSlot`]).
    skill_slot: Arc<SkillSlot>,
    /// The loaded skill's version.
    skill_version: u32,
    /// Whole cycles the running skill had completed at the last tick.
    cycle_floor: f64,
}

impl std::fmt::Debug for Supervisor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Supervisor")
            .field("mode", &self.mode())
            .field("active", &self.active)
            .field("status", &self.status)
            .finish_non_exhaustive()
    }
}

fn check_gains(field: &'static str, v: &[f64; 3], max: f64) -> Result<(), SupervisorError> {
    for &g in v {
        if !(g.is_finite() && (0.0..=max).contains(&g)) {
            return Err(SupervisorError::Value {
                field,
                value: g,
                expected: "finite, non-negative and within the slave's maximum",
            });
        }
    }
    Ok(())
}

impl Supervisor {
    /// A supervisor for the master `master` and slave `slave`, configured by its own section and
    /// those of the controllers and the safety layer it owns (`sections`). No skill is loaded
    /// ([`Supervisor::set_skill`]).
    pub fn new(
        sections: Sections<'_>,
        master: &DeviceInfo,
        slave: &DeviceInfo,
    ) -> Result<Self, SupervisorError> {
        let s = sections.supervisor;
        if !(s.transfer_blend_s.is_finite() && (0.0..=10.0).contains(&s.transfer_blend_s)) {
            return Err(SupervisorError::Value {
                field: "transfer_blend_s",
                value: s.transfer_blend_s,
                expected: "between 0 and 10 s",
            });
        }
        if !(s.takeover_distance_m.is_finite() && s.takeover_distance_m > 0.0) {
            return Err(SupervisorError::Value {
                field: "takeover_distance_m",
                value: s.takeover_distance_m,
                expected: "positive",
            });
        }
        check_gains(
            "hold.stiffness_n_per_m",
            &s.hold.stiffness_n_per_m,
            slave.max_stiffness_n_per_m,
        )?;
        check_gains(
            "hold.damping_ns_per_m",
            &s.hold.damping_ns_per_m,
            slave.max_damping_ns_per_m,
        )?;
        s.executor.validate(slave, master)?;
        let inbox = CommandInbox::new(s.inbox_capacity);
        Ok(Self {
            cfg: s.clone(),
            slave_info: slave.clone(),
            master_info: master.clone(),
            hold: Hold::new(&s.hold),
            teleop: TeleopCoupling::new(sections.teleop, slave, master)?,
            executor: None,
            replay: None,
            active: ActiveController::None,
            safety: Safety::new(sections.safety, slave, master)?,
            blend: TransferBlend::default(),
            takeover: TakeoverDetector::new(s.takeover_distance_m, s.takeover_ticks),
            takeover_reference_m: Vec3::zeros(),
            inbox,
            board: Arc::new(StatusBoard::default()),
            status: Status::default(),
            last_slave: None,
            prev_buttons: Buttons::default(),
            started: false,
            pending_finish: false,
            mode_changed_this_tick: false,
            engage_waiting_until_s: None,
            enable_requested: false,
            skill_slot: Arc::new(SkillSlot::new()),
            skill_version: 0,
            cycle_floor: 0.0,
        })
    }

    /// Load the skill to run on `start` (replacing any loaded one). Refused while it runs.
    pub fn set_skill(
        &mut self,
        primitive: Box<dyn Primitive + Send>,
    ) -> Result<(), SupervisorError> {
        let ex = SkillExecutor::new(
            &self.cfg.executor,
            primitive,
            &self.slave_info,
            &self.master_info,
        )?;
        if self.active != ActiveController::Executor {
            self.executor = Some(ex);
            self.status.skill_loaded = true;
        }
        Ok(())
    }

    /// The version number of the loaded skill (recorded in the status and in the
    /// [`Event::SkillSwapped`] of later swaps).
    pub fn set_skill_version(&mut self, version: u32) {
        self.skill_version = version;
        self.status.skill_version = version;
    }

    /// Where a thread that adapts the skill offers new versions: the supervisor swaps one in
    /// while no skill runs, or at the next cycle boundary of the running skill, with the
    /// transfer blend of any switch ([`SkillSlot`]).
    pub fn skill_slot(&self) -> Arc<SkillSlot> {
        Arc::clone(&self.skill_slot)
    }

    /// Swap in a waiting skill version when allowed (see [`Supervisor::skill_slot`]).
    fn swap_skill(&mut self, input: &TickInput, events: &mut Events) {
        let Some(ex) = self.executor.as_mut() else {
            return;
        };
        let running = self.active == ActiveController::Executor;
        if running {
            let whole = ex.cycles_completed().floor();
            let boundary = whole > self.cycle_floor;
            self.cycle_floor = whole;
            // At a cycle boundary of the running skill, or while a start is still fading in
            // (the new version is seeded from the measured state like the one it replaces).
            let at_boundary = boundary && ex.phase() == ExecutorPhase::Running;
            if !at_boundary && ex.phase() != ExecutorPhase::Starting {
                return;
            }
        } else {
            self.cycle_floor = 0.0;
        }
        let mut id = (self.skill_version, self.status.skill_method);
        if !ex.swap_skill(&self.skill_slot, &mut id, input) {
            return;
        }
        (self.skill_version, self.status.skill_method) = id;
        if running {
            self.blend
                .start(self.last_slave, input.t_s, self.cfg.transfer_blend_s);
        }
        self.status.skill_version = self.skill_version;
        self.status.skill_swaps += 1;
        self.mode_changed_this_tick = true;
        events.push(Event::SkillSwapped {
            version: self.skill_version,
            method: self.status.skill_method,
        });
        tracing::info!(
            version = self.skill_version,
            running,
            "supervisor: skill version swapped in"
        );
    }

    /// [`Supervisor::set_skill`], by value.
    pub fn with_skill(
        mut self,
        primitive: Box<dyn Primitive + Send>,
    ) -> Result<Self, SupervisorError> {
        self.set_skill(primitive)?;
        Ok(self)
    }

    /// Install the controller that `replay` runs (replacing any). Ignored while it runs.
    pub fn set_replay(&mut self, replay: Box<dyn Controller + Send>) {
        if self.active != ActiveController::Replay {
            self.replay = Some(replay);
        }
    }

    /// A sender for commands (the command socket, the command line).
    pub fn command_sender(&self) -> CommandSender {
        self.inbox.sender()
    }

    /// Queue a command, applied at the next tick.
    pub fn submit(&self, cmd: Command) -> Result<(), CommandError> {
        self.inbox.sender().send(cmd)
    }

    /// Where the status is published.
    pub fn status_board(&self) -> Arc<StatusBoard> {
        Arc::clone(&self.board)
    }

    /// The status as of the last tick.
    pub fn status(&self) -> &Status {
        &self.status
    }

    /// The current mode.
    pub fn mode(&self) -> Mode {
        match self.active {
            ActiveController::None => Mode::Disabled,
            ActiveController::Hold => Mode::Hold,
            ActiveController::Teleop => match self.teleop.phase() {
                TeleopPhase::Aligning => Mode::TeleopAligning,
                TeleopPhase::Engaged => Mode::TeleopEngaged,
                TeleopPhase::Clutched => Mode::TeleopClutched,
            },
            ActiveController::Executor => match self.executor.as_ref().map(SkillExecutor::phase) {
                Some(ExecutorPhase::Starting) => Mode::AutoStarting,
                Some(ExecutorPhase::Running) => Mode::AutoRunning,
                Some(ExecutorPhase::Finishing | ExecutorPhase::Done) | None => Mode::AutoFinishing,
            },
            ActiveController::Replay => Mode::Replay,
        }
    }

    /// The one controller that commands the slave.
    pub fn active_controller(&self) -> ActiveController {
        self.active
    }

    /// The safety layer's counters.
    pub fn safety_stats(&self) -> &SafetyStats {
        self.safety.stats()
    }

    /// The safety layer (its box and limits).
    pub fn safety(&self) -> &Safety {
        &self.safety
    }

    /// The teleoperation coupling (its map).
    pub fn teleop(&self) -> &TeleopCoupling {
        &self.teleop
    }

    /// The skill executor, when a skill is loaded.
    pub fn executor(&self) -> Option<&SkillExecutor> {
        self.executor.as_ref()
    }

    fn mode_changed(&mut self, from: Mode, cause: Cause, events: &mut Events) {
        let to = self.mode();
        if from == to {
            return;
        }
        events.push(Event::ModeChanged { from, to, cause });
        tracing::info!(from = from.as_str(), to = to.as_str(), cause = ?cause, "supervisor: mode changed");
        self.status.cause = cause;
        self.status.hold_cause = if to == Mode::Hold { Some(cause) } else { None };
        self.mode_changed_this_tick = true;
    }

    fn switch(&mut self, target: Target, cause: Cause, input: &TickInput, events: &mut Events) {
        let from = self.mode();
        let to_active = match target {
            Target::Disabled => ActiveController::None,
            Target::Hold => {
                self.hold.engage(input);
                ActiveController::Hold
            }
            Target::TeleopAligning => {
                self.teleop.engage(input);
                ActiveController::Teleop
            }
            Target::TeleopCoupled => {
                self.teleop.engage_coupled(input);
                ActiveController::Teleop
            }
            Target::Autonomous => match self.executor.as_mut() {
                Some(ex) => {
                    ex.set_map(*self.teleop.map());
                    ex.engage(input);
                    self.takeover.reset();
                    self.takeover_reference_m = input.master.position_m;
                    self.status.cycles_target = ex.cycles_target();
                    ActiveController::Executor
                }
                None => return,
            },
            Target::Replay => match self.replay.as_mut() {
                Some(r) => {
                    r.engage(input);
                    ActiveController::Replay
                }
                None => return,
            },
        };
        self.active = to_active;
        self.pending_finish = false;
        if matches!(cause, Cause::Trip(_)) {
            self.blend.cancel();
            self.safety.reseed();
        } else {
            self.blend
                .start(self.last_slave, input.t_s, self.cfg.transfer_blend_s);
        }
        if self.status.take_active && to_active != ActiveController::Teleop {
            self.status.take_active = false;
            events.push(Event::TakeStopped);
        }
        if from == self.mode() {
            // Re-engaged in the same mode (e.g. hold → hold): no transition to report, but the
            // cause of the current mode is the latest one.
            self.status.cause = cause;
        }
        self.mode_changed(from, cause, events);
    }

    fn apply_command(
        &mut self,
        cmd: Command,
        trip_active: bool,
        input: &TickInput,
        events: &mut Events,
    ) {
        use ActiveController as A;
        let accepted = match (cmd, self.active) {
            (Command::Engage, A::Teleop) => true,
            (Command::Engage, _) if trip_active => {
                // Counted (accepted or refused) when the wait ends.
                self.engage_waiting_until_s = Some(input.t_s + ENGAGE_WAIT_S);
                self.enable_requested = true;
                return;
            }
            (Command::Engage, _) => {
                self.switch(Target::TeleopAligning, Cause::Command, input, events);
                true
            }
            (Command::Disengage, A::Hold) => false,
            (Command::Disengage, A::None) => true,
            (Command::Disengage, _) => {
                self.switch(Target::Disabled, Cause::Command, input, events);
                true
            }
            (Command::Start { cycles }, A::Teleop) if !trip_active => {
                match self.executor.as_mut() {
                    Some(ex) => {
                        ex.set_cycles(cycles);
                        self.switch(Target::Autonomous, Cause::Command, input, events);
                        true
                    }
                    None => false,
                }
            }
            (Command::Start { .. }, _) => false,
            (Command::Stop, A::Executor) => {
                let from = self.mode();
                if let Some(ex) = self.executor.as_mut() {
                    ex.stop();
                }
                self.mode_changed(from, Cause::Command, events);
                true
            }
            (Command::Stop, A::Replay) => {
                self.pending_finish = true;
                true
            }
            (Command::Stop, _) => true,
            (Command::Hold, A::Hold) => true,
            (Command::Hold, _) => {
                self.switch(Target::Hold, Cause::Command, input, events);
                true
            }
            (Command::Replay, A::Teleop) if self.replay.is_some() && !trip_active => {
                self.switch(Target::Replay, Cause::Command, input, events);
                true
            }
            (Command::Replay, _) => false,
        };
        if accepted {
            self.status.commands_accepted += 1;
        } else {
            self.status.commands_rejected += 1;
            tracing::info!(
                command = cmd.as_str(),
                mode = self.mode().as_str(),
                "supervisor: command refused"
            );
        }
    }

    fn apply_buttons(&mut self, input: &TickInput, events: &mut Events) {
        let b = input.master.buttons;
        let rising_primary = b.primary() && !self.prev_buttons.primary();
        self.prev_buttons = b;
        if self.active != ActiveController::Teleop {
            return;
        }
        if rising_primary {
            self.status.take_active = !self.status.take_active;
            events.push(if self.status.take_active {
                Event::TakeStarted
            } else {
                Event::TakeStopped
            });
            tracing::info!(
                take_active = self.status.take_active,
                "supervisor: take toggled"
            );
        }
        let from = self.mode();
        match self.teleop.phase() {
            TeleopPhase::Engaged if b.secondary() => {
                let last_sent = match self.last_slave {
                    Some(SlaveCommand::Impedance(c)) => Some(c.position_m),
                    _ => None,
                };
                self.teleop.press_clutch(last_sent);
                self.mode_changed(from, Cause::Button, events);
            }
            TeleopPhase::Clutched if !b.secondary() => {
                self.teleop.release_clutch(input);
                self.mode_changed(from, Cause::Button, events);
            }
            TeleopPhase::Aligning if self.teleop.alignment_ready() => {
                self.teleop.finish_alignment(input);
                self.mode_changed(from, Cause::Aligned, events);
            }
            _ => {}
        }
    }

    fn run_active(&mut self, input: &TickInput, events: &mut Events) -> ControllerOutput {
        match self.active {
            ActiveController::None => ControllerOutput::slave_only(SlaveCommand::Idle),
            ActiveController::Hold => self.hold.tick(input, events),
            ActiveController::Teleop => self.teleop.tick(input, events),
            ActiveController::Executor => match self.executor.as_mut() {
                Some(ex) => ex.tick(input, events),
                None => ControllerOutput::slave_only(SlaveCommand::Idle),
            },
            ActiveController::Replay => match self.replay.as_mut() {
                Some(r) => r.tick(input, events),
                None => ControllerOutput::slave_only(SlaveCommand::Idle),
            },
        }
    }

    fn publish(&mut self, input: &TickInput) {
        self.status.tick = input.tick;
        self.status.t_s = input.t_s;
        self.status.mode = self.mode();
        if let Some(ex) = self.executor.as_ref() {
            self.status.cycles_completed = ex.cycles_completed();
        }
        let st = self.safety.stats();
        self.status.clamps = st.clamps();
        self.status.trips = st.trips;
        let every = self.cfg.status_every_ticks.max(1);
        if self.mode_changed_this_tick || input.tick.is_multiple_of(every) {
            self.board.publish(&self.status);
        }
    }
}

impl TickHandler for Supervisor {
    fn take_enable_request(&mut self) -> bool {
        std::mem::take(&mut self.enable_requested)
    }

    fn tick(&mut self, input: &TickInput, events: &mut Events) -> TickOutput {
        self.mode_changed_this_tick = false;
        if !self.started {
            self.started = true;
            self.prev_buttons = input.master.buttons;
            match self.cfg.startup {
                Startup::Disabled => {}
                Startup::Hold => self.switch(Target::Hold, Cause::Startup, input, events),
                Startup::Teleop => {
                    self.switch(Target::TeleopAligning, Cause::Startup, input, events)
                }
            }
        }

        // The boundary: the previous tick's controller finished.
        if self.pending_finish {
            self.pending_finish = false;
            let target = match self.cfg.on_finish {
                OnFinish::Teleop => Target::TeleopAligning,
                OnFinish::Hold => Target::Hold,
            };
            self.switch(target, Cause::Finished, input, events);
        }

        // The measured state.
        let watch_master = matches!(
            self.active,
            ActiveController::Teleop | ActiveController::Executor
        );
        let trip = if self.active == ActiveController::None {
            None
        } else {
            self.safety.check_input(input, watch_master, events)
        };
        if let Some(r) = trip {
            if self.active != ActiveController::Hold {
                self.switch(Target::Hold, Cause::Trip(r), input, events);
            }
        }

        // An engage waiting for the devices to come back (see `ENGAGE_WAIT_S`).
        if let Some(until) = self.engage_waiting_until_s {
            if self.active == ActiveController::Teleop {
                self.engage_waiting_until_s = None;
            } else if trip.is_none() {
                self.engage_waiting_until_s = None;
                self.status.commands_accepted += 1;
                self.switch(Target::TeleopAligning, Cause::Command, input, events);
            } else if input.t_s > until {
                self.engage_waiting_until_s = None;
                self.status.commands_rejected += 1;
                tracing::info!(
                    mode = self.mode().as_str(),
                    "supervisor: engage refused (the devices did not come back)"
                );
            }
        }

        // Commands, then the stylus.
        for _ in 0..MAX_COMMANDS_PER_TICK {
            let Some(cmd) = self.inbox.try_next() else {
                break;
            };
            self.apply_command(cmd, trip.is_some(), input, events);
        }
        if input.master_fresh {
            self.apply_buttons(input, events);
        }

        // Operator takeover.
        if self.active == ActiveController::Executor && trip.is_none() {
            let reference = match self.executor.as_ref() {
                Some(ex) if ex.guidance() => ex.master_reference_m(input),
                _ => self.takeover_reference_m,
            };
            if self.takeover.observe(&input.master.position_m, &reference) {
                self.status.takeovers += 1;
                self.switch(Target::TeleopCoupled, Cause::Takeover, input, events);
            }
        }

        // The adapting thread's decisions into this tick's events (never waits).
        self.skill_slot.drain_reports(events);
        // A new skill version, at a cycle boundary of the running skill or while none runs.
        if trip.is_none() {
            self.swap_skill(input, events);
        }

        // The one active controller.
        let before = self.mode();
        let out = self.run_active(input, events);
        match self.mode() {
            m if m == before => {}
            Mode::AutoFinishing => self.mode_changed(before, Cause::Finished, events),
            _ => self.mode_changed(before, Cause::Aligned, events),
        }
        if out.finished {
            self.pending_finish = true;
        }

        // Blend, then safety.
        let (slave, master) = if self.active == ActiveController::None {
            self.blend.cancel();
            (SlaveCommand::Idle, MasterCommand::zero())
        } else {
            let blended = self.blend.apply(out.slave, input.t_s);
            let f = self.safety.filter(blended, out.master, input, events);
            match f.trip {
                Some(r) if self.active != ActiveController::Hold => {
                    self.switch(Target::Hold, Cause::Trip(r), input, events);
                    (f.slave, MasterCommand::zero())
                }
                _ => (f.slave, f.master),
            }
        };
        self.last_slave = Some(slave);
        self.publish(input);
        TickOutput {
            slave,
            master,
            mode: self.mode(),
        }
    }
}
