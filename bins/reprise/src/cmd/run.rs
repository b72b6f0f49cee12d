//! `reprise run`: the supervisor with the configured devices, the skill loaded, the command
//! socket open.

use anyhow::{Context, Result};
use reprise_cell::analysis::{segments, switch_counts, switches};
use reprise_cell::session::{HandOver, Idle, Session};
use reprise_cell::{devices, DeviceConfig};
use reprise_runtime::command_socket::CommandSocket;
use reprise_runtime::log::read_log;
use reprise_runtime::{clock_for, RunLimit};
use serde::Serialize;
use std::path::PathBuf;

/// Run a learned skill on the slave under the supervisor, with the operator able to take over.
///
/// Builds the configured devices, loads the skill, and runs the 1 kHz loop on its own thread
/// with the supervisor (teleoperation at startup), the command socket (a Unix socket of mode
/// 0600, DIR/reprise-command.sock, path printed; TCP only with a token file, see --socket) and
/// a recorder writing DIR/run-NNN.rlog. Commands on
/// the socket (newline-delimited JSON, docs/command-socket.md): status, engage, disengage,
/// start {cycles}, stop, hold, subscribe, skill (list the skill versions, roll back).
///
/// With `[adapt] mode` other than "off" the cell learns from the operator's corrections while
/// it runs (docs/adaptation.md): every takeover until the hand-back, and every teleoperated
/// segment marked with the stylus button, is written beside the log as DIR/run-NNN-correctionK.csv
/// (or -takeK.csv) as it closes and adapted to on a thread of its own; an accepted version is
/// written as DIR/run-NNN.skill-vN.rskill (provenance in DIR/run-NNN.skills.json) and takes
/// over at the next start or cycle boundary; the log records every decision (`Adapted`) and
/// every swap (`SkillSwapped`). Re-learning needs the takes the skill was learned from (--takes).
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
    /// Where the command socket listens (overrides `[supervisor.socket] listen`): `unix:PATH`
    /// (Unix), or `tcp:ADDR`, which needs --socket-token (on Windows the default is
    /// `tcp:127.0.0.1:47100` with the token in `%LOCALAPPDATA%\Reprise\command-token`).
    #[arg(long, value_name = "SPEC")]
    pub socket: Option<String>,
    /// File (on Unix of mode 0600) of the token a TCP client must send first (overrides
    /// `[supervisor.socket] token_file`).
    #[arg(long, value_name = "FILE")]
    pub socket_token: Option<PathBuf>,
    /// The demonstration CSVs the skill was learned from: with `[adapt]` on, re-learning from
    /// the corrections learns from them and the corrections together (without them only
    /// re-registration is possible).
    #[arg(long, value_name = "CSV", num_args = 1..)]
    pub takes: Vec<PathBuf>,
    #[command(flatten)]
    pub live: super::LiveArgs,
}

#[derive(Debug, Serialize)]
struct RunSummary {
    log: PathBuf,
    socket: Option<String>,
    clock: String,
    loop_s: f64,
    hand_overs: Vec<HandOverSummary>,
    complete_cycles: usize,
    takeovers: usize,
    trips: usize,
    worst_jump_m: f64,
    /// The adaptation's mode (`off` when the run did not adapt).
    adapt_mode: &'static str,
    /// What each correction led to, in order.
    adaptation: Vec<reprise_cell::adapt::Decision>,
    /// The skill versions' manifest, when the run adapted.
    skill_versions: Option<PathBuf>,
    loop_stats: reprise_runtime::stats::StatsSummary,
}

#[derive(Debug, Serialize)]
struct HandOverSummary {
    start_m: [f64; 3],
    ended_by: String,
    holes_per_cycle: Option<Vec<usize>>,
}

/// Runs `reprise run`.
pub fn run(args: Args) -> Result<()> {
    let mut cfg = super::load_config(args.config.as_deref())?;
    let skill = reprise_learn::skill_file::load(&args.skill)
        .with_context(|| format!("cannot load the skill {}", args.skill.display()))?;
    let simulated = matches!(cfg.master, DeviceConfig::Sim(_));
    let world = if simulated {
        Some(cfg.simulation.world()?)
    } else {
        None
    };
    let cycles = args.cycles.max(1);
    if let (Some(world), None) = (&world, cfg.simulation.script()?) {
        let op = cfg.simulation.operator()?;
        let script =
            reprise_cell::demo::takeover_script(&cfg, world, &op, skill.reference_period_s, cycles);
        cfg.simulation.set_script(&script)?;
    }
    let path = super::new_log_path(args.out.as_deref(), &cfg, "run")?;
    let clock = clock_for(&cfg.control_loop);
    let is_virtual = clock.is_virtual();
    super::confirm_encoder_reset(&reprise_cell::bringup::encoder_reset_prompts(&cfg))?;
    let mut devs = devices::build(&cfg, clock.time_source(), true)?;
    devs.start()?;
    for w in devs.warnings() {
        eprintln!("warning: {w}");
    }
    let scripted = devs.truth.is_some();
    let notes = format!("reprise run: {}", args.skill.display());
    let mut session = Session::new(&cfg, devs, clock, &path, &notes)?;
    let live = args.live.start(&cfg)?;
    if let Some(l) = &live {
        session.set_live(l.tap());
    }
    session.set_skill(&skill)?;
    let versions = if cfg.adapt.mode == reprise_cell::adapt::AdaptMode::Off {
        None
    } else {
        let originals = args
            .takes
            .iter()
            .map(reprise_learn::Demonstration::from_csv_path)
            .collect::<std::result::Result<Vec<_>, _>>()
            .context("cannot read the takes given with --takes")?;
        let learn_options = if originals.is_empty() {
            reprise_learn::LearnOptions::default()
        } else {
            skill
                .learn_options()
                .context("cannot re-learn this skill from its takes")?
        };
        Some(
            session
                .adapt_online(&cfg.adapt, &skill, originals, learn_options)
                .context("cannot start the adaptation")?,
        )
    };

    // The command socket, on a tokio runtime of its own thread next to the loop.
    let socket = CommandSocket::new(
        session.command_sender(),
        session.status_board(),
        cfg.supervisor.socket.status_interval_ms,
    );
    let socket = match &versions {
        Some(v) => socket.with_skill_versions(v.clone()),
        None => socket,
    };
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
    // The socket lives beside the log unless configured otherwise.
    let dir = path
        .parent()
        .map(std::path::Path::to_path_buf)
        .unwrap_or_else(|| std::path::PathBuf::from("."));
    let listener = rt
        .block_on(CommandSocket::bind(&socket_cfg, &dir))
        .context("cannot open the command socket (is another `reprise run` using it? set --socket or [supervisor.socket] listen)")?;
    let socket_addr = Some(listener.describe().to_owned());
    if let Some(a) = &socket_addr {
        eprintln!("command socket on {a} (newline-delimited JSON, e.g. {{\"cmd\":\"status\"}})");
    }
    if let Some(t) = listener.token_file() {
        eprintln!(
            "  TCP: send {{\"cmd\":\"auth\",\"token\":\"...\"}} first, with the token in {}",
            t.display()
        );
    }
    let socket_task = rt.spawn(socket.serve(listener));
    if !is_virtual {
        let c = session.control();
        // Detached: the task ends with the runtime.
        drop(rt.spawn(async move {
            if crate::stop_signal::requested().await.is_ok() {
                c.stop();
            }
        }));
    }
    let limit = match (args.duration, scripted) {
        (Some(s), _) => RunLimit::duration_s(s),
        // A bound for the scripted session: two hand-overs of `cycles` cycles and the script.
        (None, true) => {
            RunLimit::duration_s(skill.reference_period_s * f64::from(cycles) * 6.0 + 60.0)
        }
        (None, false) => RunLimit::until_stopped(),
    };
    // The scripted operator's session (simulation): start the skill whenever the operator has
    // let go in teleoperation, twice (around the takeover of the script); a real operator
    // drives the supervisor through the command socket.
    let out = if scripted {
        let second = cycles - cycles.div_ceil(2) + 1;
        let driver = HandOver::new(&[cycles, second]).engaging_when_disabled();
        session.run(driver, limit, &mut |_| {})
    } else {
        session.run(Idle, limit, &mut |_| {})
    };
    super::finish_live(live);
    let out = out?;
    socket_task.abort();
    drop(rt);

    let log = read_log(&path)?;
    let hand_overs = segments(&log.frames, skill.reference_period_s, world.as_ref())?
        .into_iter()
        .map(|s| HandOverSummary {
            start_m: s.start_m,
            ended_by: s.ended_by,
            holes_per_cycle: s.holes_per_cycle,
        })
        .collect::<Vec<_>>();
    let counts = switch_counts(&switches(&log.frames, cfg.supervisor.transfer_blend_s));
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
        takeovers: counts.takeovers,
        trips: counts.trips,
        worst_jump_m: counts.worst_jump_m,
        adapt_mode: if versions.is_some() {
            cfg.adapt.mode.as_str()
        } else {
            "off"
        },
        adaptation: out.adaptation,
        skill_versions: versions.as_ref().map(|v| v.manifest_path()),
        loop_stats: out.stats,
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
    for d in &summary.adaptation {
        println!("adaptation: {}", reprise_cell::adapt::describe(d));
    }
    if let Some(m) = &summary.skill_versions {
        println!("skill versions: {}", m.display());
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
