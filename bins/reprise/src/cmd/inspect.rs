//! `reprise inspect`: what a log holds.

use anyhow::Result;
use reprise_runtime::log::read_log;
use std::path::PathBuf;

/// Show a log: header (software, devices, clock, start time, notes), takes with their ticks and
/// durations, loop statistics (period and compute p50/p99/p99.9/max, overruns, device errors)
/// and how much of the file was recovered (dropped bytes of a cut-off file, dropped frames).
///
/// Example: `reprise inspect recordings/record-001.rlog --json`
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The log file.
    pub log: PathBuf,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

fn us(ns: u64) -> f64 {
    ns as f64 * 1e-3
}

/// Run `reprise inspect`.
pub fn run(args: Args) -> Result<()> {
    let log = read_log(&args.log)?;
    if let Some(w) = log.recovery.damage_summary() {
        eprintln!("WARNING: {}: {w}", args.log.display());
    }
    let h = &log.header;
    if args.json {
        let out = serde_json::json!({
            "header": h, "frames": log.frames.len(), "takes": log.takes,
            "trailer": log.trailer, "recovery": log.recovery,
            "first_tick": log.frames.first().map(|f| f.tick), "last_tick": log.frames.last().map(|f| f.tick),
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(());
    }
    println!("log       {}", args.log.display());
    println!("software  {}", h.software);
    println!("clock     {} at {} Hz", h.clock, h.rate_hz);
    match h.start_time_unix_ns {
        Some(ns) => println!("started   {ns} ns after the Unix epoch"),
        None => println!("started   (not recorded: virtual time)"),
    }
    println!(
        "master    {} ({:?}, {})",
        h.master.name, h.master.model, h.master.backend
    );
    println!(
        "slave     {} ({:?}, {})",
        h.slave.name, h.slave.model, h.slave.backend
    );
    if !h.notes.is_empty() {
        println!("notes     {}", h.notes);
    }
    let span = match (log.frames.first(), log.frames.last()) {
        (Some(a), Some(b)) => format!(
            "ticks {}..={}, {:.3} s",
            a.tick,
            b.tick,
            (b.time_ns - a.time_ns) as f64 * 1e-9
        ),
        _ => "no frame".into(),
    };
    println!("frames    {} ({span})", log.frames.len());
    println!("takes     {}", log.takes.len());
    for t in &log.takes {
        println!(
            "  take {:>3}: ticks {}..={}, {:.3} s, {} frames{}{}",
            t.index,
            t.start_tick,
            t.end_tick,
            t.duration_s(),
            t.frames,
            if t.frames_missing > 0 {
                format!(", {} missing", t.frames_missing)
            } else {
                String::new()
            },
            if t.stopped {
                ""
            } else {
                ", not stopped (log ended)"
            }
        );
    }
    match &log.trailer {
        Some(tr) => {
            println!(
                "recorder  {} frames written, {} dropped",
                tr.frames_written, tr.frames_dropped
            );
            if let Some(s) = &tr.stats {
                println!(
                    "loop      {} ticks, {} overruns, {} device-pacing timeouts",
                    s.ticks, s.overruns, s.device_timeouts
                );
                for (name, q) in [
                    ("period", &s.period),
                    ("compute", &s.compute),
                    ("latency", &s.latency),
                ] {
                    println!(
                        "  {name:<8} p50 {:.1} µs  p99 {:.1} µs  p99.9 {:.1} µs  max {:.1} µs",
                        us(q.p50_ns),
                        us(q.p99_ns),
                        us(q.p999_ns),
                        us(q.max_ns)
                    );
                }
                println!(
                    "  errors   master read {} write {}, slave read {} write {}; events dropped {}",
                    s.master.read_errors,
                    s.master.write_errors,
                    s.slave.read_errors,
                    s.slave.write_errors,
                    s.events_dropped
                );
                println!("  realtime {:?}", s.realtime);
            }
        }
        None => println!(
            "recorder  no trailer: the run did not end cleanly (killed or still recording)"
        ),
    }
    let r = &log.recovery;
    println!(
        "recovery  {} valid bytes, {} dropped ({:?}), {} damaged range(s) skipped",
        r.bytes_valid,
        r.bytes_dropped,
        r.stop,
        r.skipped.len()
    );
    Ok(())
}
