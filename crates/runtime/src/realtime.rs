//! Real-time settings of the loop thread: SCHED_FIFO priority, `mlockall`, CPU affinity.
//!
//! Each setting is applied only when configured, and the outcome of each is reported
//! ([`RealtimeReport`]) instead of failing silently or aborting: a loop that could not get
//! SCHED_FIFO still runs, and says so in its statistics and in the log.

use crate::config::RealtimeConfig;
use serde::{Deserialize, Serialize};

/// The outcome of one setting.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Setting {
    /// Not asked for.
    #[default]
    NotRequested,
    /// Asked for and obtained.
    Obtained,
    /// Asked for and refused, with the reason (errno text).
    Failed(String),
}

impl Setting {
    /// Whether the setting is in force.
    pub fn obtained(&self) -> bool {
        matches!(self, Setting::Obtained)
    }
}

/// What the loop thread obtained.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct RealtimeReport {
    /// SCHED_FIFO at the configured priority.
    pub fifo: Setting,
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)`.
    pub mlockall: Setting,
    /// Pinning to the configured CPU.
    pub cpu_affinity: Setting,
}

fn errno_text() -> String {
    std::io::Error::last_os_error().to_string()
}

fn outcome(rc: libc::c_int) -> Setting {
    if rc == 0 {
        Setting::Obtained
    } else {
        Setting::Failed(errno_text())
    }
}

/// Apply `cfg` to the calling thread (and, for `mlockall`, the process). Call it on the loop
/// thread before the first tick; it allocates only for failure texts.
pub fn apply(cfg: &RealtimeConfig) -> RealtimeReport {
    let mut report = RealtimeReport::default();
    if cfg.mlockall {
        // SAFETY: mlockall takes flags only and touches no memory of ours.
        report.mlockall = outcome(unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) });
    }
    if let Some(cpu) = cfg.cpu {
        report.cpu_affinity = if cpu >= libc::CPU_SETSIZE as usize {
            Setting::Failed(format!("cpu {cpu} is out of range"))
        } else {
            // SAFETY: `set` is a zero-initialised cpu_set_t (a plain bit array); CPU_SET writes
            // inside it because `cpu < CPU_SETSIZE`; pid 0 means the calling thread, and the size
            // passed is the size of `set`.
            unsafe {
                let mut set: libc::cpu_set_t = core::mem::zeroed();
                libc::CPU_SET(cpu, &mut set);
                outcome(libc::sched_setaffinity(
                    0,
                    core::mem::size_of::<libc::cpu_set_t>(),
                    &set,
                ))
            }
        };
    }
    if let Some(priority) = cfg.fifo_priority {
        let param = libc::sched_param {
            sched_priority: priority,
        };
        // SAFETY: `param` is a valid sched_param; pid 0 means the calling thread.
        report.fifo = outcome(unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) });
    }
    report
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nothing_requested_changes_nothing_and_reports_not_requested() {
        let r = apply(&RealtimeConfig::default());
        assert_eq!(r, RealtimeReport::default());
    }

    #[test]
    fn an_impossible_cpu_is_reported_not_fatal() {
        let cfg = RealtimeConfig {
            cpu: Some(100_000),
            ..RealtimeConfig::default()
        };
        assert!(matches!(apply(&cfg).cpu_affinity, Setting::Failed(_)));
    }
}
