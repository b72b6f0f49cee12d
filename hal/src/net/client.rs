//! The client backend: a [`NetLink`] to a device server, split into a [`NetMaster`] and/or a
//! [`NetSlave`] that implement the HAL traits, so the runtime drives remote devices unchanged.
//!
//! - `read` drains the socket without blocking and returns the newest state; when no new state
//!   has been seen for the watchdog time (checked at each `read`) the link is **lost**: `read`
//!   and `command` return [`NetError::LinkLost`] (kind `CommunicationLost`) until the link is
//!   re-engaged with `enable` (which succeeds only once the server answers again) or rebuilt
//!   with [`NetLink::reconnect`].
//! - `command` validates against the device description and sends one datagram.
//! - Lifecycle steps are requests answered by the server; they block (polling) for at most the
//!   request timeout, retransmitting with the same request id.
//! - Nothing allocates in steady state (`read`, `command`).

use super::error::NetError;
use super::header::{Header, MessageKind, PROTOCOL_VERSION};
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
use crate::error::ErrorKind;
use crate::time::{MonotonicTime, SharedTime};
use crate::types::{
    DeviceInfo, DeviceStatus, MasterCommand, MasterState, SlaveCommand, SlaveState,
};
use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr};
use std::path::Path;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// Most datagrams drained in one call.
const MAX_DRAIN: usize = 1024;

/// What the server answered a Hello with (a Reject is an error).
enum Answer {
    Welcome(Box<Welcome>),
    Challenge(Cookie),
}

/// How the client is set up.
#[derive(Debug, Clone)]
pub struct ClientConfig {
    /// The device server.
    pub server: SocketAddr,
    /// The pre-shared key.
    pub key: Key,
    /// The devices wanted.
    pub roles: Roles,
    /// Local address to bind (default: the server's address with port 0 when it is loopback,
    /// otherwise the unspecified address of its family).
    pub bind: Option<SocketAddr>,
    /// No new state for this long ⇒ link lost, ns (default 20 ms).
    pub watchdog_ns: u64,
    /// Handshake timeout, ns (default 2 s).
    pub connect_timeout_ns: u64,
    /// Lifecycle request timeout, ns (default 1 s).
    pub request_timeout_ns: u64,
    /// Retransmission interval of Hello and lifecycle requests, ns (default 50 ms).
    pub retransmit_ns: u64,
    /// A Heartbeat is sent when nothing was sent for this long, ns (default 100 ms).
    pub heartbeat_ns: u64,
    /// Impairment of what the client sends.
    pub impairment: Impairment,
    /// Name sent in the Hello.
    pub name: String,
    /// Socket buffer size, bytes.
    pub socket_buffer_bytes: usize,
    /// Called instead of sleeping while a blocking call (handshake, lifecycle request) waits
    /// for its answer; with it, the call's timeouts and retransmissions run on the link's time
    /// source instead of the wall clock. A simulation that steps the server itself sets it (to
    /// poll the server and move its virtual time on), which makes blocking calls deterministic.
    /// The waiter must move the link's time on, or a lost answer is waited for forever.
    pub waiter: Option<Waiter>,
}

/// See [`ClientConfig::waiter`].
#[derive(Clone)]
pub struct Waiter(std::sync::Arc<dyn Fn() + Send + Sync>);

impl Waiter {
    /// A waiter calling `f` once per wait step.
    pub fn new(f: impl Fn() + Send + Sync + 'static) -> Self {
        Self(std::sync::Arc::new(f))
    }
}

impl std::fmt::Debug for Waiter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Waiter(..)")
    }
}

impl ClientConfig {
    /// Defaults for `server` with `key` and `roles`.
    pub fn new(server: SocketAddr, key: Key, roles: Roles) -> Self {
        Self {
            server,
            key,
            roles,
            bind: None,
            watchdog_ns: DEFAULT_WATCHDOG_NS,
            connect_timeout_ns: 2_000_000_000,
            request_timeout_ns: 1_000_000_000,
            retransmit_ns: 50_000_000,
            heartbeat_ns: 100_000_000,
            impairment: Impairment::none(),
            name: format!("reprise-hal {}", env!("CARGO_PKG_VERSION")),
            socket_buffer_bytes: DEFAULT_SOCKET_BUFFER,
            waiter: None,
        }
    }

    /// Defaults for `server` and `roles`, with the key read from `key_file` (see
    /// [`Key::from_file`]).
    pub fn from_key_file(
        server: SocketAddr,
        key_file: &Path,
        roles: Roles,
    ) -> Result<Self, NetError> {
        Ok(Self::new(server, Key::from_file(key_file)?, roles))
    }
}

/// Client counters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ClientStats {
    /// The link's counters.
    pub link: LinkStats,
    /// What the impairer did.
    pub impair: ImpairStats,
    /// States accepted.
    pub states: u64,
    /// Times the link was declared lost.
    pub links_lost: u64,
    /// Handshakes completed (1 + reconnects).
    pub handshakes: u64,
    /// Heartbeats sent.
    pub heartbeats: u64,
    /// Lifecycle requests retransmitted.
    pub retransmits: u64,
    /// Handshake challenges received (one per handshake, more if a cookie expired).
    pub challenges: u64,
}

struct Core {
    cfg: ClientConfig,
    time: SharedTime,
    link: Link,
    session: u64,
    master_info: Option<DeviceInfo>,
    slave_info: Option<DeviceInfo>,
    master: Option<DeviceReport<MasterState>>,
    slave: Option<DeviceReport<SlaveState>>,
    watchdog: Watchdog,
    lost: bool,
    ended: Option<ByeReason>,
    next_request: u64,
    reply: Option<LifecycleReply>,
    stats: ClientStats,
}

impl Core {
    fn now(&self) -> u64 {
        self.time.now_ns()
    }

    /// Time a blocking call has waited since `start` (wall, and link time at the start), ns: on
    /// the link's time source when a [`Waiter`] is set, else on the wall clock.
    fn waited_ns(&self, start: (Instant, u64)) -> u64 {
        if self.cfg.waiter.is_some() {
            self.now().saturating_sub(start.1)
        } else {
            u64::try_from(start.0.elapsed().as_nanos()).unwrap_or(u64::MAX)
        }
    }

    /// One wait step of a blocking call: the waiter, or a short sleep.
    fn wait_step(&self, pause: Duration) {
        match &self.cfg.waiter {
            Some(w) => (w.0)(),
            None => std::thread::sleep(pause),
        }
    }

    fn handshake(&mut self) -> Result<(), NetError> {
        let server = self.cfg.server;
        let mut nonce_bytes = [0u8; 8];
        os_random(&mut nonce_bytes).map_err(|source| NetError::Io {
            op: OS_RANDOM_OP,
            source,
        })?;
        let nonce = u64::from_le_bytes(nonce_bytes) | 1;
        let mut hello = Hello {
            nonce,
            roles: self.cfg.roles,
            watchdog_ns: self.cfg.watchdog_ns,
            client_name: self.cfg.name.clone(),
            cookie: [0; COOKIE_LEN],
        };
        let start = (Instant::now(), self.now());
        let timeout = self.cfg.connect_timeout_ns;
        let retransmit = self.cfg.retransmit_ns.max(1_000_000);
        let mut next_send = 0;
        self.session = 0;
        self.master = None;
        self.slave = None;
        self.reply = None;
        // Phase 1: Hello until Welcome (or Reject); a Challenge gives the cookie to send next,
        // at once.
        let welcome = *loop {
            let waited = self.waited_ns(start);
            if waited > timeout {
                return Err(self.connect_timeout(waited));
            }
            let now = self.now();
            if waited >= next_send {
                self.link.send(now, server, MessageKind::Hello, 0, &hello)?;
                next_send = waited.saturating_add(retransmit);
            }
            self.link.flush(now, server);
            match self.handshake_answer(now, nonce)? {
                Some(Answer::Welcome(w)) => break w,
                Some(Answer::Challenge(c)) => {
                    hello.cookie = c;
                    next_send = 0;
                    continue;
                }
                None => {}
            }
            self.wait_step(Duration::from_micros(100));
        };
        self.session = welcome.session;
        self.master_info = welcome.master;
        self.slave_info = welcome.slave;
        self.lost = false;
        self.ended = None;
        self.watchdog = Watchdog::new(self.cfg.watchdog_ns);
        // Phase 2: the first State.
        loop {
            let now = self.now();
            self.pump(now);
            if self.has_states() {
                break;
            }
            let waited = self.waited_ns(start);
            if waited > timeout {
                return Err(self.connect_timeout(waited));
            }
            self.wait_step(Duration::from_micros(100));
        }
        self.stats.handshakes += 1;
        Ok(())
    }

    fn connect_timeout(&self, waited_ns: u64) -> NetError {
        NetError::ConnectTimeout {
            server: self.cfg.server,
            waited_ms: waited_ns / 1_000_000,
        }
    }

    fn has_states(&self) -> bool {
        (!self.cfg.roles.master() || self.master.is_some())
            && (!self.cfg.roles.slave() || self.slave.is_some())
    }

    /// Drain the socket during the handshake: a Welcome, Challenge or Reject for `nonce`.
    fn handshake_answer(&mut self, now: u64, nonce: u64) -> Result<Option<Answer>, NetError> {
        for _ in 0..MAX_DRAIN {
            let (header, kind) = match self.link.recv(Some(self.cfg.server)) {
                Recv::Empty => return Ok(None),
                Recv::Dropped => continue,
                Recv::Got { header, kind, .. } => (header, kind),
            };
            match kind {
                MessageKind::Reject => {
                    let Some(r) = self.link.decode::<Reject>() else {
                        continue;
                    };
                    if r.nonce != nonce && r.nonce != 0 {
                        self.link.stats.reject(RejectReason::Unexpected);
                        continue;
                    }
                    if header.version != PROTOCOL_VERSION
                        || r.reason == RefuseReason::VersionMismatch
                    {
                        return Err(NetError::VersionMismatch {
                            server: header.version,
                            ours: PROTOCOL_VERSION,
                        });
                    }
                    return Err(NetError::Rejected(r.reason));
                }
                _ if header.version != PROTOCOL_VERSION => {
                    self.link.stats.reject(RejectReason::BadVersion)
                }
                MessageKind::Welcome => {
                    let Some(w) = self.link.decode::<Welcome>() else {
                        continue;
                    };
                    if w.nonce != nonce
                        || w.session == 0
                        || w.session != header.session
                        || w.roles != self.cfg.roles
                    {
                        self.link.stats.reject(RejectReason::Unexpected);
                        continue;
                    }
                    self.link.reset_window();
                    if self.link.admit(now, &header, w.session) {
                        return Ok(Some(Answer::Welcome(Box::new(w))));
                    }
                }
                MessageKind::Challenge => {
                    let Some(c) = self.link.decode::<Challenge>() else {
                        continue;
                    };
                    if c.nonce != nonce || header.session != 0 {
                        self.link.stats.reject(RejectReason::Unexpected);
                        continue;
                    }
                    self.stats.challenges += 1;
                    return Ok(Some(Answer::Challenge(c.cookie)));
                }
                // States of an older session and the like.
                _ => self.link.stats.reject(RejectReason::WrongSession),
            }
        }
        Ok(None)
    }

    /// Flush the impairer, drain the socket, send a heartbeat if due, run the watchdog.
    fn pump(&mut self, now: u64) {
        let server = self.cfg.server;
        self.link.flush(now, server);
        for _ in 0..MAX_DRAIN {
            match self.link.recv(Some(server)) {
                Recv::Empty => break,
                Recv::Dropped => {}
                Recv::Got { header, kind, .. } => self.handle(now, &header, kind),
            }
        }
        if self.session != 0
            && self.ended.is_none()
            && now.saturating_sub(self.link.last_send_ns()) >= self.cfg.heartbeat_ns
            && self
                .link
                .send(
                    now,
                    server,
                    MessageKind::Heartbeat,
                    self.session,
                    &Heartbeat,
                )
                .is_ok()
        {
            self.stats.heartbeats += 1;
        }
        if self.watchdog.check(now) && !self.lost {
            self.lost = true;
            self.stats.links_lost += 1;
        }
    }

    fn handle(&mut self, now: u64, header: &Header, kind: MessageKind) {
        if header.version != PROTOCOL_VERSION {
            self.link.stats.reject(RejectReason::BadVersion);
            return;
        }
        match kind {
            MessageKind::State | MessageKind::LifecycleReply | MessageKind::Bye => {
                // Newest wins for States. A reply or a Bye is acted on even when late: the
                // server sends a State every tick, so with jitter a reply is often overtaken by
                // the next States, and dropping it would cost a retransmission every time.
                match self.link.admit_verdict(now, header, self.session) {
                    Some(Admission::Newest) => {}
                    Some(Admission::Late) if kind != MessageKind::State => {}
                    _ => return,
                }
                match kind {
                    MessageKind::State => {
                        let Some(s) = self.link.decode::<StateMsg>() else {
                            return;
                        };
                        if s.master.is_some() != self.cfg.roles.master()
                            || s.slave.is_some() != self.cfg.roles.slave()
                        {
                            self.link.stats.reject(RejectReason::Unexpected);
                            return;
                        }
                        self.master = s.master.or(self.master);
                        self.slave = s.slave.or(self.slave);
                        self.stats.states += 1;
                        self.watchdog.feed(now);
                    }
                    MessageKind::LifecycleReply => {
                        if let Some(r) = self.link.decode::<LifecycleReply>() {
                            self.reply = Some(r);
                        }
                    }
                    _ => {
                        if let Some(b) = self.link.decode::<Bye>() {
                            self.ended = Some(b.reason);
                        }
                    }
                }
            }
            _ => self.link.stats.reject(RejectReason::Unexpected),
        }
    }

    fn usable(&self) -> Result<(), NetError> {
        if let Some(r) = self.ended {
            return Err(NetError::SessionEnded(r));
        }
        if self.lost {
            return Err(NetError::LinkLost);
        }
        Ok(())
    }

    fn status_of(&self, status: Option<DeviceStatus>, held: bool) -> DeviceStatus {
        if self.ended.is_some() || self.lost || held {
            return DeviceStatus::Fault(ErrorKind::CommunicationLost);
        }
        status.unwrap_or(DeviceStatus::Closed)
    }

    fn send_command(&mut self, msg: &CommandMsg) -> Result<(), NetError> {
        let now = self.now();
        self.link.send(
            now,
            self.cfg.server,
            MessageKind::Command,
            self.session,
            msg,
        )
    }

    fn lifecycle(&mut self, target: Target, op: LifecycleOp) -> Result<(), NetError> {
        if let Some(r) = self.ended {
            return Err(NetError::SessionEnded(r));
        }
        self.next_request += 1;
        let req = LifecycleRequest {
            id: self.next_request,
            target,
            op,
        };
        let start = (Instant::now(), self.now());
        let timeout = self.cfg.request_timeout_ns;
        let retransmit = self.cfg.retransmit_ns.max(1_000_000);
        let mut next_send = 0;
        let mut sends = 0u64;
        let reply = loop {
            let waited = self.waited_ns(start);
            let now = self.now();
            if waited >= next_send {
                self.link.send(
                    now,
                    self.cfg.server,
                    MessageKind::LifecycleRequest,
                    self.session,
                    &req,
                )?;
                sends += 1;
                next_send = waited.saturating_add(retransmit);
            }
            self.pump(now);
            if let Some(r) = self.reply.filter(|r| r.id == req.id && r.target == target) {
                break r;
            }
            if let Some(r) = self.ended {
                return Err(NetError::SessionEnded(r));
            }
            if waited > timeout {
                return Err(NetError::RequestTimeout { op, target });
            }
            self.wait_step(Duration::from_micros(50));
        };
        self.stats.retransmits += sends.saturating_sub(1);
        let engaged = op == LifecycleOp::Enable && reply.result.is_ok();
        match target {
            Target::Master => {
                if let Some(m) = self.master.as_mut() {
                    m.status = reply.status;
                    m.held &= !engaged;
                }
            }
            Target::Slave => {
                if let Some(s) = self.slave.as_mut() {
                    s.status = reply.status;
                    s.held &= !engaged;
                }
            }
        }
        if engaged {
            // The answer proves the link is back: re-engage our side too.
            self.lost = false;
            self.watchdog.rearm();
            self.watchdog.feed(self.now());
        }
        reply.result.map_err(|kind| NetError::Remote {
            op: op_name(op),
            kind,
        })
    }

    fn stats(&self) -> ClientStats {
        let mut s = self.stats;
        s.link = self.link.stats;
        s.impair = self.link.impair_stats();
        s
    }
}

impl Drop for Core {
    fn drop(&mut self) {
        if self.session != 0 && self.ended.is_none() {
            let now = self.now();
            let bye = Bye {
                reason: ByeReason::ClientClosed,
            };
            let _ = self
                .link
                .send(now, self.cfg.server, MessageKind::Bye, self.session, &bye);
            self.link.flush(u64::MAX, self.cfg.server);
        }
    }
}

fn op_name(op: LifecycleOp) -> &'static str {
    match op {
        LifecycleOp::Open => "open",
        LifecycleOp::Calibrate => "calibrate",
        LifecycleOp::Enable => "enable",
        LifecycleOp::Disable => "disable",
        LifecycleOp::Close => "close",
    }
}

fn lock(core: &Mutex<Core>) -> MutexGuard<'_, Core> {
    core.lock().unwrap_or_else(|p| p.into_inner())
}

/// A session with a device server. Cheap to clone (shared); the session ends (Bye) when the
/// last clone and the last device made from it are dropped.
#[derive(Clone)]
pub struct NetLink {
    core: Arc<Mutex<Core>>,
}

impl std::fmt::Debug for NetLink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let c = lock(&self.core);
        f.debug_struct("NetLink")
            .field("server", &c.cfg.server)
            .field("session", &c.session)
            .field("lost", &c.lost)
            .finish_non_exhaustive()
    }
}

fn default_bind(server: SocketAddr) -> SocketAddr {
    match server.ip() {
        ip if ip.is_loopback() => SocketAddr::new(ip, 0),
        IpAddr::V4(_) => SocketAddr::from((Ipv4Addr::UNSPECIFIED, 0)),
        IpAddr::V6(_) => SocketAddr::from((Ipv6Addr::UNSPECIFIED, 0)),
    }
}

impl NetLink {
    /// Bind, handshake and wait for the first state, on the monotonic clock.
    pub fn connect(cfg: ClientConfig) -> Result<Self, NetError> {
        Self::connect_with_time(cfg, MonotonicTime::new().shared())
    }

    /// Like [`NetLink::connect`], stamping and running the watchdog on `time` (a virtual time in
    /// tests). Handshake and request timeouts are always on the wall clock.
    pub fn connect_with_time(cfg: ClientConfig, time: SharedTime) -> Result<Self, NetError> {
        let bind = cfg.bind.unwrap_or_else(|| default_bind(cfg.server));
        let socket = bind_udp(bind, cfg.socket_buffer_bytes)?;
        let link = Link::new(socket, cfg.key.clone(), cfg.impairment);
        let mut core = Core {
            watchdog: Watchdog::new(cfg.watchdog_ns),
            cfg,
            time,
            link,
            session: 0,
            master_info: None,
            slave_info: None,
            master: None,
            slave: None,
            lost: false,
            ended: None,
            next_request: 0,
            reply: None,
            stats: ClientStats::default(),
        };
        core.handshake()?;
        Ok(Self {
            core: Arc::new(Mutex::new(core)),
        })
    }

    /// A fresh handshake on the same socket: new session, link no longer lost. Devices held by
    /// the server's watchdog stay held until `enable`.
    pub fn reconnect(&self) -> Result<(), NetError> {
        lock(&self.core).handshake()
    }

    /// The master of this session.
    pub fn master(&self) -> Result<NetMaster, NetError> {
        let c = lock(&self.core);
        let mut info = c
            .master_info
            .clone()
            .ok_or(NetError::RoleNotServed(Target::Master))?;
        info.backend = "net".into();
        Ok(NetMaster {
            core: self.core.clone(),
            info,
        })
    }

    /// The slave of this session.
    pub fn slave(&self) -> Result<NetSlave, NetError> {
        let c = lock(&self.core);
        let mut info = c
            .slave_info
            .clone()
            .ok_or(NetError::RoleNotServed(Target::Slave))?;
        info.backend = "net".into();
        Ok(NetSlave {
            core: self.core.clone(),
            info,
        })
    }

    /// Master and slave of a session with both roles.
    pub fn split(&self) -> Result<(NetMaster, NetSlave), NetError> {
        Ok((self.master()?, self.slave()?))
    }

    /// The descriptions the server sent (its own `backend` names, e.g. "sim").
    pub fn remote_info(&self) -> (Option<DeviceInfo>, Option<DeviceInfo>) {
        let c = lock(&self.core);
        (c.master_info.clone(), c.slave_info.clone())
    }

    /// Drain the socket and run the watchdog now (reads do this themselves).
    pub fn poll(&self) {
        let mut c = lock(&self.core);
        let now = c.now();
        c.pump(now);
    }

    /// Whether the link is lost (latched).
    pub fn is_lost(&self) -> bool {
        lock(&self.core).lost
    }

    /// The counters.
    pub fn stats(&self) -> ClientStats {
        lock(&self.core).stats()
    }

    /// The newest round-trip time, ns.
    pub fn last_rtt_ns(&self) -> Option<u64> {
        lock(&self.core).link.last_rtt_ns()
    }

    /// The session id.
    pub fn session_id(&self) -> u64 {
        lock(&self.core).session
    }

    /// The local address.
    pub fn local_addr(&self) -> Result<SocketAddr, NetError> {
        lock(&self.core).link.local_addr()
    }
}

/// A remote master.
pub struct NetMaster {
    core: Arc<Mutex<Core>>,
    info: DeviceInfo,
}

/// A remote slave.
pub struct NetSlave {
    core: Arc<Mutex<Core>>,
    info: DeviceInfo,
}

impl std::fmt::Debug for NetMaster {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("NetMaster")
            .field("name", &self.info.name)
            .finish_non_exhaustive()
    }
}
impl std::fmt::Debug for NetSlave {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("NetSlave")
            .field("name", &self.info.name)
            .finish_non_exhaustive()
    }
}

macro_rules! net_device {
    ($t:ty, $target:expr, $field:ident) => {
        impl $t {
            /// The link this device belongs to.
            pub fn link(&self) -> NetLink {
                NetLink {
                    core: self.core.clone(),
                }
            }
        }

        impl Device for $t {
            type Error = NetError;
            fn info(&self) -> &DeviceInfo {
                &self.info
            }
            fn status(&self) -> DeviceStatus {
                let c = lock(&self.core);
                c.status_of(c.$field.map(|r| r.status), c.$field.is_some_and(|r| r.held))
            }
            fn open(&mut self) -> Result<(), NetError> {
                lock(&self.core).lifecycle($target, LifecycleOp::Open)
            }
            fn calibrate(&mut self) -> Result<(), NetError> {
                lock(&self.core).lifecycle($target, LifecycleOp::Calibrate)
            }
            fn enable(&mut self) -> Result<(), NetError> {
                lock(&self.core).lifecycle($target, LifecycleOp::Enable)
            }
            fn disable(&mut self) -> Result<(), NetError> {
                lock(&self.core).lifecycle($target, LifecycleOp::Disable)
            }
            fn close(&mut self) -> Result<(), NetError> {
                lock(&self.core).lifecycle($target, LifecycleOp::Close)
            }
        }
    };
}

net_device!(NetMaster, Target::Master, master);
net_device!(NetSlave, Target::Slave, slave);

fn ready_to_command(status: DeviceStatus, held: bool) -> Result<(), NetError> {
    if held {
        return Err(NetError::Held);
    }
    // The HAL's refusal rules, applied to the status the server last reported.
    match crate::lifecycle::command_refusal(status) {
        Some(e) => Err(NetError::Device(e)),
        None => Ok(()),
    }
}

impl Master for NetMaster {
    fn read(&mut self) -> Result<MasterState, NetError> {
        let mut c = lock(&self.core);
        let now = c.now();
        c.pump(now);
        c.usable()?;
        let r = c.master.ok_or(NetError::NoState)?;
        r.state
            .map_err(|kind| NetError::Remote { op: "read", kind })
    }

    fn command(&mut self, cmd: &MasterCommand) -> Result<(), NetError> {
        cmd.validate(&self.info)?;
        let mut c = lock(&self.core);
        let now = c.now();
        let server = c.cfg.server;
        c.link.flush(now, server);
        c.usable()?;
        let r = c.master.ok_or(NetError::NoState)?;
        ready_to_command(r.status, r.held)?;
        c.send_command(&CommandMsg {
            master: Some(*cmd),
            slave: None,
        })
    }
}

impl Slave for NetSlave {
    fn read(&mut self) -> Result<SlaveState, NetError> {
        let mut c = lock(&self.core);
        let now = c.now();
        c.pump(now);
        c.usable()?;
        let r = c.slave.ok_or(NetError::NoState)?;
        r.state
            .map_err(|kind| NetError::Remote { op: "read", kind })
    }

    fn command(&mut self, cmd: &SlaveCommand) -> Result<(), NetError> {
        cmd.validate(&self.info)?;
        let mut c = lock(&self.core);
        let now = c.now();
        let server = c.cfg.server;
        c.link.flush(now, server);
        c.usable()?;
        let r = c.slave.ok_or(NetError::NoState)?;
        ready_to_command(r.status, r.held)?;
        c.send_command(&CommandMsg {
            master: None,
            slave: Some(*cmd),
        })
    }
}
