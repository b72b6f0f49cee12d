//! Real-time settings of the loop thread: SCHED_FIFO priority, `mlockall`, CPU affinity.
//!
//! Each setting is applied only when configured, and the outcome of each is reported
//! ([`RealtimeReport`]) instead of failing silently or aborting: a loop that could not get
//! SCHED_FIFO still runs, and says so in its statistics and in the log.
//!
//! On Windows the same three settings mean: `fifo_priority` (any value) the thread priority
//! `THREAD_PRIORITY_TIME_CRITICAL` plus a 1 ms system timer resolution (`timeBeginPeriod(1)`,
//! kept until the process ends), `cpu` the thread's affinity mask, and `mlockall` nothing (there
//! is no equivalent; it is reported as failed, with the reason).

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

/// Apply `cfg` to the calling thread (and, for `mlockall`, the process). Call it on the loop
/// thread before the first tick; it allocates only for failure texts.
pub fn apply(cfg: &RealtimeConfig) -> RealtimeReport {
    let mut report = RealtimeReport::default();
    if cfg.mlockall {
        report.mlockall = os::lock_memory();
    }
    if let Some(cpu) = cfg.cpu {
        report.cpu_affinity = os::pin_to_cpu(cpu);
    }
    if let Some(priority) = cfg.fifo_priority {
        report.fifo = os::realtime_priority(priority);
    }
    report
}

#[cfg(unix)]
mod os {
    use super::{errno_text, Setting};

    fn outcome(rc: libc::c_int) -> Setting {
        if rc == 0 {
            Setting::Obtained
        } else {
            Setting::Failed(errno_text())
        }
    }

    /// `mlockall(MCL_CURRENT | MCL_FUTURE)`.
    pub(super) fn lock_memory() -> Setting {
        // SAFETY: mlockall takes flags only and touches no memory of ours.
        outcome(unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) })
    }

    /// `sched_setaffinity` of the calling thread to `cpu` alone.
    pub(super) fn pin_to_cpu(cpu: usize) -> Setting {
        if cpu >= libc::CPU_SETSIZE as usize {
            return Setting::Failed(format!("cpu {cpu} is out of range"));
        }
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
    }

    /// SCHED_FIFO at `priority` for the calling thread.
    pub(super) fn realtime_priority(priority: i32) -> Setting {
        let param = libc::sched_param {
            sched_priority: priority,
        };
        // SAFETY: `param` is a valid sched_param; pid 0 means the calling thread.
        outcome(unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) })
    }
}

#[cfg(windows)]
mod os {
    use super::{errno_text, Setting};
    use windows_sys::Win32::Media::{timeBeginPeriod, TIMERR_NOERROR};
    use windows_sys::Win32::System::Threading::{
        GetCurrentThread, SetThreadAffinityMask, SetThreadPriority, THREAD_PRIORITY_TIME_CRITICAL,
    };

    /// Windows has no `mlockall`.
    pub(super) fn lock_memory() -> Setting {
        Setting::Failed("Windows has no mlockall; memory is not locked".into())
    }

    /// `SetThreadAffinityMask` of the calling thread to `cpu` alone.
    pub(super) fn pin_to_cpu(cpu: usize) -> Setting {
        let Some(mask) = u32::try_from(cpu).ok().and_then(|c| 1usize.checked_shl(c)) else {
            return Setting::Failed(format!("cpu {cpu} is out of range"));
        };
        // SAFETY: GetCurrentThread returns a pseudo-handle of the calling thread, valid for the
        // call; the mask is a plain integer (a CPU the process may not use makes the call fail).
        let previous = unsafe { SetThreadAffinityMask(GetCurrentThread(), mask) };
        if previous == 0 {
            Setting::Failed(errno_text())
        } else {
            Setting::Obtained
        }
    }

    /// `THREAD_PRIORITY_TIME_CRITICAL` for the calling thread and a 1 ms timer resolution;
    /// Windows has no priority levels to match SCHED_FIFO's, so `_priority` only asks for it.
    pub(super) fn realtime_priority(_priority: i32) -> Setting {
        // SAFETY: GetCurrentThread returns a pseudo-handle of the calling thread, valid for the
        // call; the priority is one of the documented constants.
        if unsafe { SetThreadPriority(GetCurrentThread(), THREAD_PRIORITY_TIME_CRITICAL) } == 0 {
            return Setting::Failed(errno_text());
        }
        // SAFETY: timeBeginPeriod takes an integer only. It is never undone: Windows restores
        // the resolution when the process ends.
        let rc = unsafe { timeBeginPeriod(1) };
        if rc == TIMERR_NOERROR {
            Setting::Obtained
        } else {
            Setting::Failed(format!("timeBeginPeriod(1) returned {rc}"))
        }
    }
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
