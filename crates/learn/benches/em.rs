//! One EM iteration (E- and M-step) of a full-covariance GMM, K = 20, on N = 4000, 16000 and
//! 64000 samples of dimension D = 3 and 7 (a noisy closed curve with the phase as the last,
//! circular dimension — the shape of phase-EM's data). A sample is one `fit_from` call with
//! `max_iterations = 1`: E-step, M-step and the closing E-step that scores the result (what
//! scikit-learn's `fit(max_iter=1)` also does); `bench/run.sh` separates the per-iteration cost.
//!
//! `em_iteration_k20_shuffled`: the same fits on the same points in a scrambled order, where the
//! E-step's bound (which works on blocks of 64 consecutive points) prunes next to nothing: the
//! cost of the dense kernels.
//!
//! The whole `learn` is measured in `benches/learn.rs`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use reprise_learn::{fit, fit_from, FitOptions};
use std::hint::black_box;

fn curve_data(n: usize, d: usize) -> Vec<f64> {
    let mut out = Vec::with_capacity(n * d);
    for i in 0..n {
        let s = std::f64::consts::TAU * i as f64 / n as f64;
        for j in 0..d - 1 {
            out.push(
                ((j + 1) as f64 * s).sin()
                    + 0.05 * ((i * 7919 + j * 104_729) % 1000) as f64 / 1000.0,
            );
        }
        out.push(s);
    }
    out
}

/// The rows of `data` (`d` wide) in a scrambled order (a fixed permutation).
fn shuffled(data: &[f64], d: usize) -> Vec<f64> {
    let n = data.len() / d;
    let mut out = Vec::with_capacity(data.len());
    for i in 0..n {
        let j = (i * 7919) % n;
        out.extend_from_slice(&data[j * d..(j + 1) * d]);
    }
    out
}

fn bench(c: &mut Criterion) {
    bench_order(c, "em_iteration_k20", &[4000, 16000, 64000], false);
    bench_order(c, "em_iteration_k20_shuffled", &[16000], true);
}

fn bench_order(c: &mut Criterion, name: &str, sizes: &[usize], shuffle: bool) {
    let mut group = c.benchmark_group(name);
    group.sample_size(20);
    for &d in &[3usize, 7] {
        for &n in sizes {
            let data = curve_data(n, d);
            let data = if shuffle { shuffled(&data, d) } else { data };
            let mut circ = vec![false; d];
            circ[d - 1] = true;
            let (init, _) = fit(
                &data,
                d,
                &circ,
                20,
                &FitOptions {
                    max_iterations: 5,
                    ..FitOptions::default()
                },
            )
            .unwrap();
            let one = FitOptions {
                max_iterations: 1,
                tolerance: 0.0,
                ..FitOptions::default()
            };
            group.bench_with_input(BenchmarkId::new(format!("d{d}"), n), &n, |b, _| {
                b.iter(|| black_box(fit_from(&init, &data, &one).unwrap().1.log_likelihood))
            });
        }
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
