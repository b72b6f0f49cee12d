//! `reprise run`: the supervisor with the configured devices, the skill loaded, the command
//! socket open.

use crate::devices;
use anyhow::{Context, Result};
use reprise::demo::{autonomous_runs, holes_per_window, switches};
use reprise_hal::Device;
use reprise_runtime::command_socket::CommandSocket;
use reprise_runtime::executor::LearnedSkill;
use reprise_runtime::log::{read_log, LogHeader};
use reprise_runtime::supervisor::{Command, Supervisor};
use reprise_runtime::{
    clock_for, Config, ControlLoop, Mode, Recorder, RecorderConfig, RunLimit, TickInput, TickOutput,
};
use reprise_sim::{OperatorConfig, WorldConfig};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Run a learned skill on the slave under the supervisor, with the operator able to take over.
///
/// Builds the configured devices, loads the skill, and runs the 1 kHz loop on its own thread
/// with the supervisor (teleoperation at startup), the command socket (a Unix socket of mode
/// 0600, DIR/reprise-command.sock, path printed; TCP only with a token file, see --socket) and
/// a recorder writing DIR/run-NNN.rlog. Commands on
/// the socket (newline-delimited JSON, docs/command-socket.md): status, engage, disengage,
/// start {cycles}, stop, hold, subscribe.
///
/// With the simulated devices (the default configuration) a scripted operator shows the whole
/// cycle on any machine, on virtual time: teleoperation, the operator lets go and the skill is
/// started for N cycles (as `{"cmd":"start","cycles":N}` would), the operator grabs the stylus
/// and pushes part-way through cycle ⌈N/2⌉ (takeover → teleoperation, bumpless), moves the slave
/// aside and lets go again, and the skill is restarted from there for the remaining cycles. The
/// summary counts the holes each complete cycle entered. With real devices the run lasts until
/// Ctrl-C or --duration.
///
/// Example:
///
///   reprise learn --kind rhythmic --out peg.rskill takes/*.csv
///
///   reprise run --config cell.toml --skill peg.rskill --cycles 3
#[derive(Debug, clap::Args)]
#[command(verbatim_doc_comment)]
pub struct Args {
    /// Configuration file (TOML); default: the built-in defaults (`reprise config --default`).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// The skill file (`reprise learn --out`).
    #[arg(long, value_name = "SKILL")]
    pub skill: PathBuf,
    /// Complete autonomous cycles of the simulated operator's session (a real operator sends
    /// `start` with the cycles they want).
    #[arg(long, value_name = "N", default_value_t = 2)]
    pub cycles: u32,
    /// Directory of the log (created if missing); default: `[recording] out_dir`.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Stop after this many seconds of loop time.
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
    /// Where the command socket listens (overrides `[supervisor.socket] listen`): `unix:PATH`, or
    /// `tcp:ADDR`, which needs --socket-token.
    #[arg(long, value_name = "SPEC")]
    pub socket: Option<String>,
    /// File (mode 0600) of the token a TCP client must send first (overrides
    /// `[supervisor.socket] token_file`).
    #[arg(long, value_name = "FILE")]
    pub socket_token: Option<PathBuf>,
}

#[derive(Debug, Serialize)]
struct RunSummary {
    log: PathBuf,
    socket: Option<String>,
    clock: String,
    loop_s: f64,
    hand_overs: Vec<HandOver>,
    complete_cycles: usize,
    takeovers: usize,
    trips: usize,
    worst_jump_m: f64,
    loop_stats: reprise_runtime::stats::StatsSummary,
}

#[derive(Debug, Serialize)]
struct HandOver {
    start_m: [f64; 3],
    ended_by: String,
    holes_per_cycle: Option<Vec<usize>>,
}

fn next_log_path(dir: &Path) -> PathBuf {
    (1..)
        .map(|n| dir.join(format!("run-{n:03}.rlog")))
        .find(|p| !p.exists())
        .unwrap_or_else(|| dir.join("run.rlog"))
}

/// Runs `reprise run`.
pub fn run(args: Args) -> Result<()> {
    let mut cfg = match &args.config {
        Some(p) => Config::load(p)?,
        None => Config::default(),
    };
    let skill = reprise_learn::skill_file::load(&args.skill)
        .with_context(|| format!("cannot load the skill {}", args.skill.display()))?;
    let primitive = LearnedSkill::new(&skill)?;
    let simulated = cfg.master.backend == reprise_runtime::config::Backend::Sim;
    if simulated && !cfg.simulation.operator.contains_key("script") {
        let world: WorldConfig = toml::Value::Table(cfg.simulation.world.clone())
            .try_into()
            .context("invalid [simulation.world]")?;
        let mut table = cfg.simulation.operator.clone();
        table.remove("script");
        let op: OperatorConfig = toml::Value::Table(table)
            .try_into()
            .context("invalid [simulation.operator]")?;
        let script = reprise::demo::takeover_script(
            &cfg,
            &world,
            &op,
            skill.reference_period_s,
            args.cycles.max(1),
        );
        cfg.simulation.operator.insert(
            "script".into(),
            toml::Value::try_from(&script).context("cannot express the operator's script")?,
        );
    }
    let dir = args
        .out
        .clone()
        .unwrap_or_else(|| cfg.recording.out_dir.clone());
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let path = next_log_path(&dir);
    let clock = clock_for(&cfg.control_loop);
    let is_virtual = clock.is_virtual();
    let devs = devices::build(&cfg, clock.time_source(), true)?;
    let (mut master, mut slave, truth) = (devs.master, devs.slave, devs.truth);
    let links = devs.links;
    master.start().context("cannot start the master")?;
    slave.start().context("cannot start the slave")?;
    let mut supervisor = Supervisor::new(&cfg, master.info(), slave.info())?;
    supervisor.set_skill(Box::new(primitive))?;
    let sender = supervisor.command_sender();
    let board = supervisor.status_board();

    // The command socket, on a tokio runtime of its own thread next to the loop.
    let socket = CommandSocket::new(
        sender.clone(),
        board,
        cfg.supervisor.socket.status_interval_ms,
    );
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .context("cannot start the async runtime of the command socket")?;
    let mut socket_cfg = cfg.supervisor.socket.clone();
    if let Some(s) = &args.socket {
        socket_cfg.listen = s.clone();
    }
    if let Some(t) = &args.socket_token {
        socket_cfg.token_file = Some(t.clone());
    }
    let listener = rt
        .block_on(CommandSocket::bind(&socket_cfg, &dir))
        .context("cannot open the command socket (is another `reprise run` using it? set --socket or [supervisor.socket] listen)")?;
    let socket_addr = Some(listener.describe().to_owned());
    if let Some(a) = &socket_addr {
        eprintln!("command socket on {a} (newline-delimited JSON, e.g. {{\"cmd\":\"status\"}})");
    }
    let socket_task = rt.spawn(socket.serve(listener));

    let mut hdr = LogHeader::new(
        master.info().clone(),
        slave.info().clone(),
        cfg.control_loop.rate_hz,
        clock.name(),
    );
    if is_virtual {
        hdr.start_time_unix_ns = None;
    }
    hdr.config = serde_json::to_value(&cfg)?;
    hdr.notes = format!("reprise run: {}", args.skill.display());
    let (recorder, sink) = Recorder::create(&path, &hdr, &RecorderConfig::from(&cfg.recording))
        .with_context(|| format!("cannot create the log {}", path.display()))?;
    let lp = ControlLoop::new(master, slave, supervisor, clock, cfg.control_loop.clone())
        .with_recorder(sink);
    let stop = lp.control();
    // The scripted operator's session (simulation): start the skill whenever the operator has
    // let go in teleoperation, twice; stop when the second hand-over has ended.
    let cycles = args.cycles.max(1);
    let second = cycles - cycles.div_ceil(2) + 1;
    let mut stage = 0u8;
    let scripted = truth.clone();
    let lp = lp.with_probe(move |_: &TickInput, out: &TickOutput| {
        if let Some(t) = &scripted {
            let auto = matches!(
                out.mode,
                Mode::AutoStarting | Mode::AutoRunning | Mode::AutoFinishing
            );
            match stage {
                0 | 3 if !t.gripping() && out.mode == Mode::TeleopEngaged => {
                    let n = if stage == 0 { cycles } else { second };
                    // A full inbox would be retried at the next tick.
                    stage += u8::from(sender.send(Command::Start { cycles: Some(n) }).is_ok());
                }
                0 | 3 if matches!(out.mode, Mode::Disabled) => {
                    let _ = sender.send(Command::Engage);
                }
                1 | 4 if auto => stage += 1,
                2 if !auto => stage = 3,
                5 if !auto => stop.stop(),
                _ => {}
            }
            if t.finished() {
                stop.stop();
            }
        }
        [0.0; 4]
    });
    if !is_virtual {
        let c = lp.control();
        // Detached: the task ends with the runtime.
        drop(rt.spawn(async move {
            if tokio::signal::ctrl_c().await.is_ok() {
                c.stop();
            }
        }));
    }
    let limit = match (args.duration, &truth) {
        (Some(s), _) => RunLimit::duration_s(s),
        // A bound for the scripted session: two hand-overs of `cycles` cycles and the script.
        (None, Some(_)) => {
            RunLimit::duration_s(skill.reference_period_s * f64::from(cycles) * 6.0 + 60.0)
        }
        (None, None) => RunLimit::until_stopped(),
    };
    let (lp, stats) = lp
        .spawn(limit)?
        .join()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    socket_task.abort();
    drop(rt);
    let (mut master, mut slave, _, _) = lp.into_parts();
    let _ = slave.disable();
    let _ = master.disable();
    let summary_stats = stats.summary();
    recorder.finish(Some(summary_stats.clone()))?;
    drop(links);

    let log = read_log(&path)?;
    let world: Option<WorldConfig> = if simulated {
        toml::Value::Table(cfg.simulation.world.clone())
            .try_into()
            .ok()
    } else {
        None
    };
    let runs = autonomous_runs(&log.frames);
    let mut hand_overs = Vec::new();
    for (frames, ended_by) in &runs {
        let start = frames
            .first()
            .map(|f| f.slave.position_m)
            .unwrap_or_default();
        let holes = match &world {
            Some(w) => Some(holes_per_window(frames, skill.reference_period_s, w)?),
            None => None,
        };
        hand_overs.push(HandOver {
            start_m: [start.x, start.y, start.z],
            ended_by: ended_by.clone(),
            holes_per_cycle: holes,
        });
    }
    let sw = switches(&log.frames, cfg.supervisor.transfer_blend_s);
    let summary = RunSummary {
        log: path.clone(),
        socket: socket_addr,
        clock: log.header.clock.clone(),
        loop_s: log.frames.last().map(|f| f.time_s()).unwrap_or(0.0),
        complete_cycles: hand_overs
            .iter()
            .filter_map(|h| h.holes_per_cycle.as_ref().map(Vec::len))
            .sum(),
        hand_overs,
        takeovers: sw.iter().filter(|s| s.cause == "takeover").count(),
        trips: sw.iter().filter(|s| s.cause.starts_with("trip")).count(),
        worst_jump_m: sw
            .iter()
            .filter(|s| s.cause != "startup")
            .filter_map(|s| s.jump_m)
            .fold(0.0, f64::max),
        loop_stats: summary_stats,
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
        return Ok(());
    }
    println!(
        "{} s of loop time ({}), log {}",
        format_args!("{:.1}", summary.loop_s),
        summary.clock,
        summary.log.display()
    );
    for (i, h) in summary.hand_overs.iter().enumerate() {
        println!(
            "hand-over {}: from ({:.1}, {:.1}, {:.1}) mm, ended by {}{}",
            i + 1,
            h.start_m[0] * 1e3,
            h.start_m[1] * 1e3,
            h.start_m[2] * 1e3,
            h.ended_by,
            h.holes_per_cycle
                .as_ref()
                .map(|v| format!("; holes per complete cycle {v:?}"))
                .unwrap_or_default()
        );
    }
    let s = &summary.loop_stats;
    println!(
        "{} takeover(s), {} trip(s), worst commanded-position jump at a switch {:.4} mm",
        summary.takeovers,
        summary.trips,
        summary.worst_jump_m * 1e3
    );
    println!(
        "loop: {} ticks, {} overruns, period p50/p99/max {}/{}/{} µs, compute p50/p99/max {:.1}/{:.1}/{:.1} µs",
        s.ticks,
        s.overruns,
        s.period.p50_ns / 1000,
        s.period.p99_ns / 1000,
        s.period.max_ns / 1000,
        s.compute.p50_ns as f64 * 1e-3,
        s.compute.p99_ns as f64 * 1e-3,
        s.compute.max_ns as f64 * 1e-3
    );
    Ok(())
}
