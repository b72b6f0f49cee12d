//! `reprise export`: a take to demonstration CSV, every take and correction at once, or a whole
//! log to MCAP.

use anyhow::{bail, Context, Result};
use reprise_runtime::export::csv::{write_take_csv, Signal};
use reprise_runtime::export::takes::export_takes;
use reprise_runtime::log::read_log;
use std::path::PathBuf;

/// Export a log: one take to the demonstration CSV that `reprise learn` reads (`t,x,y,z`, seconds
/// from the take's start, slave position in metres unless `--signal` says otherwise), or the
/// whole log to MCAP (chunked, lz4-compressed, indexed; Foxglove's 3-D scene, frames and log
/// beside the raw records; docs/viewing.md) to open in Foxglove and similar viewers.
///
/// Example: `reprise export recordings/record-001.rlog --csv take0.csv --take 0`
///
/// Example: `reprise export recordings/record-001.rlog --csv master.csv --take 2 --signal master-position`
///
/// Example: `reprise export recordings/run-001.rlog --mcap run.mcap --skill peg.rskill`
///
/// Example: `reprise export runs/run-001.rlog --takes runs/run-001-takes` (every take and every
/// operator correction, takeover until hand-back, as demonstration CSV, with a manifest
/// `run-001-takes.json` of where each came from)
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The log file.
    pub log: PathBuf,
    /// Write take `--take` as demonstration CSV to this file.
    #[arg(
        long,
        value_name = "OUT",
        conflicts_with_all = ["mcap", "takes"],
        required_unless_present_any = ["mcap", "takes"]
    )]
    pub csv: Option<PathBuf>,
    /// Write the whole log as MCAP to this file.
    #[arg(long, value_name = "OUT", conflicts_with = "takes")]
    pub mcap: Option<PathBuf>,
    /// Write every take and every operator correction (takeover until hand-back) as
    /// demonstration CSV into this directory, with a manifest `STEM-takes.json`.
    #[arg(long, value_name = "DIR")]
    pub takes: Option<PathBuf>,
    /// Take number (0-based, as `reprise inspect` lists them) for `--csv`.
    #[arg(long, default_value_t = 0)]
    pub take: usize,
    /// Signal for `--csv` and `--takes`: slave-position, slave-velocity, slave-setpoint, slave-applied-force,
    /// slave-contact-force, master-position, master-velocity, master-force, aux.
    #[arg(long, default_value = "slave-position")]
    pub signal: String,
    /// With --mcap: the skill the run executed, to show its phase and the predicted path of
    /// each cycle.
    #[arg(long, value_name = "SKILL", requires = "mcap")]
    pub skill: Option<PathBuf>,
    /// Overwrite OUT if it exists.
    #[arg(long)]
    pub force: bool,
}

fn create(path: &PathBuf, force: bool) -> Result<std::fs::File> {
    if path.exists() && !force {
        bail!("{} exists (use --force to overwrite)", path.display());
    }
    std::fs::File::create(path).with_context(|| format!("cannot create {}", path.display()))
}

/// Run `reprise export`.
pub fn run(args: Args) -> Result<()> {
    if let Some(out) = &args.mcap {
        let skill = match &args.skill {
            Some(p) => Some(
                reprise_learn::skill_file::load(p)
                    .with_context(|| format!("cannot load the skill {}", p.display()))?,
            ),
            None => None,
        };
        drop(create(out, args.force)?);
        let r = reprise_cell::viewing::export_mcap(&args.log, out, skill.as_ref())?;
        if let Some(w) = r.recovery.damage_summary() {
            eprintln!("WARNING: {}: {w}", args.log.display());
        }
        println!(
            "wrote {} ({} frames, {} messages, {} bytes)",
            out.display(),
            r.frames,
            r.messages,
            r.bytes
        );
        return Ok(());
    }
    let signal: Signal = args.signal.parse()?;
    let log = read_log(&args.log)?;
    if let Some(w) = log.recovery.damage_summary() {
        eprintln!("WARNING: {}: {w}", args.log.display());
    }
    if let Some(dir) = &args.takes {
        let m = export_takes(&log, &args.log, signal, dir, args.force)?;
        for s in &m.segments {
            let what = format!("{:?} {}", s.kind, s.index).to_lowercase();
            match (&s.file, &s.not_written) {
                (Some(f), _) => println!(
                    "{what}: {} ({} rows, {:.2} s, {})",
                    dir.join(f).display(),
                    s.rows,
                    s.duration_s,
                    s.ended_by
                ),
                (None, why) => println!(
                    "{what}: not written ({})",
                    why.as_deref().unwrap_or("unknown reason")
                ),
            }
        }
        println!("wrote {} file(s) to {}", m.files().count(), dir.display());
        return Ok(());
    }
    let Some(out) = &args.csv else {
        bail!("give --csv OUT, --takes DIR or --mcap OUT")
    };
    let frames = log.take_frames(args.take)?;
    let r = write_take_csv(frames, args.take, signal, create(out, args.force)?)?;
    println!(
        "wrote {} (take {}, {}, {} rows{})",
        out.display(),
        args.take,
        signal.as_str(),
        r.rows,
        if r.skipped > 0 {
            format!(", {} idle ticks left out", r.skipped)
        } else {
            String::new()
        }
    );
    Ok(())
}
