//! Link statistics, kept at both ends without allocating: counters, drops by reason, and a
//! fixed-bucket round-trip-time histogram.

use std::fmt;

/// Why a received datagram was dropped without being acted on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(usize)]
pub enum RejectReason {
    /// Shorter than header + tag (truncated).
    TooShort,
    /// Longer than the largest datagram.
    Oversize,
    /// Not our magic (random bytes, another protocol).
    BadMagic,
    /// Reserved header bytes not zero.
    Reserved,
    /// The payload length disagrees with the datagram length.
    BadLength,
    /// The tag does not verify: wrong key or altered bytes (unauthenticated).
    BadTag,
    /// Authenticated but another protocol version.
    BadVersion,
    /// Authenticated but an unknown message kind.
    UnknownKind,
    /// Authenticated but not for the current session (old session, or no session yet).
    WrongSession,
    /// From an address other than the session's peer.
    ForeignPeer,
    /// Older than the sequence window: a replay of old traffic.
    Stale,
    /// A handshake nonce seen before: a replayed Hello.
    ReplayedHello,
    /// Authenticated but the payload does not decode (or has trailing bytes).
    Malformed,
    /// A valid message that makes no sense here or now (a State sent to a server, a Welcome for
    /// another nonce, a command for a device the session does not carry).
    Unexpected,
}

impl RejectReason {
    /// Every reason, in index order.
    pub const ALL: [RejectReason; 14] = [
        RejectReason::TooShort,
        RejectReason::Oversize,
        RejectReason::BadMagic,
        RejectReason::Reserved,
        RejectReason::BadLength,
        RejectReason::BadTag,
        RejectReason::BadVersion,
        RejectReason::UnknownKind,
        RejectReason::WrongSession,
        RejectReason::ForeignPeer,
        RejectReason::Stale,
        RejectReason::ReplayedHello,
        RejectReason::Malformed,
        RejectReason::Unexpected,
    ];

    /// A short, stable, lower-case name.
    pub fn as_str(self) -> &'static str {
        match self {
            RejectReason::TooShort => "too-short",
            RejectReason::Oversize => "oversize",
            RejectReason::BadMagic => "bad-magic",
            RejectReason::Reserved => "reserved",
            RejectReason::BadLength => "bad-length",
            RejectReason::BadTag => "bad-tag",
            RejectReason::BadVersion => "bad-version",
            RejectReason::UnknownKind => "unknown-kind",
            RejectReason::WrongSession => "wrong-session",
            RejectReason::ForeignPeer => "foreign-peer",
            RejectReason::Stale => "stale",
            RejectReason::ReplayedHello => "replayed-hello",
            RejectReason::Malformed => "malformed",
            RejectReason::Unexpected => "unexpected",
        }
    }
}

/// Dropped datagrams by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Rejections([u64; RejectReason::ALL.len()]);

impl Rejections {
    /// Count one drop for `reason`.
    pub fn count(&mut self, reason: RejectReason) {
        if let Some(c) = self.0.get_mut(reason as usize) {
            *c += 1;
        }
    }
    /// Drops for `reason`.
    pub fn get(&self, reason: RejectReason) -> u64 {
        self.0.get(reason as usize).copied().unwrap_or(0)
    }
    /// All drops.
    pub fn total(&self) -> u64 {
        self.0.iter().sum()
    }
    /// `(reason, count)` for every reason with a non-zero count.
    pub fn nonzero(&self) -> impl Iterator<Item = (RejectReason, u64)> + '_ {
        RejectReason::ALL
            .iter()
            .map(|r| (*r, self.get(*r)))
            .filter(|(_, n)| *n > 0)
    }
}

/// Upper bounds of the RTT buckets, ns (1-2-5 series from 1 µs to 1 s); one more bucket holds
/// everything above the last bound.
pub const RTT_BOUNDS_NS: [u64; 19] = [
    1_000,
    2_000,
    5_000,
    10_000,
    20_000,
    50_000,
    100_000,
    200_000,
    500_000,
    1_000_000,
    2_000_000,
    5_000_000,
    10_000_000,
    20_000_000,
    50_000_000,
    100_000_000,
    200_000_000,
    500_000_000,
    1_000_000_000,
];

/// A fixed-bucket histogram of round-trip times.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RttHistogram {
    buckets: [u64; RTT_BOUNDS_NS.len() + 1],
    count: u64,
    sum_ns: u64,
    min_ns: u64,
    max_ns: u64,
}

impl Default for RttHistogram {
    fn default() -> Self {
        Self {
            buckets: [0; RTT_BOUNDS_NS.len() + 1],
            count: 0,
            sum_ns: 0,
            min_ns: u64::MAX,
            max_ns: 0,
        }
    }
}

impl RttHistogram {
    /// Record one round trip.
    pub fn record(&mut self, rtt_ns: u64) {
        let i = RTT_BOUNDS_NS
            .iter()
            .position(|b| rtt_ns <= *b)
            .unwrap_or(RTT_BOUNDS_NS.len());
        if let Some(c) = self.buckets.get_mut(i) {
            *c += 1;
        }
        self.count += 1;
        self.sum_ns = self.sum_ns.saturating_add(rtt_ns);
        self.min_ns = self.min_ns.min(rtt_ns);
        self.max_ns = self.max_ns.max(rtt_ns);
    }
    /// Round trips recorded.
    pub fn count(&self) -> u64 {
        self.count
    }
    /// Smallest, ns (`None` before the first).
    pub fn min_ns(&self) -> Option<u64> {
        (self.count > 0).then_some(self.min_ns)
    }
    /// Largest, ns (`None` before the first).
    pub fn max_ns(&self) -> Option<u64> {
        (self.count > 0).then_some(self.max_ns)
    }
    /// Mean, ns (`None` before the first).
    pub fn mean_ns(&self) -> Option<u64> {
        (self.count > 0).then(|| self.sum_ns / self.count)
    }
    /// Counts per bucket; bucket `i` holds RTTs up to `RTT_BOUNDS_NS[i]`, the last one the rest.
    pub fn buckets(&self) -> &[u64; RTT_BOUNDS_NS.len() + 1] {
        &self.buckets
    }
    /// The upper bound of the bucket holding quantile `q` (0..=1), ns: the true quantile is at
    /// most this (the maximum for the overflow bucket). `None` before the first round trip.
    pub fn quantile_upper_ns(&self, q: f64) -> Option<u64> {
        if self.count == 0 {
            return None;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.count as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (i, c) in self.buckets.iter().enumerate() {
            seen += c;
            if seen >= rank {
                return Some(
                    RTT_BOUNDS_NS
                        .get(i)
                        .copied()
                        .unwrap_or(self.max_ns)
                        .min(self.max_ns),
                );
            }
        }
        Some(self.max_ns)
    }
}

/// Counters of one end of a link.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkStats {
    /// Datagrams accepted and acted on.
    pub received: u64,
    /// Datagrams handed to the socket (after impairment; duplicates injected count twice).
    pub sent: u64,
    /// Sequence numbers never received (gaps), corrected when a late one arrives.
    pub lost: u64,
    /// Datagrams that arrived after a newer one (dropped: newest wins).
    pub late: u64,
    /// Datagrams received twice (dropped).
    pub duplicate: u64,
    /// Every other drop, by reason.
    pub rejected: Rejections,
    /// Socket send errors (the datagram was not sent).
    pub send_errors: u64,
    /// Socket receive errors other than "would block".
    pub recv_errors: u64,
    /// Round-trip times from echoed timestamps.
    pub rtt: RttHistogram,
}

impl LinkStats {
    /// Count a rejected datagram.
    pub fn reject(&mut self, reason: RejectReason) {
        self.rejected.count(reason);
    }
}

impl fmt::Display for LinkStats {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "received {} sent {} lost {} late {} duplicate {} rejected {}",
            self.received,
            self.sent,
            self.lost,
            self.late,
            self.duplicate,
            self.rejected.total()
        )?;
        for (r, n) in self.rejected.nonzero() {
            write!(f, " {}={n}", r.as_str())?;
        }
        if let (Some(p50), Some(p99), Some(max)) = (
            self.rtt.quantile_upper_ns(0.5),
            self.rtt.quantile_upper_ns(0.99),
            self.rtt.max_ns(),
        ) {
            write!(
                f,
                " rtt p50<={}us p99<={}us max={}us",
                p50 / 1000,
                p99 / 1000,
                max / 1000
            )?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rtt_quantiles_are_bucket_upper_bounds() {
        let mut h = RttHistogram::default();
        assert_eq!(h.quantile_upper_ns(0.5), None);
        for _ in 0..98 {
            h.record(3_000);
        }
        h.record(300_000);
        h.record(7_000_000_000);
        assert_eq!(h.quantile_upper_ns(0.5), Some(5_000));
        assert_eq!(h.quantile_upper_ns(0.99), Some(500_000));
        assert_eq!(h.quantile_upper_ns(1.0), Some(7_000_000_000));
        assert_eq!(h.min_ns(), Some(3_000));
        assert_eq!(h.count(), 100);
        assert_eq!(h.buckets().iter().sum::<u64>(), 100);
    }

    #[test]
    fn rejections_count_by_reason() {
        let mut r = Rejections::default();
        r.count(RejectReason::BadTag);
        r.count(RejectReason::BadTag);
        r.count(RejectReason::Unexpected);
        assert_eq!(r.get(RejectReason::BadTag), 2);
        assert_eq!(r.total(), 3);
        assert_eq!(r.nonzero().count(), 2);
    }
}
