//! The receive window of sequence numbers: newest wins, everything else is classified.
//!
//! The window remembers the highest sequence number accepted and which of the 64 below it were
//! seen (the IPsec anti-replay window, RFC 4303 §3.4.3). A datagram is
//! - **newer** (`seq > highest`): acted on; the numbers skipped are counted as lost,
//! - **late** (inside the window, not seen yet): counted, not acted on (newest wins); it was
//!   counted lost when skipped, so the loss count is corrected,
//! - **duplicate** (inside the window, seen): counted, dropped,
//! - **stale** (older than the window, or 0): counted, dropped — a replay of old traffic.

/// Width of the window, sequence numbers.
pub const WINDOW: u64 = 64;

/// How a sequence number relates to what was received before.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeqVerdict {
    /// Newer than anything before; `gap` numbers were skipped.
    Newer {
        /// Sequence numbers skipped since the previous newest.
        gap: u64,
    },
    /// Older than the newest, inside the window, not seen before.
    Late,
    /// Seen before.
    Duplicate,
    /// Older than the window (or 0).
    Stale,
}

/// The receive window of one session.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SeqWindow {
    highest: u64,
    seen: u64,
}

impl SeqWindow {
    /// An empty window (a new session).
    pub const fn new() -> Self {
        Self {
            highest: 0,
            seen: 0,
        }
    }

    /// The highest sequence number accepted (0: none yet).
    pub fn highest(&self) -> u64 {
        self.highest
    }

    /// Classify `seq` and record it as seen.
    pub fn observe(&mut self, seq: u64) -> SeqVerdict {
        if seq == 0 {
            return SeqVerdict::Stale;
        }
        if seq > self.highest {
            let shift = seq - self.highest;
            let gap = if self.highest == 0 { 0 } else { shift - 1 };
            self.seen = if shift >= WINDOW {
                0
            } else {
                self.seen << shift
            };
            self.seen |= 1;
            self.highest = seq;
            return SeqVerdict::Newer { gap };
        }
        let back = self.highest - seq;
        if back >= WINDOW {
            return SeqVerdict::Stale;
        }
        let bit = 1u64 << back;
        if self.seen & bit != 0 {
            SeqVerdict::Duplicate
        } else {
            self.seen |= bit;
            SeqVerdict::Late
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn newest_wins_and_the_rest_is_classified() {
        let mut w = SeqWindow::new();
        assert_eq!(w.observe(5), SeqVerdict::Newer { gap: 0 });
        assert_eq!(w.observe(6), SeqVerdict::Newer { gap: 0 });
        assert_eq!(w.observe(9), SeqVerdict::Newer { gap: 2 });
        assert_eq!(w.observe(7), SeqVerdict::Late);
        assert_eq!(w.observe(7), SeqVerdict::Duplicate);
        assert_eq!(w.observe(9), SeqVerdict::Duplicate);
        assert_eq!(w.observe(0), SeqVerdict::Stale);
        assert_eq!(w.observe(200), SeqVerdict::Newer { gap: 190 });
        assert_eq!(w.observe(9), SeqVerdict::Stale);
        assert_eq!(w.observe(137), SeqVerdict::Late);
        assert_eq!(w.observe(136), SeqVerdict::Stale);
    }
}
