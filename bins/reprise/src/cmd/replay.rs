//! `reprise replay`: play a recorded take back on the slave.

use anyhow::{Context, Result};
use reprise_cell::devices;
use reprise_hal::{Device, Slave};
use reprise_runtime::log::{read_log, LogHeader};
use reprise_runtime::replay::{Replay, ReplayConfig};
use reprise_runtime::supervisor::{Command, Supervisor};
use reprise_runtime::{clock_for, ControlLoop, Recorder, RecorderConfig, RunLimit};
use std::path::PathBuf;

/// Play a recorded take's slave trajectory back on the slave, through the supervisor and its
/// safety layer: first a minimum-jerk approach at bounded speed to the take's first point, then
/// the take at `--speed` times its recorded speed, then the supervisor's `on_finish` behaviour.
/// The master is not driven. With `--out DIR` the replay run is itself recorded.
///
/// Example: `reprise replay --config cell.toml recordings/record-001.rlog --take 2 --speed 0.5`
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Configuration file (TOML); default: the built-in defaults (simulated devices).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// The log holding the take.
    pub log: PathBuf,
    /// Take number (0-based, as `reprise inspect` lists them).
    #[arg(long, default_value_t = 0)]
    pub take: usize,
    /// Playback speed factor (1 = as recorded).
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// Peak approach speed to the first point, m/s.
    #[arg(long, default_value_t = 0.05)]
    pub approach_speed: f64,
    /// Record the replay run into this directory.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

/// Run `reprise replay`.
pub fn run(args: Args) -> Result<()> {
    let cfg = super::load_config(args.config.as_deref())?;
    let log = read_log(&args.log)?;
    if let Some(w) = log.recovery.damage_summary() {
        eprintln!("WARNING: {}: {w}", args.log.display());
    }
    let frames = log.take_frames(args.take)?;
    let clock = clock_for(&cfg.control_loop);
    let mut devs = devices::build(&cfg, clock.time_source(), false)?;
    devs.start()?;
    let rcfg = ReplayConfig {
        speed: args.speed,
        approach_speed_mps: args.approach_speed,
        ..ReplayConfig::default()
    };
    let replay = Replay::from_frames(frames, rcfg, devs.slave.info())?;
    let here = devs
        .slave
        .read()
        .context("cannot read the slave")?
        .position_m;
    let total_s = replay.approach_duration_s(&here) + replay.play_duration_s() + 1.0;
    let mut supervisor = Supervisor::new(cfg.sections(), devs.master.info(), devs.slave.info())?;
    supervisor.set_replay(Box::new(replay));
    supervisor
        .submit(Command::Replay)
        .map_err(|e| anyhow::anyhow!("cannot queue the replay: {e}"))?;
    let mut lp = ControlLoop::new(
        devs.master,
        devs.slave,
        supervisor,
        clock,
        cfg.control_loop.clone(),
    );
    let mut recorder = None;
    if let Some(dir) = &args.out {
        std::fs::create_dir_all(dir)?;
        let path = (1..)
            .map(|n| dir.join(format!("replay-{n:03}.rlog")))
            .find(|p| !p.exists())
            .unwrap_or_default();
        let mut header = LogHeader::new(
            lp.master_mut().info().clone(),
            lp.slave_mut().info().clone(),
            cfg.control_loop.rate_hz,
            cfg.control_loop.pacing.as_str(),
        );
        header.config = serde_json::to_value(&cfg)?;
        header.notes = format!(
            "replay of take {} of {} at speed {}",
            args.take,
            args.log.display(),
            args.speed
        );
        let (rec, sink) = Recorder::create(&path, &header, &RecorderConfig::from(&cfg.recording))?;
        lp = lp.with_recorder(sink);
        recorder = Some(rec);
    }
    println!(
        "replaying take {} ({:.2} s at speed {}) from {}",
        args.take,
        log.takes
            .get(args.take)
            .map(|t| t.duration_s())
            .unwrap_or(0.0),
        args.speed,
        args.log.display()
    );
    let (lp, stats) = lp.spawn(RunLimit::duration_s(total_s))?.join()?;
    let mode = lp.handler().mode();
    let (mut master, mut slave, _, _) = lp.into_parts();
    let _ = slave.disable();
    let _ = master.disable();
    println!(
        "{} ticks, {} overruns, final mode {}",
        stats.ticks,
        stats.overruns,
        mode.as_str()
    );
    if let Some(rec) = recorder {
        let r = rec.finish(Some(stats.summary()))?;
        println!("recorded the replay to {}", r.path.display());
    }
    Ok(())
}
