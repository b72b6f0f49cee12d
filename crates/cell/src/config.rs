//! The cell's configuration file (TOML): the runtime's sections (`[loop]`, `[recording]`,
//! `[teleop]`, `[safety]`, `[supervisor]`; see `reprise_runtime::config`) plus which device
//! serves each role and the simulator's settings. Every key is optional; an empty file is the
//! simulated cell. `reprise config --default` prints [`Config::default_toml`].
//!
//! A device section names its backend in `backend` and takes that backend's keys only:
//!
//! ```toml
//! [master]
//! backend = "openhaptics"   # in-process: the HD library on this machine
//! name = "omni"             # device name from Touch Setup / PHANToM Configuration
//! [master.hd]               # reprise_hal::openhaptics::OhConfig; every key optional
//! library_path = "/usr/lib/libHD.so"
//! calibration_timeout_s = 30.0
//!
//! [slave]
//! backend = "net"           # a device server (`reprise serve`)
//! address = "192.168.1.20:7700"
//! key_file = "cell.key"
//! ```
//!
//! ```
//! let cfg = reprise_cell::Config::from_toml_str("[slave]\nbackend = \"sim\"\n").unwrap();
//! assert!(matches!(cfg.slave, reprise_cell::DeviceConfig::Sim(_)));
//! ```

use reprise_hal::openhaptics::OhConfig;
use reprise_runtime::config::{parse_toml, read_toml, LoopConfig, RecordingConfig};
use reprise_runtime::safety::SafetyConfig;
use reprise_runtime::supervisor::SupervisorConfig;
use reprise_runtime::teleop::TeleopConfig;
use reprise_sim::{Action, OperatorConfig, WorldConfig};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

pub use reprise_runtime::config::ConfigError;

/// The cell's configuration.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// Teleoperation coupling (`[teleop]`).
    pub teleop: TeleopConfig,
    /// Safety layer limits (`[safety]`).
    pub safety: SafetyConfig,
    /// Supervisor behaviour (`[supervisor]`).
    pub supervisor: SupervisorConfig,
    /// The loop: rate, pacing, real-time settings (`[loop]`).
    #[serde(rename = "loop")]
    pub control_loop: LoopConfig,
    /// The master device (`[master]`).
    pub master: DeviceConfig,
    /// The slave device (`[slave]`).
    pub slave: DeviceConfig,
    /// The simulator, when a device is `sim` (`[simulation]`).
    pub simulation: SimulationConfig,
    /// The recorder (`[recording]`).
    pub recording: RecordingConfig,
    /// Adaptation from the operator's corrections (`[adapt]`, off by default).
    pub adapt: crate::adapt::AdaptConfig,
}

/// Which backend serves a device, with that backend's settings (`backend = "..."`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "backend", rename_all = "kebab-case")]
pub enum DeviceConfig {
    /// The simulator (reprise-sim): the Omni as master, the Premium 1.5A as slave.
    Sim(SimDeviceConfig),
    /// A device server over UDP (`reprise serve`, reprise-hal's network backend).
    Net(NetDeviceConfig),
    /// OpenHaptics in this process: the HD library loaded at run time.
    Openhaptics(OpenHapticsDeviceConfig),
}

impl Default for DeviceConfig {
    fn default() -> Self {
        DeviceConfig::Sim(SimDeviceConfig::default())
    }
}

impl DeviceConfig {
    /// The backend's name as written in the file.
    pub fn backend(&self) -> &'static str {
        match self {
            DeviceConfig::Sim(_) => "sim",
            DeviceConfig::Net(_) => "net",
            DeviceConfig::Openhaptics(_) => "openhaptics",
        }
    }
}

/// `backend = "sim"`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimDeviceConfig {
    /// A label; empty: the simulator's default.
    pub name: String,
}

/// `backend = "net"`: a client of a device server.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetDeviceConfig {
    /// The device server's address, e.g. "192.168.1.20:7700".
    pub address: String,
    /// The pre-shared key file (`reprise keygen`).
    pub key_file: PathBuf,
    /// The local address to bind, e.g. "0.0.0.0:0" (default: any).
    #[serde(default)]
    pub bind: Option<String>,
    /// The watchdog time, ms (default: the backend's, 20 ms).
    #[serde(default)]
    pub watchdog_ms: Option<f64>,
}

/// `backend = "openhaptics"`: a PHANToM device through the HD library, in this process.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OpenHapticsDeviceConfig {
    /// The device name from Touch Setup; empty: the default device.
    pub name: String,
    /// The backend's settings (`[master.hd]`: library path, axes, origin, watchdog, ...).
    pub hd: OhConfig,
}

/// `[simulation]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimulationConfig {
    /// Seed of every random draw (default 1).
    pub seed: u64,
    /// The simulated world (`reprise_sim::WorldConfig`; default empty: its defaults).
    pub world: toml::Table,
    /// The simulated operator (`reprise_sim::OperatorConfig`) plus an optional `script`, a list
    /// of operator actions (default empty: its defaults and [`crate::devices::default_script`]).
    pub operator: toml::Table,
}

impl Default for SimulationConfig {
    fn default() -> Self {
        Self {
            seed: 1,
            world: toml::Table::new(),
            operator: toml::Table::new(),
        }
    }
}

fn table_to<T: serde::de::DeserializeOwned>(t: &toml::Table, what: &str) -> Result<T, ConfigError> {
    toml::Value::Table(t.clone())
        .try_into()
        .map_err(|e| ConfigError::Invalid(format!("[{what}]: {e}")))
}

impl SimulationConfig {
    /// `[simulation.world]` as the simulator's world.
    pub fn world(&self) -> Result<WorldConfig, ConfigError> {
        table_to(&self.world, "simulation.world")
    }

    /// `[simulation.operator]` without its `script`, as the simulated operator's habits.
    pub fn operator(&self) -> Result<OperatorConfig, ConfigError> {
        let mut t = self.operator.clone();
        t.remove("script");
        table_to(&t, "simulation.operator")
    }

    /// `[simulation.operator] script`, when given.
    pub fn script(&self) -> Result<Option<Vec<Action>>, ConfigError> {
        self.operator
            .get("script")
            .map(|v| {
                v.clone()
                    .try_into::<Vec<Action>>()
                    .map_err(|e| ConfigError::Invalid(format!("[simulation.operator] script: {e}")))
            })
            .transpose()
    }

    /// Replace the operator's script.
    pub fn set_script(&mut self, script: &[Action]) -> Result<(), ConfigError> {
        let v = toml::Value::try_from(script).map_err(|e| {
            ConfigError::Invalid(format!("cannot express the operator's script: {e}"))
        })?;
        self.operator.insert("script".into(), v);
        Ok(())
    }
}

impl Config {
    /// Parse a configuration from TOML text and check its values.
    pub fn from_toml_str(text: &str) -> Result<Self, ConfigError> {
        let cfg: Config = parse_toml(text, None)?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Read, parse and check a configuration file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let cfg: Config = read_toml(path)?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// The runtime's sections (what the loop, the recorder and the supervisor read).
    pub fn runtime(&self) -> reprise_runtime::Config {
        reprise_runtime::Config {
            teleop: self.teleop.clone(),
            safety: self.safety.clone(),
            supervisor: self.supervisor.clone(),
            control_loop: self.control_loop.clone(),
            recording: self.recording.clone(),
        }
    }

    /// The sections a supervisor is built from.
    pub fn sections(&self) -> reprise_runtime::supervisor::Sections<'_> {
        reprise_runtime::supervisor::Sections {
            supervisor: &self.supervisor,
            teleop: &self.teleop,
            safety: &self.safety,
        }
    }

    /// Check what the types cannot: the runtime's sections, the device sections, and the
    /// simulator's tables when a device is simulated.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.runtime().validate()?;
        self.validate_openhaptics()?;
        self.adapt.validate()?;
        for (role, d) in [("master", &self.master), ("slave", &self.slave)] {
            if let DeviceConfig::Net(n) = d {
                if n.address.trim().is_empty() {
                    return Err(ConfigError::Invalid(format!(
                        "[{role}] address is empty (the device server, e.g. \"192.168.1.20:7700\")"
                    )));
                }
                if let Some(ms) = n.watchdog_ms {
                    if !(ms.is_finite() && ms > 0.0) {
                        return Err(ConfigError::Invalid(format!(
                            "[{role}] watchdog_ms = {ms} must be a positive number of milliseconds"
                        )));
                    }
                }
                if let Some(b) = &n.bind {
                    b.parse::<std::net::SocketAddr>().map_err(|e| {
                        ConfigError::Invalid(format!(
                            "[{role}] bind {b:?} is not a socket address: {e}"
                        ))
                    })?;
                }
            }
        }
        if matches!(self.master, DeviceConfig::Sim(_)) || matches!(self.slave, DeviceConfig::Sim(_))
        {
            self.simulation.world()?;
            self.simulation.operator()?;
            self.simulation.script()?;
        }
        Ok(())
    }

    /// The `[master.hd]` / `[slave.hd]` values, and two OpenHaptics devices of one library
    /// under two names (`hdInitDevice` cannot open one device twice).
    fn validate_openhaptics(&self) -> Result<(), ConfigError> {
        for (role, d) in [("master", &self.master), ("slave", &self.slave)] {
            if let DeviceConfig::Openhaptics(o) = d {
                o.hd.validate()
                    .map_err(|e| ConfigError::Invalid(format!("[{role}.hd] {e}")))?;
            }
        }
        if let (DeviceConfig::Openhaptics(m), DeviceConfig::Openhaptics(s)) =
            (&self.master, &self.slave)
        {
            if m.name == s.name && m.hd.library_path == s.hd.library_path {
                let which = if m.name.is_empty() {
                    "both empty (the default device)".to_owned()
                } else {
                    format!("both {:?}", m.name)
                };
                return Err(ConfigError::Invalid(format!(
                    "[master] and [slave] are the same OpenHaptics device: their names are {which}. \
                     Two devices need two names: set each `name` to the device's name in Touch Setup / \
                     PHANToM Configuration (docs/openhaptics.md)"
                )));
            }
        }
        Ok(())
    }

    /// The default configuration as commented TOML. Parsing it gives [`Config::default`].
    pub fn default_toml() -> String {
        format!(
            "# Reprise cell configuration. Every key is optional: a missing key takes the value shown here.\n\n{DEVICES_TOML}\n{}\n{}",
            reprise_runtime::Config::default_toml(),
            crate::adapt::DEFAULT_TOML
        )
    }
}

/// The commented part of the default file this module owns.
const DEVICES_TOML: &str = r#"[master]
# Backend, and its keys:
#   "sim"         - the simulated PHANToM Omni (master) / Premium 1.5A (slave); name = a label
#   "net"         - a device server (`reprise serve`):
#                   address = "192.168.1.20:7700", key_file = "cell.key" (`reprise keygen`),
#                   optional bind = "0.0.0.0:0", watchdog_ms = 20.0
#   "openhaptics" - the device through the HD library in this process: name = "omni" (Touch
#                   Setup / PHANToM Configuration; master and slave need two names), optional
#                   [master.hd] table: library_path, axes, origin_offset_m, watchdog_s,
#                   peak_duration_s, handshake_timeout_s, calibration_timeout_s, encoder_reset,
#                   inkwell_inverted (docs/openhaptics.md)
backend = "sim"
name = ""

[slave]
# Same keys as [master]; "sim" is the simulated PHANToM Premium 1.5A.
backend = "sim"
name = ""

[simulation]
# Seed of every random draw of the simulator; the same seed gives the same run, byte for byte.
seed = 1
# Tables read by the simulator: the world (reprise_sim::WorldConfig) and the simulated operator
# (reprise_sim::OperatorConfig, plus an optional `script` of actions).
[simulation.world]
[simulation.operator]
"#;

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    #[test]
    fn the_printed_default_file_parses_back_to_the_defaults() {
        let text = Config::default_toml();
        let cfg = Config::from_toml_str(&text).unwrap_or_else(|e| panic!("{e}\n{text}"));
        assert_eq!(cfg, Config::default());
    }

    #[test]
    fn an_empty_file_is_the_simulated_cell() {
        let cfg = Config::from_toml_str("").unwrap();
        assert_eq!(cfg, Config::default());
        assert_eq!(cfg.master.backend(), "sim");
    }

    #[test]
    fn each_backend_takes_its_own_keys_only() {
        let cfg = Config::from_toml_str(
            "[loop]\npacing = \"sleep\"\n[slave]\nbackend = \"net\"\naddress = \"127.0.0.1:7700\"\nkey_file = \"k\"\n\
             [master]\nbackend = \"openhaptics\"\nname = \"omni\"\n[master.hd]\nwatchdog_s = 0.01\n",
        )
        .unwrap();
        let DeviceConfig::Net(n) = &cfg.slave else {
            panic!("{:?}", cfg.slave)
        };
        assert_eq!(n.address, "127.0.0.1:7700");
        let DeviceConfig::Openhaptics(o) = &cfg.master else {
            panic!("{:?}", cfg.master)
        };
        assert_eq!((o.name.as_str(), o.hd.watchdog_s), ("omni", 0.01));
        // A net key on a sim device, a missing address, an unknown backend: errors naming them.
        let e = Config::from_toml_str("[slave]\nbackend = \"sim\"\naddress = \"x\"\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("address"), "{e}");
        let e = Config::from_toml_str("[slave]\nbackend = \"net\"\nkey_file = \"k\"\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("address"), "{e}");
        let e = Config::from_toml_str("[slave]\nbackend = \"usb\"\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("usb"), "{e}");
    }

    #[test]
    fn openhaptics_settings_are_checked_at_load_and_two_devices_need_two_names() {
        let cfg = Config::from_toml_str(
            "[loop]\npacing = \"sleep\"\n[master]\nbackend = \"openhaptics\"\nname = \"omni\"\n\
             [master.hd]\nencoder_reset = false\ninkwell_inverted = true\ncalibration_timeout_s = 30.0\n\
             [slave]\nbackend = \"openhaptics\"\nname = \"premium\"\n[slave.hd]\nencoder_reset = true\n",
        )
        .unwrap();
        let (DeviceConfig::Openhaptics(m), DeviceConfig::Openhaptics(s)) =
            (&cfg.master, &cfg.slave)
        else {
            panic!("{cfg:?}")
        };
        assert!(m.hd.inkwell_inverted && s.hd.encoder_reset);
        assert_eq!(m.hd.calibration_timeout_s, 30.0);
        let e = Config::from_toml_str("[loop]\npacing = \"sleep\"\n[slave]\nbackend = \"openhaptics\"\n[slave.hd]\nwatchdog_s = -1.0\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("[slave.hd]") && e.contains("watchdog_s"), "{e}");
        let e = Config::from_toml_str(
            "[slave]\nbackend = \"openhaptics\"\n[slave.hd]\nno_such_key = 1\n",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("no_such_key"), "{e}");
        let e = Config::from_toml_str(
            "[loop]\npacing = \"sleep\"\n[master]\nbackend = \"openhaptics\"\n[slave]\nbackend = \"openhaptics\"\n",
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("two names") && e.contains("default device"),
            "{e}"
        );
        // A lab trying its Omni before the slave is wired: openhaptics master, simulated slave.
        let cfg = Config::from_toml_str(
            "[loop]\npacing = \"sleep\"\n[master]\nbackend = \"openhaptics\"\nname = \"omni\"\n[slave]\nbackend = \"sim\"\n",
        )
        .unwrap();
        assert_eq!(
            (cfg.master.backend(), cfg.slave.backend()),
            ("openhaptics", "sim")
        );
    }

    #[test]
    fn values_out_of_range_are_errors_that_name_them() {
        let e = Config::from_toml_str(
            "[master]\nbackend = \"net\"\naddress = \"h:1\"\nkey_file = \"k\"\nwatchdog_ms = -1.0\n",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("watchdog_ms"), "{e}");
        let e = Config::from_toml_str("[simulation.world]\nno_such_key = 1\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("simulation.world"), "{e}");
        let e = Config::from_toml_str("[loop]\nrate_hz = -1.0\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("rate_hz"), "{e}");
    }

    #[test]
    fn the_simulator_tables_keep_free_form_values() {
        let cfg = Config::from_toml_str(
            "[simulation]\nseed = 7\n[simulation.operator]\nscript = [{ Idle = 2.0 }]\n",
        )
        .unwrap();
        assert_eq!(cfg.simulation.seed, 7);
        assert_eq!(cfg.simulation.script().unwrap().map(|s| s.len()), Some(1));
    }
}
