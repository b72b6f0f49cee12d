//! `reprise reproduce`: roll a learned skill out, no devices.

use anyhow::Context;
use reprise_learn::{RolloutLength, Skill};
use std::path::PathBuf;

/// Roll out a learned skill (pure DMP integration, no devices) and write the trajectory as CSV
/// `t,<dof names>` in the skill's units.
///
/// Without `--start` the rollout starts where (and how) the reference demonstration started;
/// with it, at rest at that position, from the phase inferred for it. `--cycles` counts full
/// phase cycles from the start phase (default 1); `--duration` gives seconds instead.
///
/// Example:
///
///   reprise reproduce --skill peg.skill --cycles 2 --out traj.csv
///
///   reprise reproduce --skill peg.skill --start 0.03,0.0,-0.03 --duration 20 --rate 200 --out traj.csv
#[derive(Debug, clap::Args)]
#[command(verbatim_doc_comment)]
pub struct Args {
    /// The skill file (from `reprise learn`).
    #[arg(long, value_name = "SKILL")]
    pub skill: PathBuf,
    /// Number of full phase cycles (default 1).
    #[arg(long, value_name = "N", conflicts_with = "duration")]
    pub cycles: Option<f64>,
    /// Duration in seconds.
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    /// Start position, one value per DOF, comma-separated (e.g. `0.03,0,-0.03`).
    #[arg(long, value_name = "x,y,z", allow_hyphen_values = true)]
    pub start: Option<String>,
    /// Output sample rate, Hz (integration runs at 1 kHz or faster regardless).
    #[arg(long, value_name = "HZ", default_value_t = 100.0)]
    pub rate: f64,
    /// Where to write the trajectory CSV.
    #[arg(long, value_name = "TRAJ.csv")]
    pub out: PathBuf,
}

fn parse_start(s: &str, skill: &Skill) -> anyhow::Result<Vec<f64>> {
    let v = s
        .split(',')
        .map(|f| {
            f.trim()
                .parse::<f64>()
                .with_context(|| format!("--start: `{f}` is not a number"))
        })
        .collect::<anyhow::Result<Vec<f64>>>()?;
    anyhow::ensure!(
        v.len() == skill.dof(),
        "--start has {} values; the skill has {} DOF ({})",
        v.len(),
        skill.dof(),
        skill.dof_names.join(",")
    );
    anyhow::ensure!(
        v.iter().all(|x| x.is_finite()),
        "--start values must be finite"
    );
    Ok(v)
}

/// Runs `reprise reproduce`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let skill = Skill::load(&args.skill)?;
    let start = args
        .start
        .as_deref()
        .map(|s| parse_start(s, &skill))
        .transpose()?;
    let length = match (args.cycles, args.duration) {
        (_, Some(d)) => RolloutLength::Duration(d),
        (Some(c), None) => RolloutLength::Cycles(c),
        (None, None) => RolloutLength::Cycles(1.0),
    };
    let traj = skill.rollout(start.as_deref(), length, args.rate)?;
    std::fs::write(&args.out, traj.to_csv())
        .with_context(|| format!("writing {}", args.out.display()))?;
    eprintln!(
        "wrote {} samples ({:.2} s, start phase {:.3}) to {}",
        traj.t_s.len(),
        traj.t_s.last().copied().unwrap_or(0.0),
        traj.phase.first().copied().unwrap_or(0.0),
        args.out.display()
    );
    Ok(())
}
