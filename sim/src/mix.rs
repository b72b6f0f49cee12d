//! The "realistic mix" of takes: what a real operator hands over, drawn from a seed.
//!
//! Four to six one-cycle takes, each starting above a hole drawn uniformly, performed with the
//! operator's [`TimingHabits::realistic`] (segments timed independently ±40 %, insertions held
//! 0.25–1 s, uneven hovers and pauses, 2–5 mm wander); one to three of the takes other than the
//! reference (the last, a full take) clipped to 30–80 % of their duration; the rows' timestamps
//! carry jitter (the sample was taken at `t` but logged at `t + e`, `e` uniform in
//! `±jitter_s`).

use crate::operator::{Action, TakeSpec, TimingHabits};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// One drawn set of takes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MixPlan {
    /// The takes, in order.
    pub takes: Vec<TakeSpec>,
    /// Fraction of each take's duration kept (1 = full).
    pub kept_fraction: Vec<f64>,
    /// Index of the reference take (the last; always full).
    pub reference: usize,
    /// Timestamp jitter bound, s.
    pub jitter_s: f64,
    /// The operator's habits.
    pub habits: TimingHabits,
}

impl MixPlan {
    /// Draws a plan from `seed` (module docs).
    pub fn draw(seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x6d69_785f_706c_616e);
        let n = rng.random_range(4..=6usize);
        let takes: Vec<TakeSpec> = (0..n)
            .map(|_| TakeSpec {
                start_hole: rng.random_range(0..4usize),
                ..TakeSpec::default()
            })
            .collect();
        let reference = n - 1;
        let n_clipped = rng.random_range(1..=3usize).min(n - 1);
        let mut others: Vec<usize> = (0..reference).collect();
        let mut kept_fraction = vec![1.0; n];
        for _ in 0..n_clipped {
            let i = rng.random_range(0..others.len());
            let j = others.swap_remove(i);
            kept_fraction[j] = rng.random_range(0.3..0.8);
        }
        Self {
            takes,
            kept_fraction,
            reference,
            jitter_s: 0.0003,
            habits: TimingHabits::realistic(),
        }
    }

    /// The operator's script: hold still (teleoperation engages), then every take with a pause
    /// after it.
    pub fn script(&self) -> Vec<Action> {
        let mut s = vec![Action::Idle(3.0)];
        for t in &self.takes {
            s.push(Action::Take(*t));
            s.push(Action::Idle(1.0));
        }
        s
    }
}

/// Adds logging jitter to evenly taken timestamps: `t_i + e_i`, `e_i` uniform in `±jitter_s`,
/// seeded. Rows stay strictly increasing as long as `2 jitter_s` is below the spacing.
pub fn jitter_timestamps(t: &mut [f64], jitter_s: f64, seed: u64) {
    if jitter_s.is_nan() || jitter_s <= 0.0 {
        return;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x6a69_7474_6572);
    for v in t.iter_mut() {
        *v += rng.random_range(-jitter_s..jitter_s);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plans_have_four_to_six_takes_with_one_to_three_clipped_and_a_full_reference() {
        for seed in 0..50 {
            let p = MixPlan::draw(seed);
            assert!((4..=6).contains(&p.takes.len()));
            assert_eq!(p.reference, p.takes.len() - 1);
            assert_eq!(p.kept_fraction[p.reference], 1.0);
            let clipped = p.kept_fraction.iter().filter(|f| **f < 1.0).count();
            assert!((1..=3).contains(&clipped), "seed {seed}: {clipped}");
            assert!(p
                .kept_fraction
                .iter()
                .all(|f| *f == 1.0 || (0.3..0.8).contains(f)));
            assert_eq!(p, MixPlan::draw(seed));
        }
    }

    #[test]
    fn jitter_keeps_timestamps_increasing() {
        let mut t: Vec<f64> = (0..5000).map(|i| i as f64 * 0.001).collect();
        jitter_timestamps(&mut t, 0.0003, 7);
        assert!(t.windows(2).all(|w| w[1] > w[0]));
        assert!(t
            .iter()
            .enumerate()
            .all(|(i, v)| (v - i as f64 * 0.001).abs() <= 0.0003));
    }
}
