//! DTW of two 3-D series of 1 000, 4 000 and 8 000 samples: distance only, with the warping path
//! in a reused workspace, and with the path in a fresh workspace per call (allocation included,
//! as dtaidistance does).
//!
//! Data: two smooth closed 3-D curves of the peg-in-hole kind (a loop with a vertical dip), the
//! second one traversed with a non-uniform speed profile and a small spatial offset, so the
//! optimal path is far from the diagonal. Reference point: dtaidistance's C implementation
//! takes about 0.3 s for 8 000 samples without the path and 0.7 s with it on the project's
//! machine; the target is at least 3× faster with the path (`bench/run.sh` measures both sides
//! on the same data, docs/performance.md). `REPRISE_SIMD=baseline` times the portable kernel instead of AVX-512.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use reprise_learn::dtw::{DtwOptions, DtwWorkspace, Series};
use std::hint::black_box;

fn take(n: usize, warp: f64, offset: f64) -> Vec<f64> {
    (0..n)
        .flat_map(|i| {
            let u = i as f64 / n as f64;
            // Phase with a speed profile: phi(u) = u + warp·sin(2πu)/(2π).
            let phi =
                u + warp * (2.0 * std::f64::consts::PI * u).sin() / (2.0 * std::f64::consts::PI);
            let a = 2.0 * std::f64::consts::PI * phi;
            [
                0.05 * a.cos() + offset,
                0.03 * (2.0 * a).sin(),
                0.02 * (3.0 * a).cos().max(0.0),
            ]
        })
        .collect()
}

fn bench_dtw(c: &mut Criterion) {
    let mut group = c.benchmark_group("dtw_3d");
    group.sample_size(10);
    let mut ws = DtwWorkspace::new();
    for n in [1000usize, 4000, 8000] {
        let a = take(n, 0.0, 0.0);
        let b = take(n, 0.6, 0.002);
        let (sa, sb) = (Series::new(&a, 3).unwrap(), Series::new(&b, 3).unwrap());
        let o = DtwOptions::default();
        group.throughput(Throughput::Elements((n * n) as u64));
        group.bench_with_input(BenchmarkId::new("distance", n), &n, |bch, _| {
            bch.iter(|| ws.distance(black_box(sa), black_box(sb), &o).unwrap())
        });
        group.bench_with_input(BenchmarkId::new("path", n), &n, |bch, _| {
            bch.iter(|| {
                ws.align(black_box(sa), black_box(sb), &o)
                    .unwrap()
                    .path
                    .len()
            })
        });
        // A fresh workspace per call: what a one-off call costs, allocation included.
        group.bench_with_input(BenchmarkId::new("path_fresh_workspace", n), &n, |bch, _| {
            bch.iter(|| {
                DtwWorkspace::new()
                    .align(black_box(sa), black_box(sb), &o)
                    .unwrap()
                    .path
                    .len()
            })
        });
    }
    let a = take(8000, 0.0, 0.0);
    let b = take(8000, 0.6, 0.002);
    let (sa, sb) = (Series::new(&a, 3).unwrap(), Series::new(&b, 3).unwrap());
    group.throughput(Throughput::Elements(8000 * 8000));
    group.bench_function("path_band_800/8000", |bch| {
        let o = DtwOptions::default().with_band(800);
        bch.iter(|| {
            ws.align(black_box(sa), black_box(sb), &o)
                .unwrap()
                .path
                .len()
        })
    });
    group.finish();
}

criterion_group!(benches, bench_dtw);
criterion_main!(benches);
