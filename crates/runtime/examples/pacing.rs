//! Wall-clock pacing of the loop on this machine: runs the loop on the monotonic clock at 1 kHz
//! with the fake devices and an idle handler, for each pacing mode, and prints the period and
//! wake-latency quantiles, overruns and periods over 2 ms.
//!
//! `cargo run --release -p reprise-runtime --example pacing -- [SECONDS] [MODE...]`
//! Modes: sleep, spin, sleep-fifo, spin-fifo (FIFO modes also mlockall; they need the permission).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use reprise_hal::VirtualTime;
use reprise_runtime::clock::MonotonicClock;
use reprise_runtime::config::{LoopConfig, Pacing, RealtimeConfig};
use reprise_runtime::fake::fake_pair_on;
use reprise_runtime::{ControlLoop, Events, Mode, RunLimit, TickHandler, TickInput, TickOutput};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

struct Idle;
impl TickHandler for Idle {
    fn tick(&mut self, _: &TickInput, _: &mut Events) -> TickOutput {
        TickOutput::idle(Mode::Disabled)
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let seconds: f64 = args.first().and_then(|s| s.parse().ok()).unwrap_or(10.0);
    let mut modes: Vec<&str> = args.iter().skip(1).map(String::as_str).collect();
    if modes.is_empty() {
        modes = vec!["sleep", "spin", "sleep-fifo", "spin-fifo"];
    }
    println!("| pacing | s | ticks | period p50 | p99 | p99.9 | max | late p50 | late p99 | late p99.9 | late max | overruns | periods > 2 ms | realtime |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    for mode in modes {
        let fifo = mode.ends_with("-fifo");
        let spin_us = if mode.starts_with("spin") { 200 } else { 0 };
        let cfg = LoopConfig {
            pacing: if spin_us > 0 {
                Pacing::Spin
            } else {
                Pacing::Sleep
            },
            spin_us,
            realtime: RealtimeConfig {
                fifo_priority: fifo.then_some(80),
                mlockall: fifo,
                cpu: None,
            },
            ..LoopConfig::default()
        };
        let (m, s) = fake_pair_on(&VirtualTime::new());
        let over_2ms = Arc::new(AtomicU64::new(0));
        let (count, mut prev) = (over_2ms.clone(), None::<f64>);
        let lp = ControlLoop::new(
            m,
            s,
            Idle,
            Box::new(MonotonicClock::new(spin_us * 1_000)),
            cfg,
        )
        .with_probe(move |i: &TickInput, _: &TickOutput| {
            if prev.is_some_and(|p| i.t_s - p > 2e-3) {
                count.fetch_add(1, Ordering::Relaxed);
            }
            prev = Some(i.t_s);
            [0.0; 4]
        });
        let (_, st) = lp
            .spawn(RunLimit::duration_s(seconds))
            .unwrap()
            .join()
            .unwrap();
        let (p, l) = (st.period.summary(), st.latency.summary());
        let us = |ns: u64| ns as f64 / 1e3;
        let rt = format!(
            "fifo {} mlock {}",
            if st.realtime.fifo.obtained() {
                "yes"
            } else if fifo {
                "REFUSED"
            } else {
                "-"
            },
            if st.realtime.mlockall.obtained() {
                "yes"
            } else if fifo {
                "REFUSED"
            } else {
                "-"
            }
        );
        println!(
            "| {mode} | {seconds} | {} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {} | {} | {rt} |",
            st.ticks,
            us(p.p50_ns),
            us(p.p99_ns),
            us(p.p999_ns),
            us(p.max_ns),
            us(l.p50_ns),
            us(l.p99_ns),
            us(l.p999_ns),
            us(l.max_ns),
            st.overruns,
            over_2ms.load(Ordering::Relaxed)
        );
    }
}
