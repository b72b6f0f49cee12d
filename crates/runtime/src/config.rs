//! The runtime configuration (TOML). Every section has documented defaults, so an empty file is a
//! valid configuration that runs on the simulator. `reprise config --default` prints it.
//!
//! Sections are owned by the module they configure: `[teleop]` by [`crate::teleop`], `[safety]` by
//! [`crate::safety`], `[supervisor]` by [`crate::supervisor`].

use serde::{Deserialize, Serialize};

/// The whole configuration.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// Teleoperation coupling.
    pub teleop: crate::teleop::TeleopConfig,
    /// Safety layer limits.
    pub safety: crate::safety::SafetyConfig,
    /// Supervisor behaviour.
    pub supervisor: crate::supervisor::SupervisorConfig,
}
