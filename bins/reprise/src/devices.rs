//! Building the master and slave from the configuration (`[master]`, `[slave]`, `[simulation]`).
//!
//! [`AnyMaster`] / [`AnySlave`] are enums over the backends, so the loop is monomorphic and
//! nothing is boxed on the 1 kHz path. Backends:
//! - `sim`: reprise-sim's SimMaster (driven by the simulated operator) and SimSlave, on the loop's
//!   time source. `[simulation.world]` is a `reprise_sim::WorldConfig`; `[simulation.operator]` is
//!   a `reprise_sim::OperatorConfig` plus an optional `script`, a list of operator actions
//!   (`{ Take = { start_hole = 1, cycles = 1 } }`, `{ Idle = 2.0 }`, ...).
//! - `net`, `openhaptics`: not wired yet. To add one: a variant in both enums, a variant in
//!   [`AnyDeviceError`] with its `kind()`, one arm in each `forward!` list and in
//!   [`build_master`]/[`build_slave`].

use anyhow::{bail, Context, Result};
use reprise_hal::{
    Device, DeviceError, DeviceInfo, DeviceStatus, ErrorKind, Master, MasterCommand, MasterState,
    SharedTime, Slave, SlaveCommand, SlaveState,
};
use reprise_runtime::config::{Backend, Config, DeviceConfig};
use reprise_sim::{
    Action, OperatorConfig, OperatorTruth, SimMaster, SimMasterConfig, SimOperator, SimSlave,
    SimSlaveConfig, TakeSpec, WorldConfig,
};

/// An error of any backend; callers match on [`reprise_hal::Error::kind`].
#[derive(Debug)]
pub enum AnyDeviceError {
    /// From a simulated device.
    Sim(DeviceError),
}

impl std::fmt::Display for AnyDeviceError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            AnyDeviceError::Sim(e) => write!(f, "sim: {e}"),
        }
    }
}

impl std::error::Error for AnyDeviceError {}

impl reprise_hal::Error for AnyDeviceError {
    fn kind(&self) -> ErrorKind {
        match self {
            AnyDeviceError::Sim(e) => e.kind,
        }
    }
}

/// The master, whatever its backend.
pub enum AnyMaster {
    /// reprise-sim's Omni.
    Sim(Box<SimMaster>),
}

/// The slave, whatever its backend.
pub enum AnySlave {
    /// reprise-sim's Premium 1.5A.
    Sim(Box<SimSlave>),
}

macro_rules! forward_device {
    ($t:ident) => {
        impl Device for $t {
            type Error = AnyDeviceError;
            fn info(&self) -> &DeviceInfo {
                match self {
                    $t::Sim(d) => d.info(),
                }
            }
            fn status(&self) -> DeviceStatus {
                match self {
                    $t::Sim(d) => d.status(),
                }
            }
            fn open(&mut self) -> Result<(), AnyDeviceError> {
                match self {
                    $t::Sim(d) => d.open().map_err(AnyDeviceError::Sim),
                }
            }
            fn calibrate(&mut self) -> Result<(), AnyDeviceError> {
                match self {
                    $t::Sim(d) => d.calibrate().map_err(AnyDeviceError::Sim),
                }
            }
            fn enable(&mut self) -> Result<(), AnyDeviceError> {
                match self {
                    $t::Sim(d) => d.enable().map_err(AnyDeviceError::Sim),
                }
            }
            fn disable(&mut self) -> Result<(), AnyDeviceError> {
                match self {
                    $t::Sim(d) => d.disable().map_err(AnyDeviceError::Sim),
                }
            }
            fn close(&mut self) -> Result<(), AnyDeviceError> {
                match self {
                    $t::Sim(d) => d.close().map_err(AnyDeviceError::Sim),
                }
            }
        }
    };
}

forward_device!(AnyMaster);
forward_device!(AnySlave);

impl Master for AnyMaster {
    fn read(&mut self) -> Result<MasterState, AnyDeviceError> {
        match self {
            AnyMaster::Sim(d) => d.read().map_err(AnyDeviceError::Sim),
        }
    }
    fn command(&mut self, cmd: &MasterCommand) -> Result<(), AnyDeviceError> {
        match self {
            AnyMaster::Sim(d) => d.command(cmd).map_err(AnyDeviceError::Sim),
        }
    }
}

impl Slave for AnySlave {
    fn read(&mut self) -> Result<SlaveState, AnyDeviceError> {
        match self {
            AnySlave::Sim(d) => d.read().map_err(AnyDeviceError::Sim),
        }
    }
    fn command(&mut self, cmd: &SlaveCommand) -> Result<(), AnyDeviceError> {
        match self {
            AnySlave::Sim(d) => d.command(cmd).map_err(AnyDeviceError::Sim),
        }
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
        Action::Idle(1.0),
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

fn table_to<T: serde::de::DeserializeOwned>(t: &toml::Table, what: &str) -> Result<T> {
    toml::Value::Table(t.clone())
        .try_into()
        .with_context(|| format!("invalid [{what}]"))
}

fn not_available(role: &str, d: &DeviceConfig) -> anyhow::Error {
    anyhow::anyhow!(
        "[{role}] backend = \"{}\" is not available in this build yet; use backend = \"sim\"",
        d.backend.as_str()
    )
}

/// Build the configured devices on `time` (the loop clock's time source), not yet started.
/// `with_operator`: drive a `sim` master with the simulated operator (record) or leave the
/// stylus alone (replay).
pub fn build(cfg: &Config, time: SharedTime, with_operator: bool) -> Result<Devices> {
    let world: WorldConfig = table_to(&cfg.simulation.world, "simulation.world")?;
    let slave = match cfg.slave.backend {
        Backend::Sim => {
            let s = SimSlave::new(SimSlaveConfig::default(), world, time.clone())
                .context("cannot build the simulated slave")?;
            AnySlave::Sim(Box::new(s))
        }
        Backend::Net | Backend::Openhaptics => return Err(not_available("slave", &cfg.slave)),
    };
    let (master, truth) = match cfg.master.backend {
        Backend::Sim => {
            let mut m = SimMaster::new(SimMasterConfig::default(), time)
                .context("cannot build the simulated master")?;
            let mut truth = None;
            if let (true, AnySlave::Sim(s)) = (with_operator, &slave) {
                let mut table = cfg.simulation.operator.clone();
                let script = match table.remove("script") {
                    Some(v) => v
                        .try_into::<Vec<Action>>()
                        .context("invalid [simulation.operator] script")?,
                    None => default_script(),
                };
                let ocfg: OperatorConfig = table_to(&table, "simulation.operator")?;
                let op = SimOperator::new(ocfg, world, s.view(), script, cfg.simulation.seed);
                truth = Some(op.truth());
                m = m.with_driver(Box::new(op));
            } else if with_operator {
                bail!(
                    "the simulated operator needs the simulated slave ([slave] backend = \"sim\")"
                );
            }
            (AnyMaster::Sim(Box::new(m)), truth)
        }
        Backend::Net | Backend::Openhaptics => return Err(not_available("master", &cfg.master)),
    };
    Ok(Devices {
        master,
        slave,
        truth,
    })
}
