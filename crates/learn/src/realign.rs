//! Realignment of rhythmic takes against their own mean path (docs/method.md, "Realigning on
//! the mean path").
//!
//! Phase-EM aligns every take to a GMM whose components each span a slice of the cycle; where a
//! component covers a whole short movement (a dip and its return), a take can sit at one phase
//! through all of it at little cost, and its movement then hardly counts in the mean. Once the
//! takes are aligned, their mean path `x̄(u)` ([`crate::mean_path`]) is a far sharper template:
//! this module searches each take's best non-decreasing path against it (the same dynamic
//! programme and bounds as phase-EM's update, [`crate::phase_path::best_path_through`]), on
//! position and soft direction of motion, with one variance per kind of dimension estimated
//! from the takes' residuals about the current mean path.

use crate::mean_path::MeanPath;
use crate::phase_em::STILL_DIRECTION;
use crate::phase_path::{best_path_through, for_each_take, PathSettings};

/// The mean path sampled on the phase grid: positions and soft directions, row-major.
pub(crate) struct Template {
    grid: usize,
    dof: usize,
    x: Vec<f64>,
    d: Vec<f64>,
}

impl Template {
    /// `path` on `grid` points per cycle, its direction at the reference's tempo (`period_s`)
    /// softened by `v0` as the takes' are.
    pub(crate) fn new(path: &MeanPath, dof: usize, grid: usize, period_s: f64, v0: f64) -> Self {
        let mut x = Vec::with_capacity(grid * dof);
        let mut d = Vec::with_capacity(grid * dof);
        let mut v = vec![0.0; dof];
        for g in 0..grid {
            let u = g as f64 / grid as f64;
            for (c, vc) in v.iter_mut().enumerate() {
                let (m, m1, _) = path.at(u, c);
                x.push(m);
                *vc = m1 / period_s;
            }
            let scale = 1.0 / (v.iter().map(|a| a * a).sum::<f64>() + v0 * v0).sqrt();
            d.extend(v.iter().map(|a| a * scale));
        }
        Self { grid, dof, x, d }
    }

    fn at(&self, u: f64) -> (&[f64], &[f64]) {
        let g = ((u.rem_euclid(1.0) * self.grid as f64).round() as usize) % self.grid;
        let r = g * self.dof..(g + 1) * self.dof;
        (&self.x[r.clone()], &self.d[r])
    }
}

/// Variances of position and direction residuals about `template` over the non-reference
/// takes at their current `progress` (per DOF, pooled), floored so that a perfect fit stays
/// usable. `takes[j]` holds rows `[x_1..x_D, d_1..d_D]`.
fn residual_variances(
    template: &Template,
    takes: &[&[f64]],
    progress: &[Vec<f64>],
    reference: usize,
) -> (f64, f64) {
    let dof = template.dof;
    let (mut sx, mut nx, mut sd, mut nd) = (0.0, 0usize, 0.0, 0usize);
    for (j, (take, prog)) in takes.iter().zip(progress).enumerate() {
        if j == reference {
            continue;
        }
        for (row, &u) in take.chunks_exact(2 * dof).zip(prog.iter()) {
            let (xm, dm) = template.at(u);
            sx += row[..dof]
                .iter()
                .zip(xm)
                .map(|(a, b)| (a - b).powi(2))
                .sum::<f64>();
            nx += dof;
            let dir = &row[dof..];
            if dir.iter().map(|a| a * a).sum::<f64>() >= STILL_DIRECTION * STILL_DIRECTION {
                sd += dir
                    .iter()
                    .zip(dm)
                    .map(|(a, b)| (a - b).powi(2))
                    .sum::<f64>();
                nd += dof;
            }
        }
    }
    // The path's own spread about its centre, for the position floor.
    let n = template.grid;
    let mut spread = 0.0;
    for c in 0..dof {
        let mean = (0..n).map(|g| template.x[g * dof + c]).sum::<f64>() / n as f64;
        spread += (0..n)
            .map(|g| (template.x[g * dof + c] - mean).powi(2))
            .sum::<f64>()
            / n as f64;
    }
    let floor_x = (1e-3 * spread.sqrt()).powi(2).max(f64::MIN_POSITIVE);
    let var_x = if nx > 0 { sx / nx as f64 } else { 0.0 };
    let var_d = if nd > 0 { sd / nd as f64 } else { 0.0 };
    (var_x.max(floor_x), var_d.max(0.05 * 0.05))
}

/// New progress of every take but the reference (which keeps `progress[reference]`): the best
/// path of each against `template`. `takes[j]` holds rows `[x_1..x_D, d_1..d_D]`; a still
/// sample (`|d| <` [`STILL_DIRECTION`]) is matched on its position alone.
pub(crate) fn realign(
    template: &Template,
    takes: &[&[f64]],
    progress: &[Vec<f64>],
    reference: usize,
    settings: &PathSettings,
) -> Vec<Vec<f64>> {
    let dof = template.dof;
    let ng = template.grid;
    let (var_x, var_d) = residual_variances(template, takes, progress, reference);
    let (ix, id) = (0.5 / var_x, 0.5 / var_d);
    let still2 = STILL_DIRECTION * STILL_DIRECTION;
    let paths = for_each_take(takes.len(), |j| {
        let take = takes[j];
        let n = take.len() / (2 * dof);
        let mut table = vec![0.0; n * ng];
        for (row, out) in take.chunks_exact(2 * dof).zip(table.chunks_exact_mut(ng)) {
            let (x, dir) = row.split_at(dof);
            let moving = dir.iter().map(|a| a * a).sum::<f64>() >= still2;
            let mut best = f64::NEG_INFINITY;
            for (g, v) in out.iter_mut().enumerate() {
                let r = g * dof..(g + 1) * dof;
                let ex: f64 = x
                    .iter()
                    .zip(&template.x[r.clone()])
                    .map(|(a, b)| (a - b).powi(2))
                    .sum();
                let ed: f64 = if moving {
                    dir.iter()
                        .zip(&template.d[r])
                        .map(|(a, b)| (a - b).powi(2))
                        .sum()
                } else {
                    0.0
                };
                *v = -ix * ex - id * ed;
                best = best.max(*v);
            }
            for v in out.iter_mut() {
                *v = (*v - best).max(-settings.clip_nats);
            }
        }
        best_path_through(&table, ng, ng, true, settings)
    });
    paths
        .into_iter()
        .enumerate()
        .map(|(j, p)| {
            if j == reference {
                progress[j].clone()
            } else {
                p.progress
            }
        })
        .collect()
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::mean_path::{PathFit, TakeSamples};
    use std::f64::consts::TAU;

    /// A 2-D cycle with a short, deep dip in `y` around `u = 0.4`.
    fn cycle(u: f64) -> [f64; 2] {
        let dip = (-((u.rem_euclid(1.0) - 0.4) / 0.012).powi(2)).exp();
        [0.05 * (TAU * u).cos(), 0.02 * (TAU * u).sin() - 0.04 * dip]
    }

    /// Rows `[x, y, dx, dy]` (soft directions) of samples at progress `us`, at `period_s` per
    /// cycle of `us`' own timing (finite differences over the samples).
    fn rows(us: &[f64], dt: f64, v0: f64) -> Vec<f64> {
        let mut out = Vec::new();
        for i in 0..us.len() {
            let (a, b) = (i.saturating_sub(1), (i + 1).min(us.len() - 1));
            let (p, q) = (cycle(us[a]), cycle(us[b]));
            let h = (b - a) as f64 * dt;
            let v = [(q[0] - p[0]) / h, (q[1] - p[1]) / h];
            let s = 1.0 / (v[0] * v[0] + v[1] * v[1] + v0 * v0).sqrt();
            let x = cycle(us[i]);
            out.extend_from_slice(&[x[0], x[1], v[0] * s, v[1] * s]);
        }
        out
    }

    #[test]
    fn a_take_with_its_dip_at_the_wrong_phase_is_put_back_on_the_template() {
        let period = 10.0;
        let n = 1000;
        let dt = period / (n - 1) as f64;
        let v0 = 0.005;
        // The reference: one cycle at constant tempo.
        let ru: Vec<f64> = (0..n).map(|i| i as f64 / (n - 1) as f64).collect();
        let rx: Vec<f64> = ru.iter().flat_map(|&u| cycle(u)).collect();
        let path = MeanPath::fit(
            &[TakeSamples {
                u: &ru,
                x: &rx,
                w: 1.0,
            }],
            2,
            &PathFit::mean(0.002, true, true),
        )
        .unwrap();
        let template = Template::new(&path, 2, 1024, period, v0);
        // A take from u = 0.25 over 0.7 cycle, slow before the dip and fast after it, whose
        // current progress is a plain linear guess (so its dip sits at the wrong phase).
        let m = 800;
        let true_u: Vec<f64> = (0..m)
            .map(|i| {
                let s = i as f64 / (m - 1) as f64;
                0.25 + 0.7 * (s + 0.15 * (std::f64::consts::PI * s).sin())
            })
            .collect();
        let take = rows(&true_u, dt, v0);
        let reference = rows(&ru, dt, v0);
        let guess: Vec<f64> = (0..m)
            .map(|i| 0.25 + 0.7 * i as f64 / (m - 1) as f64)
            .collect();
        let settings = PathSettings {
            grid: 1024,
            max_step: 8,
            clip_nats: 8.0,
            max_cycles: 8,
            smooth_half: 2,
        };
        let progress = vec![ru.clone(), guess.clone()];
        let out = realign(&template, &[&reference, &take], &progress, 0, &settings);
        assert_eq!(out[0], ru, "the reference keeps its phase");
        let err = |p: &[f64]| {
            (p.iter()
                .zip(&true_u)
                .map(|(a, b)| (a - b).powi(2))
                .sum::<f64>()
                / m as f64)
                .sqrt()
        };
        // Where the dip's bottom lands.
        let bottom = |p: &[f64]| {
            let (i, _) =
                take.chunks_exact(4)
                    .enumerate()
                    .fold((0, f64::INFINITY), |acc, (i, r)| {
                        if r[1] < acc.1 {
                            (i, r[1])
                        } else {
                            acc
                        }
                    });
            p[i]
        };
        assert!(err(&guess) > 0.02, "the guess is off: {}", err(&guess));
        assert!(
            err(&out[1]) < 0.004,
            "realigned RMS {} cycles",
            err(&out[1])
        );
        assert!(
            (bottom(&out[1]) - 0.4).abs() < 0.002,
            "dip bottom at {}",
            bottom(&out[1])
        );
    }
}
