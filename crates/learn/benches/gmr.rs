//! One GMR query: phase in, six outputs out, K = 20 — the per-tick cost of a skill.
//!
//! Data: a 7-D mixture fitted to a noisy closed curve `[f1..f6](s)` over `s ∈ [0, 2π)`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use criterion::{criterion_group, criterion_main, Criterion};
use reprise_learn::{fit, FitOptions, GmrQuery};
use std::hint::black_box;

fn curve_data(n: usize) -> Vec<f64> {
    let mut out = Vec::with_capacity(n * 7);
    for i in 0..n {
        let s = std::f64::consts::TAU * i as f64 / n as f64;
        for j in 0..6 {
            out.push(
                ((j + 1) as f64 * s).sin()
                    + 0.01 * ((i * 7919 + j * 104_729) % 1000) as f64 / 1000.0,
            );
        }
        out.push(s);
    }
    out
}

fn bench(c: &mut Criterion) {
    let data = curve_data(4000);
    let mut circ = vec![false; 7];
    circ[6] = true;
    let (gmm, _) = fit(
        &data,
        7,
        &circ,
        20,
        &FitOptions {
            max_iterations: 50,
            ..FitOptions::default()
        },
    )
    .unwrap();
    let q = GmrQuery::new(&gmm, 6, &[0, 1, 2, 3, 4, 5]).unwrap();
    let mut out = [0.0; 6];
    let mut s = 0.0;
    c.bench_function("gmr_query_k20_6out", |b| {
        b.iter(|| {
            s = (s + 0.001) % std::f64::consts::TAU;
            q.query(black_box(s), &mut out);
            black_box(out[0])
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
