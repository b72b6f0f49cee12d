//! The phase of a take as the best non-decreasing path through a model's likelihood
//! (docs/method.md, "Phase update"): dynamic time warping of the take against the model rather
//! than against another take.
//!
//! The model is a GMM over `[o, s]` (observations, then the phase last). For a phase grid
//! `s_g` and a sample `o_t`, `ℓ(t, g) = ln p(o_t, s_g)`; conditioning each component on `s`
//! makes this cheap: with `Σ_c = Σ_oo − Σ_os Σ_so/σ_ss = L Lᵀ`, `b = Σ_os/σ_ss`,
//! `u = L⁻¹(o − μ_o)` and `c = L⁻¹ b`,
//!
//! ```text
//! ln π_k N(o, s; μ_k, Σ_k) = ln π_k − ½ln(2π σ_ss) − δ²/(2σ_ss) − ½(d ln 2π + ln|Σ_c|)
//!                            − ½(|u|² − 2δ u·c + δ² |c|²),        δ = s − μ_s (wrapped)
//! ```
//!
//! so each `(t, g, k)` costs three multiply-adds once `|u|²` and `u·c` are known per `(t, k)`.
//! Each sample's row is clipped relative to its best phase, `ℓ' = max(ℓ − max_g ℓ, −clip)`, so
//! one wild sample can cost a path at most `clip` nats. The path maximises `Σ_t ℓ'(t, g_t)`
//! subject to `0 ≤ g_t − g_{t−1} ≤ max_step` on the unwrapped grid; a rhythmic take may start
//! anywhere in the first cycle and run on past `2π`.

use crate::canonical::CanonicalSystem;
use crate::cholesky::{cholesky, forward_solve, log_det, LN_2PI};
use crate::circular::wrap_pi;
use crate::error::{LearnError, Result};
use crate::gmm::Gmm;

/// Settings of the path search.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathSettings {
    /// Grid points per cycle (rhythmic) or over the whole progress `[0, 1]` (discrete).
    pub grid: usize,
    /// Largest grid advance per sample.
    pub max_step: usize,
    /// Clip of each sample's log-likelihood below its best phase, nats.
    pub clip_nats: f64,
    /// Largest number of cycles a rhythmic take may span.
    pub max_cycles: usize,
    /// Half-width, in samples, of the moving average that turns the found staircase of grid
    /// points into a progress.
    pub smooth_half: usize,
}

impl PathSettings {
    /// The largest grid advance per sample (`max_step`) for takes up to `max_speed` times as
    /// fast as a reference that advances `nominal` grid points per sample.
    pub fn max_step_for(max_speed: f64, nominal: f64) -> usize {
        ((max_speed * nominal).ceil() as usize).clamp(1, 255)
    }
}

/// A model prepared for the path search.
pub struct PathModel {
    k: usize,
    d_o: usize,
    circular: bool,
    grid: usize,
    mu_o: Vec<f64>,
    chol: Vec<f64>,
    c: Vec<f64>,
    /// Per grid point and active component: (component, A, δ, −½δ²|c|²).
    active: Vec<Vec<(usize, f64, f64, f64)>>,
    /// `ln` of the number of active components per grid point, and its largest.
    ln_count: Vec<f64>,
    ln_count_max: f64,
    /// Per component: `ln π − ½ln(2π σ_ss) − ½(d ln 2π + ln|Σ_c|)`.
    konst: Vec<f64>,
    /// Per component: `|c|² + 1/σ_ss`, the curvature of its term in `δ`.
    curv: Vec<f64>,
    /// Per component, the grid points where it is active: (grid point, A, δ, −½δ²|c|²).
    by_component: Vec<Vec<(usize, f64, f64, f64)>>,
}

/// A found path.
#[derive(Debug, Clone, PartialEq)]
pub struct Path {
    /// Unwrapped progress of every sample: cycles (rhythmic) or `[0, 1]` (discrete).
    pub progress: Vec<f64>,
    /// Unwrapped progress at the first and last sample, in cycles (rhythmic) or in `[0, 1]`.
    pub progress_start: f64,
    /// See `progress_start`.
    pub progress_end: f64,
    /// Sum of clipped log-likelihoods along the path.
    pub score: f64,
}

impl PathModel {
    /// Prepares `gmm` (dimension `d_o + 1`, phase last) on a grid.
    pub fn new(gmm: &Gmm, canonical: CanonicalSystem, grid: usize) -> Result<Self> {
        let d = gmm.dim();
        if d < 2 || grid < 4 {
            return Err(LearnError::Usage(format!(
                "path model needs ≥2 dims and ≥4 grid points (dim {d}, grid {grid})"
            )));
        }
        let d_o = d - 1;
        let k = gmm.k();
        let circular = canonical.is_circular();
        let mut mu_o = Vec::with_capacity(k * d_o);
        let mut chol = vec![0.0; k * d_o * d_o];
        let mut cvec = vec![0.0; k * d_o];
        let mut konst = vec![0.0; k];
        let mut mu_s = vec![0.0; k];
        let mut var_s = vec![0.0; k];
        let mut cc = vec![0.0; k];
        let mut sc = vec![0.0; d_o * d_o];
        for c in 0..k {
            let cov = gmm.cov(c);
            let mu = gmm.mean(c);
            let vs = cov[d_o * d + d_o];
            if !(vs > 0.0) {
                return Err(LearnError::Numerical(format!(
                    "component {c}: phase variance {vs}"
                )));
            }
            mu_o.extend_from_slice(&mu[..d_o]);
            mu_s[c] = mu[d_o];
            var_s[c] = vs;
            for a in 0..d_o {
                for b in 0..d_o {
                    sc[a * d_o + b] = cov[a * d + b] - cov[a * d + d_o] * cov[b * d + d_o] / vs;
                }
            }
            let l = &mut chol[c * d_o * d_o..(c + 1) * d_o * d_o];
            if !cholesky(&sc, d_o, l) {
                // Regularise the conditional covariance slightly.
                for a in 0..d_o {
                    sc[a * d_o + a] += 1e-9 * cov[a * d + a].abs().max(1e-300);
                }
                if !cholesky(&sc, d_o, l) {
                    return Err(LearnError::Numerical(format!(
                        "component {c}: conditional covariance not PD"
                    )));
                }
            }
            let cv = &mut cvec[c * d_o..(c + 1) * d_o];
            for a in 0..d_o {
                cv[a] = cov[a * d + d_o] / vs;
            }
            forward_solve(l, d_o, cv);
            cc[c] = cv.iter().map(|v| v * v).sum();
            konst[c] = gmm.weights()[c].max(1e-300).ln()
                - 0.5 * (LN_2PI + vs.ln())
                - 0.5 * (d_o as f64 * LN_2PI + log_det(l, d_o));
        }
        let n_grid = if circular { grid } else { grid + 1 };
        let mut active = Vec::with_capacity(n_grid);
        for g in 0..n_grid {
            let s = phase_of_grid(canonical, grid, g);
            let mut list = Vec::new();
            let mut best = (f64::NEG_INFINITY, 0usize);
            for c in 0..k {
                let mut dl = s - mu_s[c];
                if circular {
                    dl = wrap_pi(dl);
                }
                let a = konst[c] - 0.5 * dl * dl / var_s[c];
                if a > best.0 {
                    best = (a, c);
                }
                if dl.abs() <= 6.0 * var_s[c].sqrt() {
                    list.push((c, a, dl, -0.5 * dl * dl * cc[c]));
                }
            }
            if list.is_empty() {
                let c = best.1;
                let mut dl = s - mu_s[c];
                if circular {
                    dl = wrap_pi(dl);
                }
                list.push((c, best.0, dl, -0.5 * dl * dl * cc[c]));
            }
            active.push(list);
        }
        let ln_count: Vec<f64> = active.iter().map(|l| (l.len() as f64).ln()).collect();
        let ln_count_max = ln_count.iter().copied().fold(0.0, f64::max);
        let curv = (0..k).map(|c| cc[c] + 1.0 / var_s[c]).collect();
        let mut by_component = vec![Vec::new(); k];
        for (g, list) in active.iter().enumerate() {
            for &(c, a, dl, q) in list {
                by_component[c].push((g, a, dl, q));
            }
        }
        Ok(Self {
            k,
            d_o,
            circular,
            grid,
            mu_o,
            chol,
            c: cvec,
            active,
            ln_count,
            ln_count_max,
            konst,
            curv,
            by_component,
        })
    }

    /// Grid points of one cycle (rhythmic) or of `[0, 1]` (discrete).
    pub fn n_grid(&self) -> usize {
        self.active.len()
    }

    /// `|u|²` and `u·c` of every component for one observation `o`, with
    /// `u = L⁻¹(o − μ_o)` (`z` is scratch of length `d_o`).
    fn whiten(&self, o: &[f64], z: &mut [f64], uu: &mut [f64], uc: &mut [f64]) {
        let d_o = self.d_o;
        for c in 0..self.k {
            for a in 0..d_o {
                z[a] = o[a] - self.mu_o[c * d_o + a];
            }
            forward_solve(&self.chol[c * d_o * d_o..(c + 1) * d_o * d_o], d_o, z);
            uu[c] = z.iter().map(|v| v * v).sum();
            uc[c] = z
                .iter()
                .zip(&self.c[c * d_o..(c + 1) * d_o])
                .map(|(a, b)| a * b)
                .sum();
        }
    }

    /// Clipped log-likelihood table `n × n_grid` of a take (row-major `n × d_o` observations).
    ///
    /// Each entry is `max(ℓ(t, g) − max_g ℓ(t, g), −clip)`. The log-sum-exp over a grid point's
    /// active components is evaluated only where it can land above the clip. With `v_{kg}` the
    /// term of component `k` at grid point `g`, `n_g` the number of terms there and `L` a lower
    /// bound of `max_g ℓ`, a grid point whose every term has `v_{kg} + ln n_g + 1 < L − clip` is
    /// clipped whatever its sum (`ℓ ≤ max_k v + ln n_g`; the nat of margin covers rounding).
    /// Over `δ` a term is a concave parabola, `v_k ≤ A_k − ½|u|² + ½(u·c)²/(|c|² + 1/σ_ss)`,
    /// so only the components whose bound comes within the clip of `L` are evaluated before
    /// the sums: `L` is the best term of the component with the highest bound. Terms more than
    /// 746 nats below a grid point's largest are skipped: their `exp` is exactly zero. The
    /// table is the same, to the bit, as the one evaluated everywhere.
    pub fn loglik_table(&self, obs: &[f64], clip_nats: f64) -> Vec<f64> {
        let (k, d_o) = (self.k, self.d_o);
        let n = obs.len() / d_o;
        let ng = self.n_grid();
        let mut table = vec![0.0; n * ng];
        let mut uu = vec![0.0; k];
        let mut uc = vec![0.0; k];
        let mut bound = vec![0.0; k];
        let mut z = vec![0.0; d_o];
        let mut terms: Vec<f64> = Vec::with_capacity(k);
        let mut wanted = vec![false; ng];
        let term = |uu: &[f64], uc: &[f64], c: usize, a: f64, dl: f64, q: f64| {
            a - 0.5 * uu[c] + dl * uc[c] + q
        };
        for t in 0..n {
            self.whiten(&obs[t * d_o..(t + 1) * d_o], &mut z, &mut uu, &mut uc);
            // Each component's bound over the phase, and the one with the highest.
            let mut first = None;
            let mut highest = f64::NEG_INFINITY;
            for c in 0..k {
                bound[c] = self.konst[c] - 0.5 * uu[c] + 0.5 * uc[c] * uc[c] / self.curv[c];
                if bound[c] > highest {
                    highest = bound[c];
                    first = Some(c);
                }
            }
            let lower = first.map_or(f64::NEG_INFINITY, |c1| {
                self.by_component[c1]
                    .iter()
                    .map(|&(_, a, dl, q)| term(&uu, &uc, c1, a, dl, q))
                    .fold(f64::NEG_INFINITY, f64::max)
            });
            if lower.is_finite() {
                let floor = lower - clip_nats - 1.0;
                wanted.fill(false);
                for c in 0..k {
                    if bound[c] + self.ln_count_max + 1.0 < floor {
                        continue;
                    }
                    for &(g, a, dl, q) in &self.by_component[c] {
                        if !(term(&uu, &uc, c, a, dl, q) + self.ln_count[g] < floor) {
                            wanted[g] = true;
                        }
                    }
                }
            } else {
                // No usable bound: evaluate everywhere.
                wanted.fill(true);
            }
            let row = &mut table[t * ng..(t + 1) * ng];
            let mut best = f64::NEG_INFINITY;
            for ((list, v), &want) in self.active.iter().zip(row.iter_mut()).zip(&wanted) {
                if !want {
                    // Clipped below whatever the sum (see above).
                    *v = f64::NEG_INFINITY;
                    continue;
                }
                terms.clear();
                terms.extend(
                    list.iter()
                        .map(|&(c, a, dl, q)| term(&uu, &uc, c, a, dl, q)),
                );
                let m = terms
                    .iter()
                    .fold(f64::NEG_INFINITY, |m, &v| if v > m { v } else { m });
                let ll = if m.is_finite() {
                    let sum: f64 = terms
                        .iter()
                        .filter(|&&v| v - m >= -746.0 || v.is_nan())
                        .map(|v| (v - m).exp())
                        .sum();
                    m + sum.ln()
                } else {
                    f64::NEG_INFINITY
                };
                *v = ll;
                if ll > best {
                    best = ll;
                }
            }
            for v in row.iter_mut() {
                *v = if best.is_finite() {
                    (*v - best).max(-clip_nats)
                } else {
                    0.0
                };
            }
        }
        table
    }

    /// The best non-decreasing path of a take through the model.
    pub fn best_path(&self, obs: &[f64], settings: &PathSettings) -> Path {
        self.best_path_in(&self.loglik_table(obs, settings.clip_nats), settings)
    }

    /// The best non-decreasing path through a clipped log-likelihood table `n × n_grid` (rows
    /// as [`PathModel::loglik_table`] makes them; rows may come from models over different
    /// dimensions of the same phase grid, since each row is relative to its own best phase).
    pub fn best_path_in(&self, table: &[f64], settings: &PathSettings) -> Path {
        best_path_through(table, self.grid, self.n_grid(), self.circular, settings)
    }
}

/// [`PathModel::best_path_in`] on any table over a phase grid of `grid` steps per cycle (or
/// over `[0, 1]`) with `n_grid` points: `circular` for a rhythmic grid, whose path may start
/// anywhere in the first cycle and run on past it.
pub fn best_path_through(
    table: &[f64],
    grid: usize,
    n_grid: usize,
    circular: bool,
    settings: &PathSettings,
) -> Path {
    {
        let n = table.len() / n_grid.max(1);
        let ng = n_grid;
        let step = settings.max_step.max(1);
        // Unwrapped grid size.
        let nu = if circular {
            let reach = ng + n.saturating_sub(1) * step;
            reach.min(ng * settings.max_cycles.max(1)).max(ng)
        } else {
            ng
        };
        let start_span = ng; // a take may start anywhere in the first cycle / on [0, 1]
        let mut prev = vec![f64::NEG_INFINITY; nu];
        let mut cur = vec![f64::NEG_INFINITY; nu];
        let mut back = vec![0u8; n * nu];
        let step = step.min(255);
        let mut window = std::collections::VecDeque::with_capacity(step + 2);
        let mut scratch = Vec::with_capacity(nu);
        if n == 0 {
            return Path {
                progress: Vec::new(),
                progress_start: 0.0,
                progress_end: 0.0,
                score: 0.0,
            };
        }
        for (j, p) in prev.iter_mut().enumerate().take(start_span) {
            *p = table[j % ng];
        }
        // The sweep is compiled for the CPU's widest vectors (compare, select and add only, so
        // every level gives the same path).
        crate::simd::dispatch(|| {
            for t in 1..n {
                let row = &table[t * ng..(t + 1) * ng];
                let b = &mut back[t * nu..(t + 1) * nu];
                // Only grid points reachable by sample t can hold a finite score.
                let reach = (start_span + t * step).min(nu);
                for v in cur[reach..].iter_mut() {
                    *v = f64::NEG_INFINITY;
                }
                // The maximum of `prev` over `[j − step, j]`; on ties the smallest advance wins.
                if step <= DIRECT_SCAN_MAX_STEP {
                    best_advances_direct(
                        &prev[..reach],
                        &mut cur[..reach],
                        &mut b[..reach],
                        step,
                        &mut scratch,
                    );
                } else {
                    best_advances_deque(
                        &prev[..reach],
                        &mut cur[..reach],
                        &mut b[..reach],
                        step,
                        &mut window,
                    );
                }
                // Add the row: grid point `j` of the unwrapped grid is `j mod n_grid`.
                for (cycle, ngrid) in cur[..reach].chunks_mut(ng).zip(std::iter::repeat(row)) {
                    for (v, &l) in cycle.iter_mut().zip(ngrid) {
                        *v += l;
                    }
                }
                std::mem::swap(&mut prev, &mut cur);
            }
        });
        let (mut j, score) =
            prev.iter()
                .enumerate()
                .fold((0usize, f64::NEG_INFINITY), |acc, (j, &v)| {
                    if v > acc.1 {
                        (j, v)
                    } else {
                        acc
                    }
                });
        let mut idx = vec![0usize; n];
        for t in (0..n).rev() {
            idx[t] = j;
            if t > 0 {
                j -= back[t * nu + j] as usize;
            }
        }
        // Smoothing of the staircase (a moving average keeps it non-decreasing).
        let raw: Vec<f64> = idx.iter().map(|&j| j as f64).collect();
        let h = settings.smooth_half;
        let smooth: Vec<f64> = (0..n)
            .map(|t| {
                let a = t.saturating_sub(h);
                let b = (t + h + 1).min(n);
                raw[a..b].iter().sum::<f64>() / (b - a) as f64
            })
            .collect();
        let to_progress = |g: f64| g / grid as f64;
        Path {
            progress: smooth.iter().map(|&g| to_progress(g)).collect(),
            progress_start: to_progress(smooth[0]),
            progress_end: to_progress(smooth[n - 1]),
            score,
        }
    }
}

/// `search(j)` for every `j < count`, in order, on up to `available_parallelism` threads (the
/// takes dealt round-robin). A search that panicked on a worker runs again on the caller's
/// thread, so the panic surfaces there.
pub fn for_each_take<F>(count: usize, search: F) -> Vec<Path>
where
    F: Fn(usize) -> Path + Sync,
{
    let threads = std::thread::available_parallelism()
        .map_or(1, std::num::NonZeroUsize::get)
        .min(count);
    if threads <= 1 {
        return (0..count).map(&search).collect();
    }
    let mut out: Vec<Option<Path>> = vec![None; count];
    let search = &search;
    std::thread::scope(|scope| {
        let handles: Vec<_> = (0..threads)
            .map(|w| {
                scope.spawn(move || {
                    (w..count)
                        .step_by(threads)
                        .map(|j| (j, search(j)))
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        for h in handles {
            if let Ok(found) = h.join() {
                for (j, p) in found {
                    out[j] = Some(p);
                }
            }
        }
    });
    out.into_iter()
        .enumerate()
        .map(|(j, p)| p.unwrap_or_else(|| search(j)))
        .collect()
}

/// Up to this largest advance per sample, [`best_advances_direct`] is faster than the deque.
const DIRECT_SCAN_MAX_STEP: usize = 8;

/// `cur[j] = max_{0 ≤ a ≤ min(step, j)} prev[j − a]` and `back[j]` the smallest `a` attaining
/// it, by one pass over the grid per advance (for small `step`). Passes run in increasing `a`
/// and replace only on a strictly larger value, so ties keep the smallest advance. The advance
/// is selected in `scratch` (64-bit lanes like the scores, so that a pass vectorises) and
/// narrowed to `back` at the end.
#[inline(always)]
fn best_advances_direct(
    prev: &[f64],
    cur: &mut [f64],
    back: &mut [u8],
    step: usize,
    scratch: &mut Vec<u64>,
) {
    cur.copy_from_slice(prev);
    scratch.clear();
    scratch.resize(prev.len(), 0);
    for a in 1..=step.min(prev.len().saturating_sub(1)) {
        let shifted = &prev[..prev.len() - a];
        let (c, b) = (&mut cur[a..], &mut scratch[a..]);
        let a = a as u64;
        // Compare and select only: compiled for the CPU's widest vectors, every level gives
        // the same result.
        crate::simd::dispatch(move || select_larger(c, b, shifted, a));
    }
    for (b, &s) in back.iter_mut().zip(scratch.iter()) {
        *b = s as u8;
    }
}

/// Where `shifted[i] > cur[i]`: `cur[i] = shifted[i]`, `arg[i] = a`.
#[inline(always)]
fn select_larger(cur: &mut [f64], arg: &mut [u64], shifted: &[f64], a: u64) {
    let n = cur.len().min(arg.len()).min(shifted.len());
    let (cur, arg, shifted) = (&mut cur[..n], &mut arg[..n], &shifted[..n]);
    for i in 0..n {
        let (v, old) = (shifted[i], cur[i]);
        let better = v > old;
        cur[i] = if better { v } else { old };
        arg[i] = if better { a } else { arg[i] };
    }
}

/// As [`best_advances_direct`], with a sliding-window maximum (a monotone deque: O(1) per grid
/// point instead of O(step)); on ties the latest index, i.e. the smallest advance, wins.
fn best_advances_deque(
    prev: &[f64],
    cur: &mut [f64],
    back: &mut [u8],
    step: usize,
    window: &mut std::collections::VecDeque<usize>,
) {
    window.clear();
    for (j, (c, b)) in cur.iter_mut().zip(back.iter_mut()).enumerate() {
        while window.back().is_some_and(|&q| prev[q] <= prev[j]) {
            window.pop_back();
        }
        window.push_back(j);
        while window.front().is_some_and(|&q| q + step < j) {
            window.pop_front();
        }
        let arg = window.front().map_or(0, |&q| j - q);
        *c = prev[j - arg];
        *b = arg as u8;
    }
}

/// Phase of grid point `g` (progress `g/grid`).
fn phase_of_grid(canonical: CanonicalSystem, grid: usize, g: usize) -> f64 {
    phase_of_progress(canonical, g as f64 / grid as f64)
}

/// Phase of a progress (cycles for rhythmic, `[0, 1]` for discrete), wrapped for rhythmic.
pub fn phase_of_progress(canonical: CanonicalSystem, u: f64) -> f64 {
    match canonical {
        CanonicalSystem::Rhythmic { .. } => crate::circular::wrap_2pi(std::f64::consts::TAU * u),
        CanonicalSystem::Discrete { .. } => canonical.phase_of_progress(u.clamp(0.0, 1.0)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use std::f64::consts::TAU;

    /// A circular model over `[o_1, o_2, s]` whose components follow a closed curve, each with
    /// its own correlated covariance, and observations near the curve plus a few far outliers.
    fn curve_model_and_takes(seed: u64) -> (Gmm, Vec<f64>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let k = 12;
        let d = 3;
        let mut means = Vec::new();
        let mut covs = Vec::new();
        for c in 0..k {
            let s = TAU * (c as f64 + 0.5) / k as f64;
            means.extend_from_slice(&[s.cos(), (2.0 * s).sin(), s]);
            let (a, b): (f64, f64) = (rng.random_range(0.01..0.05), rng.random_range(0.01..0.05));
            let r = rng.random_range(-0.5..0.5) * (a * b).sqrt();
            let vs: f64 = rng.random_range(0.05..0.2);
            let (ca, cb) = (rng.random_range(-0.3..0.3), rng.random_range(-0.3..0.3));
            let (xa, xb) = (ca * (a * vs).sqrt(), cb * (b * vs).sqrt());
            covs.extend_from_slice(&[a, r, xa, r, b, xb, xa, xb, vs]);
        }
        let gmm = Gmm::new(
            d,
            vec![1.0 / k as f64; k],
            means,
            covs,
            vec![false, false, true],
        )
        .expect("a valid model");
        let mut obs = Vec::new();
        for t in 0..300 {
            let s = TAU * 1.3 * t as f64 / 300.0 + 0.7;
            let far = if t % 97 == 13 { 40.0 } else { 0.0 };
            obs.push(s.cos() + rng.random_range(-0.1..0.1) + far);
            obs.push((2.0 * s).sin() + rng.random_range(-0.1..0.1));
        }
        (gmm, obs)
    }

    /// The table evaluated at every grid point, without the clip bound (what `loglik_table`
    /// must reproduce to the bit).
    fn dense_table(pm: &PathModel, obs: &[f64], clip_nats: f64) -> Vec<f64> {
        let (k, d_o) = (pm.k, pm.d_o);
        let n = obs.len() / d_o;
        let ng = pm.n_grid();
        let mut table = vec![0.0; n * ng];
        let (mut uu, mut uc, mut z) = (vec![0.0; k], vec![0.0; k], vec![0.0; d_o]);
        for t in 0..n {
            pm.whiten(&obs[t * d_o..(t + 1) * d_o], &mut z, &mut uu, &mut uc);
            let row = &mut table[t * ng..(t + 1) * ng];
            let mut best = f64::NEG_INFINITY;
            for (g, list) in pm.active.iter().enumerate() {
                let terms: Vec<f64> = list
                    .iter()
                    .map(|&(c, a, dl, q)| a - 0.5 * uu[c] + dl * uc[c] + q)
                    .collect();
                let m = terms.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                row[g] = m + terms.iter().map(|v| (v - m).exp()).sum::<f64>().ln();
                best = best.max(row[g]);
            }
            for v in row.iter_mut() {
                *v = (*v - best).max(-clip_nats);
            }
        }
        table
    }

    #[test]
    fn clip_bound_skips_only_entries_that_are_clipped_anyway() {
        let canonical = CanonicalSystem::Rhythmic { omega: 1.0 };
        for seed in 0..3 {
            let (gmm, obs) = curve_model_and_takes(seed);
            for grid in [16, 64, 256] {
                let pm = PathModel::new(&gmm, canonical, grid).expect("path model");
                for clip in [0.5, 8.0, 1e4] {
                    let fast = pm.loglik_table(&obs, clip);
                    let dense = dense_table(&pm, &obs, clip);
                    let same = fast
                        .iter()
                        .zip(&dense)
                        .all(|(a, b)| a.to_bits() == b.to_bits());
                    assert!(same, "seed {seed}, grid {grid}, clip {clip}");
                }
            }
        }
    }

    #[test]
    fn direct_scan_and_deque_pick_the_same_advance_on_ties_and_unreachable_points() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut window = std::collections::VecDeque::new();
        for step in 1..=DIRECT_SCAN_MAX_STEP + 3 {
            // Few distinct values, so ties are common; −∞ marks unreachable points.
            let prev: Vec<f64> = (0..500)
                .map(|i| {
                    if i % 37 < 3 {
                        f64::NEG_INFINITY
                    } else {
                        f64::from(rng.random_range(0..4u8))
                    }
                })
                .collect();
            let (mut c1, mut b1) = (vec![0.0; 500], vec![0u8; 500]);
            let (mut c2, mut b2) = (vec![0.0; 500], vec![0u8; 500]);
            best_advances_direct(&prev, &mut c1, &mut b1, step, &mut Vec::new());
            best_advances_deque(&prev, &mut c2, &mut b2, step, &mut window);
            assert_eq!(b1, b2, "step {step}");
            assert!(c1.iter().zip(&c2).all(|(a, b)| a.to_bits() == b.to_bits()));
            for j in 0..500usize {
                let lo = j.saturating_sub(step);
                let m = prev[lo..=j]
                    .iter()
                    .copied()
                    .fold(f64::NEG_INFINITY, f64::max);
                assert_eq!(c1[j].to_bits(), m.to_bits(), "max at {j}, step {step}");
                let a = usize::from(b1[j]);
                assert!(a <= step && prev[j - a].to_bits() == m.to_bits());
                assert!((0..a).all(|s| prev[j - s] < m), "smallest advance at {j}");
            }
        }
    }
}
