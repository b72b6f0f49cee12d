//! A fixed-bucket, log-scale histogram of durations in nanoseconds, for the loop's statistics.
//!
//! Bucketing (HDR-style, 16 linear sub-buckets per power of two): a value `v < 16` has its own
//! bucket; otherwise, with `e = ⌊log2 v⌋` and `m` the 4 bits after the leading one,
//! `bucket = 16 + 16 (e − 4) + m`. A bucket spans `2^(e−4)` ns, so a reported quantile is at most
//! 1/16 = 6.25 % above the true value. The 976 buckets are an inline array: recording is a few
//! integer operations, never allocates and never fails (any `u64` fits).

use serde::{Deserialize, Serialize};

/// Sub-buckets per power of two (a power of two itself).
const SUB: u64 = 16;
/// log2 of [`SUB`].
const SUB_BITS: u32 = 4;
/// Number of buckets: 16 exact ones, then 16 per power of two from 2^4 to 2^63.
pub const BUCKETS: usize = (SUB + (64 - SUB_BITS as u64) * SUB) as usize;

/// A log-scale histogram of nanosecond durations.
#[derive(Clone)]
pub struct Histogram {
    counts: [u64; BUCKETS],
    count: u64,
    sum_ns: u128,
    min_ns: u64,
    max_ns: u64,
}

impl Default for Histogram {
    fn default() -> Self {
        Self {
            counts: [0; BUCKETS],
            count: 0,
            sum_ns: 0,
            min_ns: u64::MAX,
            max_ns: 0,
        }
    }
}

impl core::fmt::Debug for Histogram {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Histogram")
            .field("summary", &self.summary())
            .finish()
    }
}

/// The bucket a value falls in.
fn bucket_of(v_ns: u64) -> usize {
    if v_ns < SUB {
        return v_ns as usize;
    }
    let e = 63 - v_ns.leading_zeros(); // >= SUB_BITS
    let m = (v_ns >> (e - SUB_BITS)) & (SUB - 1);
    (SUB + u64::from(e - SUB_BITS) * SUB + m) as usize
}

/// The largest value that falls in bucket `b`.
fn bucket_high(b: usize) -> u64 {
    let b = b as u64;
    if b < SUB {
        return b;
    }
    let e = (b - SUB) / SUB + u64::from(SUB_BITS);
    let m = (b - SUB) % SUB;
    let shift = e - u64::from(SUB_BITS);
    let low = (SUB + m) << shift;
    low.saturating_add((1u64 << shift) - 1)
}

impl Histogram {
    /// An empty histogram.
    pub fn new() -> Self {
        Self::default()
    }

    /// Record one value.
    pub fn record(&mut self, v_ns: u64) {
        if let Some(c) = self.counts.get_mut(bucket_of(v_ns)) {
            *c += 1;
        }
        self.count += 1;
        self.sum_ns += u128::from(v_ns);
        self.min_ns = self.min_ns.min(v_ns);
        self.max_ns = self.max_ns.max(v_ns);
    }

    /// Number of values recorded.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Largest value recorded (0 when empty).
    pub fn max_ns(&self) -> u64 {
        self.max_ns
    }

    /// Smallest value recorded (0 when empty).
    pub fn min_ns(&self) -> u64 {
        if self.count == 0 {
            0
        } else {
            self.min_ns
        }
    }

    /// Mean of the recorded values (0 when empty).
    pub fn mean_ns(&self) -> f64 {
        if self.count == 0 {
            0.0
        } else {
            self.sum_ns as f64 / self.count as f64
        }
    }

    /// The value at quantile `q` (0..=1): the upper edge of the bucket holding the
    /// `⌈q·count⌉`-th smallest value, capped by the exact maximum. 0 when empty.
    pub fn quantile_ns(&self, q: f64) -> u64 {
        if self.count == 0 {
            return 0;
        }
        let q = if q.is_finite() {
            q.clamp(0.0, 1.0)
        } else {
            1.0
        };
        let rank = ((q * self.count as f64).ceil() as u64).clamp(1, self.count);
        let mut seen = 0u64;
        for (b, &c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= rank {
                return bucket_high(b).min(self.max_ns).max(self.min_ns());
            }
        }
        self.max_ns
    }

    /// Add every value of `other` to this histogram.
    pub fn merge(&mut self, other: &Histogram) {
        for (a, b) in self.counts.iter_mut().zip(other.counts.iter()) {
            *a += b;
        }
        self.count += other.count;
        self.sum_ns += other.sum_ns;
        self.min_ns = self.min_ns.min(other.min_ns);
        self.max_ns = self.max_ns.max(other.max_ns);
    }

    /// Forget every value.
    pub fn clear(&mut self) {
        *self = Self::default();
    }

    /// The figures people read: count, mean, p50, p99, p99.9, max.
    pub fn summary(&self) -> HistogramSummary {
        HistogramSummary {
            count: self.count,
            mean_ns: self.mean_ns(),
            min_ns: self.min_ns(),
            p50_ns: self.quantile_ns(0.5),
            p99_ns: self.quantile_ns(0.99),
            p999_ns: self.quantile_ns(0.999),
            max_ns: self.max_ns,
        }
    }
}

/// The quantiles of a [`Histogram`], ns (quantiles within 6.25 % above the true value).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct HistogramSummary {
    /// Number of values.
    pub count: u64,
    /// Mean.
    pub mean_ns: f64,
    /// Smallest value.
    pub min_ns: u64,
    /// Median.
    pub p50_ns: u64,
    /// 99th percentile.
    pub p99_ns: u64,
    /// 99.9th percentile.
    pub p999_ns: u64,
    /// Largest value.
    pub max_ns: u64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_value_lands_in_a_bucket_whose_upper_edge_is_within_one_sixteenth() {
        for v in (0..20_000u64).chain([1 << 40, u64::MAX / 3, u64::MAX]) {
            let b = bucket_of(v);
            assert!(b < BUCKETS, "{v} -> {b}");
            let hi = bucket_high(b);
            assert!(hi >= v, "{v}: upper edge {hi} below the value");
            assert!(
                (hi - v) as f64 <= v as f64 / 16.0 + 1.0,
                "{v}: upper edge {hi} too far"
            );
            if b > 0 {
                assert!(
                    bucket_high(b - 1) < v,
                    "{v} should not fit in the previous bucket"
                );
            }
        }
    }

    #[test]
    fn quantiles_of_a_uniform_ramp_are_the_ramp_values() {
        let mut h = Histogram::new();
        for v in 1..=1000u64 {
            h.record(v * 1000);
        }
        let s = h.summary();
        assert_eq!(s.count, 1000);
        assert_eq!(s.max_ns, 1_000_000);
        assert_eq!(s.min_ns, 1000);
        for (q, exact) in [(0.5, 500_000.0), (0.99, 990_000.0), (0.999, 999_000.0)] {
            let got = h.quantile_ns(q) as f64;
            assert!(
                got >= exact && got <= exact * (1.0 + 1.0 / 16.0),
                "q{q}: {got}"
            );
        }
        assert!((s.mean_ns - 500_500.0).abs() < 1e-6);
    }

    #[test]
    fn empty_histogram_reports_zeros_not_garbage() {
        let s = Histogram::new().summary();
        assert_eq!((s.count, s.min_ns, s.p50_ns, s.max_ns), (0, 0, 0, 0));
    }

    #[test]
    fn merge_equals_recording_everything_in_one() {
        let (mut a, mut b, mut all) = (Histogram::new(), Histogram::new(), Histogram::new());
        for v in 0..500u64 {
            a.record(v * 37);
            all.record(v * 37);
            b.record(v * 1013);
            all.record(v * 1013);
        }
        a.merge(&b);
        assert_eq!(a.summary(), all.summary());
    }
}
