//! `reprise record`: teleoperation with recording.

use crate::devices;
use anyhow::{Context, Result};
use reprise_hal::Device;
use reprise_runtime::log::{read_log, LogHeader};
use reprise_runtime::supervisor::Supervisor;
use reprise_runtime::{
    clock_for, Config, ControlLoop, Recorder, RecorderConfig, RunLimit, TickInput, TickOutput,
};
use std::path::{Path, PathBuf};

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
}

/// The first `record-NNN.rlog` that does not exist in `dir`.
fn next_log_path(dir: &Path) -> PathBuf {
    (1..)
        .map(|n| dir.join(format!("record-{n:03}.rlog")))
        .find(|p| !p.exists())
        .unwrap_or_else(|| dir.join("record.rlog"))
}

/// Stop the loop on Ctrl-C (real-time runs).
fn stop_on_ctrl_c(control: std::sync::Arc<reprise_runtime::LoopControl>) {
    let _ = std::thread::Builder::new()
        .name("ctrl-c".into())
        .spawn(move || {
            if let Ok(rt) = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
            {
                if rt.block_on(tokio::signal::ctrl_c()).is_ok() {
                    control.stop();
                }
            }
        });
}

/// Run `reprise record`.
pub fn run(args: Args) -> Result<()> {
    let cfg = match &args.config {
        Some(p) => Config::load(p)?,
        None => Config::default(),
    };
    let dir = args
        .out
        .clone()
        .unwrap_or_else(|| cfg.recording.out_dir.clone());
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let path = next_log_path(&dir);
    let clock = clock_for(&cfg.control_loop);
    let is_virtual = clock.is_virtual();
    let mut devs = devices::build(&cfg, clock.time_source(), true)?;
    devs.master.start().context("cannot start the master")?;
    devs.slave.start().context("cannot start the slave")?;
    let supervisor = Supervisor::new(&cfg, devs.master.info(), devs.slave.info())?;
    let mut header = LogHeader::new(
        devs.master.info().clone(),
        devs.slave.info().clone(),
        cfg.control_loop.rate_hz,
        cfg.control_loop.pacing.as_str(),
    );
    // Virtual runs leave the wall-clock start out so that the same seed gives the same bytes.
    header.start_time_unix_ns = if is_virtual {
        None
    } else {
        LogHeader::now_unix_ns()
    };
    header.config = serde_json::to_value(&cfg)?;
    header.notes = args
        .notes
        .clone()
        .unwrap_or_else(|| cfg.recording.notes.clone());
    if devs.truth.is_some() {
        header.aux_names = [
            "operator-phase-rad",
            "operator-take-in-progress",
            "operator-take-progress-rad",
            "operator-action-index",
        ]
        .map(String::from);
    }
    let (recorder, sink) = Recorder::create(&path, &header, &RecorderConfig::from(&cfg.recording))?;
    let lp = ControlLoop::new(
        devs.master,
        devs.slave,
        supervisor,
        clock,
        cfg.control_loop.clone(),
    )
    .with_recorder(sink);
    let control = lp.control();
    let truth = devs.truth.clone();
    let stop = control.clone();
    // The probe records the simulated operator's ground truth and ends the run, inside the loop
    // (deterministically), when the operator's script is done.
    let lp = lp.with_probe(move |_: &TickInput, _: &TickOutput| match &truth {
        Some(t) => {
            if t.finished() {
                stop.stop();
            }
            [
                t.phase_rad(),
                f64::from(u8::from(t.take_in_progress())),
                t.take_progress_rad(),
                t.action_index() as f64,
            ]
        }
        None => [0.0; 4],
    });
    if !is_virtual {
        stop_on_ctrl_c(control.clone());
    }
    let limit = RunLimit {
        max_ticks: None,
        max_duration_s: args.duration,
    };
    tracing::info!(path = %path.display(), "recording");
    let (lp, stats) = lp.spawn(limit)?.join()?;
    let (mut master, mut slave, _, _) = lp.into_parts();
    let _ = slave.disable();
    let _ = master.disable();
    let report = recorder.finish(Some(stats.summary()))?;
    let log = read_log(&path)?;
    if args.json {
        let out = serde_json::json!({
            "log": path, "ticks": stats.ticks, "frames_written": report.frames_written,
            "frames_dropped": report.frames_dropped, "takes": log.takes, "stats": stats.summary(),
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
            report.frames_dropped,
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
