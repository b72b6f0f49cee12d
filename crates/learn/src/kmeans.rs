//! Seeded k-means++ initialisation (Arthur & Vassilvitskii 2007) followed by a few Lloyd
//! iterations, on standardised data with wrapped (circular) dimensions.
//!
//! Distance: `Σ_j ((x_j − c_j)/σ_j)²`, where the difference is wrapped into `[-π, π)` on a
//! circular dimension and `σ_j` is the spread of dimension `j` (so a forcing term in the
//! hundreds does not drown a position in centimetres).

use crate::circular::{circular_mean, wrap_pi};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Per-dimension spread used to standardise distances: the standard deviation (of wrapped
/// differences to the circular mean on circular dimensions); 1 where a dimension is constant.
pub fn spreads(data: &[f64], d: usize, circular: &[bool]) -> Vec<f64> {
    let n = data.len().checked_div(d).unwrap_or(0);
    let mut out = vec![1.0; d];
    if n == 0 {
        return out;
    }
    for j in 0..d {
        let col = (0..n).map(|i| data[i * d + j]);
        let var = if circular.get(j).copied().unwrap_or(false) {
            let m = circular_mean(col.clone().map(|a| (a, 1.0))).unwrap_or(0.0);
            col.map(|a| wrap_pi(a - m).powi(2)).sum::<f64>() / n as f64
        } else {
            let mean = col.clone().sum::<f64>() / n as f64;
            col.map(|a| (a - mean).powi(2)).sum::<f64>() / n as f64
        };
        let s = var.sqrt();
        out[j] = if s.is_finite() && s > 0.0 { s } else { 1.0 };
    }
    out
}

#[inline]
fn dist2(a: &[f64], b: &[f64], circular: &[bool], scale: &[f64]) -> f64 {
    let mut s = 0.0;
    for j in 0..a.len() {
        let mut dd = a[j] - b[j];
        if circular[j] {
            dd = wrap_pi(dd);
        }
        let z = dd / scale[j];
        s += z * z;
    }
    s
}

/// k-means++ centres followed by `lloyd_iterations` Lloyd steps. Returns `k × d` centres
/// (row-major) and the label of every point. `k` is clamped to `1..=n`. Deterministic for a seed.
pub fn kmeans_pp(
    data: &[f64],
    d: usize,
    k: usize,
    circular: &[bool],
    seed: u64,
    lloyd_iterations: usize,
) -> (Vec<f64>, Vec<usize>) {
    let n = data.len().checked_div(d).unwrap_or(0);
    if n == 0 {
        return (Vec::new(), Vec::new());
    }
    let k = k.clamp(1, n);
    let scale = spreads(data, d, circular);
    let circ: Vec<bool> = (0..d)
        .map(|j| circular.get(j).copied().unwrap_or(false))
        .collect();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let row = |i: usize| &data[i * d..(i + 1) * d];

    let mut centres = Vec::with_capacity(k * d);
    let first = rng.random_range(0..n);
    centres.extend_from_slice(row(first));
    let mut best: Vec<f64> = (0..n)
        .map(|i| dist2(row(i), row(first), &circ, &scale))
        .collect();
    for c in 1..k {
        let total: f64 = best.iter().sum();
        let pick = if total > 0.0 && total.is_finite() {
            let mut target = rng.random::<f64>() * total;
            let mut chosen = n - 1;
            for (i, &b) in best.iter().enumerate() {
                if target < b {
                    chosen = i;
                    break;
                }
                target -= b;
            }
            chosen
        } else {
            rng.random_range(0..n)
        };
        centres.extend_from_slice(row(pick));
        let cen = centres[c * d..(c + 1) * d].to_vec();
        for (i, b) in best.iter_mut().enumerate() {
            let dd = dist2(row(i), &cen, &circ, &scale);
            if dd < *b {
                *b = dd;
            }
        }
    }

    let mut labels = vec![0usize; n];
    for it in 0..=lloyd_iterations {
        // Assign.
        let mut changed = false;
        for (i, label) in labels.iter_mut().enumerate() {
            let mut bi = 0;
            let mut bd = f64::INFINITY;
            for c in 0..k {
                let dd = dist2(row(i), &centres[c * d..(c + 1) * d], &circ, &scale);
                if dd < bd {
                    bd = dd;
                    bi = c;
                }
            }
            if *label != bi {
                *label = bi;
                changed = true;
            }
        }
        if it == lloyd_iterations || (!changed && it > 0) {
            break;
        }
        // Update (an empty cluster keeps its centre).
        for c in 0..k {
            let members: Vec<usize> = (0..n).filter(|&i| labels[i] == c).collect();
            if members.is_empty() {
                continue;
            }
            for j in 0..d {
                centres[c * d + j] = if circ[j] {
                    circular_mean(members.iter().map(|&i| (data[i * d + j], 1.0)))
                        .unwrap_or(centres[c * d + j])
                } else {
                    members.iter().map(|&i| data[i * d + j]).sum::<f64>() / members.len() as f64
                };
            }
        }
    }
    (centres, labels)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::TAU;

    #[test]
    fn kmeans_pp_is_reproducible_for_a_seed_and_finds_separated_clusters() {
        let mut data = Vec::new();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for c in 0..3 {
            for _ in 0..50 {
                data.push(c as f64 * 10.0 + rng.random::<f64>());
                data.push(-(c as f64) * 5.0 + rng.random::<f64>());
            }
        }
        let (a, la) = kmeans_pp(&data, 2, 3, &[false, false], 11, 10);
        let (b, lb) = kmeans_pp(&data, 2, 3, &[false, false], 11, 10);
        assert_eq!(a, b);
        assert_eq!(la, lb);
        // Every true cluster is one label.
        for c in 0..3 {
            let l0 = la[c * 50];
            assert!(la[c * 50..(c + 1) * 50].iter().all(|&l| l == l0));
        }
    }

    #[test]
    fn a_cluster_straddling_the_seam_is_one_cluster_with_its_centre_at_the_seam() {
        // Phases near 0 and near 2π are one group; phases near π another.
        let mut data = Vec::new();
        for i in 0..20 {
            let e = (i as f64 - 10.0) * 0.01;
            data.push((e).rem_euclid(TAU));
        }
        for i in 0..20 {
            data.push(3.0 + i as f64 * 0.01);
        }
        let (c, l) = kmeans_pp(&data, 1, 2, &[true], 5, 10);
        assert!(l[..20].iter().all(|&x| x == l[0]));
        assert_ne!(l[0], l[20]);
        assert!(wrap_pi(c[l[0]]).abs() < 0.02, "seam centre {}", c[l[0]]);
    }
}
