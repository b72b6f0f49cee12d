//! The device server: sits next to the devices, owns them, and serves one client session at a
//! time over the wire protocol.
//!
//! Every tick ([`DeviceServer::poll_once`]) it
//! 1. drains the socket (at most [`MAX_DATAGRAMS_PER_POLL`]): handshake, lifecycle requests and
//!    commands are handled at once; everything invalid is dropped and counted,
//! 2. runs each device's command watchdog: no valid command for the watchdog time ⇒ the slave is
//!    put in an impedance hold at its measured position and the master force is zeroed, latched
//!    until the client re-engages the device with `enable`,
//! 3. applies the newest command (unless held),
//! 4. reads every device and sends one State datagram to the session's peer,
//! 5. ends a session that has been silent for the session timeout.
//!
//! The handshake runs on the same socket and thread as the device loop (no tokio): it is a
//! single datagram exchange, and keeping it in `poll_once` makes the whole server steppable on a
//! virtual clock. [`DeviceServer::spawn`] runs `poll_once` at the tick rate on its own thread.

use super::codec::MAX_PAYLOAD;
use super::envelope::{EnvelopeConfig, MasterEnvelope, SlaveEnvelope};
use super::error::NetError;
use super::header::{MessageKind, PROTOCOL_VERSION};
use super::impair::{ImpairStats, Impairment};
use super::key::{os_random, Key, OS_RANDOM_OP};
use super::message::{
    Bye, ByeReason, Challenge, CommandMsg, Cookie, DeviceReport, Heartbeat, Hello, LifecycleOp,
    LifecycleReply, LifecycleRequest, RefuseReason, Reject, Roles, StateMsg, Target, Welcome,
    COOKIE_LEN,
};
use super::stats::{LinkStats, RejectReason};
use super::transport::{bind_udp, Admission, Link, Recv, DEFAULT_SOCKET_BUFFER};
use super::watchdog::{Watchdog, DEFAULT_WATCHDOG_NS};
use crate::device::{Device, Master, Slave};
use crate::error::{Error, ErrorKind};
use crate::time::{MonotonicTime, SharedTime};
use crate::types::{
    DeviceInfo, DeviceStatus, ImpedanceCommand, MasterCommand, MasterState, SlaveCommand,
    SlaveState, Vec3,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::marker::PhantomData;
use std::net::{Ipv4Addr, SocketAddr};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Most datagrams handled in one poll (the rest wait for the next tick), so a flood cannot
/// starve the device loop.
pub const MAX_DATAGRAMS_PER_POLL: usize = 256;
/// Handshake nonces remembered to refuse replayed Hellos. A nonce is remembered for the cookie
/// lifetime (a Hello older than that carries an expired cookie and is refused anyway); while all
/// entries are that young, a new verified Hello is dropped (counted `hellos_busy`), never an
/// entry evicted early.
pub const NONCE_MEMORY: usize = 1024;
/// Default lifetime of a handshake cookie, ns.
pub const DEFAULT_COOKIE_LIFETIME_NS: u64 = 1_000_000_000;

/// How the server is set up.
#[derive(Debug, Clone)]
pub struct ServerConfig {
    /// Address to bind (default `127.0.0.1:0`: loopback, any free port).
    pub listen: SocketAddr,
    /// The pre-shared key.
    pub key: Key,
    /// Command watchdog, ns (default 20 ms).
    pub watchdog_ns: u64,
    /// Tick period of [`DeviceServer::spawn`]'s loop, ns (default 1 ms); one State per tick.
    pub tick_ns: u64,
    /// Silence after which a session ends, ns (default 2 s).
    pub session_timeout_ns: u64,
    /// Stiffness of the watchdog hold, N/m (capped at the device's maximum).
    pub hold_stiffness_n_per_m: f64,
    /// Damping of the watchdog hold, N·s/m (capped at the device's maximum).
    pub hold_damping_ns_per_m: f64,
    /// Impairment of what the server sends.
    pub impairment: Impairment,
    /// Socket buffer size, bytes.
    pub socket_buffer_bytes: usize,
    /// How long a handshake cookie stays valid after its Challenge, ns (default 1 s).
    pub cookie_lifetime_ns: u64,
    /// The server's own limits on what reaches the devices ([`super::envelope`]).
    pub envelope: EnvelopeConfig,
}

impl ServerConfig {
    /// Defaults on loopback, any free port, with `key`.
    pub fn new(key: Key) -> Self {
        Self {
            listen: SocketAddr::from((Ipv4Addr::LOCALHOST, 0)),
            key,
            watchdog_ns: DEFAULT_WATCHDOG_NS,
            tick_ns: 1_000_000,
            session_timeout_ns: 2_000_000_000,
            hold_stiffness_n_per_m: 500.0,
            hold_damping_ns_per_m: 10.0,
            impairment: Impairment::none(),
            socket_buffer_bytes: DEFAULT_SOCKET_BUFFER,
            cookie_lifetime_ns: DEFAULT_COOKIE_LIFETIME_NS,
            envelope: EnvelopeConfig::default(),
        }
    }
}

/// Server counters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ServerStats {
    /// The link's counters.
    pub link: LinkStats,
    /// What the impairer did.
    pub impair: ImpairStats,
    /// Calls of `poll_once`.
    pub ticks: u64,
    /// Ticks of the spawned loop that started more than a tick late (skipped, never caught up).
    pub overruns: u64,
    /// Sessions opened.
    pub sessions_opened: u64,
    /// Sessions ended (Bye, timeout, replaced, shutdown).
    pub sessions_ended: u64,
    /// Handshakes refused (role unavailable, version mismatch).
    pub hellos_refused: u64,
    /// Of those, refused because a role asked for is not served here.
    pub hellos_refused_role: u64,
    /// Challenges sent (answers to a Hello without a valid cookie).
    pub challenges_sent: u64,
    /// Hellos whose cookie was present but invalid (expired, another address or nonce, forged).
    pub bad_cookies: u64,
    /// Hellos not answered because the reply would have been larger than the Hello.
    pub hellos_too_short: u64,
    /// Verified Hellos dropped because the nonce memory was full of unexpired entries.
    pub hellos_busy: u64,
    /// Commands applied to a device.
    pub commands_applied: u64,
    /// Commands a device refused.
    pub commands_refused: u64,
    /// Commands the server's envelope changed before applying them (speed, force, damping).
    pub commands_limited: u64,
    /// Commands dropped because the device is held.
    pub commands_ignored_held: u64,
    /// Late Commands dropped because their device had already received a newer Command (or a
    /// newer lifecycle request). A late Command whose device has nothing newer is acted on.
    pub commands_superseded: u64,
    /// Lifecycle requests performed (repeats answered from memory are not counted).
    pub lifecycle_requests: u64,
    /// Watchdog trips.
    pub watchdog_trips: u64,
    /// Silence from the last valid command to the latest trip, ns.
    pub last_trip_silence_ns: Option<u64>,
    /// Hold commands the device refused.
    pub hold_errors: u64,
}

/// A device type that does not exist, for a server with only a master or only a slave:
/// `DeviceServer<M, NoDevice>` or `DeviceServer<NoDevice, S>`.
#[derive(Debug)]
pub enum NoDevice {}

impl Device for NoDevice {
    type Error = crate::error::DeviceError;
    fn info(&self) -> &DeviceInfo {
        match *self {}
    }
    fn status(&self) -> DeviceStatus {
        match *self {}
    }
    fn open(&mut self) -> Result<(), Self::Error> {
        match *self {}
    }
    fn calibrate(&mut self) -> Result<(), Self::Error> {
        match *self {}
    }
    fn enable(&mut self) -> Result<(), Self::Error> {
        match *self {}
    }
    fn disable(&mut self) -> Result<(), Self::Error> {
        match *self {}
    }
    fn close(&mut self) -> Result<(), Self::Error> {
        match *self {}
    }
}
impl Master for NoDevice {
    fn read(&mut self) -> Result<MasterState, Self::Error> {
        match *self {}
    }
    fn command(&mut self, _: &MasterCommand) -> Result<(), Self::Error> {
        match *self {}
    }
}
impl Slave for NoDevice {
    fn read(&mut self) -> Result<SlaveState, Self::Error> {
        match *self {}
    }
    fn command(&mut self, _: &SlaveCommand) -> Result<(), Self::Error> {
        match *self {}
    }
}

/// What differs between serving a master and serving a slave.
trait Side {
    type Dev: Device;
    type State: Copy;
    type Command: Copy;
    type Envelope;
    fn envelope(info: &DeviceInfo, cfg: &ServerConfig) -> Self::Envelope;
    /// The command within the envelope at `now_ns`, and whether it changed.
    fn limit(
        env: &mut Self::Envelope,
        c: &Self::Command,
        measured: Option<&Self::State>,
        now_ns: u64,
    ) -> (Self::Command, bool);
    /// The server's own hold `c` went out at `now_ns`.
    fn note_hold(env: &mut Self::Envelope, c: &Self::Command, now_ns: u64);
    fn read(dev: &mut Self::Dev) -> Result<Self::State, ErrorKind>;
    fn apply(dev: &mut Self::Dev, c: &Self::Command) -> Result<(), ErrorKind>;
    /// The safe command: master force zero, slave impedance hold at `measured`.
    fn hold(info: &DeviceInfo, measured: Option<&Self::State>, cfg: &ServerConfig)
        -> Self::Command;
}

struct MasterSide<M>(PhantomData<M>);
struct SlaveSide<S>(PhantomData<S>);

impl<M: Master> Side for MasterSide<M> {
    type Dev = M;
    type State = MasterState;
    type Command = MasterCommand;
    type Envelope = MasterEnvelope;
    fn envelope(info: &DeviceInfo, cfg: &ServerConfig) -> MasterEnvelope {
        MasterEnvelope::new(info, cfg.envelope)
    }
    fn limit(
        env: &mut MasterEnvelope,
        c: &MasterCommand,
        _: Option<&MasterState>,
        now_ns: u64,
    ) -> (MasterCommand, bool) {
        env.limit(*c, now_ns)
    }
    fn note_hold(_: &mut MasterEnvelope, _: &MasterCommand, _: u64) {}
    fn read(dev: &mut M) -> Result<MasterState, ErrorKind> {
        dev.read().map_err(|e| e.kind())
    }
    fn apply(dev: &mut M, c: &MasterCommand) -> Result<(), ErrorKind> {
        dev.command(c).map_err(|e| e.kind())
    }
    fn hold(_: &DeviceInfo, _: Option<&MasterState>, _: &ServerConfig) -> MasterCommand {
        MasterCommand::zero()
    }
}

impl<S: Slave> Side for SlaveSide<S> {
    type Dev = S;
    type State = SlaveState;
    type Command = SlaveCommand;
    type Envelope = SlaveEnvelope;
    fn envelope(info: &DeviceInfo, cfg: &ServerConfig) -> SlaveEnvelope {
        SlaveEnvelope::new(info, cfg.envelope)
    }
    fn limit(
        env: &mut SlaveEnvelope,
        c: &SlaveCommand,
        measured: Option<&SlaveState>,
        now_ns: u64,
    ) -> (SlaveCommand, bool) {
        match c {
            SlaveCommand::Idle => {
                env.note(None, now_ns);
                (SlaveCommand::Idle, false)
            }
            SlaveCommand::Impedance(i) => {
                let (l, changed) = env.limit(*i, measured, now_ns);
                (SlaveCommand::Impedance(l), changed)
            }
        }
    }
    fn note_hold(env: &mut SlaveEnvelope, c: &SlaveCommand, now_ns: u64) {
        let p = match c {
            SlaveCommand::Impedance(i) => Some(i.position_m),
            SlaveCommand::Idle => None,
        };
        env.note(p, now_ns);
    }
    fn read(dev: &mut S) -> Result<SlaveState, ErrorKind> {
        dev.read().map_err(|e| e.kind())
    }
    fn apply(dev: &mut S, c: &SlaveCommand) -> Result<(), ErrorKind> {
        dev.command(c).map_err(|e| e.kind())
    }
    fn hold(info: &DeviceInfo, measured: Option<&SlaveState>, cfg: &ServerConfig) -> SlaveCommand {
        let Some(m) = measured else {
            return SlaveCommand::Idle;
        };
        // Inside the workspace box, so the hold itself passes validation.
        let p = Vec3::from_fn(|i, _| {
            m.position_m[i].clamp(info.workspace_min_m[i], info.workspace_max_m[i])
        });
        let k = cfg
            .hold_stiffness_n_per_m
            .clamp(0.0, info.max_stiffness_n_per_m);
        let d = cfg
            .hold_damping_ns_per_m
            .clamp(0.0, info.max_damping_ns_per_m);
        SlaveCommand::Impedance(ImpedanceCommand::hold(p, Vec3::repeat(k), Vec3::repeat(d)))
    }
}

/// One served device and its watchdog.
struct Served<X: Side> {
    dev: X::Dev,
    info: DeviceInfo,
    envelope: X::Envelope,
    watchdog: Watchdog,
    pending: Option<X::Command>,
    state: Result<X::State, ErrorKind>,
    last_good: Option<X::State>,
    held: bool,
    command_error: Option<ErrorKind>,
    /// Sequence number of the newest datagram of the session acted on for this device (a
    /// Command or a lifecycle request): older Commands for it are superseded.
    newest_seq: u64,
}

impl<X: Side> Served<X> {
    fn new(dev: X::Dev, cfg: &ServerConfig) -> Self {
        let info = dev.info().clone();
        let watchdog_ns = cfg.watchdog_ns;
        Self {
            envelope: X::envelope(&info, cfg),
            dev,
            info,
            watchdog: Watchdog::new(watchdog_ns),
            pending: None,
            state: Err(ErrorKind::InvalidState),
            last_good: None,
            held: false,
            command_error: None,
            newest_seq: 0,
        }
    }

    fn report(&self) -> DeviceReport<X::State> {
        DeviceReport {
            status: self.dev.status(),
            state: self.state,
            held: self.held,
            command_error: self.command_error,
        }
    }

    /// A valid command arrived in datagram `seq`: newest wins per device.
    fn command(&mut self, now_ns: u64, seq: u64, c: X::Command, stats: &mut ServerStats) {
        if seq <= self.newest_seq {
            stats.commands_superseded += 1;
            return;
        }
        self.newest_seq = seq;
        if self.held {
            stats.commands_ignored_held += 1;
            return;
        }
        self.watchdog.feed(now_ns);
        self.pending = Some(c);
    }

    /// Put the device in its safe command, measured now.
    fn engage_hold(&mut self, now_ns: u64, cfg: &ServerConfig, stats: &mut ServerStats) {
        let measured = X::read(&mut self.dev).ok().or(self.last_good);
        let c = X::hold(&self.info, measured.as_ref(), cfg);
        if X::apply(&mut self.dev, &c).is_err() {
            stats.hold_errors += 1;
        }
        X::note_hold(&mut self.envelope, &c, now_ns);
        self.pending = None;
    }

    /// Watchdog, newest command, read.
    fn tick(&mut self, now_ns: u64, cfg: &ServerConfig, stats: &mut ServerStats) {
        if self.watchdog.check(now_ns) {
            self.held = true;
            stats.watchdog_trips += 1;
            stats.last_trip_silence_ns = self
                .watchdog
                .last_fed_ns()
                .map(|l| now_ns.saturating_sub(l));
            self.engage_hold(now_ns, cfg, stats);
        }
        if let Some(c) = self.pending.take() {
            let (c, changed) = X::limit(&mut self.envelope, &c, self.last_good.as_ref(), now_ns);
            stats.commands_limited += u64::from(changed);
            match X::apply(&mut self.dev, &c) {
                Ok(()) => {
                    stats.commands_applied += 1;
                    self.command_error = None;
                }
                Err(k) => {
                    stats.commands_refused += 1;
                    self.command_error = Some(k);
                }
            }
        }
        self.state = X::read(&mut self.dev);
        if let Ok(s) = self.state {
            self.last_good = Some(s);
        }
    }

    /// The session ended while the device was being commanded: hold it.
    fn session_over(&mut self, now_ns: u64, cfg: &ServerConfig, stats: &mut ServerStats) {
        if self.watchdog.is_armed() && !self.held {
            self.held = true;
            self.engage_hold(now_ns, cfg, stats);
        }
        self.watchdog.disarm();
        self.pending = None;
        self.newest_seq = 0;
    }

    fn lifecycle(
        &mut self,
        now_ns: u64,
        op: LifecycleOp,
        cfg: &ServerConfig,
        stats: &mut ServerStats,
    ) -> Result<(), ErrorKind> {
        let r = match op {
            LifecycleOp::Open => self.dev.open(),
            LifecycleOp::Calibrate => self.dev.calibrate(),
            LifecycleOp::Enable => self.dev.enable(),
            LifecycleOp::Disable => self.dev.disable(),
            LifecycleOp::Close => self.dev.close(),
        }
        .map_err(|e| e.kind());
        match op {
            LifecycleOp::Enable if r.is_ok() => {
                // Re-engage: clear the hold, watch again from the next command, start from a
                // hold at the measured position (bumpless).
                self.held = false;
                self.watchdog.rearm();
                self.engage_hold(now_ns, cfg, stats);
            }
            LifecycleOp::Disable | LifecycleOp::Close => {
                self.held = false;
                self.watchdog.disarm();
                self.pending = None;
            }
            _ => {}
        }
        r
    }
}

#[derive(Debug, Clone, Copy)]
struct Session {
    id: u64,
    peer: SocketAddr,
    nonce: u64,
    roles: Roles,
    last_heard_ns: u64,
    last_reply: Option<LifecycleReply>,
}

/// The device server. Generic over any [`Master`] and [`Slave`]; use [`NoDevice`] for the one
/// it does not serve.
pub struct DeviceServer<M: Master, S: Slave> {
    cfg: ServerConfig,
    link: Link,
    addr: SocketAddr,
    master: Option<Served<MasterSide<M>>>,
    slave: Option<Served<SlaveSide<S>>>,
    session: Option<Session>,
    /// `(nonce, admitted at ns)` of verified Hellos; nonce 0 marks a free entry.
    nonces: Box<[(u64, u64); NONCE_MEMORY]>,
    /// Random per server run: keys the handshake cookies.
    cookie_secret: Key,
    rng: ChaCha8Rng,
    stats: ServerStats,
}

impl<M: Master, S: Slave> std::fmt::Debug for DeviceServer<M, S> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DeviceServer")
            .field("addr", &self.addr)
            .field("session", &self.session)
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

impl<M: Master> DeviceServer<M, NoDevice> {
    /// A server of a master only.
    pub fn master_only(cfg: ServerConfig, master: M) -> Result<Self, NetError> {
        Self::bind(cfg, Some(master), None)
    }
}

impl<S: Slave> DeviceServer<NoDevice, S> {
    /// A server of a slave only.
    pub fn slave_only(cfg: ServerConfig, slave: S) -> Result<Self, NetError> {
        Self::bind(cfg, None, Some(slave))
    }
}

impl<M: Master, S: Slave> DeviceServer<M, S> {
    /// Bind `cfg.listen` and serve `master` and/or `slave`. Nothing runs until
    /// [`DeviceServer::poll_once`] or [`DeviceServer::spawn`].
    pub fn bind(cfg: ServerConfig, master: Option<M>, slave: Option<S>) -> Result<Self, NetError> {
        let socket = bind_udp(cfg.listen, cfg.socket_buffer_bytes)?;
        let link = Link::new(socket, cfg.key.clone(), cfg.impairment);
        let addr = link.local_addr()?;
        let mut seed = [0u8; 32];
        let mut secret = [0u8; 32];
        for b in [&mut seed, &mut secret] {
            os_random(b).map_err(|source| NetError::Io {
                op: OS_RANDOM_OP,
                source,
            })?;
        }
        Ok(Self {
            master: master.map(|m| Served::new(m, &cfg)),
            slave: slave.map(|s| Served::new(s, &cfg)),
            link,
            addr,
            session: None,
            nonces: Box::new([(0, 0); NONCE_MEMORY]),
            cookie_secret: Key::from_bytes(secret),
            rng: ChaCha8Rng::from_seed(seed),
            stats: ServerStats::default(),
            cfg,
        })
    }

    /// The bound address (with the port the OS picked).
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// The configuration.
    pub fn config(&self) -> &ServerConfig {
        &self.cfg
    }

    /// The counters.
    pub fn stats(&self) -> ServerStats {
        let mut s = self.stats;
        s.link = self.link.stats;
        s.impair = self.link.impair_stats();
        s
    }

    /// The current session's peer.
    pub fn peer(&self) -> Option<SocketAddr> {
        self.session.map(|s| s.peer)
    }

    /// The current session id.
    pub fn session_id(&self) -> Option<u64> {
        self.session.map(|s| s.id)
    }

    /// Whether the watchdog holds the device `target`.
    pub fn is_held(&self, target: Target) -> bool {
        match target {
            Target::Master => self.master.as_ref().is_some_and(|m| m.held),
            Target::Slave => self.slave.as_ref().is_some_and(|s| s.held),
        }
    }

    /// When the watchdog of `target` tripped (server clock, ns).
    pub fn tripped_at_ns(&self, target: Target) -> Option<u64> {
        match target {
            Target::Master => self
                .master
                .as_ref()
                .and_then(|m| m.watchdog.tripped_at_ns()),
            Target::Slave => self.slave.as_ref().and_then(|s| s.watchdog.tripped_at_ns()),
        }
    }

    /// The served master.
    pub fn master(&self) -> Option<&M> {
        self.master.as_ref().map(|m| &m.dev)
    }
    /// The served master, mutably (a simulator's stepping, tests).
    pub fn master_mut(&mut self) -> Option<&mut M> {
        self.master.as_mut().map(|m| &mut m.dev)
    }
    /// The served slave.
    pub fn slave(&self) -> Option<&S> {
        self.slave.as_ref().map(|s| &s.dev)
    }
    /// The served slave, mutably.
    pub fn slave_mut(&mut self) -> Option<&mut S> {
        self.slave.as_mut().map(|s| &mut s.dev)
    }
    /// The devices back.
    pub fn into_devices(self) -> (Option<M>, Option<S>) {
        (self.master.map(|m| m.dev), self.slave.map(|s| s.dev))
    }

    /// One tick of the server at `now_ns` (its own clock: monotonic in [`DeviceServer::spawn`],
    /// or a virtual time in tests). Never blocks; never fails (everything is counted).
    pub fn poll_once(&mut self, now_ns: u64) {
        self.stats.ticks += 1;
        // Datagrams from other addresses are dropped only once the session is established (an
        // in-session datagram from its peer was admitted): a Hello alone proves nothing (it may be
        // a capture replayed to a restarted server), so a pending session never locks out the
        // real client's new Hello.
        for _ in 0..MAX_DATAGRAMS_PER_POLL {
            let peer = self
                .session
                .filter(|_| self.link.session_started())
                .map(|s| s.peer);
            match self.link.recv(peer) {
                Recv::Empty => break,
                Recv::Dropped => {}
                Recv::Got { from, header, kind } => self.handle(now_ns, from, &header, kind),
            }
        }
        let (cfg, stats) = (&self.cfg, &mut self.stats);
        if let Some(m) = self.master.as_mut() {
            m.tick(now_ns, cfg, stats);
        }
        if let Some(s) = self.slave.as_mut() {
            s.tick(now_ns, cfg, stats);
        }
        if let Some(s) = self.session {
            self.link.flush(now_ns, s.peer);
            let msg = StateMsg {
                master: self
                    .master
                    .as_ref()
                    .filter(|_| s.roles.master())
                    .map(Served::report),
                slave: self
                    .slave
                    .as_ref()
                    .filter(|_| s.roles.slave())
                    .map(Served::report),
            };
            // A State always fits (fixed-size types); an encoding error is counted as a send error.
            if self
                .link
                .send(now_ns, s.peer, MessageKind::State, s.id, &msg)
                .is_err()
            {
                self.link.stats.send_errors += 1;
            }
            if now_ns.saturating_sub(s.last_heard_ns) > self.cfg.session_timeout_ns {
                self.end_session(now_ns, Some(ByeReason::SessionTimeout));
            }
        }
    }

    /// End the session (if any) with a Bye and hold every commanded device.
    pub fn shutdown(&mut self, now_ns: u64) {
        self.end_session(now_ns, Some(ByeReason::ServerShutdown));
    }

    fn end_session(&mut self, now_ns: u64, bye: Option<ByeReason>) {
        let Some(s) = self.session.take() else { return };
        if let Some(reason) = bye {
            let _ = self
                .link
                .send(now_ns, s.peer, MessageKind::Bye, s.id, &Bye { reason });
            self.link.flush(u64::MAX, s.peer);
        }
        let (cfg, stats) = (&self.cfg, &mut self.stats);
        if let Some(m) = self.master.as_mut() {
            m.session_over(now_ns, cfg, stats);
        }
        if let Some(sl) = self.slave.as_mut() {
            sl.session_over(now_ns, cfg, stats);
        }
        self.stats.sessions_ended += 1;
    }

    fn handle(
        &mut self,
        now_ns: u64,
        from: SocketAddr,
        header: &super::header::Header,
        kind: MessageKind,
    ) {
        if header.version != PROTOCOL_VERSION {
            if kind == MessageKind::Hello {
                // The nonce is the first field of every version's Hello.
                let nonce = self.link.decode_prefix::<u64>().unwrap_or(0);
                self.refuse(now_ns, from, nonce, RefuseReason::VersionMismatch);
            }
            self.link.stats.reject(RejectReason::BadVersion);
            return;
        }
        match kind {
            MessageKind::Hello => self.hello(now_ns, from, header),
            MessageKind::Command
            | MessageKind::LifecycleRequest
            | MessageKind::Bye
            | MessageKind::Heartbeat => {
                let Some(mut s) = self.session else {
                    self.link.stats.reject(RejectReason::WrongSession);
                    return;
                };
                // Newest wins — per device for Commands: the master's and the slave's Commands
                // share the client's sequence numbers, so with jitter one device's Command often
                // arrives after the other's newer one. Every other late datagram is dropped (a
                // late lifecycle request could repeat an operation already superseded).
                match self.link.admit_verdict(now_ns, header, s.id) {
                    Some(Admission::Newest) => {}
                    Some(Admission::Late) if kind == MessageKind::Command => {}
                    _ => return,
                }
                s.last_heard_ns = now_ns;
                self.session = Some(s);
                match kind {
                    MessageKind::Command => self.command(now_ns, header.seq, s),
                    MessageKind::LifecycleRequest => self.lifecycle(now_ns, header.seq, s),
                    MessageKind::Bye => {
                        if self.link.decode::<Bye>().is_some() {
                            self.end_session(now_ns, None);
                        }
                    }
                    _ => {
                        let _ = self.link.decode::<Heartbeat>();
                    }
                }
            }
            MessageKind::Welcome
            | MessageKind::Reject
            | MessageKind::Challenge
            | MessageKind::State
            | MessageKind::LifecycleReply => {
                self.link.stats.reject(RejectReason::Unexpected);
            }
        }
    }

    fn refuse(&mut self, now_ns: u64, to: SocketAddr, nonce: u64, reason: RefuseReason) {
        self.stats.hellos_refused += 1;
        // A Reject may answer a Hello of another version, not verified: never larger than it.
        let limit = self.link.last_datagram_len();
        match self.link.send_at_most(
            now_ns,
            to,
            MessageKind::Reject,
            0,
            &Reject { nonce, reason },
            limit,
        ) {
            Ok(true) => {}
            Ok(false) => self.stats.hellos_too_short += 1,
            Err(_) => self.link.stats.send_errors += 1,
        }
        self.link.flush(u64::MAX, to);
    }

    /// The cookie for a Hello with `nonce` from `from` at `issued_ns`:
    /// `issued_ns (u64 LE) ‖ BLAKE3_keyed(secret, issued_ns ‖ address ‖ port ‖ nonce)[0..16]`.
    fn cookie(&self, issued_ns: u64, from: SocketAddr, nonce: u64) -> Cookie {
        let mut input = [0u8; 8 + 16 + 2 + 8];
        input[..8].copy_from_slice(&issued_ns.to_le_bytes());
        let ip = match from.ip() {
            std::net::IpAddr::V4(a) => a.to_ipv6_mapped().octets(),
            std::net::IpAddr::V6(a) => a.octets(),
        };
        input[8..24].copy_from_slice(&ip);
        input[24..26].copy_from_slice(&from.port().to_le_bytes());
        input[26..].copy_from_slice(&nonce.to_le_bytes());
        let mac = super::auth::tag(&self.cookie_secret, &input);
        let mut c = [0u8; COOKIE_LEN];
        c[..8].copy_from_slice(&issued_ns.to_le_bytes());
        c[8..].copy_from_slice(&mac);
        c
    }

    /// Whether `cookie` was issued by this server run to `from` for `nonce` within the cookie
    /// lifetime (constant-time comparison of the MAC).
    fn cookie_valid(&self, cookie: &Cookie, now_ns: u64, from: SocketAddr, nonce: u64) -> bool {
        let mut issued = [0u8; 8];
        issued.copy_from_slice(&cookie[..8]);
        let issued_ns = u64::from_le_bytes(issued);
        if issued_ns > now_ns || now_ns - issued_ns > self.cfg.cookie_lifetime_ns {
            return false;
        }
        let want = self.cookie(issued_ns, from, nonce);
        want.iter()
            .zip(cookie.iter())
            .fold(0u8, |acc, (a, b)| acc | (a ^ b))
            == 0
    }

    /// Answer a Hello without a valid cookie with a Challenge, never larger than the Hello.
    fn challenge(&mut self, now_ns: u64, to: SocketAddr, nonce: u64) {
        let c = Challenge {
            nonce,
            cookie: self.cookie(now_ns, to, nonce),
        };
        let limit = self.link.last_datagram_len();
        match self
            .link
            .send_at_most(now_ns, to, MessageKind::Challenge, 0, &c, limit)
        {
            Ok(true) => self.stats.challenges_sent += 1,
            Ok(false) => self.stats.hellos_too_short += 1,
            Err(_) => self.link.stats.send_errors += 1,
        }
        self.link.flush(u64::MAX, to);
    }

    /// Remember a verified Hello's nonce: `false` if it was seen within the cookie lifetime (a
    /// replay) or the memory is full of such nonces (counted busy).
    fn remember_nonce(&mut self, now_ns: u64, nonce: u64) -> bool {
        let lifetime = self.cfg.cookie_lifetime_ns;
        let mut free = None;
        for (i, (n, at)) in self.nonces.iter_mut().enumerate() {
            if *n != 0 && now_ns.saturating_sub(*at) > lifetime {
                *n = 0;
            }
            if *n == nonce && nonce != 0 {
                self.link.stats.reject(RejectReason::ReplayedHello);
                return false;
            }
            if *n == 0 && free.is_none() {
                free = Some(i);
            }
        }
        match free.and_then(|i| self.nonces.get_mut(i)) {
            Some(slot) => {
                *slot = (nonce, now_ns);
                true
            }
            None => {
                self.stats.hellos_busy += 1;
                false
            }
        }
    }

    fn hello(&mut self, now_ns: u64, from: SocketAddr, header: &super::header::Header) {
        if header.session != 0 {
            self.link.stats.reject(RejectReason::WrongSession);
            return;
        }
        let Some(hello) = self.link.decode::<Hello>() else {
            return;
        };
        // Nothing of a Hello is acted on before its cookie shows that the sender receives at
        // its source address: a captured or spoofed Hello only earns a Challenge, no larger.
        if !self.cookie_valid(&hello.cookie, now_ns, from, hello.nonce) {
            if hello.cookie != [0; COOKIE_LEN] {
                self.stats.bad_cookies += 1;
            }
            self.challenge(now_ns, from, hello.nonce);
            return;
        }
        if let Some(s) = self
            .session
            .filter(|s| s.nonce == hello.nonce && s.peer == from)
        {
            if self.link.session_started() {
                // The client is already in the session: this Hello is a replay.
                self.link.stats.reject(RejectReason::ReplayedHello);
            } else {
                // A retransmitted Hello (our Welcome was lost): answer again, same session.
                self.link.admit_handshake(now_ns, header);
                self.welcome(now_ns, s);
            }
            return;
        }
        if !self.remember_nonce(now_ns, hello.nonce) {
            return;
        }
        if (hello.roles.master() && self.master.is_none())
            || (hello.roles.slave() && self.slave.is_none())
        {
            self.stats.hellos_refused_role += 1;
            self.refuse(now_ns, from, hello.nonce, RefuseReason::RoleUnavailable);
            return;
        }
        // A new handshake from the peer replaces its session.
        self.end_session(now_ns, None);
        let id = loop {
            let id: u64 = self.rng.random();
            if id != 0 {
                break id;
            }
        };
        let s = Session {
            id,
            peer: from,
            nonce: hello.nonce,
            roles: hello.roles,
            last_heard_ns: now_ns,
            last_reply: None,
        };
        self.session = Some(s);
        self.stats.sessions_opened += 1;
        self.link.reset_session();
        self.link.admit_handshake(now_ns, header);
        self.welcome(now_ns, s);
    }

    fn welcome(&mut self, now_ns: u64, s: Session) {
        let w = Welcome {
            nonce: s.nonce,
            session: s.id,
            roles: s.roles,
            master: self
                .master
                .as_ref()
                .filter(|_| s.roles.master())
                .map(|m| m.info.clone()),
            slave: self
                .slave
                .as_ref()
                .filter(|_| s.roles.slave())
                .map(|m| m.info.clone()),
            watchdog_ns: self.cfg.watchdog_ns,
            state_period_ns: self.cfg.tick_ns,
            session_timeout_ns: self.cfg.session_timeout_ns,
        };
        if self
            .link
            .send(now_ns, s.peer, MessageKind::Welcome, s.id, &w)
            .is_err()
        {
            // Device descriptions longer than a datagram: counted, the client times out.
            self.link.stats.send_errors += 1;
        }
        self.link.flush(now_ns, s.peer);
    }

    fn command(&mut self, now_ns: u64, seq: u64, s: Session) {
        let Some(c) = self.link.decode::<CommandMsg>() else {
            return;
        };
        let stats = &mut self.stats;
        let mut unexpected = false;
        if let Some(mc) = c.master {
            match self.master.as_mut().filter(|_| s.roles.master()) {
                Some(m) => m.command(now_ns, seq, mc, stats),
                None => unexpected = true,
            }
        }
        if let Some(sc) = c.slave {
            match self.slave.as_mut().filter(|_| s.roles.slave()) {
                Some(sl) => sl.command(now_ns, seq, sc, stats),
                None => unexpected = true,
            }
        }
        if unexpected {
            self.link.stats.reject(RejectReason::Unexpected);
        }
    }

    fn lifecycle(&mut self, now_ns: u64, seq: u64, mut s: Session) {
        let Some(req) = self.link.decode::<LifecycleRequest>() else {
            return;
        };
        // A lifecycle request is a barrier for its device: Commands sent before it, arriving
        // late, are superseded.
        match req.target {
            Target::Master => {
                if let Some(m) = self.master.as_mut() {
                    m.newest_seq = m.newest_seq.max(seq);
                }
            }
            Target::Slave => {
                if let Some(sl) = self.slave.as_mut() {
                    sl.newest_seq = sl.newest_seq.max(seq);
                }
            }
        }
        let reply = match s
            .last_reply
            .filter(|r| r.id == req.id && r.target == req.target)
        {
            Some(r) => r,
            None => {
                self.stats.lifecycle_requests += 1;
                let (cfg, stats) = (&self.cfg, &mut self.stats);
                let (result, status) = match req.target {
                    Target::Master => match self.master.as_mut().filter(|_| s.roles.master()) {
                        Some(m) => (m.lifecycle(now_ns, req.op, cfg, stats), m.dev.status()),
                        None => (Err(ErrorKind::Unavailable), DeviceStatus::Closed),
                    },
                    Target::Slave => match self.slave.as_mut().filter(|_| s.roles.slave()) {
                        Some(sl) => (sl.lifecycle(now_ns, req.op, cfg, stats), sl.dev.status()),
                        None => (Err(ErrorKind::Unavailable), DeviceStatus::Closed),
                    },
                };
                let r = LifecycleReply {
                    id: req.id,
                    target: req.target,
                    op: req.op,
                    result,
                    status,
                };
                s.last_reply = Some(r);
                self.session = Some(s);
                r
            }
        };
        let _ = self
            .link
            .send(now_ns, s.peer, MessageKind::LifecycleReply, s.id, &reply);
        self.link.flush(now_ns, s.peer);
    }

    /// Run [`DeviceServer::poll_once`] every `tick_ns` on its own thread, on the monotonic clock.
    pub fn spawn(self) -> Result<ServerHandle<M, S>, NetError>
    where
        M: Send + 'static,
        S: Send + 'static,
    {
        self.spawn_with(MonotonicTime::new().shared(), |_, _| {})
    }

    /// Like [`DeviceServer::spawn`], stamping with `time` and calling `before_tick(server, now)`
    /// before every poll (a simulator steps its world there). Pacing is on the wall clock with
    /// absolute deadlines; a tick that starts more than one period late is counted as an
    /// overrun and the schedule restarts from now (no burst of catch-up ticks).
    pub fn spawn_with<F>(
        self,
        time: SharedTime,
        mut before_tick: F,
    ) -> Result<ServerHandle<M, S>, NetError>
    where
        M: Send + 'static,
        S: Send + 'static,
        F: FnMut(&mut Self, u64) + Send + 'static,
    {
        let stop = Arc::new(AtomicBool::new(false));
        let shared = Arc::new(Mutex::new(self.stats()));
        let addr = self.addr;
        let tick = Duration::from_nanos(self.cfg.tick_ns.max(1));
        let (stop2, shared2) = (stop.clone(), shared.clone());
        let mut server = self;
        let join = std::thread::Builder::new()
            .name("reprise-net-server".into())
            .spawn(move || {
                let mut next = Instant::now();
                while !stop2.load(Ordering::Acquire) {
                    let now = time.now_ns();
                    before_tick(&mut server, now);
                    server.poll_once(time.now_ns());
                    if server.stats.ticks.is_multiple_of(16) {
                        if let Ok(mut g) = shared2.try_lock() {
                            *g = server.stats();
                        }
                    }
                    next += tick;
                    let wall = Instant::now();
                    if next > wall {
                        std::thread::sleep(next - wall);
                    } else if wall - next > tick {
                        server.stats.overruns += 1;
                        next = wall;
                    }
                }
                server.shutdown(time.now_ns());
                server
            })
            .map_err(|_| NetError::Thread("could not spawn the server thread"))?;
        Ok(ServerHandle {
            stop,
            join: Some(join),
            stats: shared,
            addr,
        })
    }
}

/// A server running on its own thread.
#[derive(Debug)]
pub struct ServerHandle<M: Master, S: Slave> {
    stop: Arc<AtomicBool>,
    join: Option<std::thread::JoinHandle<DeviceServer<M, S>>>,
    stats: Arc<Mutex<ServerStats>>,
    addr: SocketAddr,
}

impl<M: Master, S: Slave> ServerHandle<M, S> {
    /// The bound address.
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// The counters, as of at most 16 ticks ago.
    pub fn stats(&self) -> ServerStats {
        match self.stats.lock() {
            Ok(g) => *g,
            Err(p) => *p.into_inner(),
        }
    }

    /// Whether the thread is still running.
    pub fn is_running(&self) -> bool {
        self.join.as_ref().is_some_and(|j| !j.is_finished())
    }

    /// Stop the loop (a Bye to the peer, commanded devices held) and get the server back.
    pub fn stop(mut self) -> Result<DeviceServer<M, S>, NetError> {
        self.stop.store(true, Ordering::Release);
        let j = self
            .join
            .take()
            .ok_or(NetError::Thread("already stopped"))?;
        j.join()
            .map_err(|_| NetError::Thread("the server thread panicked"))
    }
}

impl<M: Master, S: Slave> Drop for ServerHandle<M, S> {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(j) = self.join.take() {
            let _ = j.join();
        }
    }
}

/// Check at compile time that a State with both devices fits a datagram.
const _: () = assert!(MAX_PAYLOAD > 400);
