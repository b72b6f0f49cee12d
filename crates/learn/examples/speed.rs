//! Learning time on 15-second rhythmic takes recorded at 1 kHz (six by default), default
//! settings.
//!
//! `cargo run --release -p reprise-learn --example speed [-- TAKES]`
#![allow(clippy::unwrap_used, clippy::expect_used)]

use reprise_learn::synth::{draw_takes, sample_takes, SynthOptions};
use reprise_learn::{learn, Demonstration, LearnOptions};
use std::time::Instant;

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(6);
    let takes = draw_takes(&SynthOptions::full_takes_15s(n), 1);
    let demos = sample_takes(&takes, 1000.0, 1).unwrap();
    let csv: Vec<String> = demos.iter().map(Demonstration::to_csv).collect();
    println!(
        "{} takes, {:?} rows",
        demos.len(),
        demos.iter().map(|d| d.len()).collect::<Vec<_>>()
    );
    let mut times = Vec::new();
    for _ in 0..5 {
        let t0 = Instant::now();
        let parsed: Vec<Demonstration> = csv
            .iter()
            .enumerate()
            .map(|(i, c)| {
                Demonstration::from_csv_bytes(format!("take{i}.csv"), c.as_bytes()).unwrap()
            })
            .collect();
        let t1 = Instant::now();
        let l = learn(&parsed, &LearnOptions::default(), &mut |_| {}).unwrap();
        let t2 = Instant::now();
        println!(
            "parse {:.0} ms, learn {:.0} ms (K = {:?}, iterations {:?})",
            (t1 - t0).as_secs_f64() * 1e3,
            (t2 - t1).as_secs_f64() * 1e3,
            l.report.components,
            l.skill.summary.iterations
        );
        times.push((t2 - t0).as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    println!("median parse+learn {:.0} ms", times[times.len() / 2] * 1e3);
}
