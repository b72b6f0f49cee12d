//! The link watchdog: trips when nothing valid arrived for the timeout, and stays tripped (latched)
//! until it is explicitly re-armed.

/// Default watchdog time, ns (20 ms).
pub const DEFAULT_WATCHDOG_NS: u64 = 20_000_000;

/// A latched watchdog on a caller-supplied clock (ns).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Watchdog {
    timeout_ns: u64,
    last_fed_ns: Option<u64>,
    tripped_at_ns: Option<u64>,
}

impl Watchdog {
    /// A disarmed watchdog with `timeout_ns`.
    pub const fn new(timeout_ns: u64) -> Self {
        Self {
            timeout_ns,
            last_fed_ns: None,
            tripped_at_ns: None,
        }
    }

    /// The timeout, ns.
    pub fn timeout_ns(&self) -> u64 {
        self.timeout_ns
    }

    /// Something valid arrived at `now_ns`: arms the watchdog if disarmed. Feeding a tripped
    /// watchdog does not clear the trip (see [`Watchdog::rearm`]).
    pub fn feed(&mut self, now_ns: u64) {
        self.last_fed_ns = Some(self.last_fed_ns.map_or(now_ns, |l| l.max(now_ns)));
    }

    /// Stop watching (device disabled or session over); clears a trip.
    pub fn disarm(&mut self) {
        self.last_fed_ns = None;
        self.tripped_at_ns = None;
    }

    /// Clear a trip and stop watching until the next [`Watchdog::feed`] (re-engage).
    pub fn rearm(&mut self) {
        self.disarm();
    }

    /// Whether the watchdog is watching.
    pub fn is_armed(&self) -> bool {
        self.last_fed_ns.is_some()
    }

    /// When it was last fed, ns.
    pub fn last_fed_ns(&self) -> Option<u64> {
        self.last_fed_ns
    }

    /// Whether it has tripped (and not been re-armed).
    pub fn is_tripped(&self) -> bool {
        self.tripped_at_ns.is_some()
    }

    /// When it tripped, ns.
    pub fn tripped_at_ns(&self) -> Option<u64> {
        self.tripped_at_ns
    }

    /// Check at `now_ns`; returns `true` exactly once, at the check that trips it (silence of
    /// more than the timeout since the last feed).
    pub fn check(&mut self, now_ns: u64) -> bool {
        if self.tripped_at_ns.is_some() {
            return false;
        }
        match self.last_fed_ns {
            Some(last) if now_ns.saturating_sub(last) > self.timeout_ns => {
                self.tripped_at_ns = Some(now_ns);
                true
            }
            _ => false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trips_once_after_the_timeout_and_latches_until_rearmed() {
        let mut w = Watchdog::new(20);
        assert!(!w.check(1000), "disarmed never trips");
        w.feed(100);
        assert!(!w.check(120));
        assert!(w.check(121));
        assert!(!w.check(122), "trips once");
        w.feed(130);
        assert!(w.is_tripped(), "feeding does not clear a trip");
        w.rearm();
        assert!(!w.is_tripped() && !w.is_armed());
    }
}
