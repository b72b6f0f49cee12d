//! `reprise learn`: learn a skill from demonstration CSV files.

use anyhow::Context;
use clap::ValueEnum;
use reprise_learn::{
    learn, read_demonstrations, ComponentChoice, EmProgress, ForcingTargets, Format, LearnOptions,
    Method, SkillKind, Stage,
};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};

/// Learn a skill (DMP + GMM, phase-aligning EM) from demonstration CSV files.
///
/// Each CSV has a header `t,<dof>...` (`t` in seconds, strictly increasing; e.g. `t,x,y,z` in
/// metres). The reference demonstration (`--reference`, else the first file) must be one full
/// execution; the others may be slower or faster, start elsewhere in the cycle or stop part-way:
/// their phases are estimated while the model is fitted.
///
/// Example:
///
///   reprise learn --kind rhythmic --out peg.skill examples/demos/take*.csv
///
///   reprise learn --kind rhythmic --components 40 --json --out peg.skill a.csv b.csv
#[derive(Debug, clap::Args)]
#[command(verbatim_doc_comment)]
pub struct Args {
    /// Kind of movement: a repeated cycle or a point-to-point movement.
    #[arg(long, value_enum)]
    pub kind: KindArg,
    /// Learning method: `em-dmp` (ours), `em-dmp-paper` (the paper's form, for comparison), or
    /// the DTW baselines of the paper's comparison, `dtw-gmr` and `dtw-dmp`.
    #[arg(long, value_enum, default_value_t = MethodArg::EmDmp)]
    pub method: MethodArg,
    /// Number of Gaussian components (default: chosen by BIC over 20..60).
    #[arg(long, value_name = "K")]
    pub components: Option<usize>,
    /// The reference (complete) demonstration; default the first file. Added to the
    /// demonstrations if not among them.
    #[arg(long, value_name = "FILE")]
    pub reference: Option<PathBuf>,
    /// Seed of the random initialisation (k-means++), for reproducible runs.
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub seed: u64,
    /// Print a machine-readable summary (JSON) on stdout instead of the text summary.
    #[arg(long)]
    pub json: bool,
    /// Skill file format.
    #[arg(long, value_enum, default_value_t = FormatArg::Bin)]
    pub format: FormatArg,
    /// Where to write the skill.
    #[arg(long, value_name = "SKILL")]
    pub out: PathBuf,
    /// Demonstration CSV files.
    #[arg(value_name = "DEMO.csv", required = true)]
    pub demos: Vec<PathBuf>,
}

/// `--kind`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum KindArg {
    /// A repeated cycle (phase 0..2π).
    Rhythmic,
    /// A point-to-point movement (phase 1 → 0).
    Discrete,
}

/// `--method`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum MethodArg {
    /// DMP + GMM with phase-EM, our defaults.
    EmDmp,
    /// The paper's form of phase-EM (per-DOF, per-sample update, K = 20).
    EmDmpPaper,
    /// Baseline: DTW alignment, GMM/GMR over phase and position (Calinon 2007).
    DtwGmr,
    /// Baseline: DTW-aligned forcing terms, GMM over phase and forcing term (Alizadeh 2014).
    DtwDmp,
}

/// `--format`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum FormatArg {
    /// Binary (bincode, checksummed).
    Bin,
    /// Human-readable JSON.
    Json,
}

fn same_file(a: &Path, b: &Path) -> bool {
    a == b
        || match (a.canonicalize(), b.canonicalize()) {
            (Ok(x), Ok(y)) => x == y,
            _ => false,
        }
}

/// Runs `reprise learn`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let kind = match args.kind {
        KindArg::Rhythmic => SkillKind::Rhythmic,
        KindArg::Discrete => SkillKind::Discrete,
    };
    let method = match args.method {
        MethodArg::EmDmp => Method::EmDmp,
        MethodArg::EmDmpPaper => Method::EmDmpPaper,
        MethodArg::DtwGmr => Method::DtwGmr,
        MethodArg::DtwDmp => Method::DtwDmp,
    };
    let mut opts = LearnOptions::for_method(method, kind);
    opts.em.seed = args.seed;
    if let Some(k) = args.components {
        anyhow::ensure!(k >= 1, "--components must be at least 1");
        opts.em.components = ComponentChoice::Fixed(k);
    }
    let mut paths = args.demos.clone();
    if let Some(r) = &args.reference {
        match paths.iter().position(|p| same_file(p, r)) {
            Some(i) => opts.reference = i,
            None => {
                paths.insert(0, r.clone());
                opts.reference = 0;
            }
        }
    }
    let demos = read_demonstrations(&paths)?;

    let bar = if std::io::stderr().is_terminal() {
        let b = indicatif::ProgressBar::new(opts.em.max_iterations as u64);
        if let Ok(style) = indicatif::ProgressStyle::with_template(
            "{spinner} {prefix} [{bar:30}] {pos}/{len} {msg}",
        ) {
            b.set_style(style.progress_chars("=> "));
        }
        b.enable_steady_tick(std::time::Duration::from_millis(100));
        Some(b)
    } else {
        None
    };
    let started = std::time::Instant::now();
    let mut on_progress = |p: &EmProgress| {
        let Some(b) = &bar else { return };
        b.set_prefix(format!("model {}/{}", p.group + 1, p.groups));
        match p.stage {
            Stage::Aligning => {
                b.set_position(0);
                b.set_message("aligning takes to the reference");
            }
            Stage::Iteration => {
                if let Some(s) = p.stat {
                    b.set_length(p.max_iterations.max(s.iteration) as u64);
                    b.set_position(s.iteration as u64);
                    b.set_message(format!(
                        "K={} log-lik {:.1}, mean phase change {:.4}",
                        s.components, s.log_likelihood, s.mean_phase_change
                    ));
                }
            }
            Stage::ChoosingComponents => b.set_message("choosing the number of components (BIC)"),
            Stage::Done => {}
        }
    };
    let learned = learn(&demos, &opts, &mut on_progress)?;
    let elapsed = started.elapsed();
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let format = match args.format {
        FormatArg::Bin => Format::Binary,
        FormatArg::Json => Format::Json,
    };
    learned
        .skill
        .save(&args.out, format)
        .with_context(|| format!("writing the skill to {}", args.out.display()))?;

    let skill = &learned.skill;
    let report = &learned.report;
    if args.json {
        let takes: Vec<serde_json::Value> = report
            .takes
            .iter()
            .enumerate()
            .map(|(j, t)| {
                serde_json::json!({
                    "file": t.name,
                    "reference": j == opts.reference,
                    "phase_start_cycles": t.spans.first().map(|s| s.start),
                    "phase_span_cycles": t.spans.first().map(|s| s.span),
                    "spans_per_model": t.spans,
                })
            })
            .collect();
        let v = serde_json::json!({
            "skill": args.out,
            "kind": skill.kind.as_str(),
            "method": skill.method.as_str(),
            "dof": skill.dof_names,
            "reference_period_s": skill.reference_period_s,
            "components": report.components,
            "bic": report.bic,
            "iterations": report.iterations,
            "converged": report.converged,
            "log_likelihood": skill.summary.log_likelihood,
            "demonstrations": takes,
            "elapsed_s": elapsed.as_secs_f64(),
        });
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        println!(
            "learned a {} skill ({}) over {} from {} demonstrations in {:.2} s -> {}",
            skill.kind.as_str(),
            skill.method.as_str(),
            skill.dof_names.join(","),
            demos.len(),
            elapsed.as_secs_f64(),
            args.out.display()
        );
        println!("reference period {:.3} s", skill.reference_period_s);
        // What sized the encoding when it is not the alignment's model.
        let encoding = match opts.forcing {
            ForcingTargets::MeanPath {
                component_spacing_s,
                ..
            } => format!(
                "one per {component_spacing_s} s of the cycle for the mean path's forcing term"
            ),
            ForcingTargets::EachTake => "the encoding's".to_string(),
        };
        for (g, its) in report.iterations.iter().enumerate() {
            let last = its.last();
            let candidates: Vec<usize> = report.bic[g].iter().map(|(k, _)| *k).collect();
            let best = report.bic[g]
                .iter()
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .map(|(k, _)| *k);
            let bic = match best {
                None => "fixed".to_string(),
                Some(k) if k == report.components[g] => {
                    format!("chosen by BIC from {candidates:?}")
                }
                Some(k) => format!(
                    "{encoding}; the alignment's K = {k}, chosen by BIC from {candidates:?}"
                ),
            };
            println!(
                "model {}: K = {} ({bic}), {} iterations{}, log-likelihood {:.1}",
                g + 1,
                report.components[g],
                its.len(),
                if report.converged[g] {
                    " (converged)"
                } else {
                    " (iteration cap)"
                },
                last.map(|s| s.log_likelihood).unwrap_or(f64::NAN)
            );
        }
        let unit = if kind == SkillKind::Rhythmic {
            "cycles"
        } else {
            "of the movement"
        };
        for (j, t) in report.takes.iter().enumerate() {
            let s = t.spans.first();
            println!(
                "  {}{}: starts at {:.2}, spans {:.2} {unit}",
                t.name,
                if j == opts.reference {
                    " (reference)"
                } else {
                    ""
                },
                s.map(|s| s.start).unwrap_or(0.0),
                s.map(|s| s.span).unwrap_or(0.0),
            );
        }
    }
    Ok(())
}
