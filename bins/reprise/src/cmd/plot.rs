//! `reprise plot`: the figures for any takes and skills.

use anyhow::{Context, Result};
use reprise_cell::plot::{self, Track};
use reprise_learn::{learn, read_demonstrations, RolloutLength, Skill};
use reprise_sim::WorldConfig;
use std::path::PathBuf;

/// Draw figures (SVG) of demonstration takes and learned skills.
///
/// - With takes: DIR/takes.svg — the takes in a top view (x–z, the holes of the default plate
///   drawn) and per axis against time, start marked by a circle, end by a square.
/// - With skills: DIR/reproductions.svg — one cycle of each skill's rollout (from where its
///   reference started, or --start) in a top view with the holes and its height against time.
/// - With both: DIR/phase-<skill>.svg per skill — the takes' y against the phase the skill's
///   method estimates for them (learning again from the takes with the skill's own options) and
///   the learned trajectory over it.
///
/// Example:
///
///   reprise plot --takes take1.csv take2.csv take3.csv --skill peg.skill --out figures
#[derive(Debug, clap::Args)]
#[command(verbatim_doc_comment)]
pub struct Args {
    /// Demonstration CSV files (`t,x,y,z`).
    #[arg(long, num_args = 1.., value_name = "CSV")]
    pub takes: Vec<PathBuf>,
    /// Skill files.
    #[arg(long = "skill", num_args = 1.., value_name = "SKILL")]
    pub skills: Vec<PathBuf>,
    /// Start position of the rollouts, `x,y,z` (m); default: where each skill's reference started.
    #[arg(long, value_name = "x,y,z", allow_hyphen_values = true)]
    pub start: Option<String>,
    /// Cycles of each rollout.
    #[arg(long, default_value_t = 1.0)]
    pub cycles: f64,
    /// Output directory.
    #[arg(long, value_name = "DIR", default_value = "figures")]
    pub out: PathBuf,
}

/// Runs `reprise plot`.
pub fn run(args: Args) -> Result<()> {
    anyhow::ensure!(
        !args.takes.is_empty() || !args.skills.is_empty(),
        "give --takes and/or --skill"
    );
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let world = WorldConfig::default();
    let start = args
        .start
        .as_deref()
        .map(|s| {
            s.split(',')
                .map(|f| {
                    f.trim()
                        .parse::<f64>()
                        .with_context(|| format!("--start: `{f}` is not a number"))
                })
                .collect::<Result<Vec<f64>>>()
        })
        .transpose()?;
    let demos = read_demonstrations(&args.takes)?;
    let mut written = Vec::new();
    if !demos.is_empty() {
        let tracks: Vec<Track> = demos
            .iter()
            .map(|d| {
                let name = std::path::Path::new(&d.name)
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_else(|| d.name.clone());
                Track::from_demo(&name, d)
            })
            .collect();
        let p = args.out.join("takes.svg");
        plot::takes_figure(&p, "Takes", &tracks, Some(&world))?;
        written.push(p);
    }
    let mut runs = Vec::new();
    for path in &args.skills {
        let skill = Skill::load(path)?;
        let stem = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "skill".into());
        let traj = skill.rollout(start.as_deref(), RolloutLength::Cycles(args.cycles), 200.0)?;
        runs.push(Track::from_trajectory(
            &format!("{stem} ({})", skill.method.as_str()),
            &traj,
        ));
        if !demos.is_empty() {
            let learned =
                learn(&demos, &skill.learn_options()?, &mut |_| {}).with_context(|| {
                    format!("learning again with the options of {}", path.display())
                })?;
            let one = learned
                .skill
                .rollout(None, RolloutLength::Cycles(1.0), 100.0)?;
            let p = args.out.join(format!("phase-{stem}.svg"));
            plot::phase_figure(
                &p,
                &format!(
                    "{stem} ({}): y against the estimated phase",
                    skill.method.as_str()
                ),
                1,
                &demos,
                &learned.report,
                Some(&one),
            )?;
            written.push(p);
        }
    }
    if !runs.is_empty() {
        let p = args.out.join("reproductions.svg");
        plot::reproductions_figure(&p, "Reproductions (rollouts)", &runs, &world)?;
        written.push(p);
    }
    for p in written {
        println!("{}", p.display());
    }
    Ok(())
}
