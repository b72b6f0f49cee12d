//! Time sources. A device stamps its states with the time of a [`TimeSource`]; the runtime paces
//! its loop on the same source. Simulation uses [`VirtualTime`], which only moves when told to, so
//! a minute of operation runs in a fraction of a second and every run is reproducible; hardware
//! uses [`MonotonicTime`].

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Instant;

/// A source of time in nanoseconds since its own origin. Reading it never blocks or allocates.
pub trait TimeSource: Send + Sync {
    /// Nanoseconds since the origin of this source.
    fn now_ns(&self) -> u64;
    /// Seconds since the origin of this source.
    fn now_s(&self) -> f64 {
        self.now_ns() as f64 * 1e-9
    }
}

/// A time source shared between the loop and the devices.
pub type SharedTime = Arc<dyn TimeSource>;

/// Virtual time: starts at zero and moves only through [`VirtualTime::advance_to`]. Clones share
/// the same time.
#[derive(Debug, Clone, Default)]
pub struct VirtualTime {
    ns: Arc<AtomicU64>,
}

impl VirtualTime {
    /// A new virtual time at zero.
    pub fn new() -> Self {
        Self::default()
    }
    /// Move time forward to `ns`; time never goes back (an earlier `ns` is ignored).
    pub fn advance_to(&self, ns: u64) {
        self.ns.fetch_max(ns, Ordering::AcqRel);
    }
    /// Move time forward by `dt_ns`.
    pub fn advance_by(&self, dt_ns: u64) {
        self.ns.fetch_add(dt_ns, Ordering::AcqRel);
    }
    /// This source as a [`SharedTime`].
    pub fn shared(&self) -> SharedTime {
        Arc::new(self.clone())
    }
}

impl TimeSource for VirtualTime {
    fn now_ns(&self) -> u64 {
        self.ns.load(Ordering::Acquire)
    }
}

/// The monotonic clock of the machine, counted from the moment this value was made.
#[derive(Debug, Clone, Copy)]
pub struct MonotonicTime {
    origin: Instant,
}

impl MonotonicTime {
    /// A monotonic time source whose origin is now.
    pub fn new() -> Self {
        Self {
            origin: Instant::now(),
        }
    }
    /// The instant this source counts from.
    pub fn origin(&self) -> Instant {
        self.origin
    }
    /// This source as a [`SharedTime`].
    pub fn shared(&self) -> SharedTime {
        Arc::new(*self)
    }
}

impl Default for MonotonicTime {
    fn default() -> Self {
        Self::new()
    }
}

impl TimeSource for MonotonicTime {
    fn now_ns(&self) -> u64 {
        u64::try_from(self.origin.elapsed().as_nanos()).unwrap_or(u64::MAX)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn virtual_time_never_goes_back_and_clones_share_it() {
        let t = VirtualTime::new();
        let u = t.clone();
        t.advance_to(1_000);
        t.advance_to(500);
        assert_eq!(u.now_ns(), 1_000);
        u.advance_by(10);
        assert_eq!(t.now_ns(), 1_010);
    }

    #[test]
    fn monotonic_time_is_monotone() {
        let t = MonotonicTime::new();
        let a = t.now_ns();
        let b = t.now_ns();
        assert!(b >= a);
    }
}
