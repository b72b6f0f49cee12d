//! The contract between the loop and whatever decides the commands each tick.
//!
//! Order inside one tick (fixed): the loop reads master and slave, builds a [`TickInput`], calls
//! [`TickHandler::tick`] (the supervisor: it runs the one active controller and the safety layer),
//! writes the [`TickOutput`] commands to the devices, then hands the frame to the recorder.
//! `tick` must not allocate, lock a contended mutex, block or do I/O.

use reprise_hal::{MasterCommand, MasterState, SlaveCommand, SlaveState};
use serde::{Deserialize, Serialize};

/// What a handler sees at one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickInput {
    /// Tick number since the loop started.
    pub tick: u64,
    /// Loop time at this tick, s (from the loop's time source).
    pub t_s: f64,
    /// Time since the previous tick, s: the period on a virtual clock and on the first tick;
    /// on a wall clock the measured wake-to-wake time, within ½ to 10 periods (more than one
    /// after an overrun: skipped ticks are not caught up, so controllers integrate over the gap).
    pub dt_s: f64,
    /// Freshest master state (the last good one if `master_fresh` is false).
    pub master: MasterState,
    /// Freshest slave state (the last good one if `slave_fresh` is false).
    pub slave: SlaveState,
    /// Whether the master read succeeded this tick.
    pub master_fresh: bool,
    /// Whether the slave read succeeded this tick.
    pub slave_fresh: bool,
}

/// What a handler commands at one tick. Exactly one controller produced it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickOutput {
    /// Command for the slave, after the safety layer.
    pub slave: SlaveCommand,
    /// Force for the master, after its limits.
    pub master: MasterCommand,
    /// The supervisor mode that produced these commands.
    pub mode: Mode,
}

impl TickOutput {
    /// Slave idle, no master force, `mode`.
    pub fn idle(mode: Mode) -> Self {
        Self {
            slave: SlaveCommand::Idle,
            master: MasterCommand::zero(),
            mode,
        }
    }
}

/// Supervisor mode, as recorded in every frame. Compact and `Copy` so the loop can log it
/// without allocating.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Mode {
    /// Devices disabled; nothing commanded.
    Disabled,
    /// Teleoperation: the master's pose being matched before engaging.
    TeleopAligning,
    /// Teleoperation: the slave follows the master.
    TeleopEngaged,
    /// Teleoperation: clutch pressed, the slave holds while the master is re-positioned.
    TeleopClutched,
    /// Autonomous: the skill executor is starting (start phase inferred, approach).
    AutoStarting,
    /// Autonomous: the skill runs.
    AutoRunning,
    /// Autonomous: finishing at a rest point.
    AutoFinishing,
    /// Replaying a recorded take.
    Replay,
    /// Holding position for a reason (see the event log).
    Hold,
}

impl Mode {
    /// A short, stable name.
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Disabled => "disabled",
            Mode::TeleopAligning => "teleop-aligning",
            Mode::TeleopEngaged => "teleop-engaged",
            Mode::TeleopClutched => "teleop-clutched",
            Mode::AutoStarting => "auto-starting",
            Mode::AutoRunning => "auto-running",
            Mode::AutoFinishing => "auto-finishing",
            Mode::Replay => "replay",
            Mode::Hold => "hold",
        }
    }

    /// One of autonomous execution's modes (starting, running, finishing).
    pub fn is_autonomous(self) -> bool {
        matches!(
            self,
            Mode::AutoStarting | Mode::AutoRunning | Mode::AutoFinishing
        )
    }

    /// One of teleoperation's modes (aligning, engaged, clutched).
    pub fn is_teleop(self) -> bool {
        matches!(
            self,
            Mode::TeleopEngaged | Mode::TeleopClutched | Mode::TeleopAligning
        )
    }
}

/// Why the supervisor changed mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Cause {
    /// The loop started.
    Startup,
    /// A stylus button.
    Button,
    /// A command from the command socket or the command line.
    Command,
    /// The operator moved or pushed the master during autonomous execution.
    Takeover,
    /// The aligning phase finished: master and slave agree.
    Aligned,
    /// The skill finished its cycles (or the replay its take).
    Finished,
    /// The safety layer tripped.
    Trip(TripReason),
}

impl Cause {
    /// A short description: `startup`, `button`, ..., `trip: Watchdog`.
    pub fn describe(self) -> String {
        match self {
            Cause::Startup => "startup".into(),
            Cause::Button => "button".into(),
            Cause::Command => "command".into(),
            Cause::Takeover => "takeover".into(),
            Cause::Aligned => "aligned".into(),
            Cause::Finished => "finished".into(),
            Cause::Trip(r) => format!("trip: {r:?}"),
        }
    }
}

/// What made the safety layer trip.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum TripReason {
    /// A non-finite value in a state or command.
    NonFinite,
    /// The setpoint or the slave left the workspace box by more than the trip margin.
    Workspace,
    /// Commanded or measured speed above the trip threshold.
    Speed,
    /// Commanded force above the trip threshold.
    Force,
    /// A device or the link was silent past the watchdog deadline.
    Watchdog,
    /// A device reported a fault.
    DeviceFault,
    /// Tracking error between setpoint and measured slave position too large.
    TrackingError,
    /// A device kept answering with a sample whose stamp (device time or sequence number) did not
    /// advance for `safety.stale_ticks` ticks: a frozen device or server.
    Stale,
}

impl TripReason {
    /// Every reason, in code order.
    pub const ALL: [TripReason; 8] = [
        TripReason::NonFinite,
        TripReason::Workspace,
        TripReason::Speed,
        TripReason::Force,
        TripReason::Watchdog,
        TripReason::DeviceFault,
        TripReason::TrackingError,
        TripReason::Stale,
    ];

    /// The stable code of the reason (log files, counters): its index in [`TripReason::ALL`].
    pub fn code(self) -> u8 {
        match self {
            TripReason::NonFinite => 0,
            TripReason::Workspace => 1,
            TripReason::Speed => 2,
            TripReason::Force => 3,
            TripReason::Watchdog => 4,
            TripReason::DeviceFault => 5,
            TripReason::TrackingError => 6,
            TripReason::Stale => 7,
        }
    }

    /// The reason of code `c`, if any.
    pub fn from_code(c: u8) -> Option<Self> {
        Self::ALL.get(usize::from(c)).copied()
    }
}

/// Something that happened at a tick and must be logged. `Copy` and allocation-free.
/// How a skill version was made (the adaptation that preceded it, if any).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SkillMethod {
    /// Not said (an offer without a method, or a log older than the method's byte).
    #[default]
    Unrecorded,
    /// Learned from demonstrations and loaded.
    Loaded,
    /// Re-registered: moved by a rigid motion fitted to a correction.
    ReRegister,
    /// Learned again from the takes and the corrections.
    ReLearn,
}

impl SkillMethod {
    /// Its name as in the versions' manifest (`loaded`, `re-register`, `re-learn`,
    /// `unrecorded`).
    pub fn as_str(self) -> &'static str {
        match self {
            SkillMethod::Unrecorded => "unrecorded",
            SkillMethod::Loaded => "loaded",
            SkillMethod::ReRegister => "re-register",
            SkillMethod::ReLearn => "re-learn",
        }
    }

    /// The method named `name` (as [`SkillMethod::as_str`]); anything else is `Unrecorded`.
    pub fn from_name(name: &str) -> Self {
        match name {
            "loaded" => SkillMethod::Loaded,
            "re-register" => SkillMethod::ReRegister,
            "re-learn" => SkillMethod::ReLearn,
            _ => SkillMethod::Unrecorded,
        }
    }

    /// Its code in a log's event (0 unrecorded, 1 loaded, 2 re-register, 3 re-learn).
    pub fn code(self) -> u8 {
        match self {
            SkillMethod::Unrecorded => 0,
            SkillMethod::Loaded => 1,
            SkillMethod::ReRegister => 2,
            SkillMethod::ReLearn => 3,
        }
    }

    /// The method of code `code` (unknown codes: `None`).
    pub fn of_code(code: u8) -> Option<Self> {
        Some(match code {
            0 => SkillMethod::Unrecorded,
            1 => SkillMethod::Loaded,
            2 => SkillMethod::ReRegister,
            3 => SkillMethod::ReLearn,
            _ => return None,
        })
    }
}

/// What the adaptation did with one correction (the [`Event::Adapted`] of the log).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AdaptVerdict {
    /// A new version was made, recorded and offered (it takes over at the next cycle boundary).
    Accepted,
    /// The candidate's rollout left the workspace box.
    RefusedOutsideEnvelope,
    /// The candidate's rollout was faster than the speed limit.
    RefusedTooFast,
    /// Outside the corrected phases the candidate's path moved too far from the last good one.
    RefusedTooFar,
    /// The candidate's rollout failed.
    RefusedRollout,
    /// Nothing was done (adaptation off, correction too short).
    Ignored,
    /// The adaptation failed with an error (the running version stays).
    Failed,
}

impl AdaptVerdict {
    /// Its name (`accepted`, `refused-too-far`, ...).
    pub fn as_str(self) -> &'static str {
        match self {
            AdaptVerdict::Accepted => "accepted",
            AdaptVerdict::RefusedOutsideEnvelope => "refused-outside-envelope",
            AdaptVerdict::RefusedTooFast => "refused-too-fast",
            AdaptVerdict::RefusedTooFar => "refused-too-far",
            AdaptVerdict::RefusedRollout => "refused-rollout",
            AdaptVerdict::Ignored => "ignored",
            AdaptVerdict::Failed => "failed",
        }
    }

    /// Its code in a log's event (1 accepted, 2–5 refused, 6 ignored, 7 failed).
    pub fn code(self) -> u8 {
        match self {
            AdaptVerdict::Accepted => 1,
            AdaptVerdict::RefusedOutsideEnvelope => 2,
            AdaptVerdict::RefusedTooFast => 3,
            AdaptVerdict::RefusedTooFar => 4,
            AdaptVerdict::RefusedRollout => 5,
            AdaptVerdict::Ignored => 6,
            AdaptVerdict::Failed => 7,
        }
    }

    /// The verdict of code `code` (unknown codes: `None`).
    pub fn of_code(code: u8) -> Option<Self> {
        Some(match code {
            1 => AdaptVerdict::Accepted,
            2 => AdaptVerdict::RefusedOutsideEnvelope,
            3 => AdaptVerdict::RefusedTooFast,
            4 => AdaptVerdict::RefusedTooFar,
            5 => AdaptVerdict::RefusedRollout,
            6 => AdaptVerdict::Ignored,
            7 => AdaptVerdict::Failed,
            _ => return None,
        })
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Event {
    /// The supervisor changed mode.
    ModeChanged {
        /// Mode before.
        from: Mode,
        /// Mode after.
        to: Mode,
        /// Why.
        cause: Cause,
    },
    /// A demonstration take started (stylus button or command).
    TakeStarted,
    /// A demonstration take stopped.
    TakeStopped,
    /// The safety layer clamped a command (it still went out, limited).
    Clamped {
        /// Which limit: 0 workspace, 1 speed, 2 force, 3 master force.
        limit: u8,
    },
    /// The safety layer tripped.
    Tripped(TripReason),
    /// A new skill version took over the skill executor at this tick (at a cycle boundary of
    /// the running skill, or while none ran); every later tick is commanded by it.
    SkillSwapped {
        /// The version now in use.
        version: u32,
        /// How that version was made ([`SkillMethod::Unrecorded`] in logs older than this
        /// field).
        method: SkillMethod,
    },
    /// The adaptation decided about one correction (reported by the adapting thread through
    /// the skill slot and logged at the next tick).
    Adapted {
        /// What it decided.
        verdict: AdaptVerdict,
        /// The version made (accepted) or the version the candidate was derived from.
        version: u32,
        /// How the candidate was made (`Unrecorded` when none was).
        method: SkillMethod,
    },
    /// A device read or write failed.
    DeviceError {
        /// Which device.
        role: reprise_hal::DeviceRole,
        /// What kind of error.
        kind: reprise_hal::ErrorKind,
    },
}

/// A fixed-capacity buffer of events for one tick; pushing past capacity counts a drop instead of
/// allocating.
#[derive(Debug, Clone)]
pub struct Events {
    buf: [Option<Event>; Events::CAPACITY],
    len: usize,
    dropped: u64,
}

impl Default for Events {
    fn default() -> Self {
        Self {
            buf: [None; Events::CAPACITY],
            len: 0,
            dropped: 0,
        }
    }
}

impl Events {
    /// How many events one tick can carry.
    pub const CAPACITY: usize = 16;
    /// Record `e`; counts a drop when full.
    pub fn push(&mut self, e: Event) {
        if let Some(slot) = self.buf.get_mut(self.len) {
            *slot = Some(e);
            self.len += 1;
        } else {
            self.dropped += 1;
        }
    }
    /// The events of this tick, in order.
    pub fn iter(&self) -> impl Iterator<Item = &Event> + '_ {
        self.buf.iter().take(self.len).flatten()
    }
    /// Number of events held.
    pub fn len(&self) -> usize {
        self.len
    }
    /// Whether no event is held.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
    /// Events dropped for lack of room since creation.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }
    /// Forget the held events (not the drop count).
    pub fn clear(&mut self) {
        self.len = 0;
    }
}

/// Decides the commands of every tick. The supervisor implements it; so can simple test handlers.
pub trait TickHandler {
    /// Compute this tick's commands from `input`, pushing whatever happened to `events`.
    /// Must not allocate, block or do I/O.
    fn tick(&mut self, input: &TickInput, events: &mut Events) -> TickOutput;

    /// Whether the loop should enable both devices again after this tick (asked at most once
    /// per request; the default never asks). The supervisor asks when an engage arrives while
    /// the measured state is stale — a network link latched lost after a cut comes back only
    /// through a device `enable`. The loop calls `enable` on both devices before sending this
    /// tick's commands; it may block (a network round trip): it is never asked in steady state.
    fn take_enable_request(&mut self) -> bool {
        false
    }
}
