//! `reprise reproduce`: roll a learned skill out, no devices.

use anyhow::Context;
use reprise_learn::{RolloutLength, RolloutStart, Skill, SkillKind, StartPhase};
use std::path::PathBuf;

/// Roll out a learned skill (pure DMP integration, no devices) and write the trajectory as CSV
/// `t,<dof names>` in the skill's units.
///
/// Without `--start` the rollout starts where (and how) the reference demonstration started;
/// with it, at rest at that position: a discrete skill starts its movement there (phase 1), a
/// rhythmic one at the phase inferred for that position (`--start-phase` overrides both).
/// `--goal` moves the goal of a discrete skill (the shape scales and rotates with goal − start)
/// or the centre of a rhythmic skill's cycle. `--cycles` counts full phase cycles from the start
/// phase (default 1); `--duration` gives seconds instead. Fails, writing nothing, if the
/// rollout is not finite.
///
/// Example:
///
///   reprise reproduce --skill peg.skill --cycles 2 --out traj.csv
///
///   reprise reproduce --skill peg.skill --start 0.03,0.0,-0.03 --duration 20 --rate 200 --out traj.csv
///
///   reprise reproduce --skill reach.skill --start 0,0 --goal 0.1,0.05 --cycles 1.5 --out traj.csv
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
    /// Goal (discrete) or centre of the cycle (rhythmic), one value per DOF, comma-separated.
    #[arg(long, value_name = "x,y,z", allow_hyphen_values = true)]
    pub goal: Option<String>,
    /// Start phase: `auto` (discrete: 1, the start of the movement; rhythmic: inferred from
    /// `--start`), `infer` (from the start position, with the skill's method), or a number
    /// (rad for rhythmic, in (0, 1] for discrete).
    #[arg(
        long,
        value_name = "auto|infer|S",
        default_value = "auto",
        allow_hyphen_values = true
    )]
    pub start_phase: String,
    /// Output sample rate, Hz (integration runs at 1 kHz or faster regardless).
    #[arg(long, value_name = "HZ", default_value_t = 100.0)]
    pub rate: f64,
    /// Where to write the trajectory CSV.
    #[arg(long, value_name = "TRAJ.csv")]
    pub out: PathBuf,
}

fn parse_point(flag: &str, s: &str, skill: &Skill) -> anyhow::Result<Vec<f64>> {
    let v = s
        .split(',')
        .map(|f| {
            f.trim().parse::<f64>().with_context(|| {
                format!(
                    "{flag}: `{}` is not a number",
                    reprise_learn::demo::truncated(f)
                )
            })
        })
        .collect::<anyhow::Result<Vec<f64>>>()?;
    anyhow::ensure!(
        v.len() == skill.dof(),
        "{flag} has {} values; the skill has {} DOF ({})",
        v.len(),
        skill.dof(),
        skill.dof_names.join(",")
    );
    anyhow::ensure!(
        v.iter().all(|x| x.is_finite()),
        "{flag} values must be finite"
    );
    Ok(v)
}

fn parse_phase(s: &str, kind: SkillKind) -> anyhow::Result<StartPhase> {
    match s {
        "auto" => Ok(StartPhase::Auto),
        "infer" => Ok(StartPhase::Infer),
        other => {
            let v: f64 = other.parse().with_context(|| {
                format!(
                    "--start-phase: `{}` is not auto, infer or a number",
                    reprise_learn::demo::truncated(other)
                )
            })?;
            let ok = match kind {
                SkillKind::Discrete => v > 0.0 && v <= 1.0,
                SkillKind::Rhythmic => v.is_finite(),
            };
            anyhow::ensure!(
                ok,
                "--start-phase {v} is outside the {} phase range",
                kind.as_str()
            );
            Ok(StartPhase::At(v))
        }
    }
}

/// Runs `reprise reproduce`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let skill = Skill::load(&args.skill)?;
    let start = args
        .start
        .as_deref()
        .map(|s| parse_point("--start", s, &skill))
        .transpose()?;
    let goal = args
        .goal
        .as_deref()
        .map(|s| parse_point("--goal", s, &skill))
        .transpose()?;
    let phase = parse_phase(&args.start_phase, skill.kind)?;
    let length = match (args.cycles, args.duration) {
        (_, Some(d)) => RolloutLength::Duration(d),
        (Some(c), None) => RolloutLength::Cycles(c),
        (None, None) => RolloutLength::Cycles(1.0),
    };
    let traj = skill.rollout_from(
        &RolloutStart {
            x: start.as_deref(),
            goal: goal.as_deref(),
            phase,
        },
        length,
        args.rate,
    )?;
    anyhow::ensure!(
        !traj.t_s.is_empty() && traj.x.iter().flatten().all(|v| v.is_finite()),
        "the rollout produced no finite samples; nothing written"
    );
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
