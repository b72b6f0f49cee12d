//! Operator takeover: the master moved or was pushed away from where autonomous execution
//! expects it.
//!
//! During autonomous execution the master has a *reference* position: with haptic guidance, the
//! master position that maps to the measured slave, `p_ref = Rᵀ (x_s − o) / s` (the guidance
//! spring pulls the hand there, so a deviation means the operator pushes against it); without
//! guidance, where the master was when execution started. The operator takes over when
//!
//! ```text
//! |p_m − p_ref| > d_takeover   for n consecutive ticks
//! ```
//!
//! The few ticks of persistence reject a single corrupt sample; the latency of a takeover is
//! therefore `n` ticks from the first tick past the threshold.

use reprise_hal::Vec3;

/// Debounced distance-threshold detector.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TakeoverDetector {
    threshold_m: f64,
    ticks_required: u32,
    count: u32,
}

impl TakeoverDetector {
    /// A detector firing after `ticks_required` (at least 1) consecutive ticks beyond
    /// `threshold_m`.
    pub fn new(threshold_m: f64, ticks_required: u32) -> Self {
        Self {
            threshold_m,
            ticks_required: ticks_required.max(1),
            count: 0,
        }
    }

    /// Forget the history (a new autonomous run).
    pub fn reset(&mut self) {
        self.count = 0;
    }

    /// Account for one tick; whether the operator has taken over. A non-finite position never
    /// counts as a takeover (the safety layer trips on it instead).
    pub fn observe(&mut self, master_m: &Vec3, reference_m: &Vec3) -> bool {
        let d = (master_m - reference_m).norm();
        if d.is_finite() && d > self.threshold_m {
            self.count = self.count.saturating_add(1);
        } else {
            self.count = 0;
        }
        self.count >= self.ticks_required
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_takeover_fires_after_the_required_consecutive_ticks_only() {
        let mut d = TakeoverDetector::new(0.01, 3);
        let r = Vec3::zeros();
        let far = Vec3::new(0.02, 0.0, 0.0);
        assert!(!d.observe(&far, &r));
        assert!(!d.observe(&Vec3::zeros(), &r)); // one stray sample resets
        assert!(!d.observe(&far, &r));
        assert!(!d.observe(&far, &r));
        assert!(d.observe(&far, &r));
        assert!(!d.observe(&Vec3::repeat(f64::NAN), &r));
    }
}
