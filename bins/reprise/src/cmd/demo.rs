//! `reprise demo`: the whole pipeline on the simulator in one command.

use anyhow::Result;
use indicatif::{ProgressBar, ProgressStyle};
use reprise_cell::demo::{self, DemoOptions, DemoSummary, Progress, Scenario};
use reprise_cell::moved_plate::MovedPlate;
use reprise_hal::net::Impairment;
use std::io::IsTerminal;
use std::path::PathBuf;

/// The whole pipeline on the simulator, in one command.
///
/// The simulated operator teleoperates the simulated Premium 1.5A through the simulated Omni
/// (behind the network backend on loopback unless --no-network) and records takes of the kind
/// the paper describes: uneven in speed, one starting above another hole, one aborted part-way.
/// The skill is learned (em-dmp), then handed the slave through the supervisor; part-way through
/// a cycle the operator takes over (bumpless), lets go again, and the skill restarts from
/// wherever the operator left the slave. Prints what happens and a summary (holes per take and
/// per autonomous cycle, phase spans recovered, worst hand-over jump, loop and link statistics);
/// writes the logs, the takes as CSV, the skill file, figures, MCAP exports and summary.json into
/// DIR. Exits non-zero, naming the stage, if any stage fails.
///
/// Example:
///
///   reprise demo
///
///   reprise demo --seed 7 --cycles 4 --out /tmp/demo --no-network --json
///
///   reprise demo --scenario moved-plate --seed 3 --out /tmp/moved
#[derive(Debug, clap::Args)]
#[command(verbatim_doc_comment)]
pub struct Args {
    /// Seed of the simulated operator.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Takes to record (at least 2).
    #[arg(long, default_value_t = 4)]
    pub takes: usize,
    /// Complete autonomous cycles, over the two hand-overs around the takeover.
    #[arg(long, default_value_t = 3)]
    pub cycles: u32,
    /// The simulated operator's nominal cycle period, s.
    #[arg(long, value_name = "S", default_value_t = 8.0)]
    pub period: f64,
    /// Output directory.
    #[arg(long, value_name = "DIR", default_value = "reprise-demo")]
    pub out: PathBuf,
    /// Drive the simulated devices directly instead of through the network backend on loopback.
    #[arg(long)]
    pub no_network: bool,
    /// Impair the loopback link, both directions: e.g. "loss=0.05,delay=2ms,jitter=1ms,seed=7".
    #[arg(long, value_name = "SPEC")]
    pub impair: Option<Impairment>,
    /// Run at wall-clock speed with real-time pacing (default: virtual time, as fast as the CPU).
    #[arg(long)]
    pub realtime: bool,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
    /// After the plain demo, `moved-plate`: move the simulated plate, let the operator correct
    /// the misses and the cell adapt (summary.json gets `adaptation`).
    #[arg(long, value_name = "NAME", default_value = "plain", value_parser = parse_scenario)]
    pub scenario: Scenario,
    /// Rounds (sessions) on the moved plate (`--scenario moved-plate`).
    #[arg(long, value_name = "N", default_value_t = MovedPlate::default().rounds)]
    pub rounds: u32,
    #[command(flatten)]
    pub live: super::LiveArgs,
}

fn parse_scenario(s: &str) -> Result<Scenario, String> {
    match s {
        "plain" => Ok(Scenario::Plain),
        "moved-plate" => Ok(Scenario::MovedPlate),
        _ => Err(format!("unknown scenario `{s}` (plain, moved-plate)")),
    }
}

/// Runs `reprise demo`.
pub fn run(args: Args) -> Result<()> {
    let opts = DemoOptions {
        seed: args.seed,
        takes: args.takes,
        cycles: args.cycles,
        out_dir: args.out.clone(),
        network: !args.no_network,
        realtime: args.realtime,
        cycle_period_s: args.period,
        impairment: args.impair,
        live: None,
        scenario: args.scenario,
        moved_plate: MovedPlate {
            rounds: args.rounds,
            ..MovedPlate::default()
        },
    };
    if opts.impairment.is_some() && !opts.network {
        anyhow::bail!("--impair needs the network backend (drop --no-network)");
    }
    let live = args.live.start(&reprise_cell::Config::default())?;
    let opts = DemoOptions {
        live: live.as_ref().map(|l| l.tap()),
        ..opts
    };
    let tty = std::io::stderr().is_terminal() && !args.json;
    let mut bar: Option<ProgressBar> = None;
    let style = ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} {msg}")
        .unwrap_or_else(|_| ProgressStyle::default_bar());
    let quiet = args.json;
    let summary = demo::run(&opts, &mut |p| match p {
        Progress::Begin { what, steps, .. } => {
            if tty && steps > 0 {
                let b = ProgressBar::new(steps);
                b.set_style(style.clone());
                b.set_message(what);
                bar = Some(b);
            } else if tty {
                let b = ProgressBar::new_spinner();
                b.set_message(what);
                b.enable_steady_tick(std::time::Duration::from_millis(100));
                bar = Some(b);
            } else if !quiet {
                eprintln!("… {what}");
            }
        }
        Progress::Advance(n) => {
            if let Some(b) = &bar {
                b.set_position(n);
            }
        }
        Progress::End { stage, message } => {
            if let Some(b) = bar.take() {
                b.finish_and_clear();
            }
            if !quiet {
                eprintln!("✓ {:<7} {message}", stage.as_str());
            }
        }
    });
    if let Some(b) = bar.take() {
        b.finish_and_clear();
    }
    super::finish_live(live);
    let summary = summary?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        print!("{}", render(&summary));
    }
    let ok = summary.takeovers >= 1
        && summary.autonomous_cycles > 0
        && summary.cycles_with_all_four == summary.autonomous_cycles
        && summary.worst_jump_m < 1e-3;
    if let Some(a) = &summary.adaptation {
        if a.corrections_until_recovered.is_none() {
            anyhow::bail!(
                "the moved plate was not recovered: {} (see {})",
                a.line(),
                summary.files.summary.display()
            );
        }
    }
    if !ok {
        anyhow::bail!(
            "stage `run` did not meet its checks: {}/{} autonomous cycles entered all four holes, {} takeover(s), worst jump {:.3} mm (see {})",
            summary.cycles_with_all_four,
            summary.autonomous_cycles,
            summary.takeovers,
            summary.worst_jump_m * 1e3,
            summary.files.summary.display()
        );
    }
    Ok(())
}

/// The human-readable summary.
pub fn render(s: &DemoSummary) -> String {
    let mut o = String::new();
    let net = match (&s.options.network, &s.options.impairment) {
        (true, Some(i)) => format!("network backend on loopback impaired by {i}"),
        (true, None) => "network backend on loopback".to_string(),
        (false, _) => "direct".to_string(),
    };
    let clock = if s.options.realtime {
        "wall clock"
    } else {
        "virtual clock"
    };
    o.push_str(&format!(
        "\nReprise demo — seed {}, {net}, {clock}: {:.1} s simulated in {:.1} s\n\n",
        s.options.seed, s.sim_time_s, s.wall_time_s
    ));
    o.push_str("Takes recorded\n");
    for t in &s.takes {
        let kind = if t.aborted {
            "aborted".to_string()
        } else {
            format!("from hole {}", t.start_hole)
        };
        o.push_str(&format!(
            "  take {}  {:<12} {:5.1} s  {} hole(s)  phase span recovered {} (true {:.2}) cycles\n",
            t.index,
            kind,
            t.duration_s,
            t.holes,
            t.recovered_span_cycles
                .map_or("–".into(), |v| format!("{v:.2}")),
            t.true_span_cycles
        ));
    }
    o.push_str(&format!(
        "\nSkill: {} (period {:.2} s, components {:?})\n\nAutonomous\n",
        s.method, s.skill_period_s, s.components
    ));
    for (i, g) in s.segments.iter().enumerate() {
        o.push_str(&format!(
            "  hand-over {}: {} cycle(s) asked from ({:.1}, {:.1}, {:.1}) mm, ended by {}; holes per complete cycle {:?}\n",
            i + 1,
            g.cycles_asked,
            g.start_m[0] * 1e3,
            g.start_m[1] * 1e3,
            g.start_m[2] * 1e3,
            g.ended_by,
            g.holes_per_cycle
        ));
    }
    o.push_str(&format!(
        "  {}/{} complete cycles entered all four holes; {} takeover(s); {} trip(s)\n",
        s.cycles_with_all_four, s.autonomous_cycles, s.takeovers, s.trips
    ));
    o.push_str(&format!(
        "  worst commanded jump at a switch: position {:.4} mm, velocity {:.2} mm/s\n",
        s.worst_jump_m * 1e3,
        s.worst_velocity_jump_mps * 1e3
    ));
    o.push_str(&format!(
        "  safety clamps (ticks): workspace {}, speed {}, force {}, master force {}\n",
        s.clamps[0], s.clamps[1], s.clamps[2], s.clamps[3]
    ));
    for (name, l) in [("record", &s.record_loop), ("run", &s.run_loop)] {
        // On the virtual clock no time passes while a tick computes (that keeps the logs
        // reproducible byte for byte), so the compute figures are only meaningful with --realtime.
        let compute = if s.options.realtime {
            format!(
                "compute p50/p99/max {:.1}/{:.1}/{:.1} µs",
                l.compute_us[0], l.compute_us[1], l.compute_us[2]
            )
        } else {
            "compute not timed on the virtual clock (--realtime times it; per-tick cost: docs/performance.md)".to_string()
        };
        o.push_str(&format!(
            "\nLoop ({name}): {} ticks, {} overruns, period p50/p99/max {:.0}/{:.0}/{:.0} µs, {compute}, {} device errors, {} frames dropped",
            l.ticks, l.overruns, l.period_us[0], l.period_us[1], l.period_us[2],
            l.device_errors, l.frames_dropped
        ));
    }
    o.push('\n');
    if let Some(l) = &s.link {
        o.push_str(&format!(
            "Link: {} sent, {} received, {} lost, {} late, {} rejected, {} states, link lost {} time(s); server applied {} commands, lost {}, late {} ({} superseded), {} watchdog trip(s); impairers dropped {}\n",
            l.sent, l.received, l.lost, l.late, l.rejected, l.states, l.links_lost,
            l.server_commands_applied, l.server_lost, l.server_late, l.server_commands_superseded,
            l.server_watchdog_trips, l.impair_dropped
        ));
    }
    if let Some(a) = &s.adaptation {
        o.push_str(&format!("\nMoved plate: {}\n", a.line()));
        o.push_str(&format!(
            "  holes per cycle: {}\n",
            a.cycles
                .iter()
                .map(|c| format!("{} (v{})", c.holes, c.skill_version))
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    let f = &s.files;
    o.push_str(&format!(
        "\nFiles in {}:\n  logs      {} {}\n  takes     {}\n  skill     {} (+ {})\n  MCAP      {}\n  figures   {}\n  summary   {}\n",
        f.dir.display(),
        f.record_log.display(),
        f.run_log.display(),
        s.takes.iter().map(|t| t.csv.display().to_string()).collect::<Vec<_>>().join(" "),
        f.skill.display(),
        f.skill_json.display(),
        f.mcap.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(" "),
        f.figures.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(" "),
        f.summary.display()
    ));
    o
}
