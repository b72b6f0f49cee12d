//! Watchdog: a device or link silent past its deadline.
//!
//! The loop marks every tick whose read failed (`slave_fresh` / `master_fresh` false). The
//! watchdog remembers when the current silence began and expires once it has lasted longer than
//! the deadline: `t − t_silent_since > deadline`. One fresh sample re-arms it.

/// Silence tracker for one device.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Watchdog {
    silent_since_s: Option<f64>,
}

impl Watchdog {
    /// Account for one tick at loop time `t_s`; returns whether the silence has lasted longer
    /// than `deadline_s`.
    pub fn observe(&mut self, fresh: bool, t_s: f64, deadline_s: f64) -> bool {
        if fresh {
            self.silent_since_s = None;
            return false;
        }
        let since = *self.silent_since_s.get_or_insert(t_s);
        t_s - since > deadline_s
    }

    /// How long the device has been silent at `t_s`, s (0 when it is not).
    pub fn silent_for_s(&self, t_s: f64) -> f64 {
        self.silent_since_s.map_or(0.0, |s| (t_s - s).max(0.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_watchdog_expires_only_after_the_deadline_and_rearms_on_a_fresh_sample() {
        let mut w = Watchdog::default();
        let dt = 1e-3;
        let mut expired_at = None;
        for k in 0..50 {
            let t = k as f64 * dt;
            if w.observe(false, t, 0.020) && expired_at.is_none() {
                expired_at = Some(k);
            }
        }
        // Silent from tick 0: 21 ms later is the first tick past a 20 ms deadline.
        assert_eq!(expired_at, Some(21));
        assert!(!w.observe(true, 0.05, 0.020));
        assert_eq!(w.silent_for_s(0.06), 0.0);
    }
}
