//! Commands to the supervisor and the allocation-free inbox that carries them into the loop.
//!
//! The inbox is a bounded [`std::sync::mpsc::sync_channel`]: senders (the command socket, the
//! command line, tests) only ever `try_send`, so no sender is ever parked on it, and the loop only
//! ever `try_recv`s, which on the bounded (array) channel is a few atomic operations — it neither
//! allocates nor blocks (the channel's internal lock is taken only to wake parked threads, and
//! none ever park). A full inbox refuses the command ([`CommandError::Full`]) rather than wait.

use serde::{Deserialize, Serialize};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError};

/// What an operator or program can ask the supervisor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(tag = "cmd", rename_all = "kebab-case")]
pub enum Command {
    /// Teleoperate: from Disabled, Hold, Autonomous or Replay to Teleop (aligning). The only way
    /// out of Hold.
    Engage,
    /// Stop commanding the slave (motors off): Teleop, Autonomous or Replay to Disabled. Refused
    /// in Hold (Hold is left only by an engage).
    Disengage,
    /// Run the loaded skill from Teleop for `cycles` cycles (`None`: until stopped).
    Start {
        /// Number of cycles; absent = until `stop`.
        #[serde(default)]
        cycles: Option<u32>,
    },
    /// Finish the skill at its rest point (or end the replay) now.
    Stop,
    /// Hold the slave where it is, from any state.
    Hold,
    /// Replay the loaded take from Teleop (when a replay controller is installed).
    Replay,
}

impl Command {
    /// A short, stable name.
    pub fn as_str(&self) -> &'static str {
        match self {
            Command::Engage => "engage",
            Command::Disengage => "disengage",
            Command::Start { .. } => "start",
            Command::Stop => "stop",
            Command::Hold => "hold",
            Command::Replay => "replay",
        }
    }
}

/// A command could not be queued.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum CommandError {
    /// The inbox is full (the loop is not draining it: stalled or not started).
    #[error(
        "the supervisor's command inbox is full ({capacity} commands queued); is the loop running?"
    )]
    Full {
        /// Inbox capacity.
        capacity: usize,
    },
    /// The supervisor is gone.
    #[error("the supervisor is gone (the loop stopped)")]
    Disconnected,
}

/// The sending side; cheap to clone, `Send + Sync`.
#[derive(Debug, Clone)]
pub struct CommandSender {
    tx: SyncSender<Command>,
    capacity: usize,
}

impl CommandSender {
    /// Queue `cmd` without waiting.
    pub fn send(&self, cmd: Command) -> Result<(), CommandError> {
        self.tx.try_send(cmd).map_err(|e| match e {
            TrySendError::Full(_) => CommandError::Full {
                capacity: self.capacity,
            },
            TrySendError::Disconnected(_) => CommandError::Disconnected,
        })
    }
}

/// The receiving side, owned by the supervisor.
#[derive(Debug)]
pub struct CommandInbox {
    rx: Receiver<Command>,
    tx: CommandSender,
}

impl CommandInbox {
    /// An inbox holding up to `capacity` commands (at least 1).
    pub fn new(capacity: usize) -> Self {
        let capacity = capacity.max(1);
        let (tx, rx) = std::sync::mpsc::sync_channel(capacity);
        Self {
            rx,
            tx: CommandSender { tx, capacity },
        }
    }

    /// A sender for this inbox.
    pub fn sender(&self) -> CommandSender {
        self.tx.clone()
    }

    /// The next queued command, if any; never blocks or allocates.
    pub fn try_next(&self) -> Option<Command> {
        self.rx.try_recv().ok()
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn commands_arrive_in_order_and_a_full_inbox_refuses_instead_of_waiting() {
        let inbox = CommandInbox::new(2);
        let tx = inbox.sender();
        tx.send(Command::Engage).unwrap();
        tx.send(Command::Start { cycles: Some(3) }).unwrap();
        assert_eq!(
            tx.send(Command::Stop),
            Err(CommandError::Full { capacity: 2 })
        );
        assert_eq!(inbox.try_next(), Some(Command::Engage));
        assert_eq!(inbox.try_next(), Some(Command::Start { cycles: Some(3) }));
        assert_eq!(inbox.try_next(), None);
    }

    #[test]
    fn commands_have_a_stable_json_form() {
        let c: Command = serde_json::from_str(r#"{"cmd":"start","cycles":3}"#).unwrap();
        assert_eq!(c, Command::Start { cycles: Some(3) });
        let c: Command = serde_json::from_str(r#"{"cmd":"start"}"#).unwrap();
        assert_eq!(c, Command::Start { cycles: None });
        assert_eq!(
            serde_json::to_string(&Command::Hold).unwrap(),
            r#"{"cmd":"hold"}"#
        );
    }
}
