//! Loop statistics: period, compute-time and wake-latency histograms, overruns, per-device error
//! counts and recorder drops. [`LoopStats`] is kept by the loop (allocation-free), published
//! every N ticks to a [`LiveStats`] that other threads read without locking, and returned at the
//! end of a run. [`StatsSummary`] is its serialisable digest (log trailer, `reprise inspect`).
//!
//! All durations come from the loop's clock: with a virtual clock the period is exactly one period
//! and compute time is zero (no virtual time passes while computing), which keeps simulated logs
//! byte-for-byte reproducible; wall-clock compute cost is measured by the criterion bench.

use crate::histogram::{Histogram, HistogramSummary};
use crate::realtime::RealtimeReport;
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicU64, Ordering};

/// Read and write errors of one device.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct DeviceCounters {
    /// Failed reads.
    pub read_errors: u64,
    /// Failed command writes.
    pub write_errors: u64,
}

/// What the loop keeps while running.
#[derive(Debug, Clone, Default)]
pub struct LoopStats {
    /// Ticks run.
    pub ticks: u64,
    /// Ticks that woke a full period or more after their deadline (the schedule was re-anchored).
    pub overruns: u64,
    /// Ticks with device pacing whose slave sample did not arrive before the timeout.
    pub device_timeouts: u64,
    /// Wake-to-wake time between consecutive ticks, ns.
    pub period: Histogram,
    /// From wake-up to the frame handed to the recorder, ns.
    pub compute: Histogram,
    /// Wake time minus deadline, ns.
    pub latency: Histogram,
    /// Master errors.
    pub master: DeviceCounters,
    /// Slave errors.
    pub slave: DeviceCounters,
    /// Frames handed to the recorder.
    pub frames_queued: u64,
    /// Frames the recorder had no room for.
    pub frames_dropped: u64,
    /// Events lost because a tick had more than [`crate::Events::CAPACITY`].
    pub events_dropped: u64,
    /// What the real-time settings obtained.
    pub realtime: RealtimeReport,
}

impl LoopStats {
    /// The digest.
    pub fn summary(&self) -> StatsSummary {
        StatsSummary {
            ticks: self.ticks,
            overruns: self.overruns,
            device_timeouts: self.device_timeouts,
            period: self.period.summary(),
            compute: self.compute.summary(),
            latency: self.latency.summary(),
            master: self.master,
            slave: self.slave,
            frames_queued: self.frames_queued,
            frames_dropped: self.frames_dropped,
            events_dropped: self.events_dropped,
            realtime: self.realtime.clone(),
        }
    }
}

/// Serialisable digest of [`LoopStats`].
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct StatsSummary {
    /// Ticks run.
    pub ticks: u64,
    /// Overruns (re-anchored ticks).
    pub overruns: u64,
    /// Device-pacing timeouts.
    pub device_timeouts: u64,
    /// Period, ns.
    pub period: HistogramSummary,
    /// Compute time, ns.
    pub compute: HistogramSummary,
    /// Wake latency, ns.
    pub latency: HistogramSummary,
    /// Master errors.
    pub master: DeviceCounters,
    /// Slave errors.
    pub slave: DeviceCounters,
    /// Frames handed to the recorder.
    pub frames_queued: u64,
    /// Frames dropped for lack of room.
    pub frames_dropped: u64,
    /// Events dropped for lack of room in a tick.
    pub events_dropped: u64,
    /// Real-time settings obtained.
    pub realtime: RealtimeReport,
}

/// Statistics the loop publishes every N ticks, readable from any thread without a lock: a
/// sequence lock over atomic fields (odd sequence = being written; a reader retries).
#[derive(Debug, Default)]
pub struct LiveStats {
    seq: AtomicU64,
    fields: [AtomicU64; LIVE_FIELDS],
}

const LIVE_FIELDS: usize = 14;

/// One consistent reading of [`LiveStats`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct LiveSnapshot {
    /// Ticks run.
    pub ticks: u64,
    /// Overruns.
    pub overruns: u64,
    /// Device-pacing timeouts.
    pub device_timeouts: u64,
    /// Period p50, ns.
    pub period_p50_ns: u64,
    /// Period p99, ns.
    pub period_p99_ns: u64,
    /// Period maximum, ns.
    pub period_max_ns: u64,
    /// Compute p50, ns.
    pub compute_p50_ns: u64,
    /// Compute p99, ns.
    pub compute_p99_ns: u64,
    /// Compute maximum, ns.
    pub compute_max_ns: u64,
    /// Master read plus write errors.
    pub master_errors: u64,
    /// Slave read plus write errors.
    pub slave_errors: u64,
    /// Frames queued to the recorder.
    pub frames_queued: u64,
    /// Frames dropped by the recorder.
    pub frames_dropped: u64,
    /// Loop time at publication, ns.
    pub time_ns: u64,
}

impl LiveSnapshot {
    fn to_array(self) -> [u64; LIVE_FIELDS] {
        [
            self.ticks,
            self.overruns,
            self.device_timeouts,
            self.period_p50_ns,
            self.period_p99_ns,
            self.period_max_ns,
            self.compute_p50_ns,
            self.compute_p99_ns,
            self.compute_max_ns,
            self.master_errors,
            self.slave_errors,
            self.frames_queued,
            self.frames_dropped,
            self.time_ns,
        ]
    }
    fn from_array(a: [u64; LIVE_FIELDS]) -> Self {
        let [ticks, overruns, device_timeouts, period_p50_ns, period_p99_ns, period_max_ns, compute_p50_ns, compute_p99_ns, compute_max_ns, master_errors, slave_errors, frames_queued, frames_dropped, time_ns] =
            a;
        Self {
            ticks,
            overruns,
            device_timeouts,
            period_p50_ns,
            period_p99_ns,
            period_max_ns,
            compute_p50_ns,
            compute_p99_ns,
            compute_max_ns,
            master_errors,
            slave_errors,
            frames_queued,
            frames_dropped,
            time_ns,
        }
    }

    /// The snapshot of `s` at loop time `time_ns` (quantiles cost ~1000 additions each).
    pub fn of(s: &LoopStats, time_ns: u64) -> Self {
        Self {
            ticks: s.ticks,
            overruns: s.overruns,
            device_timeouts: s.device_timeouts,
            period_p50_ns: s.period.quantile_ns(0.5),
            period_p99_ns: s.period.quantile_ns(0.99),
            period_max_ns: s.period.max_ns(),
            compute_p50_ns: s.compute.quantile_ns(0.5),
            compute_p99_ns: s.compute.quantile_ns(0.99),
            compute_max_ns: s.compute.max_ns(),
            master_errors: s.master.read_errors + s.master.write_errors,
            slave_errors: s.slave.read_errors + s.slave.write_errors,
            frames_queued: s.frames_queued,
            frames_dropped: s.frames_dropped,
            time_ns,
        }
    }
}

impl LiveStats {
    /// Empty live statistics.
    pub fn new() -> Self {
        Self::default()
    }

    /// Publish `snap` (single writer: the loop).
    pub fn publish(&self, snap: &LiveSnapshot) {
        let s = self.seq.load(Ordering::Relaxed);
        self.seq.store(s.wrapping_add(1), Ordering::Relaxed);
        std::sync::atomic::fence(Ordering::Release);
        for (f, v) in self.fields.iter().zip(snap.to_array()) {
            f.store(v, Ordering::Relaxed);
        }
        self.seq.store(s.wrapping_add(2), Ordering::Release);
    }

    /// The latest consistent snapshot.
    pub fn read(&self) -> LiveSnapshot {
        loop {
            let s1 = self.seq.load(Ordering::Acquire);
            if s1 % 2 == 1 {
                std::hint::spin_loop();
                continue;
            }
            let mut a = [0u64; LIVE_FIELDS];
            for (v, f) in a.iter_mut().zip(self.fields.iter()) {
                *v = f.load(Ordering::Relaxed);
            }
            std::sync::atomic::fence(Ordering::Acquire);
            if self.seq.load(Ordering::Relaxed) == s1 {
                return LiveSnapshot::from_array(a);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_published_snapshot_reads_back_whole() {
        let live = LiveStats::new();
        assert_eq!(live.read(), LiveSnapshot::default());
        let snap = LiveSnapshot {
            ticks: 5,
            frames_dropped: 2,
            time_ns: 99,
            ..LiveSnapshot::default()
        };
        live.publish(&snap);
        assert_eq!(live.read(), snap);
    }
}
