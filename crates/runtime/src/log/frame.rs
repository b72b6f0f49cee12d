//! One tick as recorded: states, commands actually sent, mode, events and the probe's channel.

use crate::tick::{Events, Mode};
use reprise_hal::{MasterCommand, MasterState, SlaveCommand, SlaveState};

/// Everything the loop knew and did at one tick. `Clone` and fixed-size, so the loop can hand it
/// to the recorder without allocating.
#[derive(Debug, Clone)]
pub struct Frame {
    /// Tick number since the loop started.
    pub tick: u64,
    /// Loop time at the tick's wake-up, ns since the loop clock's origin.
    pub time_ns: u64,
    /// The master state the handler saw (the last good one when `master_fresh` is false).
    pub master: MasterState,
    /// The slave state the handler saw (the last good one when `slave_fresh` is false).
    pub slave: SlaveState,
    /// Whether this tick's master read succeeded.
    pub master_fresh: bool,
    /// Whether this tick's slave read succeeded.
    pub slave_fresh: bool,
    /// The master command sent (after limits).
    pub master_cmd: MasterCommand,
    /// The slave command sent (after the safety layer).
    pub slave_cmd: SlaveCommand,
    /// Whether the master accepted its command.
    pub master_cmd_ok: bool,
    /// Whether the slave accepted its command.
    pub slave_cmd_ok: bool,
    /// Whether a demonstration take is running at this tick (set on the tick of `TakeStarted`,
    /// clear on the tick of `TakeStopped`).
    pub in_take: bool,
    /// The supervisor mode that produced the commands.
    pub mode: Mode,
    /// What happened at this tick (device errors, mode changes, take boundaries, ...).
    pub events: Events,
    /// Events of this tick lost because more than [`Events::CAPACITY`] happened.
    pub events_dropped: u32,
    /// The probe's channel (e.g. the simulated operator's ground truth); zeros without a probe.
    pub aux: [f64; 4],
}

impl Default for Frame {
    fn default() -> Self {
        Self {
            tick: 0,
            time_ns: 0,
            master: MasterState::default(),
            slave: SlaveState::default(),
            master_fresh: false,
            slave_fresh: false,
            master_cmd: MasterCommand::zero(),
            slave_cmd: SlaveCommand::Idle,
            master_cmd_ok: false,
            slave_cmd_ok: false,
            in_take: false,
            mode: Mode::Disabled,
            events: Events::default(),
            events_dropped: 0,
            aux: [0.0; 4],
        }
    }
}

impl Frame {
    /// Loop time, s.
    pub fn time_s(&self) -> f64 {
        self.time_ns as f64 * 1e-9
    }
}

impl PartialEq for Frame {
    fn eq(&self, o: &Self) -> bool {
        self.tick == o.tick
            && self.time_ns == o.time_ns
            && self.master == o.master
            && self.slave == o.slave
            && self.master_fresh == o.master_fresh
            && self.slave_fresh == o.slave_fresh
            && self.master_cmd == o.master_cmd
            && self.slave_cmd == o.slave_cmd
            && self.master_cmd_ok == o.master_cmd_ok
            && self.slave_cmd_ok == o.slave_cmd_ok
            && self.in_take == o.in_take
            && self.mode == o.mode
            && self.events.iter().eq(o.events.iter())
            && self.events_dropped == o.events_dropped
            && self
                .aux
                .iter()
                .zip(o.aux.iter())
                .all(|(a, b)| a.to_bits() == b.to_bits())
    }
}
