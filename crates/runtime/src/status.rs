//! The supervisor's status, published for the command socket and the command line.
//!
//! The loop publishes a [`Status`] (a small `Copy` value) with `try_lock` on a mutex that readers
//! hold only for the time of a copy: the loop never waits — when a reader happens to hold the
//! lock, that tick's publication is skipped (counted) and the next one goes through. Readers get
//! the latest snapshot and a version number that grows with every publication, so a subscriber
//! can tell a new status from an old one.

use crate::tick::{Cause, Mode};
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;

/// A snapshot of the supervisor.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Status {
    /// Tick of the snapshot.
    pub tick: u64,
    /// Loop time of the snapshot, s.
    pub t_s: f64,
    /// Current mode.
    pub mode: Mode,
    /// Why the supervisor entered the current mode.
    pub cause: Cause,
    /// Why the supervisor is holding, when in Hold.
    pub hold_cause: Option<Cause>,
    /// Whether a skill is loaded (so `start` can be accepted).
    pub skill_loaded: bool,
    /// Cycles the skill has completed in the current or last autonomous run.
    pub cycles_completed: f64,
    /// Cycles asked for in the current or last autonomous run (`None`: until stopped).
    pub cycles_target: Option<u32>,
    /// Whether a demonstration take is being recorded.
    pub take_active: bool,
    /// Operator takeovers since the start.
    pub takeovers: u64,
    /// Safety clamps since the start.
    pub clamps: u64,
    /// Safety trips since the start.
    pub trips: u64,
    /// Commands accepted since the start.
    pub commands_accepted: u64,
    /// Commands refused (not valid in the mode they arrived in) since the start.
    pub commands_rejected: u64,
    /// The skill version loaded in the executor (0 before any version number was given).
    pub skill_version: u32,
    /// Skill versions swapped in since the start.
    pub skill_swaps: u64,
    /// How the version in the executor was made (the adaptation that produced it), as the
    /// last `SkillSwapped` event says.
    #[serde(default)]
    pub skill_method: crate::tick::SkillMethod,
}

impl Default for Status {
    fn default() -> Self {
        Self {
            tick: 0,
            t_s: 0.0,
            mode: Mode::Disabled,
            cause: Cause::Startup,
            hold_cause: None,
            skill_loaded: false,
            cycles_completed: 0.0,
            cycles_target: None,
            take_active: false,
            takeovers: 0,
            clamps: 0,
            trips: 0,
            commands_accepted: 0,
            commands_rejected: 0,
            skill_version: 0,
            skill_swaps: 0,
            skill_method: crate::tick::SkillMethod::Unrecorded,
        }
    }
}

/// Where the loop publishes its status.
#[derive(Debug, Default)]
pub struct StatusBoard {
    latest: Mutex<Status>,
    version: AtomicU64,
    skipped: AtomicU64,
}

impl StatusBoard {
    /// Publish `s` if no reader holds the board right now; never waits.
    pub fn publish(&self, s: &Status) {
        match self.latest.try_lock() {
            Ok(mut g) => {
                *g = *s;
                self.version.fetch_add(1, Ordering::Release);
            }
            Err(_) => {
                self.skipped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    /// The latest status and its version.
    pub fn latest(&self) -> (Status, u64) {
        let s = match self.latest.lock() {
            Ok(g) => *g,
            Err(poisoned) => *poisoned.into_inner(),
        };
        (s, self.version.load(Ordering::Acquire))
    }

    /// Publications skipped because a reader held the board.
    pub fn skipped(&self) -> u64 {
        self.skipped.load(Ordering::Relaxed)
    }
}
