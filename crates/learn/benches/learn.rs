//! The whole default `learn` (rhythmic, our method, K chosen by BIC) on four and on six
//! synthetic 15-s one-cycle takes at 1 kHz (`SynthOptions::full_takes_15s`, the `speed`
//! example's set: 60 004 and 90 006 rows), from parsed demonstrations, and with the CSV parse
//! included (what `reprise learn` does with files already read). Target: six takes under
//! 0.5 s, so that the cell can re-learn between two cycles.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use reprise_learn::synth::{draw_takes, sample_takes, SynthOptions};
use reprise_learn::{learn, Demonstration, LearnOptions};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("learn_default_15s_takes_1khz");
    group.sample_size(10);
    for takes in [4, 6] {
        let demos = sample_takes(
            &draw_takes(&SynthOptions::full_takes_15s(takes), 1),
            1000.0,
            1,
        )
        .unwrap();
        let csv: Vec<String> = demos.iter().map(Demonstration::to_csv).collect();
        group.bench_with_input(BenchmarkId::new("learn", takes), &demos, |b, demos| {
            b.iter(|| black_box(learn(demos, &LearnOptions::default(), &mut |_| {}).unwrap()))
        });
        group.bench_with_input(
            BenchmarkId::new("parse_and_learn", takes),
            &csv,
            |b, csv| {
                b.iter(|| {
                    let parsed: Vec<Demonstration> = csv
                        .iter()
                        .enumerate()
                        .map(|(i, c)| {
                            Demonstration::from_csv_bytes(format!("take{i}.csv"), c.as_bytes())
                                .unwrap()
                        })
                        .collect();
                    black_box(learn(&parsed, &LearnOptions::default(), &mut |_| {}).unwrap())
                })
            },
        );
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
