//! One EM iteration (E- and M-step) of a full-covariance GMM, K = 20, on N = 4000 and 16000
//! samples of dimension D = 3 and 7 (a noisy closed curve with the phase as the last, circular
//! dimension — the shape of phase-EM's data).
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

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("em_iteration_k20");
    group.sample_size(20);
    for &d in &[3usize, 7] {
        for &n in &[4000usize, 16000] {
            let data = curve_data(n, d);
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
