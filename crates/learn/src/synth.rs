//! Synthetic four-hole peg-in-hole demonstrations with known phase, for tests, examples and
//! benchmarks (the simulator in `reprise-sim` is the realistic source; this is the closed form).
//!
//! The nominal cycle ([`nominal`]), phase `φ ∈ [0, 2π)`, frame as the devices report it
//! (`y` up): four holes at the corners of a 60 mm square in the `x–z` plane, visited
//! counter-clockwise seen from above. Each quarter of the cycle hovers above hole `q`, dips
//! 30 mm into it and rises (40 % of the quarter, C² bump `64v³(1−v)³`), then moves to hole
//! `q+1` along a C² quintic with a 5 mm lift. A take ([`Take`]) runs the cycle from a start
//! phase over a fraction of it with a smooth monotone time warp, plus smooth spatial wander and
//! a little white sensor noise.

use crate::demo::Demonstration;
use crate::error::Result;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::{FRAC_PI_2, PI, TAU};

/// Hover height above the plate, m (y).
pub const HOVER_Y_M: f64 = 0.0;
/// Depth of a dip, m.
pub const DIP_DEPTH_M: f64 = 0.03;
/// Half side of the square of holes, m.
pub const HALF_SIDE_M: f64 = 0.03;
/// Nominal period, s.
pub const NOMINAL_PERIOD_S: f64 = 10.0;

fn bump(v: f64) -> f64 {
    if (0.0..=1.0).contains(&v) {
        64.0 * v.powi(3) * (1.0 - v).powi(3)
    } else {
        0.0
    }
}

fn smoothstep5(v: f64) -> f64 {
    let v = v.clamp(0.0, 1.0);
    v * v * v * (10.0 - 15.0 * v + 6.0 * v * v)
}

/// Centre `(x, z)` of hole `q` (mod 4), m.
pub fn hole(q: usize) -> (f64, f64) {
    let a = PI / 4.0 + (q % 4) as f64 * FRAC_PI_2;
    (
        HALF_SIDE_M * 2f64.sqrt() * a.cos(),
        HALF_SIDE_M * 2f64.sqrt() * a.sin(),
    )
}

/// The nominal cycle at phase `phi` (any real; taken mod 2π): `[x, y, z]`, m.
pub fn nominal(phi: f64) -> [f64; 3] {
    let p = phi.rem_euclid(TAU);
    let q = ((p / FRAC_PI_2).floor() as usize).min(3);
    let u = p / FRAC_PI_2 - q as f64;
    let (hx, hz) = hole(q);
    if u < 0.5 {
        let y = HOVER_Y_M - DIP_DEPTH_M * bump((u - 0.05) / 0.4);
        [hx, y, hz]
    } else {
        let (nx, nz) = hole(q + 1);
        let v = (u - 0.5) / 0.5;
        let w = smoothstep5(v);
        [
            hx + (nx - hx) * w,
            HOVER_Y_M + 0.005 * bump(v),
            hz + (nz - hz) * w,
        ]
    }
}

/// One synthetic take: its parameters and the phase at any time.
#[derive(Debug, Clone, PartialEq)]
pub struct Take {
    /// Phase at the start, rad.
    pub start_phase: f64,
    /// Cycles covered (1.0 = a full cycle; 0.5 = clipped half way).
    pub span: f64,
    /// Duration, s.
    pub duration_s: f64,
    /// Warp coefficients `a_k` of `w(τ) = τ + Σ a_k sin(kπτ)/(kπ)`.
    pub warp: Vec<f64>,
    /// Wander per axis: `(amplitude m, frequency Hz, phase rad)` terms.
    pub wander: [Vec<(f64, f64, f64)>; 3],
    /// White sensor noise standard deviation, m.
    pub noise_m: f64,
    /// Duration factor of each segment the take passes through, from its start phase on
    /// ([`SEGMENT_BOUNDS`] per quarter; empty: every segment at the same pace). The phase is
    /// piecewise linear in the (warped) time with these relative durations.
    pub segment_factors: Vec<f64>,
}

/// Where the segments of a quarter begin, as fractions of the quarter: hover, descent, ascent,
/// hover, traverse. The nominal cycle is at rest or at its dip bottom at every boundary, so a
/// change of pace there keeps the motion continuous.
pub const SEGMENT_BOUNDS: [f64; 5] = [0.0, 0.05, 0.25, 0.45, 0.5];

/// Segment boundary `i` (counting from the start of quarter 0 over every cycle), rad.
fn segment_boundary(i: i64) -> f64 {
    let q = i.div_euclid(5);
    FRAC_PI_2 * (q as f64 + SEGMENT_BOUNDS[i.rem_euclid(5) as usize])
}

impl Take {
    /// The phase reached after the fraction `w ∈ [0, 1]` of the take's (warped) time: linear
    /// without segment factors, else piecewise linear with the segments' relative durations.
    fn phase_of_warped(&self, w: f64) -> f64 {
        let total = TAU * self.span;
        if self.segment_factors.is_empty() || total.is_nan() || total <= 0.0 {
            return self.start_phase + total * w;
        }
        let end = self.start_phase + total;
        // Pieces: (phase from, phase to, factor).
        // Factor k belongs to segment `quarter_first + k` (as drawn).
        let quarter_first = ((self.start_phase / FRAC_PI_2).floor() as i64) * 5;
        let mut i = quarter_first;
        while segment_boundary(i + 1) <= self.start_phase {
            i += 1;
        }
        let mut pieces = Vec::new();
        let mut from = self.start_phase;
        while from < end {
            let to = segment_boundary(i + 1).min(end);
            let k = (i - quarter_first).max(0) as usize;
            let f = self.segment_factors[k.min(self.segment_factors.len() - 1)];
            pieces.push((from, to, f.max(1e-3)));
            from = to;
            i += 1;
        }
        let cost: f64 = pieces.iter().map(|(a, b, f)| (b - a) * f).sum();
        let mut left = w.clamp(0.0, 1.0) * cost;
        for &(a, b, f) in &pieces {
            let c = (b - a) * f;
            if left <= c {
                return a + left / f;
            }
            left -= c;
        }
        end
    }

    /// Fraction of the take's duration at which it reaches phase `phi` (its start phase plus
    /// `[0, 2π·span]`), by bisection: the inverse of [`Take::phase_at`] in normalised time.
    pub fn time_fraction_of_phase(&self, phi: f64) -> f64 {
        let (mut lo, mut hi) = (0.0, 1.0);
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if self.phase_of_warped(self.warp_fn(mid)) < phi {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        0.5 * (lo + hi)
    }

    /// Monotone warp `w: [0,1] → [0,1]`.
    pub fn warp_fn(&self, tau: f64) -> f64 {
        let mut w = tau;
        for (k, a) in self.warp.iter().enumerate() {
            let kk = (k + 1) as f64 * PI;
            w += a * (kk * tau).sin() / kk;
        }
        w
    }

    /// Inverse of [`Take::warp_fn`] by bisection.
    pub fn warp_inv(&self, w: f64) -> f64 {
        let (mut lo, mut hi) = (0.0, 1.0);
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if self.warp_fn(mid) < w {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        0.5 * (lo + hi)
    }

    /// True (unwrapped) phase at time `t_s` from the take's start.
    pub fn phase_at(&self, t_s: f64) -> f64 {
        self.phase_of_warped(self.warp_fn((t_s / self.duration_s).clamp(0.0, 1.0)))
    }

    /// Position at `t_s` without the white noise.
    pub fn position_at(&self, t_s: f64) -> [f64; 3] {
        let mut p = nominal(self.phase_at(t_s));
        for (axis, terms) in self.wander.iter().enumerate() {
            for &(a, f, ph) in terms {
                p[axis] += a * (TAU * f * t_s + ph).sin();
            }
        }
        p
    }

    /// Samples the take at `rate_hz` (white noise from `rng`) as a demonstration `t,x,y,z`.
    pub fn sample(&self, name: &str, rate_hz: f64, rng: &mut impl Rng) -> Result<Demonstration> {
        let n = (self.duration_s * rate_hz).floor() as usize + 1;
        let mut t = Vec::with_capacity(n);
        let mut cols = vec![
            Vec::with_capacity(n),
            Vec::with_capacity(n),
            Vec::with_capacity(n),
        ];
        for i in 0..n {
            let ts = i as f64 / rate_hz;
            let p = self.position_at(ts);
            t.push(ts);
            for (c, v) in cols.iter_mut().zip(p) {
                // Uniform noise with the given standard deviation (√3 scaling).
                c.push(v + self.noise_m * 3f64.sqrt() * (2.0 * rng.random::<f64>() - 1.0));
            }
        }
        Demonstration::new(name, vec!["x".into(), "y".into(), "z".into()], t, cols)
    }
}

/// How to draw a set of takes.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthOptions {
    /// Number of takes (the first is the reference: full cycle from phase 0).
    pub takes: usize,
    /// Range of the span of clipped takes, cycles.
    pub clip_range: (f64, f64),
    /// Which of takes 1.. are clipped (cycled if shorter).
    pub clipped: Vec<bool>,
    /// Whether takes 1.. start above another hole (else at phase 0).
    pub shifted_starts: bool,
    /// Largest warp coefficient magnitude (sum over terms stays below 0.7: monotone).
    pub warp: f64,
    /// Speed range relative to the nominal period.
    pub speed_range: (f64, f64),
    /// Wander amplitude per term, m.
    pub wander_m: f64,
    /// White sensor noise, m.
    pub noise_m: f64,
    /// Segment durations drawn independently in `[1 − spread, 1 + spread]` × their nominal
    /// (0: none; [`Take::segment_factors`]).
    pub segment_spread: f64,
    /// Hover segments (at rest above a hole) drawn up to this many times their nominal length
    /// instead (1: like the others).
    pub hover_factor_max: f64,
}

impl Default for SynthOptions {
    fn default() -> Self {
        Self {
            takes: 4,
            clip_range: (0.4, 0.7),
            clipped: vec![true, false, true],
            shifted_starts: true,
            warp: 0.3,
            speed_range: (0.85, 1.2),
            wander_m: 0.0007,
            noise_m: 0.00005,
            segment_spread: 0.0,
            hover_factor_max: 1.0,
        }
    }
}

impl SynthOptions {
    /// `takes` full one-cycle takes of 15 s (the nominal 10-s cycle at 2/3 speed), the others
    /// starting above other holes: the data of the learning-speed figures (the `speed` example
    /// and the `learn` benchmark).
    pub fn full_takes_15s(takes: usize) -> Self {
        Self {
            takes,
            clipped: vec![false],
            speed_range: (10.0 / 15.0, 10.0 / 15.0),
            ..Self::default()
        }
    }

    /// A harder set: six takes, segments timed independently (±40 %), hovers up to 4× their
    /// nominal length, 2 mm wander, starts above other holes, three of five clipped.
    pub fn realistic() -> Self {
        Self {
            takes: 6,
            clip_range: (0.3, 0.8),
            clipped: vec![true, false, true, false, true],
            segment_spread: 0.4,
            hover_factor_max: 4.0,
            wander_m: 0.002,
            ..Self::default()
        }
    }
}

/// Draws takes with `seed`.
pub fn draw_takes(opts: &SynthOptions, seed: u64) -> Vec<Take> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..opts.takes.max(1))
        .map(|j| {
            let reference = j == 0;
            let clipped = !reference
                && !opts.clipped.is_empty()
                && opts.clipped[(j - 1) % opts.clipped.len()];
            let span = if clipped {
                opts.clip_range.0 + (opts.clip_range.1 - opts.clip_range.0) * rng.random::<f64>()
            } else {
                1.0
            };
            let start_phase = if reference || !opts.shifted_starts {
                0.0
            } else {
                // Above hole 1, 2 or 3, with a little offset.
                (1 + (j - 1) % 3) as f64 * FRAC_PI_2 + 0.05 * (2.0 * rng.random::<f64>() - 1.0)
            };
            let speed = opts.speed_range.0
                + (opts.speed_range.1 - opts.speed_range.0) * rng.random::<f64>();
            let scale = if reference { 0.5 } else { 1.0 };
            let warp = (0..3)
                .map(|_| scale * opts.warp * (2.0 * rng.random::<f64>() - 1.0) * 0.7 / 1.0)
                .collect::<Vec<_>>();
            let warp = {
                let s: f64 = warp.iter().map(|a: &f64| a.abs()).sum();
                if s > 0.7 {
                    warp.iter().map(|a| a * 0.7 / s).collect()
                } else {
                    warp
                }
            };
            let mut wander: [Vec<(f64, f64, f64)>; 3] = Default::default();
            for w in &mut wander {
                for _ in 0..2 {
                    w.push((
                        opts.wander_m * (0.5 + rng.random::<f64>()),
                        0.05 + 0.3 * rng.random::<f64>(),
                        TAU * rng.random::<f64>(),
                    ));
                }
            }
            let segment_factors: Vec<f64> =
                if opts.segment_spread > 0.0 || opts.hover_factor_max > 1.0 {
                    // Five segments per quarter, at most 5 cycles' worth from the start.
                    let first = (start_phase / FRAC_PI_2).floor() as i64 * 5;
                    (0..25)
                        .map(|k| {
                            let seg = (first + k).rem_euclid(5);
                            if (seg == 0 || seg == 3) && opts.hover_factor_max > 1.0 {
                                1.0 + (opts.hover_factor_max - 1.0) * rng.random::<f64>()
                            } else {
                                1.0 + opts.segment_spread * (2.0 * rng.random::<f64>() - 1.0)
                            }
                        })
                        .collect()
                } else {
                    Vec::new()
                };
            Take {
                start_phase,
                span,
                duration_s: NOMINAL_PERIOD_S * span / speed,
                warp,
                wander,
                noise_m: opts.noise_m,
                segment_factors,
            }
        })
        .collect()
}

/// A correction-like take (drawn with `seed`): from just past hole 1 through hole 3 (three
/// quarters of a cycle) in 8 s, with its wander scaled to about `wander_m` per term (a hand
/// guiding a peg into holes wanders less than one demonstrating freely).
pub fn correction_take(seed: u64, wander_m: f64) -> Take {
    let opts = SynthOptions {
        takes: 2,
        ..SynthOptions::default()
    };
    let mut take = draw_takes(&opts, seed)
        .pop()
        .unwrap_or_else(|| draw_takes(&SynthOptions::default(), seed).remove(0));
    take.start_phase = FRAC_PI_2 + 0.02;
    take.span = 0.75;
    take.duration_s = 8.0;
    let scale = wander_m / opts.wander_m;
    for terms in &mut take.wander {
        for t in terms.iter_mut() {
            t.0 *= scale;
        }
    }
    take
}

/// Samples every take at `rate_hz` (names `take1`, `take2`, ...).
pub fn sample_takes(takes: &[Take], rate_hz: f64, seed: u64) -> Result<Vec<Demonstration>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x9e37_79b9_7f4a_7c15);
    takes
        .iter()
        .enumerate()
        .map(|(j, t)| t.sample(&format!("take{}", j + 1), rate_hz, &mut rng))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_nominal_cycle_is_closed_and_dips_into_every_hole() {
        let a = nominal(0.0);
        let b = nominal(TAU - 1e-9);
        for i in 0..3 {
            assert!((a[i] - b[i]).abs() < 1e-6);
        }
        for q in 0..4 {
            let p = nominal(q as f64 * FRAC_PI_2 + 0.25 * FRAC_PI_2);
            assert!(
                (p[1] - (HOVER_Y_M - DIP_DEPTH_M)).abs() < 1e-9,
                "bottom of dip {q}"
            );
            let (hx, hz) = hole(q);
            assert!((p[0] - hx).abs() < 1e-12 && (p[2] - hz).abs() < 1e-12);
        }
    }

    /// A learn report whose progress is the ground truth mapped to the reference's phase
    /// (plus `offset` cycles on the non-reference takes).
    fn truth_report(
        takes: &[Take],
        demos: &[Demonstration],
        offset: f64,
    ) -> crate::learn::LearnReport {
        let r = &takes[0];
        let takes_rep = takes
            .iter()
            .zip(demos)
            .enumerate()
            .map(|(j, (t, d))| {
                let progress = d
                    .t_s
                    .iter()
                    .map(|&ts| {
                        let phi = t.phase_at(ts);
                        let k = (phi / TAU).floor();
                        k + r.time_fraction_of_phase(phi - k * TAU)
                            + if j == 0 { 0.0 } else { offset }
                    })
                    .collect();
                crate::learn::TakeReport {
                    name: d.name.clone(),
                    t_s: d.t_s.clone(),
                    progress: vec![progress],
                    spans: Vec::new(),
                }
            })
            .collect();
        crate::learn::LearnReport {
            iterations: Vec::new(),
            bic: Vec::new(),
            components: Vec::new(),
            converged: Vec::new(),
            takes: takes_rep,
        }
    }

    #[test]
    fn a_full_take_has_four_dips_at_the_holes_and_the_landmark_error_of_the_truth_is_zero() {
        let opts = SynthOptions::realistic();
        let takes = draw_takes(&opts, 4);
        let demos = sample_takes(&takes, 200.0, 4).unwrap();
        let ds = dips(&demos[0], 1, 0.3 * DIP_DEPTH_M);
        assert_eq!(ds.len(), 4, "{ds:?}");
        for (q, d) in ds.iter().enumerate() {
            let (hx, hz) = hole(q);
            assert!((d.across[0] - hx).abs() < 0.006 && (d.across[1] - hz).abs() < 0.006);
            assert!(
                (d.bottom + DIP_DEPTH_M).abs() < 0.006,
                "bottom {}",
                d.bottom
            );
            assert!(d.up_s > d.down_s);
        }
        let e = landmark_phase_error(
            &demos,
            &truth_report(&takes, &demos, 0.0),
            0,
            1,
            0.009,
            0.015,
        )
        .unwrap();
        assert!(e.dips >= 8, "{e:?}");
        assert!(e.bottom_rms_rad < 0.01, "{e:?}");
        // A constant lag of 1 % of a cycle shows as 2π/100 at every dip.
        let e = landmark_phase_error(
            &demos,
            &truth_report(&takes, &demos, 0.01),
            0,
            1,
            0.009,
            0.015,
        )
        .unwrap();
        assert!((e.bottom_rms_rad - 0.01 * TAU).abs() < 0.01, "{e:?}");
    }

    #[test]
    fn segment_factors_time_the_segments_independently() {
        let mut opts = SynthOptions::realistic();
        opts.clipped = vec![false];
        let take = &draw_takes(&opts, 1)[0];
        assert!(!take.segment_factors.is_empty());
        // Phase is monotone, covers the span, and inverts.
        let mut prev = -1.0;
        for i in 0..=2000 {
            let p = take.phase_at(take.duration_s * i as f64 / 2000.0);
            assert!(p >= prev);
            prev = p;
        }
        assert!((prev - (take.start_phase + TAU * take.span)).abs() < 1e-9);
        let phi = take.start_phase + 1.3;
        let f = take.time_fraction_of_phase(phi);
        assert!((take.phase_at(f * take.duration_s) - phi).abs() < 1e-6);
    }

    #[test]
    fn warps_are_monotone_and_invertible() {
        for t in draw_takes(&SynthOptions::default(), 3) {
            let mut prev = -1.0;
            for i in 0..=1000 {
                let w = t.warp_fn(i as f64 / 1000.0);
                assert!(w > prev);
                prev = w;
            }
            assert!((t.warp_inv(t.warp_fn(0.37)) - 0.37).abs() < 1e-9);
        }
    }
}

/// Recovery figures of a learned skill against the ground truth of its synthetic takes.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Recovery {
    /// RMS phase error of each non-reference take (over every model group), rad.
    pub phase_rms_per_take_rad: Vec<f64>,
    /// RMS phase error over every non-reference sample, rad.
    pub phase_rms_rad: f64,
    /// Largest absolute phase error of any sample, rad.
    pub phase_max_rad: f64,
    /// RMS 3-D distance of one reproduced cycle (from the reference start) to the nominal cycle
    /// at the same phase, m.
    pub reproduction_rms_m: f64,
}

/// Visits the phase error of every sample of every non-reference take of a learn report:
/// `e = wrap(2π u − ψ)`, where `u` is the estimated progress of the sample (take `j`, model group
/// `g`, time `t` s from the take's start) and `ψ = truth(j, g, t)` the phase the method should
/// have found (the reference's phase of the take's true state at `t`). `visit(j, e)` receives
/// each error in order: takes, then groups, then samples. A `None` from `truth` stops the visit
/// and is returned. This is the one phase-recovery measure: [`evaluate`] (synthetic takes) and
/// the cell's experiment (simulated takes) differ only in where the truth comes from.
pub fn visit_phase_errors(
    report: &crate::learn::LearnReport,
    reference: usize,
    mut truth: impl FnMut(usize, usize, f64) -> Option<f64>,
    mut visit: impl FnMut(usize, f64),
) -> Option<()> {
    for (j, tr) in report.takes.iter().enumerate() {
        if j == reference {
            continue;
        }
        for (g, prog) in tr.progress.iter().enumerate() {
            for (&t, &u) in tr.t_s.iter().zip(prog) {
                let psi = truth(j, g, t)?;
                visit(j, crate::circular::wrap_pi(TAU * u - psi));
            }
        }
    }
    Some(())
}

/// Compares estimated phases and one reproduced cycle with the ground truth. The phase the
/// method can recover is the reference's: a true phase `φ` corresponds to
/// `ψ(φ) = 2π w_ref⁻¹(φ/2π)` (the reference's phase is linear in its time).
pub fn evaluate(
    takes: &[Take],
    skill: &crate::skill::Skill,
    report: &crate::learn::LearnReport,
) -> Result<Recovery> {
    let r = skill.provenance.reference;
    let refr = takes.get(r).or(takes.last()).ok_or_else(|| {
        crate::error::LearnError::Inconsistent("no synthetic takes to evaluate against".into())
    })?;
    let psi = |phi: f64| TAU * refr.time_fraction_of_phase(phi.rem_euclid(TAU));
    // Per take: sum of squares and count, in the order the samples are visited.
    let mut acc: Vec<(f64, usize)> = vec![(0.0, 0); report.takes.len()];
    let mut max = 0.0f64;
    visit_phase_errors(
        report,
        r,
        |j, _, t| takes.get(j).map(|take| psi(take.phase_at(t))),
        |j, e| {
            if let Some(a) = acc.get_mut(j) {
                a.0 += e * e;
                a.1 += 1;
            }
            max = max.max(e.abs());
        },
    )
    .ok_or_else(|| {
        crate::error::LearnError::Inconsistent(format!(
            "a learn report of {} takes evaluated against {} synthetic takes",
            report.takes.len(),
            takes.len()
        ))
    })?;
    let mut per_take = Vec::new();
    let (mut sum, mut count) = (0.0, 0usize);
    for (j, &(s, c)) in acc.iter().enumerate() {
        if j == r || j >= takes.len() {
            continue;
        }
        per_take.push((s / c.max(1) as f64).sqrt());
        sum += s;
        count += c;
    }
    let traj = skill.rollout(None, crate::skill::RolloutLength::Cycles(1.0), 100.0)?;
    let mut se = 0.0;
    for (x, &s) in traj.x.iter().zip(&traj.phase) {
        let phi = refr.phase_of_warped(refr.warp_fn(s / TAU));
        let n = nominal(phi);
        se += (0..3).map(|i| (x[i] - n[i]).powi(2)).sum::<f64>();
    }
    Ok(Recovery {
        phase_rms_per_take_rad: per_take,
        phase_rms_rad: (sum / count.max(1) as f64).sqrt(),
        phase_max_rad: max,
        reproduction_rms_m: (se / traj.x.len().max(1) as f64).sqrt(),
    })
}

/// One dip of a take into a hole: where the tip passed half depth going down and coming up.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Dip {
    /// Time of the downward half-depth crossing, s from the take's first row.
    pub down_s: f64,
    /// Time of the upward half-depth crossing, s from the take's first row.
    pub up_s: f64,
    /// Mean position of the other axes between the two crossings (which hole), in the take's
    /// units.
    pub across: Vec<f64>,
    /// Lowest value of the vertical axis in the dip.
    pub bottom: f64,
}

/// The complete dips of a take along the axis `up` (higher values are up): maximal runs of rows
/// below the half level between the take's typical height (its median) and its lowest point,
/// that begin and end inside the take, crossing times linearly interpolated. A take less than
/// `min_depth` deep has none.
pub fn dips(demo: &Demonstration, up: usize, min_depth: f64) -> Vec<Dip> {
    let (Some(y), t) = (demo.columns.get(up), &demo.t_s) else {
        return Vec::new();
    };
    let n = y.len().min(t.len());
    if n < 3 {
        return Vec::new();
    }
    let mut sorted: Vec<f64> = y[..n].to_vec();
    sorted.sort_by(f64::total_cmp);
    let top = sorted[n / 2];
    let bottom = sorted[0];
    if (top - bottom).is_nan() || top - bottom < min_depth {
        return Vec::new();
    }
    let half = 0.5 * (top + bottom);
    let t0 = t[0];
    let cross = |i: usize| {
        // Between rows i-1 and i.
        let (a, b) = (y[i - 1], y[i]);
        let w = if b != a { (half - a) / (b - a) } else { 0.5 };
        t[i - 1] + w.clamp(0.0, 1.0) * (t[i] - t[i - 1]) - t0
    };
    let mut out = Vec::new();
    let mut i = 1;
    while i < n {
        if y[i] < half && y[i - 1] >= half {
            let start = i;
            let mut j = i;
            while j < n && y[j] < half {
                j += 1;
            }
            if j < n {
                let across = (0..demo.columns.len())
                    .filter(|&c| c != up)
                    .map(|c| demo.columns[c][start..j].iter().sum::<f64>() / (j - start) as f64)
                    .collect();
                out.push(Dip {
                    down_s: cross(start),
                    up_s: cross(j),
                    across,
                    bottom: y[start..j].iter().copied().fold(f64::INFINITY, f64::min),
                });
            }
            i = j + 1;
        } else {
            i += 1;
        }
    }
    out
}

/// How well the estimated phases of a learn report line up the takes' dips with the
/// reference's.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LandmarkError {
    /// RMS over the matched dips of the non-reference takes of the phase error of the dip's
    /// bottom, rad.
    pub bottom_rms_rad: f64,
    /// Largest absolute bottom error, rad.
    pub bottom_max_rad: f64,
    /// RMS of the errors at the half-depth crossings themselves (both edges), rad.
    pub edge_rms_rad: f64,
    /// Dips compared.
    pub dips: usize,
}

/// The landmark metric of a rhythmic learn report: every complete dip of every non-reference
/// take ([`dips`]) is matched to the reference's dip nearest across (the same hole, at most
/// `match_radius` away); a dip's bottom is placed, in estimated phase, midway between the phases
/// of its two half-depth crossings (so it does not depend on how long the tip stayed down), and
/// its error is the wrapped difference to the reference dip's bottom phase. Every model group's
/// estimate counts. `None` when no dip could be compared.
pub fn landmark_phase_error(
    demos: &[Demonstration],
    report: &crate::learn::LearnReport,
    reference: usize,
    up: usize,
    min_depth: f64,
    match_radius: f64,
) -> Option<LandmarkError> {
    use crate::circular::wrap_pi;
    let phase = |take: &crate::learn::TakeReport, g: usize, t: f64| -> Option<f64> {
        let p = take.progress.get(g)?;
        Some(TAU * crate::preprocess::interp(&take.t_s, p, t, &mut 0))
    };
    let bottom = |take: &crate::learn::TakeReport, g: usize, d: &Dip| -> Option<(f64, f64, f64)> {
        let a = phase(take, g, d.down_s)?;
        let b = phase(take, g, d.up_s)?;
        Some((a + 0.5 * wrap_pi(b - a), a, b))
    };
    let rrep = report.takes.get(reference)?;
    let rdips = dips(demos.get(reference)?, up, min_depth);
    let (mut s2, mut e2, mut max, mut n) = (0.0, 0.0, 0.0f64, 0usize);
    for (j, (demo, rep)) in demos.iter().zip(&report.takes).enumerate() {
        if j == reference {
            continue;
        }
        for d in dips(demo, up, min_depth) {
            let nearest = rdips
                .iter()
                .map(|r| {
                    let dist2: f64 = r
                        .across
                        .iter()
                        .zip(&d.across)
                        .map(|(a, b)| (a - b).powi(2))
                        .sum();
                    (dist2, r)
                })
                .min_by(|a, b| a.0.total_cmp(&b.0));
            let Some((dist2, rd)) = nearest else { continue };
            if dist2.sqrt() > match_radius {
                continue;
            }
            for g in 0..rep.progress.len() {
                let gr = g.min(rrep.progress.len().saturating_sub(1));
                let (Some((bt, at, ut)), Some((br, ar, ur))) =
                    (bottom(rep, g, &d), bottom(rrep, gr, rd))
                else {
                    continue;
                };
                let e = wrap_pi(bt - br);
                s2 += e * e;
                e2 += 0.5 * (wrap_pi(at - ar).powi(2) + wrap_pi(ut - ur).powi(2));
                max = max.max(e.abs());
                n += 1;
            }
        }
    }
    (n > 0).then(|| LandmarkError {
        bottom_rms_rad: (s2 / n as f64).sqrt(),
        bottom_max_rad: max,
        edge_rms_rad: (e2 / n as f64).sqrt(),
        dips: n,
    })
}

/// How closely a reproduced cycle follows the takes it was learned from.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Fidelity {
    /// RMS distance of the reproduced cycle to the phase-aligned median of the takes, in the
    /// takes' units.
    pub rms: f64,
    /// Per dip of the reproduced cycle: its depth error against the median bottom of the takes'
    /// dips at the same hole (positive: deeper than the takes).
    pub dip_errors: Vec<f64>,
}

impl Fidelity {
    /// The largest dip error in magnitude (0 without dips).
    pub fn worst_dip(&self) -> f64 {
        self.dip_errors.iter().fold(0.0f64, |m, e| m.max(e.abs()))
    }
}

fn median(v: &mut [f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    })
}

/// Reproduction fidelity of a rhythmic skill (definition in docs/method.md):
/// the skill is rolled out for `1 + cycles` cycles from the reference's start at `rate_hz`, the
/// first cycle (the start transient) is dropped, and the rest is compared
/// - sample by sample with the **phase-aligned median of the takes**: every row of every take
///   put at its estimated phase (the learn report) and binned into `bins` equal phase bins; in
///   each bin, each take present stands for the mean of its rows there, and the bin's value is
///   the per-axis median over those takes (one vote per take, so a take that dwells in a bin
///   does not outvote one that passes through it); the rollout sample's distance to its bin's
///   median;
/// - dip by dip ([`dips`] along axis `up`, deeper than `min_depth`): each reproduced dip's lowest
///   point against the median of the lowest points of the takes' dips at the same hole (nearest
///   across within `match_radius`).
#[allow(clippy::too_many_arguments)]
pub fn reproduction_fidelity(
    demos: &[Demonstration],
    report: &crate::learn::LearnReport,
    skill: &crate::skill::Skill,
    cycles: f64,
    rate_hz: f64,
    bins: usize,
    up: usize,
    min_depth: f64,
    match_radius: f64,
) -> Result<Fidelity> {
    use crate::error::LearnError;
    let dof = skill.dof_names.len();
    let bins = bins.max(8);
    let bin_of = |u: f64| ((u.rem_euclid(1.0) * bins as f64) as usize).min(bins - 1);
    // Per bin and DOF, the takes' means there.
    let mut binned: Vec<Vec<Vec<f64>>> = vec![vec![Vec::new(); dof]; bins];
    let mut sums = vec![(0.0, 0usize); bins * dof];
    for (demo, rep) in demos.iter().zip(&report.takes) {
        let Some(prog) = rep.progress.first() else {
            continue;
        };
        sums.fill((0.0, 0));
        let t0 = demo.t_s.first().copied().unwrap_or(0.0);
        let mut hint = 0;
        for (i, &t) in demo.t_s.iter().enumerate() {
            if t - t0 > rep.t_s.last().copied().unwrap_or(0.0) + 1e-9 {
                break;
            }
            let u = crate::preprocess::interp(&rep.t_s, prog, t - t0, &mut hint);
            let b = bin_of(u);
            for (d, col) in demo.columns.iter().enumerate().take(dof) {
                let (sum, n) = &mut sums[b * dof + d];
                *sum += col[i];
                *n += 1;
            }
        }
        for (k, &(sum, n)) in sums.iter().enumerate() {
            if n > 0 {
                binned[k / dof][k % dof].push(sum / n as f64);
            }
        }
    }
    let med: Vec<Option<Vec<f64>>> = binned
        .iter_mut()
        .map(|b| b.iter_mut().map(|v| median(v)).collect())
        .collect();
    let traj = skill.rollout(
        None,
        crate::skill::RolloutLength::Cycles(1.0 + cycles),
        rate_hz,
    )?;
    let skip = traj.t_s.partition_point(|t| *t < skill.reference_period_s);
    let (mut se, mut n) = (0.0, 0usize);
    for (x, &s) in traj.x.iter().zip(&traj.phase).skip(skip) {
        if let Some(m) = &med[bin_of(s / TAU)] {
            se += x.iter().zip(m).map(|(a, b)| (a - b).powi(2)).sum::<f64>();
            n += 1;
        }
    }
    if n == 0 {
        return Err(LearnError::Numerical(
            "no reproduced sample had a median to compare with".into(),
        ));
    }
    let rolled = Demonstration::new(
        "rollout",
        skill.dof_names.clone(),
        traj.t_s[skip..].to_vec(),
        (0..dof)
            .map(|d| traj.x[skip..].iter().map(|x| x[d]).collect())
            .collect(),
    )?;
    let take_dips: Vec<Dip> = demos.iter().flat_map(|d| dips(d, up, min_depth)).collect();
    let dip_errors = dips(&rolled, up, min_depth)
        .iter()
        .filter_map(|rd| {
            let mut bottoms: Vec<f64> = take_dips
                .iter()
                .filter(|td| {
                    td.across
                        .iter()
                        .zip(&rd.across)
                        .map(|(a, b)| (a - b).powi(2))
                        .sum::<f64>()
                        .sqrt()
                        <= match_radius
                })
                .map(|td| td.bottom)
                .collect();
            median(&mut bottoms).map(|m| m - rd.bottom)
        })
        .collect();
    Ok(Fidelity {
        rms: (se / n as f64).sqrt(),
        dip_errors,
    })
}

/// [`reproduction_fidelity`] of `learned` with the rollout every evaluation here uses: two
/// cycles after the start transient at 100 Hz, 400 phase bins; dips along axis `up` deeper
/// than `min_depth`, matched within `match_radius`.
pub fn cycle_fidelity(
    demos: &[Demonstration],
    learned: &crate::learn::Learned,
    up: usize,
    min_depth: f64,
    match_radius: f64,
) -> Result<Fidelity> {
    reproduction_fidelity(
        demos,
        &learned.report,
        &learned.skill,
        2.0,
        100.0,
        400,
        up,
        min_depth,
        match_radius,
    )
}

/// [`landmark_phase_error`] and [`cycle_fidelity`] with the settings for the synthetic cycle:
/// `y` up, dips deeper than 30 % of [`DIP_DEPTH_M`], holes matched within 15 mm. The reference
/// is take 0.
pub fn landmarks_and_fidelity(
    demos: &[Demonstration],
    learned: &crate::learn::Learned,
) -> Result<(Option<LandmarkError>, Fidelity)> {
    let (up, depth, radius) = (1, 0.3 * DIP_DEPTH_M, 0.015);
    let lm = landmark_phase_error(demos, &learned.report, 0, up, depth, radius);
    let f = cycle_fidelity(demos, learned, up, depth, radius)?;
    Ok((lm, f))
}
