//! Supervisor (being built).

use serde::{Deserialize, Serialize};

/// Configuration of the supervisor module.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SupervisorConfig {}
