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
        Ok(Self {
            k,
            d_o,
            circular,
            grid,
            mu_o,
            chol,
            c: cvec,
            active,
        })
    }

    /// Grid points of one cycle (rhythmic) or of `[0, 1]` (discrete).
    pub fn n_grid(&self) -> usize {
        self.active.len()
    }

    /// Clipped log-likelihood table `n × n_grid` of a take (row-major `n × d_o` observations).
    pub fn loglik_table(&self, obs: &[f64], clip_nats: f64) -> Vec<f64> {
        let (k, d_o) = (self.k, self.d_o);
        let n = obs.len() / d_o;
        let ng = self.n_grid();
        let mut table = vec![0.0; n * ng];
        let mut uu = vec![0.0; k];
        let mut uc = vec![0.0; k];
        let mut z = vec![0.0; d_o];
        let mut terms: Vec<f64> = Vec::with_capacity(k);
        for t in 0..n {
            let o = &obs[t * d_o..(t + 1) * d_o];
            for c in 0..k {
                for a in 0..d_o {
                    z[a] = o[a] - self.mu_o[c * d_o + a];
                }
                forward_solve(&self.chol[c * d_o * d_o..(c + 1) * d_o * d_o], d_o, &mut z);
                uu[c] = z.iter().map(|v| v * v).sum();
                uc[c] = z
                    .iter()
                    .zip(&self.c[c * d_o..(c + 1) * d_o])
                    .map(|(a, b)| a * b)
                    .sum();
            }
            let row = &mut table[t * ng..(t + 1) * ng];
            let mut best = f64::NEG_INFINITY;
            for (g, list) in self.active.iter().enumerate() {
                terms.clear();
                let mut m = f64::NEG_INFINITY;
                for &(c, a, dl, q) in list {
                    let v = a - 0.5 * uu[c] + dl * uc[c] + q;
                    if v > m {
                        m = v;
                    }
                    terms.push(v);
                }
                let ll = if m.is_finite() {
                    m + terms.iter().map(|v| (v - m).exp()).sum::<f64>().ln()
                } else {
                    f64::NEG_INFINITY
                };
                row[g] = ll;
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
        let n = obs.len() / self.d_o.max(1);
        let ng = self.n_grid();
        let table = self.loglik_table(obs, settings.clip_nats);
        let step = settings.max_step.max(1);
        // Unwrapped grid size.
        let nu = if self.circular {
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
        for t in 1..n {
            let row = &table[t * ng..(t + 1) * ng];
            let b = &mut back[t * nu..(t + 1) * nu];
            // Only grid points reachable by sample t can hold a finite score.
            let reach = (start_span + t * step).min(nu);
            for v in cur[reach..].iter_mut() {
                *v = f64::NEG_INFINITY;
            }
            // Sliding-window maximum of `prev` over `[j − step, j]` (a monotone deque: O(1)
            // per grid point instead of O(step)); on ties the latest index, i.e. the smallest
            // advance, wins.
            window.clear();
            for j in 0..reach {
                while window.back().is_some_and(|&q| prev[q] <= prev[j]) {
                    window.pop_back();
                }
                window.push_back(j);
                while window.front().is_some_and(|&q| q + step < j) {
                    window.pop_front();
                }
                let arg = window.front().map_or(0, |&q| j - q);
                cur[j] = prev[j - arg] + row[j % ng];
                b[j] = arg as u8;
            }
            std::mem::swap(&mut prev, &mut cur);
        }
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
        // Light smoothing of the staircase (a moving average keeps it non-decreasing).
        let raw: Vec<f64> = idx.iter().map(|&j| j as f64).collect();
        let h = 2usize;
        let smooth: Vec<f64> = (0..n)
            .map(|t| {
                let a = t.saturating_sub(h);
                let b = (t + h + 1).min(n);
                raw[a..b].iter().sum::<f64>() / (b - a) as f64
            })
            .collect();
        let to_progress = |g: f64| g / self.grid as f64;
        Path {
            progress: smooth.iter().map(|&g| to_progress(g)).collect(),
            progress_start: to_progress(smooth[0]),
            progress_end: to_progress(smooth[n - 1]),
            score,
        }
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
