//! Clocks that pace the loop: [`VirtualClock`] for simulation and [`MonotonicClock`] for hardware.
//!
//! A clock tells the time and waits until an absolute deadline. The loop computes every deadline
//! itself (`anchor + k·period`, see [`crate::control_loop`]), so a clock never accumulates drift.
//!
//! - [`VirtualClock`] owns a [`VirtualTime`]: "waiting" moves virtual time to the deadline at once,
//!   so the loop runs as fast as the CPU allows and every run is reproducible. Give the same
//!   `VirtualTime` (or its [`VirtualClock::time_source`]) to the simulated devices.
//! - [`MonotonicClock`] reads `CLOCK_MONOTONIC` and sleeps with
//!   `clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)`; with `spin_ns > 0` it sleeps until
//!   `spin_ns` before the deadline and spins on the clock for the rest, trading CPU for jitter.
//!   Elsewhere (Windows) it reads `std::time::Instant` (the performance counter) and sleeps with
//!   `std::thread::sleep` to the deadline (on Windows 10 1803 and later a high-resolution
//!   waitable timer; before, a `Sleep` of whole timer periods, 1 ms with the `[loop.realtime]`
//!   priority, see [`crate::realtime`]), then spins to the deadline as above.

use reprise_hal::{SharedTime, TimeSource, VirtualTime};
use std::sync::Arc;

/// What paces the loop. Reading the time and waiting never allocate.
pub trait Clock: Send {
    /// Nanoseconds since this clock's origin.
    fn now_ns(&self) -> u64;
    /// Return at or after the absolute time `deadline_ns` (a virtual clock moves time there).
    fn sleep_until(&mut self, deadline_ns: u64);
    /// Whether time is virtual: runs are deterministic and nothing real waits, so the recorder
    /// should wait for room rather than drop frames.
    fn is_virtual(&self) -> bool;
    /// The same time as a [`SharedTime`], for devices that stamp their states with it.
    fn time_source(&self) -> SharedTime;
    /// A short name for reports ("virtual", "sleep", "spin").
    fn name(&self) -> &'static str;
}

/// Virtual time that the loop advances by exactly one period per tick.
#[derive(Debug, Clone, Default)]
pub struct VirtualClock {
    time: VirtualTime,
}

impl VirtualClock {
    /// A virtual clock at zero.
    pub fn new() -> Self {
        Self::default()
    }
    /// A virtual clock driving an existing virtual time (shared with simulated devices).
    pub fn with_time(time: VirtualTime) -> Self {
        Self { time }
    }
    /// The virtual time this clock moves.
    pub fn time(&self) -> &VirtualTime {
        &self.time
    }
}

impl Clock for VirtualClock {
    fn now_ns(&self) -> u64 {
        self.time.now_ns()
    }
    fn sleep_until(&mut self, deadline_ns: u64) {
        self.time.advance_to(deadline_ns);
    }
    fn is_virtual(&self) -> bool {
        true
    }
    fn time_source(&self) -> SharedTime {
        self.time.shared()
    }
    fn name(&self) -> &'static str {
        "virtual"
    }
}

/// Nanoseconds of `CLOCK_MONOTONIC`.
#[cfg(target_os = "linux")]
fn monotonic_raw_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux, so the
    // call cannot fail (and if it did, `ts` stays zero, which is still initialised memory).
    unsafe {
        libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts);
    }
    (ts.tv_sec as u64)
        .saturating_mul(1_000_000_000)
        .saturating_add(ts.tv_nsec as u64)
}

/// Sleep until `CLOCK_MONOTONIC` reads `abs_raw_ns` (absolute, so a late wake-up never drifts).
#[cfg(target_os = "linux")]
fn sleep_until_raw_ns(abs_raw_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (abs_raw_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (abs_raw_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: `ts` is a valid timespec; the remainder pointer may be null with
        // TIMER_ABSTIME. The call only blocks the calling thread.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                core::ptr::null_mut(),
            )
        };
        // Interrupted by a signal: sleep again to the same absolute time.
        if rc != libc::EINTR {
            break;
        }
    }
}

/// Nanoseconds of `Instant` (the performance counter on Windows) since the first call in this process.
#[cfg(not(target_os = "linux"))]
fn monotonic_raw_ns() -> u64 {
    static EPOCH: std::sync::OnceLock<std::time::Instant> = std::sync::OnceLock::new();
    let elapsed = EPOCH.get_or_init(std::time::Instant::now).elapsed();
    u64::try_from(elapsed.as_nanos()).unwrap_or(u64::MAX)
}

/// Sleep until [`monotonic_raw_ns`] reads about `abs_raw_ns`; the caller spins for the rest.
#[cfg(not(target_os = "linux"))]
fn sleep_until_raw_ns(abs_raw_ns: u64) {
    let now = monotonic_raw_ns();
    if abs_raw_ns > now {
        std::thread::sleep(std::time::Duration::from_nanos(abs_raw_ns - now));
    }
}

/// `CLOCK_MONOTONIC` counted from an origin, as a [`TimeSource`].
#[derive(Debug, Clone, Copy)]
struct MonotonicSource {
    origin_raw_ns: u64,
}

impl TimeSource for MonotonicSource {
    fn now_ns(&self) -> u64 {
        monotonic_raw_ns().saturating_sub(self.origin_raw_ns)
    }
}

/// The machine's monotonic clock with absolute-deadline sleeps and an optional final spin.
#[derive(Debug, Clone, Copy)]
pub struct MonotonicClock {
    source: MonotonicSource,
    spin_ns: u64,
}

impl MonotonicClock {
    /// A monotonic clock whose origin is now; it sleeps until `spin_ns` before each deadline
    /// and spins for the rest (`spin_ns = 0`: sleep only).
    pub fn new(spin_ns: u64) -> Self {
        Self {
            source: MonotonicSource {
                origin_raw_ns: monotonic_raw_ns(),
            },
            spin_ns,
        }
    }
    /// How long before a deadline the clock stops sleeping and spins, ns.
    pub fn spin_ns(&self) -> u64 {
        self.spin_ns
    }
}

impl Clock for MonotonicClock {
    fn now_ns(&self) -> u64 {
        self.source.now_ns()
    }

    fn sleep_until(&mut self, deadline_ns: u64) {
        let wake_ns = deadline_ns.saturating_sub(self.spin_ns);
        if self.now_ns() < wake_ns {
            sleep_until_raw_ns(self.source.origin_raw_ns.saturating_add(wake_ns));
        }
        while self.now_ns() < deadline_ns {
            core::hint::spin_loop();
        }
    }

    fn is_virtual(&self) -> bool {
        false
    }

    fn time_source(&self) -> SharedTime {
        Arc::new(self.source)
    }

    fn name(&self) -> &'static str {
        if self.spin_ns > 0 {
            "spin"
        } else {
            "sleep"
        }
    }
}

/// The clock `cfg.pacing` asks for: a fresh [`VirtualClock`] for `virtual`, otherwise a
/// [`MonotonicClock`] (spinning the last `spin_us` for `spin`; `device` pacing uses the
/// monotonic clock for its timeouts).
pub fn clock_for(cfg: &crate::config::LoopConfig) -> Box<dyn Clock> {
    use crate::config::Pacing;
    match cfg.pacing {
        Pacing::Virtual => Box::new(VirtualClock::new()),
        Pacing::Sleep | Pacing::Device => Box::new(MonotonicClock::new(0)),
        Pacing::Spin => Box::new(MonotonicClock::new(cfg.spin_us.saturating_mul(1_000))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn virtual_clock_jumps_to_the_deadline_and_shares_its_time() {
        let mut c = VirtualClock::new();
        let shared = c.time_source();
        c.sleep_until(1_000_000);
        assert_eq!(c.now_ns(), 1_000_000);
        assert_eq!(shared.now_ns(), 1_000_000);
        c.sleep_until(10); // never back
        assert_eq!(c.now_ns(), 1_000_000);
    }

    #[test]
    fn monotonic_clock_never_wakes_before_the_deadline() {
        for spin_ns in [0, 200_000] {
            let mut c = MonotonicClock::new(spin_ns);
            let deadline = c.now_ns() + 2_000_000;
            c.sleep_until(deadline);
            assert!(c.now_ns() >= deadline);
            assert!(c.time_source().now_ns() >= deadline);
        }
    }
}
