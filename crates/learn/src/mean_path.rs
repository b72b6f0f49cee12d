//! The phase-indexed mean path of aligned takes, and the forcing term that reproduces it.
//!
//! Once phase-EM has placed every sample of every take at a phase of the reference, each take
//! is a path `x_j(u)` over the reference's progress `u` (cycles). The cycle the skill should
//! repeat is their (weighted) mean `x̄(u)`, performed at the reference's tempo: `du/dt = τ`. Its
//! forcing term `F(u)`, computed from `x̄`, `x̄' τ` and `x̄'' τ²`, is the one whose DMP rollout is
//! `x̄` itself. Computing each take's forcing term from its own derivatives instead mixes
//! tempos: a segment performed `k×` faster has `ẍ` about `k²` larger, so averaging the takes'
//! forcing terms at one phase over- or undershoots the dips (docs/method.md, "Mean-path forcing
//! terms").
//!
//! `x̄` is a local-polynomial (quadratic by default, or linear) kernel regression of the
//! samples' positions on their progress (a Gaussian kernel, circular for rhythmic skills),
//! evaluated on an even grid; its derivatives are cubic Savitzky–Golay derivatives along that
//! grid.

use crate::error::{LearnError, Result};
use crate::preprocess::SavitzkyGolay;

/// Grid points per cycle (rhythmic) or over the movement (discrete).
const GRID: usize = 2048;

/// The mean path on its grid.
#[derive(Debug, Clone)]
pub(crate) struct MeanPath {
    periodic: bool,
    dof: usize,
    /// Grid spacing in progress units.
    du: f64,
    /// Row-major `GRID × dof`: `x̄`, `dx̄/du`, `d²x̄/du²`.
    value: Vec<f64>,
    d1: Vec<f64>,
    d2: Vec<f64>,
}

/// One take's samples: progress (cycles, unwrapped for rhythmic) and positions (row-major,
/// `dof` values per sample), and the take's weight.
pub(crate) struct TakeSamples<'a> {
    pub u: &'a [f64],
    pub x: &'a [f64],
    pub w: f64,
}

/// How [`MeanPath::fit`] regresses each take and averages the takes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct PathFit {
    /// Standard deviation of the Gaussian kernel, progress units; in `(0, 0.25)`.
    pub bandwidth: f64,
    /// Progress is taken modulo 1 and the path closes on itself; otherwise progress is clamped
    /// to `[0, 1]`.
    pub periodic: bool,
    /// Each take's regression is a local parabola, else a local line.
    pub quadratic: bool,
    /// `Some(c)`: at every grid point and per DOF, the takes' robust average (a pseudo-Huber
    /// M-estimate of location with scale `c` times the takes' typical spread about their mean,
    /// [`robust_average`]) instead of their mean, when every take weighs the same.
    pub robust: Option<f64>,
}

impl PathFit {
    /// The takes' weighted mean under a kernel of `bandwidth`.
    #[cfg(test)]
    pub(crate) fn mean(bandwidth: f64, periodic: bool, quadratic: bool) -> Self {
        Self {
            bandwidth,
            periodic,
            quadratic,
            robust: None,
        }
    }
}

/// Re-weighting rounds of [`robust_average`].
const ROBUST_ROUNDS: usize = 10;

/// Fraction of a cycle over which a take's weight ramps in from its first sample and out to
/// its last, so a clipped take enters and leaves the mean without a step.
const END_RAMP: f64 = 0.03;

impl MeanPath {
    /// Fits the mean path of `takes` as `how` says. Each take is first regressed on its own;
    /// at every grid point the takes present there are averaged by their weights (and, when
    /// `how.robust`, re-weighted by how far each lies from the others), so a take that lingers
    /// at a phase (a pause, a hover) counts once, as every other take.
    pub(crate) fn fit(takes: &[TakeSamples<'_>], dof: usize, how: &PathFit) -> Result<Self> {
        let PathFit {
            bandwidth,
            periodic,
            quadratic,
            robust,
        } = *how;
        // Takes of unequal weight (a re-learn that favours a correction) are averaged by their
        // weights: a robust average sides with the heavier take as soon as it outweighs the
        // others, so the path would step where that take's weight ramps in, not blend.
        let mut weights = takes.iter().map(|t| t.w).filter(|w| *w > 0.0);
        let first_weight = weights.next();
        let robust = robust.filter(|_| weights.all(|w| Some(w) == first_weight));
        if !(bandwidth.is_finite() && bandwidth > 0.0 && bandwidth < 0.25) {
            return Err(LearnError::InvalidOption(format!(
                "mean-path bandwidth {bandwidth} cycles must be in (0, 0.25)"
            )));
        }
        if dof == 0 {
            return Err(LearnError::Usage("mean path of no DOF".into()));
        }
        let du = if periodic {
            1.0 / GRID as f64
        } else {
            1.0 / (GRID - 1) as f64
        };
        // Every take's own regression on the grid: weight · presence (0 where absent) and x̄_j.
        let mut own: Vec<(Vec<f64>, Vec<f64>)> = Vec::with_capacity(takes.len());
        let mut xj = vec![0.0; dof];
        // The kernel sums of `x`, `z·x` and `z²·x` per DOF, reused at every grid point.
        let mut sums = vec![0.0; 3 * dof];
        for take in takes {
            if !(take.w > 0.0 && take.w.is_finite()) {
                continue;
            }
            let pts = take_points(take, dof, bandwidth, periodic, true);
            if pts.is_empty() {
                continue;
            }
            let us: Vec<f64> = pts.iter().map(|p| p.0).collect();
            let mut wp = vec![0.0; GRID];
            let mut x = vec![0.0; GRID * dof];
            for g in 0..GRID {
                let ug = g as f64 * du;
                let Some(presence) = local_poly(
                    &pts, &us, ug, bandwidth, periodic, quadratic, &mut sums, &mut xj,
                ) else {
                    continue;
                };
                if xj.iter().all(|v| v.is_finite()) {
                    wp[g] = take.w * presence;
                    x[g * dof..(g + 1) * dof].copy_from_slice(&xj);
                }
            }
            own.push((wp, x));
        }
        let mut value = vec![0.0; GRID * dof];
        let mut valid = vec![false; GRID];
        for g in 0..GRID {
            let den: f64 = own.iter().map(|(w, _)| w[g]).sum();
            if den > 1e-9 {
                for c in 0..dof {
                    value[g * dof + c] =
                        own.iter().map(|(w, x)| w[g] * x[g * dof + c]).sum::<f64>() / den;
                }
                valid[g] = (0..dof).all(|c| value[g * dof + c].is_finite());
            }
        }
        if let Some(factor) = robust {
            robust_average(&own, &mut value, &valid, dof, factor);
        }
        fill_gaps(&mut value, &valid, dof, periodic)?;
        // Derivatives along the grid: cubic Savitzky–Golay over about ±1 bandwidth.
        let m = ((bandwidth / du).round() as usize).clamp(3, GRID / 8);
        let sg = SavitzkyGolay::new(m, 3)?;
        let mut d1 = vec![0.0; GRID * dof];
        let mut d2 = vec![0.0; GRID * dof];
        let mut col = Vec::with_capacity(GRID + 2 * m);
        for c in 0..dof {
            col.clear();
            if periodic {
                col.extend((GRID - m..GRID).map(|g| value[g * dof + c]));
                col.extend((0..GRID).map(|g| value[g * dof + c]));
                col.extend((0..m).map(|g| value[g * dof + c]));
            } else {
                col.extend((0..GRID).map(|g| value[g * dof + c]));
            }
            let off = if periodic { m } else { 0 };
            let c1 = sg.centre_weights(1);
            let c2 = sg.centre_weights(2);
            for g in 0..GRID {
                d1[g * dof + c] = sg.apply_at(&col, 1, du, g + off, &c1);
                d2[g * dof + c] = sg.apply_at(&col, 2, du, g + off, &c2);
            }
        }
        if value.iter().chain(&d1).chain(&d2).any(|v| !v.is_finite()) {
            return Err(LearnError::Numerical("mean path is not finite".into()));
        }
        Ok(Self {
            periodic,
            dof,
            du,
            value,
            d1,
            d2,
        })
    }

    /// `(x̄, dx̄/du, d²x̄/du²)` of DOF `c` at progress `u`, linearly interpolated on the grid.
    pub(crate) fn at(&self, u: f64, c: usize) -> (f64, f64, f64) {
        let u = if self.periodic {
            u.rem_euclid(1.0)
        } else {
            u.clamp(0.0, 1.0)
        };
        let pos = u / self.du;
        let i = (pos.floor() as usize).min(GRID - 1);
        let frac = pos - i as f64;
        let j = if self.periodic {
            (i + 1) % GRID
        } else {
            (i + 1).min(GRID - 1)
        };
        let lerp = |v: &[f64]| {
            let a = v.get(i * self.dof + c).copied().unwrap_or(0.0);
            let b = v.get(j * self.dof + c).copied().unwrap_or(a);
            a + (b - a) * frac
        };
        (lerp(&self.value), lerp(&self.d1), lerp(&self.d2))
    }
}

/// Replaces the takes' mean in `value` (per grid point, `dof` values; only where `valid`) by a
/// robust average: per DOF, `ε` is `factor` times the median over grid points of the takes'
/// weighted mean absolute deviation from their mean (the typical spread between takes, so the
/// scale is in the takes' own units), and at each grid point [`ROBUST_ROUNDS`] rounds re-weight
/// every take by `ε / √(r² + ε²)` of its distance `r` from the current estimate (a smooth
/// approximation to the median: a take that lies apart, a shallower dip or a wandering hand,
/// pulls the path by about `ε` rather than by its whole distance). `own[j]`: take `j`'s weight
/// times presence per grid point and its regression, as in [`MeanPath::fit`].
fn robust_average(
    own: &[(Vec<f64>, Vec<f64>)],
    value: &mut [f64],
    valid: &[bool],
    dof: usize,
    factor: f64,
) {
    let n = valid.len();
    for c in 0..dof {
        let mut spread: Vec<f64> = (0..n)
            .filter(|&g| valid[g] && own.iter().filter(|(w, _)| w[g] > 0.0).count() >= 2)
            .map(|g| {
                let den: f64 = own.iter().map(|(w, _)| w[g]).sum();
                own.iter()
                    .map(|(w, x)| w[g] * (x[g * dof + c] - value[g * dof + c]).abs())
                    .sum::<f64>()
                    / den
            })
            .collect();
        spread.sort_by(f64::total_cmp);
        let eps = factor * spread.get(spread.len() / 2).copied().unwrap_or(0.0);
        if !(eps > 0.0 && eps.is_finite()) {
            continue;
        }
        for g in (0..n).filter(|&g| valid[g]) {
            let mut m = value[g * dof + c];
            for _ in 0..ROBUST_ROUNDS {
                let (mut num, mut den) = (0.0, 0.0);
                for (w, x) in own.iter().filter(|(w, _)| w[g] > 0.0) {
                    let xv = x[g * dof + c];
                    let k = w[g] * eps / ((xv - m).powi(2) + eps * eps).sqrt();
                    num += k * xv;
                    den += k;
                }
                if den > 0.0 {
                    m = num / den;
                }
            }
            value[g * dof + c] = m;
        }
    }
}

/// One take's own path at even phases ([`take_rows`]): progress in `[0, 1)` (rhythmic) or
/// `[0, 1]`, positions row-major, and each row's weight.
pub(crate) struct TakeRows {
    pub u: Vec<f64>,
    pub x: Vec<f64>,
    pub weight: Vec<f64>,
}

/// Presence below which a take is left out at a phase of [`take_rows`]: there its local
/// polynomial extrapolates from the edge of what it covers.
const MIN_PRESENCE: f64 = 0.05;

/// Every take's own local-polynomial path (the regression [`MeanPath::fit`] averages, without
/// its end ramp) at `rows` even phases over the cycle (rhythmic) or the movement, where the
/// take is present. A row weighs the take's weight times how fully the take is present there,
/// divided by the sum of that over the takes at the same phase, so every phase weighs the same
/// in a model fitted to the rows: rows sampled in time crowd where a take moves slowly or
/// pauses and thin out on its fast movements, which is where the forcing term changes fastest.
pub(crate) fn take_rows(
    takes: &[TakeSamples<'_>],
    dof: usize,
    how: &PathFit,
    rows: usize,
) -> Vec<TakeRows> {
    let PathFit {
        bandwidth,
        periodic,
        quadratic,
        ..
    } = *how;
    let phases = even_phases(rows, periodic);
    let mut sums = vec![0.0; 3 * dof];
    let mut xj = vec![0.0; dof];
    let mut total = vec![0.0; phases.len()];
    let mut at: Vec<Vec<usize>> = Vec::with_capacity(takes.len());
    let mut out: Vec<TakeRows> = takes
        .iter()
        .map(|take| {
            let mut t = TakeRows {
                u: Vec::new(),
                x: Vec::new(),
                weight: Vec::new(),
            };
            let mut idx = Vec::new();
            let pts = if take.w > 0.0 && take.w.is_finite() {
                take_points(take, dof, bandwidth, periodic, false)
            } else {
                Vec::new()
            };
            if pts.is_empty() {
                at.push(idx);
                return t;
            }
            let us: Vec<f64> = pts.iter().map(|p| p.0).collect();
            for (g, (tot, &ug)) in total.iter_mut().zip(&phases).enumerate() {
                match local_poly(
                    &pts, &us, ug, bandwidth, periodic, quadratic, &mut sums, &mut xj,
                ) {
                    Some(p) if p >= MIN_PRESENCE && xj.iter().all(|v| v.is_finite()) => {
                        t.u.push(ug);
                        t.x.extend_from_slice(&xj);
                        t.weight.push(take.w * p);
                        *tot += take.w * p;
                        idx.push(g);
                    }
                    _ => {}
                }
            }
            at.push(idx);
            t
        })
        .collect();
    for (t, idx) in out.iter_mut().zip(&at) {
        for (w, &g) in t.weight.iter_mut().zip(idx) {
            *w /= total[g];
        }
    }
    out
}

/// `rows` (at least 2) even progress values over the cycle, `[0, 1)` when `periodic`, else over
/// the movement, `[0, 1]` with both ends.
pub(crate) fn even_phases(rows: usize, periodic: bool) -> Vec<f64> {
    let rows = rows.max(2);
    let step = if periodic {
        1.0 / rows as f64
    } else {
        1.0 / (rows - 1) as f64
    };
    (0..rows).map(|g| g as f64 * step).collect()
}

/// One take's samples as `(progress, position, weight)`, sorted by progress (wrapped into
/// `[0, 1)` when `periodic`, else clamped to `[0, 1]`), non-finite samples left out. A sample's
/// weight is the progress it stands for (half the distance to its neighbours), so samples where
/// the take lingers share the little progress they cover, times the end ramp when `ramp`.
fn take_points<'a>(
    take: &TakeSamples<'a>,
    dof: usize,
    bandwidth: f64,
    periodic: bool,
    ramp: bool,
) -> Vec<(f64, &'a [f64], f64)> {
    let (first, last) = match (take.u.first(), take.u.last()) {
        (Some(&a), Some(&b)) if a.is_finite() && b.is_finite() => (a, b),
        _ => return Vec::new(),
    };
    let n = take.u.len().min(take.x.len() / dof.max(1));
    let mut pts: Vec<(f64, &'a [f64], f64)> = Vec::with_capacity(n);
    for i in 0..n {
        let u = take.u[i];
        let x = &take.x[i * dof..(i + 1) * dof];
        if !(u.is_finite() && x.iter().all(|v| v.is_finite())) {
            continue;
        }
        let before = take.u[i.saturating_sub(1)];
        let after = take.u[(i + 1).min(n - 1)];
        let span = if n > 1 {
            ((after - before) / ((i + 1).min(n - 1) - i.saturating_sub(1)) as f64).abs()
        } else {
            bandwidth
        };
        if !(span.is_finite() && span > 0.0) {
            continue;
        }
        let inside = ((u - first).min(last - u) / END_RAMP).clamp(0.0, 1.0);
        let ramp = if ramp {
            (inside * inside * (3.0 - 2.0 * inside)).max(1e-3)
        } else {
            1.0
        };
        let u = if periodic {
            u.rem_euclid(1.0)
        } else {
            u.clamp(0.0, 1.0)
        };
        pts.push((u, x, ramp * span.min(0.25)));
    }
    pts.sort_by(|a, b| a.0.total_cmp(&b.0));
    pts
}

/// Local-polynomial Gaussian-kernel estimate at `ug` from `pts` (sorted by progress `us`) into
/// `out` (one value per DOF; `sums`, three times that many, is scratch): a local parabola when
/// `quadratic` (it does not cut a dip's bottom by its curvature, as a local line does by about
/// half the curvature times the squared kernel width), else a local line; either falls back to
/// the lower degree where the samples do not determine it. Returns how fully the take is present
/// there (in `[0, 1]`), or `None` when no sample is within reach.
#[allow(clippy::too_many_arguments)]
fn local_poly(
    pts: &[(f64, &[f64], f64)],
    us: &[f64],
    ug: f64,
    bandwidth: f64,
    periodic: bool,
    quadratic: bool,
    sums: &mut [f64],
    out: &mut [f64],
) -> Option<f64> {
    let dof = out.len();
    let reach = 4.0 * bandwidth;
    // Offsets in kernel widths, so the moments stay well scaled.
    let inv_h = 1.0 / bandwidth;
    let mut s = [0.0f64; 5];
    let (t0, rest) = sums.split_at_mut(dof);
    let (t1, t2) = rest.split_at_mut(dof);
    t0.fill(0.0);
    t1.fill(0.0);
    t2.fill(0.0);
    let shifts: &[f64] = if periodic { &[-1.0, 0.0, 1.0] } else { &[0.0] };
    for &shift in shifts {
        let lo = ug - reach - shift;
        let hi = ug + reach - shift;
        if hi < 0.0 || lo > 1.0 {
            continue;
        }
        let start = us.partition_point(|&u| u < lo);
        for &(u, x, weight) in pts.iter().skip(start) {
            if u > hi {
                break;
            }
            let z = (u + shift - ug) * inv_h;
            let kr = (-0.5 * z * z).exp() * weight;
            let z2 = z * z;
            s[0] += kr;
            s[1] += kr * z;
            s[2] += kr * z2;
            s[3] += kr * z2 * z;
            s[4] += kr * z2 * z2;
            for c in 0..dof {
                let v = kr * x[c];
                t0[c] += v;
                t1[c] += v * z;
                t2[c] += v * z2;
            }
        }
    }
    if !(s[0] > 0.0) {
        return None;
    }
    // First row of the inverse moment matrix (the intercept's weights).
    let c00 = s[2] * s[4] - s[3] * s[3];
    let c01 = s[2] * s[3] - s[1] * s[4];
    let c02 = s[1] * s[3] - s[2] * s[2];
    let det3 = s[0] * c00 + s[1] * c01 + s[2] * c02;
    let det2 = s[0] * s[2] - s[1] * s[1];
    let fit = if quadratic && det3 > 1e-9 * s[0] * s[2] * s[4] {
        2
    } else if det2 > 1e-9 * s[0] * s[2] {
        1
    } else {
        0
    };
    for c in 0..dof {
        out[c] = match fit {
            2 => (c00 * t0[c] + c01 * t1[c] + c02 * t2[c]) / det3,
            1 => (s[2] * t0[c] - s[1] * t1[c]) / det2,
            _ => t0[c] / s[0],
        };
    }
    // Presence: the share of the kernel's mass the take covers (1 where it passes once, ramped
    // at its ends), so a take counts as much as every other wherever it is present.
    let mass = bandwidth * (2.0 * std::f64::consts::PI).sqrt();
    Some((s[0] / mass).min(1.0))
}

/// Grid points without data take the linear interpolation of the nearest valid ones on each
/// side (circularly when `periodic`), or the nearest valid one at an open end.
fn fill_gaps(value: &mut [f64], valid: &[bool], dof: usize, periodic: bool) -> Result<()> {
    let n = valid.len();
    let known: Vec<usize> = (0..n).filter(|&g| valid[g]).collect();
    let (Some(&first), Some(&last)) = (known.first(), known.last()) else {
        return Err(LearnError::Numerical(
            "mean path: no grid point has data".into(),
        ));
    };
    if known.len() == n {
        return Ok(());
    }
    for g in 0..n {
        if valid[g] {
            continue;
        }
        let next = known.iter().copied().find(|&k| k > g);
        let prev = known.iter().copied().rev().find(|&k| k < g);
        let (a, b, ga, gb) = match (prev, next) {
            (Some(a), Some(b)) => (a, b, a as f64, b as f64),
            (None, Some(b)) if periodic => (last, b, last as f64 - n as f64, b as f64),
            (Some(a), None) if periodic => (a, first, a as f64, (first + n) as f64),
            (None, Some(b)) => (b, b, b as f64, b as f64 + 1.0),
            (Some(a), None) => (a, a, a as f64, a as f64 + 1.0),
            (None, None) => continue,
        };
        let f = if gb > ga {
            ((g as f64 - ga) / (gb - ga)).clamp(0.0, 1.0)
        } else {
            0.0
        };
        for c in 0..dof {
            let va = value[a * dof + c];
            let vb = value[b * dof + c];
            value[g * dof + c] = va + (vb - va) * f;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::TAU;

    fn take<'a>(u: &'a [f64], x: &'a [f64], w: f64) -> TakeSamples<'a> {
        TakeSamples { u, x, w }
    }

    #[test]
    fn a_sampled_cycle_gives_back_its_path_and_derivatives() {
        // x(u) = sin(2πu) sampled by three "takes" at shifted points, one of them lingering
        // (many samples) over [0.3, 0.31].
        let mut data = Vec::new();
        for j in 0..3 {
            let mut us = Vec::new();
            for i in 0..400 {
                let u = (i as f64 + j as f64 / 3.0) / 400.0;
                us.push(u);
                if j == 1 && (0.3..0.31).contains(&u) {
                    us.extend(std::iter::repeat_n(u, 30));
                }
            }
            let xs: Vec<f64> = us.iter().map(|u| (TAU * u).sin()).collect();
            data.push((us, xs));
        }
        let takes: Vec<TakeSamples<'_>> = data
            .iter()
            .map(|(u, x)| TakeSamples { u, x, w: 1.0 })
            .collect();
        let mp = MeanPath::fit(&takes, 1, &PathFit::mean(0.004, true, false)).unwrap();
        for k in 0..50 {
            let u = k as f64 / 50.0 + 0.003;
            let (x, d1, d2) = mp.at(u, 0);
            assert!((x - (TAU * u).sin()).abs() < 2e-3, "x at {u}: {x}");
            assert!((d1 - TAU * (TAU * u).cos()).abs() < 0.05, "x' at {u}: {d1}");
            // The takes' own ends (the seam at u = 0) are ramped, which bends x'' there.
            if (END_RAMP..1.0 - END_RAMP).contains(&u) {
                let want = -TAU * TAU * (TAU * u).sin();
                assert!(
                    (d2 - want).abs() < 0.5 + 0.03 * want.abs(),
                    "x'' at {u}: {d2}"
                );
            }
        }
    }

    #[test]
    fn takes_count_once_by_weight_and_a_clipped_take_enters_smoothly() {
        // A full take at 0 and a take at 1 over [0.2, 0.6] only, weight 3.
        let u0: Vec<f64> = (0..400).map(|i| i as f64 / 400.0).collect();
        let x0 = vec![0.0; 400];
        // The clipped take samples its range four times as densely.
        let u1: Vec<f64> = (0..640).map(|i| 0.2 + 0.4 * i as f64 / 640.0).collect();
        let x1 = vec![1.0; 640];
        let takes = [take(&u0, &x0, 1.0), take(&u1, &x1, 3.0)];
        let mp = MeanPath::fit(&takes, 1, &PathFit::mean(0.002, true, false)).unwrap();
        let (x, _, _) = mp.at(0.4, 0);
        assert!((x - 0.75).abs() < 1e-3, "{x}");
        let (x, _, _) = mp.at(0.8, 0);
        assert!(x.abs() < 1e-3, "{x}");
        // No step where the clipped take enters: the slope stays bounded by the ramp's.
        let worst = (0..400)
            .map(|k| mp.at(0.15 + k as f64 * 1e-4, 0).1.abs())
            .fold(0.0, f64::max);
        assert!(worst < 3.0 * 0.75 / END_RAMP, "slope {worst}");
        assert!(MeanPath::fit(&takes[..0], 1, &PathFit::mean(0.002, true, false)).is_err());
        assert!(MeanPath::fit(&takes, 1, &PathFit::mean(0.0, true, false)).is_err());
    }

    /// Five takes of `x = offset` with offsets a few hundredths apart; take 4 dips to −1 over
    /// `u` in [0.4, 0.5] where the others do not.
    fn four_alike_and_one_apart() -> Vec<(Vec<f64>, Vec<f64>)> {
        (0..5)
            .map(|j| {
                let u: Vec<f64> = (0..1000).map(|i| i as f64 / 1000.0).collect();
                let offset = 0.01 * j as f64;
                let x = u
                    .iter()
                    .map(|&u| {
                        if j == 4 && (0.4..0.5).contains(&u) {
                            -1.0
                        } else {
                            offset
                        }
                    })
                    .collect();
                (u, x)
            })
            .collect()
    }

    #[test]
    fn a_robust_average_is_pulled_little_by_one_take_that_lies_apart() {
        let data = four_alike_and_one_apart();
        let takes: Vec<TakeSamples<'_>> = data
            .iter()
            .map(|(u, x)| TakeSamples { u, x, w: 1.0 })
            .collect();
        let mean = MeanPath::fit(&takes, 1, &PathFit::mean(0.002, true, true)).unwrap();
        let robust = MeanPath::fit(
            &takes,
            1,
            &PathFit {
                robust: Some(0.5),
                ..PathFit::mean(0.002, true, true)
            },
        )
        .unwrap();
        // Where take 4 lies apart, the mean moves by a fifth of its distance; the robust
        // average stays with the other four (0 to 0.03).
        let (m, _, _) = mean.at(0.45, 0);
        let (r, _, _) = robust.at(0.45, 0);
        assert!((m - (0.06 - 1.0) / 5.0).abs() < 1e-3, "mean {m}");
        assert!((-0.01..0.04).contains(&r), "robust {r}");
        // Elsewhere both are the takes' middle, 0.02.
        for u in [0.1, 0.7] {
            let (m, _, _) = mean.at(u, 0);
            let (r, _, _) = robust.at(u, 0);
            assert!(
                (m - 0.02).abs() < 1e-9 && (r - 0.02).abs() < 1e-3,
                "{u}: {m} {r}"
            );
        }
        // Takes of unequal weight are averaged by their weights: here the plain mean of four
        // takes at 1 and take 4 at 2.
        let weighted: Vec<TakeSamples<'_>> = data
            .iter()
            .enumerate()
            .map(|(j, (u, x))| take(u, x, if j == 4 { 2.0 } else { 1.0 }))
            .collect();
        let (m, _, _) = MeanPath::fit(
            &weighted,
            1,
            &PathFit {
                robust: Some(0.5),
                ..PathFit::mean(0.002, true, true)
            },
        )
        .unwrap()
        .at(0.45, 0);
        assert!((m - (0.06 - 2.0) / 6.0).abs() < 1e-3, "weighted {m}");
        // A single take has no spread to scale by: its path is its own.
        let one = MeanPath::fit(
            &takes[..1],
            1,
            &PathFit {
                robust: Some(0.5),
                ..PathFit::mean(0.002, true, true)
            },
        )
        .unwrap();
        assert!(one.at(0.45, 0).0.abs() < 1e-9);
    }

    #[test]
    fn rows_even_in_phase_give_every_phase_the_same_weight() {
        // Take 0 covers the cycle and pauses at u = 0.3 for 300 samples; take 1 covers
        // [0.2, 0.6] only, with weight 2.
        let mut u0: Vec<f64> = (0..1000).map(|i| i as f64 / 1000.0).collect();
        u0.splice(300..300, std::iter::repeat_n(0.3, 300));
        let x0: Vec<f64> = u0.iter().map(|&u| (TAU * u).sin()).collect();
        let u1: Vec<f64> = (0..400).map(|i| 0.2 + 0.4 * i as f64 / 400.0).collect();
        let x1: Vec<f64> = u1.iter().map(|&u| (TAU * u).sin() + 0.1).collect();
        let takes = [take(&u0, &x0, 1.0), take(&u1, &x1, 2.0)];
        let rows = take_rows(&takes, 1, &PathFit::mean(0.004, true, true), 200);
        // Take 0 has a row at each of the 200 phases, the pause counting as one; take 1 only
        // where it is.
        assert_eq!(rows[0].u.len(), 200);
        assert!(rows[1].u.iter().all(|&u| (0.19..0.61).contains(&u)));
        assert!(
            rows[1].u.len() > 75 && rows[1].u.len() < 90,
            "{}",
            rows[1].u.len()
        );
        // Every phase's rows weigh 1 together; inside both takes, take 1 weighs twice take 0.
        let mut total = vec![0.0; 200];
        for t in &rows {
            for (&u, &w) in t.u.iter().zip(&t.weight) {
                total[(u * 200.0).round() as usize % 200] += w;
            }
        }
        assert!(total.iter().all(|w| (w - 1.0).abs() < 1e-12), "{total:?}");
        let at = |t: &TakeRows, u: f64| {
            let i = t.u.iter().position(|&v| (v - u).abs() < 1e-9).unwrap();
            (t.x[i], t.weight[i])
        };
        let ((x0, w0), (x1, w1)) = (at(&rows[0], 0.4), at(&rows[1], 0.4));
        assert!((w1 - 2.0 * w0).abs() < 1e-9, "{w0} {w1}");
        // Each row's position is its take's own path.
        assert!((x0 - (TAU * 0.4).sin()).abs() < 1e-3 && (x1 - x0 - 0.1).abs() < 1e-3);
    }

    #[test]
    fn a_local_parabola_keeps_a_narrow_dip_deep() {
        // A dip 0.01 cycle wide (standard deviation) and a kernel of 0.004: a local line cuts
        // the bottom by about half the curvature times the squared kernel width (8 %).
        let u: Vec<f64> = (0..4000).map(|i| i as f64 / 4000.0).collect();
        let x: Vec<f64> = u
            .iter()
            .map(|u| -(-((u - 0.5) / 0.01).powi(2) / 2.0).exp())
            .collect();
        let takes = [TakeSamples {
            u: &u,
            x: &x,
            w: 1.0,
        }];
        let bottom = |quadratic| {
            let mp = MeanPath::fit(&takes, 1, &PathFit::mean(0.004, true, quadratic)).unwrap();
            mp.at(0.5, 0).0
        };
        let (line, parabola) = (bottom(false) + 1.0, bottom(true) + 1.0);
        assert!(line > 0.05, "the local line cuts the bottom: {line}");
        assert!(parabola.abs() < 0.2 * line, "{parabola} vs {line}");
    }

    #[test]
    fn any_number_of_dofs_is_averaged_each_on_its_own() {
        // Ten DOFs (a 7-joint arm with a gripper has more than the three of a Cartesian tip):
        // DOF c of the take is c·u.
        let dof = 10;
        let u: Vec<f64> = (0..500).map(|i| i as f64 / 499.0).collect();
        let x: Vec<f64> = u
            .iter()
            .flat_map(|u| (0..dof).map(move |c| c as f64 * u))
            .collect();
        let takes = [TakeSamples {
            u: &u,
            x: &x,
            w: 1.0,
        }];
        let mp = MeanPath::fit(&takes, dof, &PathFit::mean(0.01, false, false)).unwrap();
        for c in 0..dof {
            let (v, d1, _) = mp.at(0.5, c);
            assert!((v - 0.5 * c as f64).abs() < 1e-6, "DOF {c}: {v}");
            assert!((d1 - c as f64).abs() < 1e-3, "DOF {c}: {d1}");
        }
    }
}
