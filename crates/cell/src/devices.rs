//! Building the master and slave from the configuration (`[master]`, `[slave]`, `[simulation]`).
//!
//! [`AnyMaster`] / [`AnySlave`] are enums over the backends, so the loop is monomorphic and
//! nothing is boxed on the 1 kHz path. Backends:
//! - `sim`: reprise-sim's SimMaster (driven by the simulated operator) and SimSlave, on the loop's
//!   time source. `[simulation.world]` is a `reprise_sim::WorldConfig`; `[simulation.operator]` is
//!   a `reprise_sim::OperatorConfig` plus an optional `script`, a list of operator actions
//!   (`{ Take = { start_hole = 1, cycles = 1 } }`, `{ Idle = 2.0 }`, ...).
//! - `net`: a client of a device server (`reprise serve`) at `address`, authenticated with the
//!   pre-shared key in `key_file` (`reprise keygen`); master and slave may come from one server
//!   (one session) or from two.
//! - **loopback** (for the simulator, [`sim_cell`] with [`NetMode::Loopback`]): the simulated
//!   devices behind a [`DeviceServer`] on 127.0.0.1 and a client of both, so a simulated session
//!   exercises the real network path over real UDP sockets. On virtual time the server is
//!   stepped in lockstep with the loop ([`LoopbackMaster`]: one `poll_once(now)` at the start of
//!   every tick), so a loopback run stays deterministic; on wall-clock time the server runs on
//!   its own 1 kHz thread.
//! - `openhaptics`: reprise-hal's OpenHaptics backend in this process (the HD library loaded at
//!   run time; a machine without it gives [`CellError::Unavailable`] naming what to set).
//!
//! To add a backend: a variant in both enums, a variant in [`AnyDeviceError`] with its `kind()`,
//! one arm in `on_backend!` and in `forward_device!`'s `info`/`status`, a [`DeviceConfig`]
//! variant with its settings, and one arm in [`build`].

use crate::config::{Config, DeviceConfig, NetDeviceConfig, OpenHapticsDeviceConfig};
use crate::error::{bail, CellError, Context, Result};
use reprise_hal::net::{
    ClientConfig, ClientStats, DeviceServer, Impairment, Key, NetError, NetLink, NetMaster,
    NetSlave, Roles, ServerConfig, ServerHandle, ServerStats, Waiter,
};
use reprise_hal::openhaptics::{OhError, OpenHapticsMaster, OpenHapticsSlave};
use reprise_hal::{
    Device, DeviceError, DeviceInfo, DeviceStatus, ErrorKind, Master, MasterCommand, MasterState,
    SharedTime, Slave, SlaveCommand, SlaveState, TimeSource,
};
use reprise_sim::{
    Action, OperatorConfig, OperatorTruth, SimMaster, SimMasterConfig, SimOperator, SimSlave,
    SimSlaveConfig, TakeSpec, WorldConfig,
};
use std::net::{SocketAddr, ToSocketAddrs};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};

/// An error of any backend; callers match on [`reprise_hal::Error::kind`].
#[derive(Debug, thiserror::Error)]
pub enum AnyDeviceError {
    /// From a simulated device.
    #[error("sim: {0}")]
    Sim(DeviceError),
    /// From the network backend.
    #[error("net: {0}")]
    Net(NetError),
    /// From the OpenHaptics backend.
    #[error("openhaptics: {0}")]
    OpenHaptics(OhError),
}

impl reprise_hal::Error for AnyDeviceError {
    fn kind(&self) -> ErrorKind {
        match self {
            AnyDeviceError::Sim(e) => e.kind,
            AnyDeviceError::Net(e) => reprise_hal::Error::kind(e),
            AnyDeviceError::OpenHaptics(e) => reprise_hal::Error::kind(e),
        }
    }
}

/// The master, whatever its backend.
pub enum AnyMaster {
    /// reprise-sim's Omni.
    Sim(Box<SimMaster>),
    /// A master served by a device server.
    Net(Box<NetMaster>),
    /// A master served by an in-process device server stepped in lockstep (loopback).
    Loopback(Box<LoopbackMaster>),
    /// A PHANToM through the HD library in this process.
    OpenHaptics(Box<OpenHapticsMaster>),
}

/// The slave, whatever its backend.
pub enum AnySlave {
    /// reprise-sim's Premium 1.5A.
    Sim(Box<SimSlave>),
    /// A slave served by a device server.
    Net(Box<NetSlave>),
    /// A slave served by an in-process device server stepped in lockstep (loopback).
    Loopback(Box<LoopbackSlave>),
    /// A PHANToM through the HD library in this process.
    OpenHaptics(Box<OpenHapticsSlave>),
}

/// `$call` on the backend of `$self` (an [`AnyMaster`] or [`AnySlave`] named by `$t`), its
/// error wrapped in the backend's [`AnyDeviceError`] variant.
macro_rules! on_backend {
    ($t:ident, $self:expr, $d:ident => $call:expr) => {
        match $self {
            $t::Sim($d) => $call.map_err(AnyDeviceError::Sim),
            $t::Net($d) => $call.map_err(AnyDeviceError::Net),
            $t::Loopback($d) => $call.map_err(AnyDeviceError::Net),
            $t::OpenHaptics($d) => $call.map_err(AnyDeviceError::OpenHaptics),
        }
    };
}

macro_rules! forward_device {
    ($t:ident) => {
        impl Device for $t {
            type Error = AnyDeviceError;
            fn info(&self) -> &DeviceInfo {
                match self {
                    $t::Sim(d) => d.info(),
                    $t::Net(d) => d.info(),
                    $t::Loopback(d) => d.info(),
                    $t::OpenHaptics(d) => d.info(),
                }
            }
            fn status(&self) -> DeviceStatus {
                match self {
                    $t::Sim(d) => d.status(),
                    $t::Net(d) => d.status(),
                    $t::Loopback(d) => d.status(),
                    $t::OpenHaptics(d) => d.status(),
                }
            }
            fn open(&mut self) -> Result<(), AnyDeviceError> {
                on_backend!($t, self, d => d.open())
            }
            fn calibrate(&mut self) -> Result<(), AnyDeviceError> {
                on_backend!($t, self, d => d.calibrate())
            }
            fn enable(&mut self) -> Result<(), AnyDeviceError> {
                on_backend!($t, self, d => d.enable())
            }
            fn disable(&mut self) -> Result<(), AnyDeviceError> {
                on_backend!($t, self, d => d.disable())
            }
            fn close(&mut self) -> Result<(), AnyDeviceError> {
                on_backend!($t, self, d => d.close())
            }
        }
    };
}

forward_device!(AnyMaster);
forward_device!(AnySlave);

impl Master for AnyMaster {
    fn read(&mut self) -> Result<MasterState, AnyDeviceError> {
        on_backend!(AnyMaster, self, d => d.read())
    }
    fn command(&mut self, cmd: &MasterCommand) -> Result<(), AnyDeviceError> {
        on_backend!(AnyMaster, self, d => d.command(cmd))
    }
}

impl Slave for AnySlave {
    fn read(&mut self) -> Result<SlaveState, AnyDeviceError> {
        on_backend!(AnySlave, self, d => d.read())
    }
    fn command(&mut self, cmd: &SlaveCommand) -> Result<(), AnyDeviceError> {
        on_backend!(AnySlave, self, d => d.command(cmd))
    }
}

/// The devices of a configuration, plus the simulated operator's ground truth when simulated.
pub struct Devices {
    /// The master.
    pub master: AnyMaster,
    /// The slave.
    pub slave: AnySlave,
    /// The simulated operator's ground truth (`sim` master with an operator).
    pub truth: Option<OperatorTruth>,
    /// The network links (`net` backends, loopback), for their statistics.
    pub links: Vec<NetLink>,
    /// The in-process device server of a loopback cell on wall-clock time (its own thread; it
    /// stops when dropped).
    pub server: Option<ServerHandle<SimMaster, SimSlave>>,
    /// The in-process device server of a loopback cell on virtual time (stepped by the master).
    pub lockstep: Option<SharedServer>,
}

impl Devices {
    /// Open, calibrate and enable both devices (`Device::start`).
    pub fn start(&mut self) -> Result<()> {
        self.master.start().context("cannot start the master")?;
        self.slave.start().context("cannot start the slave")?;
        Ok(())
    }

    /// What the OpenHaptics devices did not report when opened, and what is used instead
    /// (published figures), each line naming its role: for the operator to read before a run.
    pub fn warnings(&self) -> Vec<String> {
        let master = match &self.master {
            AnyMaster::OpenHaptics(m) => m.report(),
            _ => None,
        };
        let slave = match &self.slave {
            AnySlave::OpenHaptics(s) => s.report(),
            _ => None,
        };
        [("master", master), ("slave", slave)]
            .into_iter()
            .flat_map(|(role, r)| {
                r.map(|r| r.warnings)
                    .unwrap_or_default()
                    .into_iter()
                    .map(move |w| format!("[{role}] {w}"))
            })
            .collect()
    }

    /// The counters of the network path: every link's client counters and the in-process
    /// server's (loopback); `None` when no device is remote.
    pub fn net_stats(&self) -> Option<NetStats> {
        net_stats(&self.links, self.server.as_ref(), self.lockstep.as_ref())
    }
}

/// The counters of the network path of `links` and an in-process server (see
/// [`Devices::net_stats`]).
pub fn net_stats(
    links: &[NetLink],
    server: Option<&ServerHandle<SimMaster, SimSlave>>,
    lockstep: Option<&SharedServer>,
) -> Option<NetStats> {
    if links.is_empty() {
        return None;
    }
    let server = match (server, lockstep) {
        (Some(h), _) => Some(h.stats()),
        (None, Some(s)) => Some(lock_server(s).stats()),
        (None, None) => None,
    };
    Some(NetStats {
        clients: links.iter().map(NetLink::stats).collect(),
        server,
    })
}

/// Counters of the network path.
#[derive(Debug, Clone)]
pub struct NetStats {
    /// Per link, the client's counters.
    pub clients: Vec<ClientStats>,
    /// The in-process server's counters (loopback).
    pub server: Option<ServerStats>,
}

/// What the simulated operator does by default: five one-cycle takes from different holes at
/// uneven speeds, the fourth aborted half way, with pauses between them.
pub fn default_script() -> Vec<Action> {
    let take = |start_hole, speed, abort_at| {
        Action::Take(TakeSpec {
            start_hole,
            cycles: 1,
            abort_at,
            speed,
        })
    };
    vec![
        // Hold still first: teleoperation engages once the master has been still.
        Action::Idle(3.0),
        take(0, None, None),
        Action::Idle(1.0),
        take(1, Some(1.2), None),
        Action::Idle(1.0),
        take(2, Some(0.8), None),
        Action::Idle(1.0),
        take(3, None, Some(0.5)),
        Action::Idle(1.0),
        take(0, Some(1.1), None),
        Action::Idle(1.0),
    ]
}

/// The OpenHaptics device `d` on `time`, not opened yet; a machine without the HD library
/// gives a [`CellError::Unavailable`] that says so.
fn openhaptics<D>(
    role: &str,
    d: &OpenHapticsDeviceConfig,
    open: impl FnOnce(&str, &reprise_hal::openhaptics::OhConfig) -> Result<D, OhError>,
) -> Result<D> {
    open(&d.name, &d.hd).map_err(|e| {
        if reprise_hal::Error::kind(&e) == ErrorKind::Unavailable {
            CellError::Unavailable(format!(
                "[{role}] backend = \"openhaptics\": {e} (set [{role}.hd] library_path or {}, or use backend = \"sim\" or \"net\")",
                reprise_hal::openhaptics::LIBRARY_ENV
            ))
        } else {
            CellError::Step {
                what: format!("[{role}] backend = \"openhaptics\": cannot open {:?}", d.name),
                source: Box::new(e),
            }
        }
    })
}

/// Build the configured devices on `time` (the loop clock's time source), not yet started.
/// `with_operator`: drive a `sim` master with the simulated operator (record) or leave the
/// stylus alone (replay).
pub fn build(cfg: &Config, time: SharedTime, with_operator: bool) -> Result<Devices> {
    let world = cfg.simulation.world()?;
    for (role, d) in [("master", &cfg.master), ("slave", &cfg.slave)] {
        // A real device runs on the wall clock: virtual time would outrun its servo loop and
        // trip its watchdog at once.
        if matches!(d, DeviceConfig::Openhaptics(_))
            && cfg.control_loop.pacing == reprise_runtime::config::Pacing::Virtual
        {
            bail!(
                "[{role}] backend = \"openhaptics\" needs a real-time loop: set [loop] pacing = \"sleep\" \
                 (or \"spin\" / \"device\"); \"virtual\" is for simulated devices only"
            );
        }
    }
    let mut links: Vec<NetLink> = Vec::new();
    // One session (both roles) when master and slave come from the same device server.
    let same_server = match (&cfg.master, &cfg.slave) {
        (DeviceConfig::Net(m), DeviceConfig::Net(s)) => {
            m.address == s.address && m.key_file == s.key_file
        }
        _ => false,
    };
    let slave = match &cfg.slave {
        DeviceConfig::Sim(_) => {
            let s = SimSlave::new(SimSlaveConfig::default(), world, time.clone())
                .context("cannot build the simulated slave")?;
            AnySlave::Sim(Box::new(s))
        }
        DeviceConfig::Net(n) => {
            let roles = if same_server {
                Roles::Both
            } else {
                Roles::Slave
            };
            let link = connect(n, "slave", roles, &time)?;
            let s = link
                .slave()
                .context("the device server does not serve a slave")?;
            links.push(link);
            AnySlave::Net(Box::new(s))
        }
        DeviceConfig::Openhaptics(o) => {
            let t = time.clone();
            let s = openhaptics("slave", o, |n, c| OpenHapticsSlave::with_time(n, c, t))?;
            AnySlave::OpenHaptics(Box::new(s))
        }
    };
    let (master, truth) = match &cfg.master {
        DeviceConfig::Sim(_) => {
            let mut truth = None;
            let m = match (with_operator, &slave) {
                (true, AnySlave::Sim(s)) => {
                    let script = cfg.simulation.script()?.unwrap_or_else(default_script);
                    let ocfg = cfg.simulation.operator()?;
                    let op = SimOperator::new(ocfg, world, s.view(), script, cfg.simulation.seed);
                    truth = Some(op.truth());
                    // The stylus starts where the operator's map puts the slave's start (see
                    // `operator_master`), so the offset captured at the first engage is the one
                    // the operator believes in.
                    operator_master(&ocfg, op, time.clone())?
                }
                (true, _) => bail!(
                    "the simulated operator needs the simulated slave ([slave] backend = \"sim\")"
                ),
                (false, _) => SimMaster::new(SimMasterConfig::default(), time.clone())
                    .context("cannot build the simulated master")?,
            };
            (AnyMaster::Sim(Box::new(m)), truth)
        }
        DeviceConfig::Net(n) => {
            let link = match links.first() {
                Some(l) if same_server => l.clone(),
                _ => {
                    let l = connect(n, "master", Roles::Master, &time)?;
                    links.push(l.clone());
                    l
                }
            };
            let m = link
                .master()
                .context("the device server does not serve a master")?;
            (AnyMaster::Net(Box::new(m)), None)
        }
        DeviceConfig::Openhaptics(o) => {
            let t = time.clone();
            let m = openhaptics("master", o, |n, c| OpenHapticsMaster::with_time(n, c, t))?;
            (AnyMaster::OpenHaptics(Box::new(m)), None)
        }
    };
    Ok(Devices {
        master,
        slave,
        truth,
        links,
        server: None,
        lockstep: None,
    })
}

/// The simulated Omni driven by `operator`, its stylus where the operator's map puts the
/// simulated slave's start, not in the inkwell: the supervisor captures the master-to-slave
/// offset when teleoperation engages, and from the inkwell that offset leaves two of the holes
/// beyond the Omni's stops.
fn operator_master(
    habits: &OperatorConfig,
    operator: SimOperator,
    time: SharedTime,
) -> Result<SimMaster> {
    let master_cfg = SimMasterConfig {
        initial_position_m: Some(
            habits
                .map
                .inverse_position(&SimSlaveConfig::default().initial_position_m),
        ),
        ..SimMasterConfig::default()
    };
    Ok(SimMaster::new(master_cfg, time)
        .context("cannot build the simulated master")?
        .with_driver(Box::new(operator)))
}

/// The client of `[role]` (`address`, `key_file`, `bind`, `watchdog_ms`), connected.
fn connect(d: &NetDeviceConfig, role: &str, roles: Roles, time: &SharedTime) -> Result<NetLink> {
    let address = d.address.as_str();
    let server: SocketAddr = address
        .to_socket_addrs()
        .with_context(|| format!("[{role}] address {address:?} is not a socket address"))?
        .next()
        .with_context(|| format!("[{role}] address {address:?} resolves to nothing"))?;
    let key = Key::from_file(&d.key_file)
        .with_context(|| format!("[{role}] cannot read the key file {}", d.key_file.display()))?;
    let mut cc = ClientConfig::new(server, key, roles);
    if let Some(b) = d.bind.as_deref() {
        cc.bind = Some(
            b.parse()
                .with_context(|| format!("[{role}] bind {b:?} is not a socket address"))?,
        );
    }
    if let Some(ms) = d.watchdog_ms {
        if !(ms.is_finite() && ms > 0.0) {
            bail!("[{role}] watchdog_ms must be a positive number of milliseconds, got {ms}");
        }
        cc.watchdog_ns = (ms * 1e6) as u64;
    }
    NetLink::connect_with_time(cc, time.clone())
        .with_context(|| format!("cannot connect to the device server at {server} for the {role}"))
}

/// How a simulated cell reaches its devices.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum NetMode {
    /// The loop drives the simulated devices directly.
    Direct,
    /// Through the network backend over UDP on 127.0.0.1, to an in-process device server.
    Loopback {
        /// Step the server in lockstep with the loop's virtual time (deterministic); otherwise
        /// it runs on its own thread at 1 kHz of wall-clock time.
        lockstep: bool,
        /// What each end does to the datagrams it sends (loss, delay, ...; `None`: nothing).
        impairment: Option<Impairment>,
    },
}

/// An in-process device server around the simulated devices, shared by the loopback master and
/// slave.
pub type SharedServer = Arc<Mutex<DeviceServer<SimMaster, SimSlave>>>;

fn lock_server(s: &SharedServer) -> MutexGuard<'_, DeviceServer<SimMaster, SimSlave>> {
    s.lock().unwrap_or_else(|p| p.into_inner())
}

/// The time of the network path of a loopback cell on virtual time: the loop's time plus an
/// offset that only the client's [`Waiter`] moves. Virtual time stands still during a blocking
/// client call (handshake, lifecycle request) — the simulated devices do not move — so the
/// waiter, called by the blocking call instead of sleeping, polls the server and moves the
/// network's time on by [`WAIT_STEP_NS`]: retransmissions, delayed datagrams of an impaired
/// link and timeouts then fall due, all on the one thread, so that runs are reproducible.
pub struct NetTime {
    base: SharedTime,
    offset_ns: AtomicU64,
}

impl TimeSource for NetTime {
    fn now_ns(&self) -> u64 {
        self.base
            .now_ns()
            .saturating_add(self.offset_ns.load(Ordering::Acquire))
    }
}

/// How far the network's time moves per wait step of a blocking call on a lockstep link, ns.
const WAIT_STEP_NS: u64 = 100_000;

/// The waiter of a lockstep loopback link (see [`NetTime`]).
fn lockstep_waiter(server: SharedServer, net: Arc<NetTime>) -> Waiter {
    Waiter::new(move || {
        lock_server(&server).poll_once(net.now_ns());
        net.offset_ns.fetch_add(WAIT_STEP_NS, Ordering::AcqRel);
    })
}

/// The client master of a loopback cell on virtual time. Its `read` first steps the in-process
/// device server once at the loop's time (the server takes the commands of the previous tick,
/// ticks the simulated devices and sends their states), so that the master's and the slave's
/// reads of this tick see the state of this instant.
///
/// The loop reads the master first in every tick (`control_loop.rs`), which is what makes this
/// the one place to step the server.
pub struct LoopbackMaster {
    client: NetMaster,
    server: SharedServer,
    time: Arc<NetTime>,
}

/// The client slave of a loopback cell on virtual time (see [`LoopbackMaster`]).
pub struct LoopbackSlave {
    client: NetSlave,
}

macro_rules! loopback_device {
    ($t:ident) => {
        impl Device for $t {
            type Error = NetError;
            fn info(&self) -> &DeviceInfo {
                self.client.info()
            }
            fn status(&self) -> DeviceStatus {
                self.client.status()
            }
            fn open(&mut self) -> Result<(), NetError> {
                self.client.open()
            }
            fn calibrate(&mut self) -> Result<(), NetError> {
                self.client.calibrate()
            }
            fn enable(&mut self) -> Result<(), NetError> {
                self.client.enable()
            }
            fn disable(&mut self) -> Result<(), NetError> {
                self.client.disable()
            }
            fn close(&mut self) -> Result<(), NetError> {
                self.client.close()
            }
        }
    };
}

loopback_device!(LoopbackMaster);
loopback_device!(LoopbackSlave);

impl Master for LoopbackMaster {
    fn read(&mut self) -> Result<MasterState, NetError> {
        lock_server(&self.server).poll_once(self.time.now_ns());
        self.client.read()
    }
    fn command(&mut self, cmd: &MasterCommand) -> Result<(), NetError> {
        self.client.command(cmd)
    }
}

impl Slave for LoopbackSlave {
    fn read(&mut self) -> Result<SlaveState, NetError> {
        self.client.read()
    }
    fn command(&mut self, cmd: &SlaveCommand) -> Result<(), NetError> {
        self.client.command(cmd)
    }
}

/// A simulated cell: the simulated Omni driven by the simulated operator playing `script`, and
/// the simulated Premium 1.5A in `world`, on `time`; reached directly or through the network
/// backend on loopback (`mode`). The devices are started.
pub fn sim_cell(
    world: WorldConfig,
    operator: OperatorConfig,
    script: Vec<Action>,
    seed: u64,
    time: SharedTime,
    mode: NetMode,
) -> Result<Devices> {
    let mut slave = SimSlave::new(SimSlaveConfig::default(), world, time.clone())
        .context("cannot build the simulated slave")?;
    let op = SimOperator::new(operator, world, slave.view(), script, seed);
    let truth = op.truth();
    let mut master = operator_master(&operator, op, time.clone())?;
    let (lockstep, impairment) = match mode {
        NetMode::Direct => {
            master
                .start()
                .context("cannot start the simulated master")?;
            slave.start().context("cannot start the simulated slave")?;
            return Ok(Devices {
                master: AnyMaster::Sim(Box::new(master)),
                slave: AnySlave::Sim(Box::new(slave)),
                truth: Some(truth),
                links: Vec::new(),
                server: None,
                lockstep: None,
            });
        }
        NetMode::Loopback {
            lockstep,
            impairment,
        } => (lockstep, impairment),
    };
    // A fresh key per cell: it never leaves the process.
    let key = Key::generate().context("cannot generate a key for the loopback link")?;
    let mut sc = ServerConfig::new(key.clone());
    if let Some(imp) = impairment {
        // Each end impairs what it sends; different seeds, so the two directions lose
        // different datagrams.
        sc.impairment = Impairment {
            seed: imp.seed.wrapping_add(1),
            ..imp
        };
    }
    let server = DeviceServer::bind(sc, Some(master), Some(slave))
        .context("cannot bind the loopback device server")?;
    let addr = server.local_addr();
    let mut cc = ClientConfig::new(addr, key, Roles::Both);
    if let Some(imp) = impairment {
        cc.impairment = imp;
    }
    if lockstep {
        let shared: SharedServer = Arc::new(Mutex::new(server));
        let net = Arc::new(NetTime {
            base: time,
            offset_ns: AtomicU64::new(0),
        });
        cc.waiter = Some(lockstep_waiter(shared.clone(), net.clone()));
        let net_shared: SharedTime = net.clone();
        let link = NetLink::connect_with_time(cc, net_shared)
            .with_context(|| format!("cannot connect to the loopback device server at {addr}"))?;
        let (m, s) = link
            .split()
            .context("the loopback server serves both devices")?;
        let mut master = LoopbackMaster {
            client: m,
            server: shared.clone(),
            time: net.clone(),
        };
        let mut slave = LoopbackSlave { client: s };
        master
            .start()
            .context("cannot start the master over the loopback link")?;
        slave
            .start()
            .context("cannot start the slave over the loopback link")?;
        Ok(Devices {
            master: AnyMaster::Loopback(Box::new(master)),
            slave: AnySlave::Loopback(Box::new(slave)),
            truth: Some(truth),
            links: vec![link],
            server: None,
            lockstep: Some(shared),
        })
    } else {
        let handle = server
            .spawn()
            .context("cannot start the loopback device server thread")?;
        let link = NetLink::connect_with_time(cc, time)
            .with_context(|| format!("cannot connect to the loopback device server at {addr}"))?;
        let (mut m, mut s) = link
            .split()
            .context("the loopback server serves both devices")?;
        m.start()
            .context("cannot start the master over the loopback link")?;
        s.start()
            .context("cannot start the slave over the loopback link")?;
        Ok(Devices {
            master: AnyMaster::Net(Box::new(m)),
            slave: AnySlave::Net(Box::new(s)),
            truth: Some(truth),
            links: vec![link],
            server: Some(handle),
            lockstep: None,
        })
    }
}
