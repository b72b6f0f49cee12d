//! The loop: one thread that, every period, reads the devices, asks the [`TickHandler`] for the
//! commands, writes them and hands the tick to the recorder.
//!
//! ## One tick, in this order (fixed)
//! 1. **Wait** for the tick's absolute deadline `anchor + k·period` on the [`Clock`]
//!    (or, with device pacing, for a new slave sample: its `seq` changes, or the timeout passes).
//! 2. **Read** the master, then the slave. A failed read counts an error for that device, pushes
//!    [`Event::DeviceError`] and leaves `*_fresh = false` with the last good state; a device whose
//!    status is not `Enabled` is not fresh either.
//! 3. **Decide**: [`TickHandler::tick`] (the supervisor: the active controller, then safety); if the
//!    handler asks ([`TickHandler::take_enable_request`]: an engage after a fault), both devices
//!    are enabled again before the write (a recovery step that may block, never steady state).
//! 4. **Write** the slave command, then the master command; failures are counted and pushed as
//!    events like read failures.
//! 5. **Probe** fills the frame's `aux` channel; command-line take requests become
//!    `TakeStarted`/`TakeStopped` events.
//! 6. **Record**: the frame is copied into the recorder's queue (dropped and counted when full),
//!    and into the live view's queue when one is attached (never waited for).
//! 7. **Statistics**: period (wake to wake), latency (wake minus deadline), compute (wake to 6).
//!
//! ## Overruns
//! A tick that wakes a full period or more after its deadline is an overrun: it is counted and
//! the schedule is re-anchored at the wake time. The loop never "catches up" with a burst of
//! late ticks: after a 5 ms stall the next tick comes one period later, not five at once.
//!
//! ## Steady state
//! Nothing in a tick allocates, blocks on I/O, takes a contended lock or awaits
//! (`tests/no_alloc.rs` counts allocations over thousands of recorded ticks). Real-time settings
//! are applied on the loop thread before the first tick and reported in [`LoopStats::realtime`].
//!
//! ## Example
//! ```
//! use reprise_runtime::control_loop::{ControlLoop, LoopControl, RunLimit};
//! use reprise_runtime::clock::VirtualClock;
//! use reprise_runtime::config::LoopConfig;
//! # use reprise_runtime::{Events, Mode, TickHandler, TickInput, TickOutput};
//! # struct Idle;
//! # impl TickHandler for Idle {
//! #     fn tick(&mut self, _: &TickInput, _: &mut Events) -> TickOutput { TickOutput::idle(Mode::Disabled) }
//! # }
//! # fn devices() -> (impl reprise_hal::Master + Send + 'static, impl reprise_hal::Slave + Send + 'static) {
//! #     reprise_runtime::fake::fake_pair()
//! # }
//! let (master, slave) = devices();
//! let lp = ControlLoop::new(master, slave, Idle, Box::new(VirtualClock::new()), LoopConfig::default());
//! let control = lp.control(); // stop flag, take requests, live statistics
//! let thread = lp.spawn(RunLimit::ticks(1000)).unwrap();
//! let (_lp, stats) = thread.join().unwrap();
//! assert_eq!(stats.ticks, 1000);
//! assert_eq!(control.live().ticks, 1000);
//! ```

use crate::clock::Clock;
use crate::config::{LoopConfig, Pacing};
use crate::log::Frame;
use crate::probe::{NoProbe, Probe};
use crate::realtime;
use crate::recorder::RecorderSink;
use crate::stats::{LiveSnapshot, LiveStats, LoopStats};
use crate::tick::{Event, Events, TickHandler, TickInput};
use crate::viz::LiveSink;
use reprise_hal::{DeviceRole, DeviceStatus, Error as _, Master, MasterState, Slave, SlaveState};
use std::sync::atomic::{AtomicBool, AtomicU8, Ordering};
use std::sync::Arc;

/// When a run ends (whichever comes first; the stop flag always works).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RunLimit {
    /// Stop after this many ticks.
    pub max_ticks: Option<u64>,
    /// Stop once this much loop-clock time has passed since the run's first tick, s.
    pub max_duration_s: Option<f64>,
}

impl RunLimit {
    /// Run until stopped.
    pub fn until_stopped() -> Self {
        Self::default()
    }
    /// Run `n` ticks.
    pub fn ticks(n: u64) -> Self {
        Self {
            max_ticks: Some(n),
            max_duration_s: None,
        }
    }
    /// Run for `s` seconds of loop time.
    pub fn duration_s(s: f64) -> Self {
        Self {
            max_ticks: None,
            max_duration_s: Some(s),
        }
    }
}

const TAKE_NONE: u8 = 0;
const TAKE_START: u8 = 1;
const TAKE_STOP: u8 = 2;
const TAKE_TOGGLE: u8 = 3;

/// Shared with other threads: the stop flag, take requests and live statistics.
#[derive(Debug, Default)]
pub struct LoopControl {
    stop: AtomicBool,
    take: AtomicU8,
    live: LiveStats,
}

impl LoopControl {
    /// A fresh control block.
    pub fn new() -> Arc<Self> {
        Arc::new(Self::default())
    }
    /// Ask the loop to stop after the current tick.
    pub fn stop(&self) {
        self.stop.store(true, Ordering::Release);
    }
    /// Whether a stop was asked for.
    pub fn stop_requested(&self) -> bool {
        self.stop.load(Ordering::Acquire)
    }
    /// Start a take at the next tick (no effect if one is running).
    pub fn request_take_start(&self) {
        self.take.store(TAKE_START, Ordering::Release);
    }
    /// Stop the running take at the next tick (no effect if none is running).
    pub fn request_take_stop(&self) {
        self.take.store(TAKE_STOP, Ordering::Release);
    }
    /// Start or stop a take at the next tick.
    pub fn request_take_toggle(&self) {
        self.take.store(TAKE_TOGGLE, Ordering::Release);
    }
    /// The latest published statistics.
    pub fn live(&self) -> LiveSnapshot {
        self.live.read()
    }
}

/// The loop, owning its devices, handler, clock, probe and recorder sink.
pub struct ControlLoop<M, S, H, P = NoProbe> {
    master: M,
    slave: S,
    handler: H,
    probe: P,
    clock: Box<dyn Clock>,
    cfg: LoopConfig,
    recorder: Option<RecorderSink>,
    live: Option<LiveSink>,
    control: Arc<LoopControl>,
    stats: LoopStats,
    realtime_applied: bool,
    tick: u64,
    last_master: MasterState,
    last_slave: SlaveState,
    in_take: bool,
    frame: Frame,
}

impl<M: Master, S: Slave, H: TickHandler> ControlLoop<M, S, H, NoProbe> {
    /// A loop over started devices (`Device::start` done by the caller), paced by `clock` at
    /// `cfg.rate_hz` (device pacing when `cfg.pacing` is [`Pacing::Device`]).
    pub fn new(master: M, slave: S, handler: H, clock: Box<dyn Clock>, cfg: LoopConfig) -> Self {
        Self {
            master,
            slave,
            handler,
            probe: NoProbe,
            clock,
            cfg,
            recorder: None,
            live: None,
            control: LoopControl::new(),
            stats: LoopStats::default(),
            realtime_applied: false,
            tick: 0,
            last_master: MasterState::default(),
            last_slave: SlaveState::default(),
            in_take: false,
            frame: Frame::default(),
        }
    }
}

impl<M: Master, S: Slave, H: TickHandler, P: Probe> ControlLoop<M, S, H, P> {
    /// The same loop with `probe` filling the `aux` channel.
    pub fn with_probe<Q: Probe>(self, probe: Q) -> ControlLoop<M, S, H, Q> {
        ControlLoop {
            master: self.master,
            slave: self.slave,
            handler: self.handler,
            probe,
            clock: self.clock,
            cfg: self.cfg,
            recorder: self.recorder,
            live: self.live,
            control: self.control,
            stats: self.stats,
            realtime_applied: self.realtime_applied,
            tick: self.tick,
            last_master: self.last_master,
            last_slave: self.last_slave,
            in_take: self.in_take,
            frame: self.frame,
        }
    }

    /// Record every tick through `sink`. With a virtual clock the sink waits for room instead of
    /// dropping frames.
    pub fn with_recorder(mut self, mut sink: RecorderSink) -> Self {
        sink.set_wait_when_full(self.clock.is_virtual());
        self.recorder = Some(sink);
        self
    }

    /// Also hand every tick to the live view through `sink`. Unlike the recorder it never
    /// waits, on any clock: a frame that finds its queue full is dropped and counted there.
    pub fn with_live(mut self, sink: LiveSink) -> Self {
        self.live = Some(sink);
        self
    }

    /// Use an existing control block (stop flag, take requests, live statistics).
    pub fn with_control(mut self, control: Arc<LoopControl>) -> Self {
        self.control = control;
        self
    }

    /// The control block.
    pub fn control(&self) -> Arc<LoopControl> {
        self.control.clone()
    }

    /// The handler.
    pub fn handler(&self) -> &H {
        &self.handler
    }
    /// The handler, mutably (between runs).
    pub fn handler_mut(&mut self) -> &mut H {
        &mut self.handler
    }
    /// The master.
    pub fn master_mut(&mut self) -> &mut M {
        &mut self.master
    }
    /// The slave.
    pub fn slave_mut(&mut self) -> &mut S {
        &mut self.slave
    }
    /// The clock.
    pub fn clock(&self) -> &dyn Clock {
        self.clock.as_ref()
    }
    /// Statistics so far.
    pub fn stats(&self) -> &LoopStats {
        &self.stats
    }
    /// Ticks run so far (the next tick's number).
    pub fn ticks(&self) -> u64 {
        self.tick
    }
    /// Whether a take is running.
    pub fn in_take(&self) -> bool {
        self.in_take
    }

    /// Take the loop apart: devices, handler and probe.
    pub fn into_parts(self) -> (M, S, H, P) {
        (self.master, self.slave, self.handler, self.probe)
    }

    /// Run on the calling thread until `limit` or the stop flag; returns the statistics so far.
    /// Real-time settings are applied to the calling thread on the first run.
    pub fn run(&mut self, limit: RunLimit) -> LoopStats {
        if !self.realtime_applied {
            self.stats.realtime = realtime::apply(&self.cfg.realtime);
            self.realtime_applied = true;
        }
        let period_ns = self.cfg.period_ns();
        let device_paced = self.cfg.pacing == Pacing::Device;
        let timeout_ns = (self.cfg.device_timeout_ms * 1e6).max(1.0) as u64;
        let live_every = self.cfg.live_every_ticks.max(1);
        let start_ns = self.clock.now_ns();
        let end_tick = limit.max_ticks.map(|n| self.tick.saturating_add(n));
        let end_ns = limit
            .max_duration_s
            .map(|s| start_ns.saturating_add((s.max(0.0) * 1e9).round() as u64));
        let mut anchor_ns = start_ns;
        let mut k: u64 = 0;
        let mut prev_wake: Option<u64> = None;
        loop {
            if self.control.stop_requested() || end_tick.is_some_and(|e| self.tick >= e) {
                break;
            }
            let deadline_ns = anchor_ns.saturating_add(k.saturating_mul(period_ns));
            if end_ns.is_some_and(|e| deadline_ns >= e) {
                break;
            }
            // 1. wait
            let paced_read = if device_paced {
                let since = prev_wake.unwrap_or(start_ns);
                Some(self.wait_for_slave_sample(since.saturating_add(timeout_ns), period_ns))
            } else {
                self.clock.sleep_until(deadline_ns);
                None
            };
            let wake_ns = self.clock.now_ns();
            // The controllers step by the time that really passed (after a stall or an
            // overrun, more than a period: ticks are skipped, not caught up, so the skill and
            // the filters must integrate over the gap), within [½, 10] periods.
            let step_ns = match prev_wake {
                Some(p) => {
                    let elapsed = wake_ns.saturating_sub(p);
                    self.stats.period.record(elapsed);
                    elapsed.clamp(period_ns / 2, period_ns.saturating_mul(10))
                }
                None => period_ns,
            };
            prev_wake = Some(wake_ns);
            if !device_paced {
                let late_ns = wake_ns.saturating_sub(deadline_ns);
                self.stats.latency.record(late_ns);
                if late_ns >= period_ns {
                    self.stats.overruns += 1;
                    anchor_ns = wake_ns;
                    k = 0;
                }
            }
            k += 1;
            self.one_tick(wake_ns, step_ns, paced_read);
            let done_ns = self.clock.now_ns();
            self.stats.compute.record(done_ns.saturating_sub(wake_ns));
            self.stats.ticks += 1;
            if self.stats.ticks.is_multiple_of(live_every) {
                self.control
                    .live
                    .publish(&LiveSnapshot::of(&self.stats, wake_ns));
            }
        }
        let now = self.clock.now_ns();
        self.control
            .live
            .publish(&LiveSnapshot::of(&self.stats, now));
        self.stats.clone()
    }

    /// Device pacing: poll the slave until its sequence number changes or `timeout_at_ns`.
    /// Returns the last read (a timeout counts and returns whatever the last read gave).
    fn wait_for_slave_sample(
        &mut self,
        timeout_at_ns: u64,
        period_ns: u64,
    ) -> Result<SlaveState, S::Error> {
        let poll_ns = (period_ns / 20).clamp(1_000, 50_000);
        let last_seq = self.last_slave.stamp.seq;
        loop {
            let r = self.slave.read();
            if matches!(&r, Ok(s) if s.stamp.seq != last_seq) {
                return r;
            }
            let now = self.clock.now_ns();
            if now >= timeout_at_ns {
                self.stats.device_timeouts += 1;
                return r;
            }
            self.clock
                .sleep_until(now.saturating_add(poll_ns).min(timeout_at_ns));
        }
    }

    fn one_tick(
        &mut self,
        wake_ns: u64,
        step_ns: u64,
        paced: Option<Result<SlaveState, S::Error>>,
    ) {
        let mut events = Events::default();
        // 2. read
        let master_fresh = match self.master.read() {
            Ok(s) => {
                self.last_master = s;
                true
            }
            Err(e) => {
                self.stats.master.read_errors += 1;
                events.push(Event::DeviceError {
                    role: DeviceRole::Master,
                    kind: e.kind(),
                });
                false
            }
        };
        let slave_read = match paced {
            Some(r) => r,
            None => self.slave.read(),
        };
        let slave_fresh = match slave_read {
            Ok(s) => {
                self.last_slave = s;
                true
            }
            Err(e) => {
                self.stats.slave.read_errors += 1;
                events.push(Event::DeviceError {
                    role: DeviceRole::Slave,
                    kind: e.kind(),
                });
                false
            }
        };
        // A device that is not enabled is not fresh, whatever its read returned: a faulted
        // device, a remote device its server holds (its commands stopped arriving: a one-way
        // cut), a latched link loss, a device disabled behind the loop's back. The supervisor's
        // watchdog then sends the cell to Hold, and an engage re-enables the devices.
        let master_fresh = master_fresh && self.master.status() == DeviceStatus::Enabled;
        let slave_fresh = slave_fresh && self.slave.status() == DeviceStatus::Enabled;
        let input = TickInput {
            tick: self.tick,
            t_s: wake_ns as f64 * 1e-9,
            dt_s: step_ns as f64 * 1e-9,
            master: self.last_master,
            slave: self.last_slave,
            master_fresh,
            slave_fresh,
        };
        // 3. decide
        let out = self.handler.tick(&input, &mut events);
        if self.handler.take_enable_request() {
            // Recovery (an engage after a fault), not steady state: `enable` is idempotent on
            // an enabled device and, over the network, clears a latched link loss and the
            // server's hold. Failures are device errors like any other.
            if let Err(e) = self.slave.enable() {
                self.stats.slave.write_errors += 1;
                events.push(Event::DeviceError {
                    role: DeviceRole::Slave,
                    kind: e.kind(),
                });
            }
            if let Err(e) = self.master.enable() {
                self.stats.master.write_errors += 1;
                events.push(Event::DeviceError {
                    role: DeviceRole::Master,
                    kind: e.kind(),
                });
            }
        }
        // 4. write
        let slave_cmd_ok = match self.slave.command(&out.slave) {
            Ok(()) => true,
            Err(e) => {
                self.stats.slave.write_errors += 1;
                events.push(Event::DeviceError {
                    role: DeviceRole::Slave,
                    kind: e.kind(),
                });
                false
            }
        };
        let master_cmd_ok = match self.master.command(&out.master) {
            Ok(()) => true,
            Err(e) => {
                self.stats.master.write_errors += 1;
                events.push(Event::DeviceError {
                    role: DeviceRole::Master,
                    kind: e.kind(),
                });
                false
            }
        };
        // 5. probe, takes
        let aux = self.probe.sample(&input, &out);
        self.update_take(&mut events);
        // 6. record
        let dropped = events.dropped();
        self.stats.events_dropped += dropped;
        let f = &mut self.frame;
        f.tick = self.tick;
        f.time_ns = wake_ns;
        f.master = input.master;
        f.slave = input.slave;
        f.master_fresh = master_fresh;
        f.slave_fresh = slave_fresh;
        f.master_cmd = out.master;
        f.slave_cmd = out.slave;
        f.master_cmd_ok = master_cmd_ok;
        f.slave_cmd_ok = slave_cmd_ok;
        f.in_take = self.in_take;
        f.mode = out.mode;
        f.events = events;
        f.events_dropped = u32::try_from(dropped).unwrap_or(u32::MAX);
        f.aux = aux;
        if let Some(sink) = self.recorder.as_mut() {
            if sink.push(&self.frame) {
                self.stats.frames_queued += 1;
            } else {
                self.stats.frames_dropped += 1;
            }
        }
        if let Some(live) = self.live.as_mut() {
            live.push(&self.frame);
        }
        self.tick += 1;
    }

    /// Follow the handler's take events, then apply a pending command-line request.
    fn update_take(&mut self, events: &mut Events) {
        for e in events.iter() {
            match e {
                Event::TakeStarted => self.in_take = true,
                Event::TakeStopped => self.in_take = false,
                _ => {}
            }
        }
        let req = self.control.take.swap(TAKE_NONE, Ordering::AcqRel);
        let start = match req {
            TAKE_START => !self.in_take,
            TAKE_TOGGLE => !self.in_take,
            _ => false,
        };
        let stop = match req {
            TAKE_STOP | TAKE_TOGGLE => self.in_take,
            _ => false,
        };
        if start {
            events.push(Event::TakeStarted);
            self.in_take = true;
        } else if stop {
            events.push(Event::TakeStopped);
            self.in_take = false;
        }
    }
}

/// What a loop thread returns: the loop (devices, handler, probe) and its statistics.
pub type Finished<M, S, H, P> = (ControlLoop<M, S, H, P>, LoopStats);

/// A loop running on its own thread.
pub struct LoopThread<M, S, H, P> {
    handle: std::thread::JoinHandle<Finished<M, S, H, P>>,
    control: Arc<LoopControl>,
}

/// The loop thread panicked (a handler or device bug).
#[derive(Debug, thiserror::Error)]
#[error("the loop thread panicked")]
pub struct LoopPanicked;

impl<M, S, H, P> ControlLoop<M, S, H, P>
where
    M: Master + Send + 'static,
    S: Slave + Send + 'static,
    H: TickHandler + Send + 'static,
    P: Probe + Send + 'static,
{
    /// Run on a new thread named `reprise-loop` (never an async executor).
    pub fn spawn(mut self, limit: RunLimit) -> std::io::Result<LoopThread<M, S, H, P>> {
        let control = self.control();
        let handle = std::thread::Builder::new()
            .name("reprise-loop".into())
            .spawn(move || {
                let stats = self.run(limit);
                (self, stats)
            })?;
        Ok(LoopThread { handle, control })
    }
}

impl<M, S, H, P> LoopThread<M, S, H, P> {
    /// The control block (stop, takes, live statistics).
    pub fn control(&self) -> &Arc<LoopControl> {
        &self.control
    }
    /// Ask the loop to stop.
    pub fn stop(&self) {
        self.control.stop();
    }
    /// Whether the loop has returned.
    pub fn is_finished(&self) -> bool {
        self.handle.is_finished()
    }
    /// Wait for the loop to return; gives the loop back with its statistics.
    pub fn join(self) -> Result<Finished<M, S, H, P>, LoopPanicked> {
        self.handle.join().map_err(|_| LoopPanicked)
    }
}
