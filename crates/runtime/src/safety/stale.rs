//! Stale-state detection: a device that keeps answering with the same sample.
//!
//! The watchdog catches a device whose reads fail; a device (or a device server) that freezes
//! while its reads still succeed returns the same stamp again and again, and the measured state
//! would be taken as fresh. Every successful read's [`Stamp`] must advance — both the device time
//! and the sequence number strictly greater than the previous sample's. A sample that does not is
//! stale; `limit` consecutive stale samples trip. Failed reads (not fresh) are the watchdog's and
//! leave the count as it is. One advancing sample clears it.

use reprise_hal::Stamp;

/// Stale-sample counter for one device.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StaleDetector {
    last: Option<Stamp>,
    stale_ticks: u32,
}

impl StaleDetector {
    /// Account for one tick whose read succeeded (`fresh`) with `stamp`; returns whether the
    /// samples have not advanced for `limit` consecutive ticks or more.
    pub fn observe(&mut self, fresh: bool, stamp: &Stamp, limit: u32) -> bool {
        if fresh {
            let advanced = self
                .last
                .is_none_or(|l| stamp.seq > l.seq && stamp.device_time_ns > l.device_time_ns);
            self.stale_ticks = if advanced {
                0
            } else {
                self.stale_ticks.saturating_add(1)
            };
            self.last = Some(*stamp);
        }
        self.stale_ticks >= limit.max(1)
    }

    /// Consecutive ticks without an advancing sample.
    pub fn stale_ticks(&self) -> u32 {
        self.stale_ticks
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stamp(t_ns: u64, seq: u64) -> Stamp {
        Stamp {
            device_time_ns: t_ns,
            seq,
        }
    }

    #[test]
    fn a_frozen_stamp_trips_after_the_limit_and_an_advancing_one_clears_it() {
        let mut d = StaleDetector::default();
        for k in 1..=10 {
            assert!(!d.observe(true, &stamp(k * 1_000_000, k), 5));
        }
        // Frozen at the 10th sample: the 5th repeat trips.
        let trips: Vec<bool> = (0..6)
            .map(|_| d.observe(true, &stamp(10_000_000, 10), 5))
            .collect();
        assert_eq!(trips, [false, false, false, false, true, true]);
        assert!(!d.observe(true, &stamp(11_000_000, 11), 5));
    }

    #[test]
    fn a_sequence_that_advances_with_a_frozen_clock_is_stale_too() {
        let mut d = StaleDetector::default();
        let mut tripped = false;
        for k in 1..=10 {
            tripped |= d.observe(true, &stamp(5, k), 3);
        }
        assert!(tripped);
        let mut d = StaleDetector::default();
        let mut tripped = false;
        for k in 1..=10 {
            tripped |= d.observe(true, &stamp(k * 1000, 7), 3);
        }
        assert!(tripped);
    }

    #[test]
    fn failed_reads_neither_count_nor_clear() {
        let mut d = StaleDetector::default();
        d.observe(true, &stamp(1, 1), 2);
        d.observe(true, &stamp(1, 1), 2);
        assert_eq!(d.stale_ticks(), 1);
        for _ in 0..10 {
            assert!(!d.observe(false, &stamp(1, 1), 2));
        }
        assert!(d.observe(true, &stamp(1, 1), 2));
    }
}
