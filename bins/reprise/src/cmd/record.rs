//! `reprise record`: teleoperation with recording.

use anyhow::Result;
use reprise_cell::devices;
use reprise_cell::session::{Idle, Session};
use reprise_runtime::log::read_log;
use reprise_runtime::{clock_for, RunLimit};
use std::path::PathBuf;

/// Teleoperate with recording: every tick (states, commands sent, mode, events) goes to a log.
///
/// Builds the devices of the configuration (by default the simulated Omni and Premium 1.5A with
/// the simulated operator, who performs five demonstration takes and then stops; runs on
/// virtual time, so it takes seconds on any machine), runs the 1 kHz loop with the supervisor
/// in teleoperation, and writes `DIR/record-NNN.rlog`. The primary stylus button starts and
/// stops a take. On hardware the run ends with Ctrl-C or `--duration`.
///
/// Example: `reprise record --config cell.toml --out recordings --duration 60`
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Configuration file (TOML); default: the built-in defaults (`reprise config --default`).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Directory of the log (created if missing); default: `[recording] out_dir`.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Stop after this many seconds of loop time.
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    /// Notes stored in the log header (default: `[recording] notes`).
    #[arg(long)]
    pub notes: Option<String>,
    /// Print the result as JSON.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub live: super::LiveArgs,
}

/// Stop the loop on the operator's stop request (real-time runs): Ctrl-C or SIGTERM (Windows:
/// Ctrl-C, Ctrl-Break, closing the console).
pub(crate) fn stop_on_request(control: std::sync::Arc<reprise_runtime::LoopControl>) {
    let _ = std::thread::Builder::new()
        .name("ctrl-c".into())
        .spawn(move || {
            if let Ok(rt) = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
            {
                if rt.block_on(crate::stop_signal::requested()).is_ok() {
                    control.stop();
                }
            }
        });
}

/// Run `reprise record`.
pub fn run(args: Args) -> Result<()> {
    let cfg = super::load_config(args.config.as_deref())?;
    let path = super::new_log_path(args.out.as_deref(), &cfg, "record")?;
    let clock = clock_for(&cfg.control_loop);
    let is_virtual = clock.is_virtual();
    super::confirm_encoder_reset(&reprise_cell::bringup::encoder_reset_prompts(&cfg))?;
    let mut devs = devices::build(&cfg, clock.time_source(), true)?;
    devs.start()?;
    for w in devs.warnings() {
        eprintln!("warning: {w}");
    }
    let notes = args
        .notes
        .clone()
        .unwrap_or_else(|| cfg.recording.notes.clone());
    let mut session = Session::new(&cfg, devs, clock, &path, &notes)?;
    let live = args.live.start(&cfg)?;
    if let Some(l) = &live {
        session.set_live(l.tap());
    }
    if !is_virtual {
        stop_on_request(session.control());
    }
    let limit = RunLimit {
        max_ticks: None,
        max_duration_s: args.duration,
    };
    tracing::info!(path = %path.display(), "recording");
    // The session ends, inside the loop (deterministically), when a simulated operator's script
    // is done; with a person at the stylus, at the limit or on Ctrl-C.
    let out = session.run(Idle, limit, &mut |_| {});
    super::finish_live(live);
    let out = out?;
    let stats = &out.stats;
    let log = read_log(&path)?;
    if args.json {
        let out = serde_json::json!({
            "log": path, "ticks": stats.ticks, "frames_written": out.frames_written,
            "frames_dropped": out.frames_dropped, "takes": log.takes, "stats": stats,
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!(
            "recorded {} ticks ({:.1} s) to {}",
            stats.ticks,
            stats.ticks as f64 / cfg.control_loop.rate_hz,
            path.display()
        );
        println!(
            "{} take(s), {} frame(s) dropped, {} overrun(s)",
            log.takes.len(),
            out.frames_dropped,
            stats.overruns
        );
        for t in &log.takes {
            println!(
                "  take {}: ticks {}..={} ({:.2} s){}",
                t.index,
                t.start_tick,
                t.end_tick,
                t.duration_s(),
                if t.stopped { "" } else { ", not stopped" }
            );
        }
    }
    Ok(())
}
