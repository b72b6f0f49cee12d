//! Scoring a slave trajectory against the plate: which holes the peg entered, in what order, by
//! what margin, and how many distinct holes each cycle reached (the measure of the paper's
//! Table I; docs/method.md, "Evaluation").
//!
//! A sample `p` is **in** hole `k` when both
//!
//! ```text
//! ρ_k(p) ≤ tol        tol = R − r_peg + slack       (horizontal distance to the hole axis)
//! y_top − p_y ≥ d_ins                                (depth below the plate top)
//! ```
//!
//! Its **margin** is `min(tol − ρ_k, (y_top − p_y) − d_ins)`: positive inside, and the distance to
//! the nearer of the two boundaries. A hole's margin is the best margin over the trajectory, so a
//! hole was entered exactly when its margin is positive; a negative margin says how far the
//! trajectory stayed from entering it. An **entry** is a maximal run of consecutive samples in the
//! same hole.
//!
//! **Cycles**: entries are grouped greedily in time order; a group closes when the next entry's
//! hole is already in it. `holes_per_cycle` holds the size of each group: a reproduction that
//! visits 0, 1, 2, 3, 0, 1, 2, 3 scores [4, 4]; one that skips hole 2 scores [3, 3]; a trajectory
//! that never enters a hole scores an empty list (report 0).

use crate::world::WorldConfig;
use reprise_hal::Vec3;
use serde::{Deserialize, Serialize};

/// Thresholds of the score.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ScoreConfig {
    /// Extra horizontal tolerance beyond the clearance, m (default 0.5 mm: the penalty contact
    /// lets the peg sink into a wall by a fraction of a millimetre).
    pub slack_m: f64,
    /// Depth below the plate top the tip must pass, m (default 10 mm).
    pub insertion_threshold_m: f64,
}

impl Default for ScoreConfig {
    fn default() -> Self {
        Self {
            slack_m: 0.0005,
            insertion_threshold_m: 0.010,
        }
    }
}

/// One entry into a hole.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HoleEntry {
    /// The hole (0–3).
    pub hole: usize,
    /// Time of the first sample inside, s.
    pub enter_s: f64,
    /// Time of the last sample inside, s.
    pub exit_s: f64,
    /// Best margin during the entry, m.
    pub margin_m: f64,
    /// Deepest point below the plate top, m.
    pub max_depth_m: f64,
}

/// The score of one trajectory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Score {
    /// Entries in time order.
    pub entries: Vec<HoleEntry>,
    /// The holes in the order they were entered (one per entry).
    pub order: Vec<usize>,
    /// Best margin per hole over the whole trajectory, m (positive: entered).
    pub hole_margin_m: [f64; 4],
    /// Whether each hole was entered at all.
    pub entered: [bool; 4],
    /// Distinct holes reached in each cycle (module docs).
    pub holes_per_cycle: Vec<usize>,
    /// Distinct holes entered over the whole trajectory.
    pub distinct_holes: usize,
    /// Per hole, how far beyond the insertion threshold the deepest entry went, m (`-∞` if the
    /// hole was never entered).
    pub hole_depth_margin_m: [f64; 4],
    /// Smallest margin among the entered holes' best margins, m (`None` if none entered).
    pub smallest_entry_margin_m: Option<f64>,
    /// Consecutive entries that went on counter-clockwise (`next = prev + 1 mod 4`).
    pub ccw_steps: usize,
    /// Consecutive entries that did not.
    pub other_steps: usize,
}

/// Why a trajectory cannot be scored.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ScoreError {
    /// Times and positions differ in length.
    #[error("{times} times but {positions} positions")]
    Length {
        /// Number of times.
        times: usize,
        /// Number of positions.
        positions: usize,
    },
    /// A time or position is not finite, or time goes back.
    #[error("sample {index}: {reason}")]
    BadSample {
        /// Sample index.
        index: usize,
        /// What is wrong.
        reason: &'static str,
    },
}

/// The margin of `p` in hole `k` (module docs), m.
pub fn margin_m(world: &WorldConfig, cfg: &ScoreConfig, p: &Vec3, k: usize) -> f64 {
    let tol = world.clearance_m() + cfg.slack_m;
    let depth = world.plate_top_y_m() - p.y;
    (tol - world.horizontal_distance_m(p, k)).min(depth - cfg.insertion_threshold_m)
}

/// Score a trajectory of `times_s` (non-decreasing) and peg tip `positions_m` (slave frame).
pub fn score_trajectory(
    times_s: &[f64],
    positions_m: &[Vec3],
    world: &WorldConfig,
    cfg: &ScoreConfig,
) -> Result<Score, ScoreError> {
    if times_s.len() != positions_m.len() {
        return Err(ScoreError::Length {
            times: times_s.len(),
            positions: positions_m.len(),
        });
    }
    let mut hole_margin_m = [f64::NEG_INFINITY; 4];
    let mut entries: Vec<HoleEntry> = Vec::new();
    let mut current: Option<HoleEntry> = None;
    let mut last_t = f64::NEG_INFINITY;
    for (index, (&t, p)) in times_s.iter().zip(positions_m.iter()).enumerate() {
        if !t.is_finite() || !p.iter().all(|v| v.is_finite()) {
            return Err(ScoreError::BadSample {
                index,
                reason: "not finite",
            });
        }
        if t < last_t {
            return Err(ScoreError::BadSample {
                index,
                reason: "time goes back",
            });
        }
        last_t = t;
        let mut inside = None;
        for (k, best) in hole_margin_m.iter_mut().enumerate() {
            let m = margin_m(world, cfg, p, k);
            *best = best.max(m);
            if m > 0.0 {
                inside = Some((k, m));
            }
        }
        let depth = world.plate_top_y_m() - p.y;
        current = match (current, inside) {
            (Some(mut e), Some((k, m))) if e.hole == k => {
                e.exit_s = t;
                e.margin_m = e.margin_m.max(m);
                e.max_depth_m = e.max_depth_m.max(depth);
                Some(e)
            }
            (prev, now) => {
                if let Some(e) = prev {
                    entries.push(e);
                }
                now.map(|(hole, m)| HoleEntry {
                    hole,
                    enter_s: t,
                    exit_s: t,
                    margin_m: m,
                    max_depth_m: depth,
                })
            }
        };
    }
    if let Some(e) = current {
        entries.push(e);
    }
    let order: Vec<usize> = entries.iter().map(|e| e.hole).collect();
    let mut holes_per_cycle = Vec::new();
    let mut group = [false; 4];
    for &k in &order {
        if group.get(k).copied().unwrap_or(false) {
            holes_per_cycle.push(group.iter().filter(|b| **b).count());
            group = [false; 4];
        }
        if let Some(g) = group.get_mut(k) {
            *g = true;
        }
    }
    if group.iter().any(|b| *b) {
        holes_per_cycle.push(group.iter().filter(|b| **b).count());
    }
    let entered = hole_margin_m.map(|m| m > 0.0);
    let mut hole_depth_margin_m = [f64::NEG_INFINITY; 4];
    for e in &entries {
        if let Some(d) = hole_depth_margin_m.get_mut(e.hole) {
            *d = d.max(e.max_depth_m - cfg.insertion_threshold_m);
        }
    }
    let smallest_entry_margin_m = hole_margin_m
        .iter()
        .filter(|m| **m > 0.0)
        .copied()
        .reduce(f64::min);
    let ccw_steps = order
        .windows(2)
        .filter(|w| matches!(w, [a, b] if (a + 1) % 4 == *b))
        .count();
    Ok(Score {
        distinct_holes: entered.iter().filter(|e| **e).count(),
        other_steps: order.len().saturating_sub(1) - ccw_steps,
        entries,
        order,
        hole_margin_m,
        hole_depth_margin_m,
        entered,
        holes_per_cycle,
        smallest_entry_margin_m,
        ccw_steps,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cycle::nominal_cycle;

    #[test]
    fn the_nominal_cycle_twice_scores_four_holes_per_cycle_in_ccw_order() {
        let w = WorldConfig::default();
        let one = nominal_cycle(&w, 400);
        let p: Vec<Vec3> = one.iter().chain(one.iter()).map(|s| s.position_m).collect();
        let t: Vec<f64> = (0..p.len()).map(|i| i as f64 * 0.01).collect();
        let s = score_trajectory(&t, &p, &w, &ScoreConfig::default()).unwrap();
        assert_eq!(s.order, vec![0, 1, 2, 3, 0, 1, 2, 3]);
        assert_eq!(s.holes_per_cycle, vec![4, 4]);
        assert_eq!(s.ccw_steps, 7);
        // Nominal: on the axis (ρ = 0) and 18 mm deep: margin = min(1.5 mm, 8 mm) = 1.5 mm.
        let m = s.smallest_entry_margin_m.unwrap();
        assert!((m - 0.0015).abs() < 1e-12, "{m}");
        // 18 mm deep with the insertion threshold at 10 mm: 8 mm beyond it at every hole.
        for d in s.hole_depth_margin_m {
            assert!((d - 0.008).abs() < 1e-9, "{:?}", s.hole_depth_margin_m);
        }
        assert!(serde_json::to_string(&s).is_ok());
    }

    #[test]
    fn a_cycle_skipping_a_hole_scores_three_and_a_near_miss_has_a_negative_margin() {
        let w = WorldConfig::default();
        let deep = |k: usize, off: f64| w.hole_centre_m(k) + Vec3::new(off, -0.015, 0.0);
        let high = Vec3::new(0.0, 0.0, 0.0);
        let p = vec![
            deep(0, 0.0),
            high,
            deep(1, 0.0),
            high,
            deep(2, 0.0016),
            high,
            deep(3, 0.0),
            high,
            deep(0, 0.0),
        ];
        let t: Vec<f64> = (0..p.len()).map(|i| i as f64).collect();
        let s = score_trajectory(&t, &p, &w, &ScoreConfig::default()).unwrap();
        assert_eq!(s.order, vec![0, 1, 3, 0]);
        assert_eq!(s.holes_per_cycle, vec![3, 1]);
        assert!(!s.entered[2]);
        assert!((s.hole_margin_m[2] + 0.0001).abs() < 1e-12);
        // 15 mm deep: 5 mm beyond the 10 mm threshold; hole 2 was never entered.
        assert_eq!(s.hole_depth_margin_m[2], f64::NEG_INFINITY);
        for k in [0, 1, 3] {
            assert!(
                (s.hole_depth_margin_m[k] - 0.005).abs() < 1e-9,
                "{:?}",
                s.hole_depth_margin_m
            );
        }
        assert_eq!(s.ccw_steps, 2);
        assert_eq!(s.other_steps, 1);
    }

    #[test]
    fn bad_input_is_an_error_not_a_panic() {
        let w = WorldConfig::default();
        let c = ScoreConfig::default();
        assert!(matches!(
            score_trajectory(&[0.0], &[], &w, &c),
            Err(ScoreError::Length { .. })
        ));
        let p = [Vec3::zeros(), Vec3::zeros()];
        assert!(matches!(
            score_trajectory(&[1.0, 0.0], &p, &w, &c),
            Err(ScoreError::BadSample { index: 1, .. })
        ));
        let s = score_trajectory(&[], &[], &w, &c).unwrap();
        assert!(s.holes_per_cycle.is_empty());
    }
}
