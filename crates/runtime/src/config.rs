//! The runtime's configuration (TOML): the sections the loop, the recorder and the supervisor
//! read. Every section has documented defaults, so an empty file is a valid configuration
//! ([`Config::default_toml`] prints it with comments). Which devices the loop drives is not the
//! runtime's business: the cell's configuration (`reprise-cell`) adds `[master]`, `[slave]` and
//! `[simulation]` to these sections.
//!
//! Sections are owned by the module they configure: `[teleop]` by [`crate::teleop`], `[safety]` by
//! [`crate::safety`], `[supervisor]` by [`crate::supervisor`]; `[loop]` and `[recording]` are
//! defined here.
//!
//! ```
//! let cfg = reprise_runtime::Config::from_toml_str("[loop]\nrate_hz = 500.0\n").unwrap();
//! assert_eq!(cfg.control_loop.rate_hz, 500.0);
//! assert_eq!(cfg.recording.flush_interval_ms, 100);
//! ```

use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The runtime's sections.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// Teleoperation coupling.
    pub teleop: crate::teleop::TeleopConfig,
    /// Safety layer limits.
    pub safety: crate::safety::SafetyConfig,
    /// Supervisor behaviour.
    pub supervisor: crate::supervisor::SupervisorConfig,
    /// The loop: rate, pacing, real-time settings (`[loop]`).
    #[serde(rename = "loop")]
    pub control_loop: LoopConfig,
    /// The recorder (`[recording]`).
    pub recording: RecordingConfig,
}

/// Errors loading a configuration.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read the configuration {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The text is not a valid configuration (syntax, unknown key, wrong type).
    #[error("invalid configuration{}: {source}", where_(.path))]
    Parse {
        /// The file, when read from one.
        path: Option<PathBuf>,
        /// What the TOML parser said (with line and column).
        source: toml::de::Error,
    },
    /// A value is out of range.
    #[error("invalid configuration: {0}")]
    Invalid(String),
    /// A numeric setting is outside its documented range (the message names the key).
    #[error(transparent)]
    Range(#[from] RangeError),
    /// The `[safety]` section is inconsistent (the message names the key).
    #[error(transparent)]
    Safety(#[from] crate::safety::SafetyError),
}

/// A numeric setting outside its documented range, named by its key.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("invalid configuration: {key} = {} is outside its range {range}", shown(*.value))]
pub struct RangeError {
    /// The key, `section.name`.
    pub key: &'static str,
    /// The value given.
    pub value: f64,
    /// The documented range, e.g. `(0, 5]`.
    pub range: &'static str,
}

/// `v` as the message shows it: plain for ordinary magnitudes, in exponent form beyond, so an
/// absurd value never prints hundreds of digits.
fn shown(v: f64) -> String {
    if v == 0.0 || (1e-3..1e6).contains(&v.abs()) || !v.is_finite() {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

/// Check that `value` is finite and in `[lo, hi]` (or `(lo, hi]` when `open_low`); the error
/// names `key` and `range` (the range as documented).
pub fn check_range(
    key: &'static str,
    value: f64,
    lo: f64,
    hi: f64,
    open_low: bool,
    range: &'static str,
) -> Result<(), RangeError> {
    let low_ok = if open_low { value > lo } else { value >= lo };
    if value.is_finite() && low_ok && value <= hi {
        Ok(())
    } else {
        Err(RangeError { key, value, range })
    }
}

fn where_(p: &Option<PathBuf>) -> String {
    p.as_ref()
        .map(|p| format!(" in {}", p.display()))
        .unwrap_or_default()
}

/// `text` parsed as TOML into `T`; errors name `path` when the text came from a file.
pub fn parse_toml<T: serde::de::DeserializeOwned>(
    text: &str,
    path: Option<&Path>,
) -> Result<T, ConfigError> {
    toml::from_str(text).map_err(|source| ConfigError::Parse {
        path: path.map(Path::to_owned),
        source,
    })
}

/// The TOML file `path` parsed into `T`.
pub fn read_toml<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
        path: path.to_owned(),
        source,
    })?;
    parse_toml(&text, Some(path))
}

impl Config {
    /// Parse a configuration from TOML text and check its values.
    pub fn from_toml_str(text: &str) -> Result<Self, ConfigError> {
        let cfg: Config = parse_toml(text, None)?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Read and parse a configuration file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let cfg: Config = read_toml(path)?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Check every numeric setting against its documented range (the sections' `validate`),
    /// naming the key of the first one out of range. Device-dependent checks (a force limit
    /// above the slave's rating, the safety box inside its workspace) happen when the safety
    /// layer is built for the devices (`Safety::new`).
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.control_loop.validate()?;
        self.recording.validate()?;
        self.safety.validate()?;
        self.teleop.validate()?;
        self.supervisor.validate()?;
        self.supervisor
            .socket
            .validate()
            .map_err(|e| ConfigError::Invalid(e.to_string()))?;
        Ok(())
    }

    /// The sections a [`crate::supervisor::Supervisor`] is built from.
    pub fn sections(&self) -> crate::supervisor::Sections<'_> {
        crate::supervisor::Sections {
            supervisor: &self.supervisor,
            teleop: &self.teleop,
            safety: &self.safety,
        }
    }

    /// The default configuration as commented TOML (what `reprise config --default` prints).
    /// Parsing it gives [`Config::default`].
    pub fn default_toml() -> String {
        #[derive(Serialize)]
        struct Others<'a> {
            teleop: &'a crate::teleop::TeleopConfig,
            safety: &'a crate::safety::SafetyConfig,
            supervisor: &'a crate::supervisor::SupervisorConfig,
        }
        let d = Config::default();
        let others = toml::to_string(&Others {
            teleop: &d.teleop,
            safety: &d.safety,
            supervisor: &d.supervisor,
        })
        .unwrap_or_else(|e| {
            format!("# (could not render the teleop/safety/supervisor defaults: {e})\n")
        });
        format!("{DEFAULT_TOML_HEAD}\n# Teleoperation coupling, safety limits and supervisor (see their documentation).\n{others}")
    }
}

/// The commented part of the default file this module owns.
const DEFAULT_TOML_HEAD: &str = r#"# Reprise runtime sections. Every key is optional: a missing key takes the value shown here.

[loop]
# Loop rate, Hz.
rate_hz = 1000.0
# What paces the ticks:
#   "virtual" - simulated time, as fast as the CPU allows, deterministic (simulator only)
#   "sleep"   - CLOCK_MONOTONIC absolute deadlines with clock_nanosleep
#   "spin"    - sleep until spin_us before each deadline, then spin
#   "device"  - each new slave sample (its sequence number changes) starts a tick
pacing = "virtual"
# With pacing = "spin": how long before each deadline to stop sleeping and spin, µs.
spin_us = 200
# With pacing = "device": how long to wait for a new slave sample before ticking anyway, ms.
device_timeout_ms = 5.0
# Live statistics are published every this many ticks.
live_every_ticks = 100

[loop.realtime]
# SCHED_FIFO priority of the loop thread (1..99); absent = normal scheduling.
# On Windows any value asks for the time-critical thread priority and a 1 ms timer resolution.
# fifo_priority = 80
# Lock all pages in memory (mlockall) before the first tick (Linux; Windows has no equivalent).
mlockall = false
# Pin the loop thread to this CPU; absent = no pinning.
# cpu = 1

[recording]
# The writer thread hands buffered frames to the file at least this often, ms.
flush_interval_ms = 100
# Frames the loop can queue for the writer before it counts drops.
queue_capacity = 4096
# Where `reprise record` writes logs when --out is not given.
out_dir = "recordings"
# Free text stored in the log header.
notes = ""
"#;

/// How the loop is paced.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Pacing {
    /// Virtual time: one period per tick, as fast as the CPU allows, deterministic.
    #[default]
    Virtual,
    /// Monotonic clock, absolute-deadline sleep.
    Sleep,
    /// Monotonic clock, sleep then spin the last `spin_us`.
    Spin,
    /// A new slave sample starts each tick (timeout `device_timeout_ms`).
    Device,
}

impl Pacing {
    /// The name used in the file.
    pub fn as_str(self) -> &'static str {
        match self {
            Pacing::Virtual => "virtual",
            Pacing::Sleep => "sleep",
            Pacing::Spin => "spin",
            Pacing::Device => "device",
        }
    }
}

/// `[loop]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LoopConfig {
    /// Loop rate, Hz (default 1000).
    pub rate_hz: f64,
    /// Pacing (default virtual).
    pub pacing: Pacing,
    /// Spin time before each deadline with `pacing = "spin"`, µs (default 200).
    pub spin_us: u64,
    /// Wait for a new slave sample with `pacing = "device"`, ms (default 5).
    pub device_timeout_ms: f64,
    /// Publish live statistics every this many ticks (default 100).
    pub live_every_ticks: u64,
    /// Real-time settings of the loop thread.
    pub realtime: RealtimeConfig,
}

impl Default for LoopConfig {
    fn default() -> Self {
        Self {
            rate_hz: 1000.0,
            pacing: Pacing::Virtual,
            spin_us: 200,
            device_timeout_ms: 5.0,
            live_every_ticks: 100,
            realtime: RealtimeConfig::default(),
        }
    }
}

impl LoopConfig {
    /// Ranges: `rate_hz` (0, 100 000], `spin_us` [0, 100 000], `device_timeout_ms` (0, 1 000],
    /// `live_every_ticks` [1, 10⁶], `realtime.fifo_priority` [1, 99].
    pub fn validate(&self) -> Result<(), RangeError> {
        check_range(
            "loop.rate_hz",
            self.rate_hz,
            0.0,
            100_000.0,
            true,
            "(0, 100000]",
        )?;
        check_range(
            "loop.spin_us",
            self.spin_us as f64,
            0.0,
            100_000.0,
            false,
            "[0, 100000]",
        )?;
        check_range(
            "loop.device_timeout_ms",
            self.device_timeout_ms,
            0.0,
            1_000.0,
            true,
            "(0, 1000]",
        )?;
        check_range(
            "loop.live_every_ticks",
            self.live_every_ticks as f64,
            1.0,
            1e6,
            false,
            "[1, 1000000]",
        )?;
        if let Some(p) = self.realtime.fifo_priority {
            check_range(
                "loop.realtime.fifo_priority",
                f64::from(p),
                1.0,
                99.0,
                false,
                "[1, 99]",
            )?;
        }
        Ok(())
    }

    /// The nominal period, ns.
    pub fn period_ns(&self) -> u64 {
        (1e9 / self.rate_hz).round().max(1.0) as u64
    }
}

/// `[loop.realtime]`: applied when set and permitted; the outcome is reported.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RealtimeConfig {
    /// SCHED_FIFO priority 1..=99 (default: none, normal scheduling); on Windows any value asks
    /// for the time-critical thread priority ([`crate::realtime`]).
    pub fifo_priority: Option<i32>,
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)` before the first tick (default false).
    pub mlockall: bool,
    /// Pin the loop thread to this CPU (default: none).
    pub cpu: Option<usize>,
}

/// `[recording]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RecordingConfig {
    /// The writer hands buffered frames to the file at least this often, ms (default 100).
    pub flush_interval_ms: u64,
    /// Frames queued between the loop and the writer (default 4096).
    pub queue_capacity: usize,
    /// Default output directory (default "recordings").
    pub out_dir: PathBuf,
    /// Free text for the log header.
    pub notes: String,
}

impl RecordingConfig {
    /// Ranges: `flush_interval_ms` [1, 60 000], `queue_capacity` [2, 1 048 576] (a frame is a
    /// few hundred bytes: at most a few hundred MB queued).
    pub fn validate(&self) -> Result<(), RangeError> {
        check_range(
            "recording.flush_interval_ms",
            self.flush_interval_ms as f64,
            1.0,
            60_000.0,
            false,
            "[1, 60000]",
        )?;
        check_range(
            "recording.queue_capacity",
            self.queue_capacity as f64,
            2.0,
            1_048_576.0,
            false,
            "[2, 1048576]",
        )
    }
}

impl Default for RecordingConfig {
    fn default() -> Self {
        Self {
            flush_interval_ms: 100,
            queue_capacity: 4096,
            out_dir: PathBuf::from("recordings"),
            notes: String::new(),
        }
    }
}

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
    fn an_empty_file_is_the_default_configuration() {
        assert_eq!(Config::from_toml_str("").unwrap(), Config::default());
    }

    #[test]
    fn unknown_keys_and_bad_values_are_errors_that_name_them() {
        let e = Config::from_toml_str("[loop]\nrate = 3\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("rate"), "{e}");
        let e = Config::from_toml_str("[loop]\nrate_hz = -1.0\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("rate_hz"), "{e}");
        let e = Config::from_toml_str("[loop]\npacing = \"fast\"\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("fast"), "{e}");
    }
}

#[cfg(test)]
mod range_tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use proptest::prelude::*;

    /// Before: every one of these passed `config --check`; `queue_capacity = 1e10` then made
    /// `record` abort on a 5.8 TB allocation.
    #[test]
    fn absurd_values_are_refused_with_the_key_named() {
        for (toml, key) in [
            ("[safety]\nmax_force_n = -5.0\n", "safety.max_force_n"),
            (
                "[safety]\nworkspace_min_m = [0.1, 0.0, 0.0]\nworkspace_max_m = [0.0, 0.1, 0.1]\n",
                "safety.workspace_min_m[0]",
            ),
            ("[safety]\nwatchdog_ms = 1e12\n", "safety.watchdog_ms"),
            ("[safety]\ntrip_speed_mps = 1e9\n", "safety.trip_speed_mps"),
            ("[safety]\nmax_speed_mps = nan\n", "safety.max_speed_mps"),
            ("[safety]\nstale_ticks = 0\n", "safety.stale_ticks"),
            (
                "[safety]\ntrip_push_force_n = 0.0\n",
                "safety.trip_push_force_n",
            ),
            (
                "[safety]\ntrip_push_speed_mps = nan\n",
                "safety.trip_push_speed_mps",
            ),
            (
                "[safety]\ntrip_push_time_ms = -1.0\n",
                "safety.trip_push_time_ms",
            ),
            (
                "[recording]\nqueue_capacity = 10000000000\n",
                "recording.queue_capacity",
            ),
            (
                "[loop]\ndevice_timeout_ms = 1e300\n",
                "loop.device_timeout_ms",
            ),
            (
                "[supervisor.socket]\nstatus_interval_ms = 0\n",
                "status_interval_ms",
            ),
            (
                "[teleop]\nalign_speed_mps = 1e300\n",
                "teleop.align_speed_mps",
            ),
            ("[teleop]\nscale = 0.0\n", "teleop.scale"),
            (
                "[teleop]\nstiffness_n_per_m = [1.0, nan, 1.0]\n",
                "teleop.stiffness_n_per_m",
            ),
            (
                "[supervisor]\ninbox_capacity = 10000000000\n",
                "supervisor.inbox_capacity",
            ),
            (
                "[supervisor]\ntakeover_ticks = 0\n",
                "supervisor.takeover_ticks",
            ),
            (
                "[supervisor]\ntakeover_distance_m = -1.0\n",
                "supervisor.takeover_distance_m",
            ),
            (
                "[supervisor.hold]\ndamping_ns_per_m = [1e9, 1.0, 1.0]\n",
                "supervisor.hold.damping_ns_per_m",
            ),
        ] {
            let e = Config::from_toml_str(toml).unwrap_err().to_string();
            assert!(e.contains(key), "{toml}: {e}");
        }
    }

    #[test]
    fn a_force_limit_above_the_slave_rating_is_an_error() {
        let cfg = Config::from_toml_str("[safety]\nmax_force_n = 20.0\n").unwrap();
        let e = crate::safety::Safety::new(
            &cfg.safety,
            &reprise_hal::DeviceInfo::phantom_premium_15a("s", "t"),
            &reprise_hal::DeviceInfo::phantom_omni("m", "t"),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("max_force_n") && e.contains("8.5"), "{e}");
    }

    const KEYS: [(&str, &str); 27] = [
        ("safety", "workspace_margin_m"),
        ("safety", "workspace_trip_m"),
        ("safety", "max_speed_mps"),
        ("safety", "trip_speed_mps"),
        ("safety", "max_force_n"),
        ("safety", "trip_contact_force_n"),
        ("safety", "trip_contact_time_ms"),
        ("safety", "trip_push_force_n"),
        ("safety", "trip_push_speed_mps"),
        ("safety", "trip_push_time_ms"),
        ("safety", "trip_tracking_error_m"),
        ("safety", "watchdog_ms"),
        ("safety", "master_peak_time_s"),
        ("safety", "slave_peak_time_s"),
        ("loop", "rate_hz"),
        ("loop", "device_timeout_ms"),
        ("recording", "flush_interval_ms"),
        ("recording", "queue_capacity"),
        ("safety", "stale_ticks"),
        ("teleop", "scale"),
        ("teleop", "align_speed_mps"),
        ("teleop", "align_time_s"),
        ("teleop", "force_feedback_gain"),
        ("supervisor", "takeover_distance_m"),
        ("supervisor", "takeover_ticks"),
        ("supervisor", "inbox_capacity"),
        ("supervisor", "transfer_blend_s"),
    ];

    fn value() -> impl Strategy<Value = String> {
        prop_oneof![
            any::<f64>().prop_map(|v| format!("{v:?}")),
            any::<i64>().prop_map(|v| v.to_string()),
            Just("nan".to_owned()),
            Just("inf".to_owned()),
            Just("-inf".to_owned()),
            "[ -~]{0,12}",
        ]
    }

    proptest! {
        /// Any value for any key: the loader never panics, and a configuration it accepts builds
        /// a safety layer for the simulated devices unless the force limit is above the rating.
        #[test]
        fn the_config_loader_accepts_only_values_in_range(k in 0usize..KEYS.len(), v in value()) {
            let (section, key) = KEYS[k];
            let text = format!("[{section}]\n{key} = {v}\n");
            match Config::from_toml_str(&text) {
                Ok(cfg) => {
                    let r = crate::safety::Safety::new(
                        &cfg.safety,
                        &reprise_hal::DeviceInfo::phantom_premium_15a("s", "t"),
                        &reprise_hal::DeviceInfo::phantom_omni("m", "t"),
                    );
                    if let Err(e) = r {
                        let e = e.to_string();
                        prop_assert!(e.contains("max_force_n") || e.contains("safety box"), "{text}: {e}");
                    }
                }
                Err(e) => {
                    let e = e.to_string();
                    prop_assert!(e.contains(key), "{text}: {e}");
                }
            }
        }
    }
}
