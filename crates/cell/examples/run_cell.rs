//! Build a cell from a configuration file and run a session on it: teleoperation with recording,
//! or, given a skill file, hand-overs to the skill (the operator takes back over at any time).
//!
//!     cargo run -p reprise-cell --example run_cell -- [CONFIG.toml [OUT.rlog [SKILL.rskill]]]
//!
//! Without arguments it runs `crates/cell/examples/cell.toml`: the simulated cell, whose
//! simulated operator records three takes (seconds on any machine). With a skill, the hand-over
//! driver starts it whenever the simulated operator lets go of the stylus (a `Release` in the
//! operator's script; `reprise_cell::demo::takeover_script` writes one with a takeover); with a
//! person at real devices, start and stop the skill through the command socket (`reprise run`).

use reprise_cell::analysis::{segments, switch_counts, switches};
use reprise_cell::session::{HandOver, Idle, Session};
use reprise_cell::{devices, Config};
use reprise_runtime::log::read_log;
use reprise_runtime::{clock_for, RunLimit};
use std::path::PathBuf;

fn main() -> std::process::ExitCode {
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args()
        .skip(1)
        .filter(|a| !a.is_empty())
        .map(PathBuf::from);
    let default = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("examples/cell.toml");
    let config = args.next().unwrap_or(default);
    let log = args.next().unwrap_or_else(|| "cell-session.rlog".into());
    let skill = args.next();
    let _ = std::fs::remove_file(&log);

    // The cell: configuration, clock, devices.
    let cfg = Config::load(&config)?;
    let clock = clock_for(&cfg.control_loop);
    let mut devs = devices::build(&cfg, clock.time_source(), true)?;
    devs.start()?;

    // One session: record, or hand over to the skill twice (two cycles, then one).
    let mut session = Session::new(&cfg, devs, clock, &log, "run_cell example")?;
    let period_s = match &skill {
        Some(path) => {
            let skill = reprise_learn::skill_file::load(path)?;
            session.set_skill(&skill)?;
            Some(skill.reference_period_s)
        }
        None => None,
    };
    let limit = RunLimit::duration_s(600.0);
    let out = match period_s {
        Some(_) => session.run(HandOver::new(&[2, 1]), limit, &mut |_| {})?,
        None => session.run(Idle, limit, &mut |_| {})?,
    };

    // What the log says.
    let log = read_log(&out.log)?;
    println!(
        "{} ticks, {} take(s) in {}",
        out.stats.ticks,
        log.takes.len(),
        out.log.display()
    );
    let counts = switch_counts(&switches(&log.frames, cfg.supervisor.transfer_blend_s));
    println!(
        "{} takeover(s), {} trip(s), worst jump {:.3} mm",
        counts.takeovers,
        counts.trips,
        counts.worst_jump_m * 1e3
    );
    if let Some(p) = period_s {
        let world = cfg.simulation.world()?;
        for s in segments(&log.frames, p, Some(&world))? {
            println!(
                "hand-over ended by {}: holes per cycle {:?}",
                s.ended_by, s.holes_per_cycle
            );
        }
    }
    Ok(())
}
