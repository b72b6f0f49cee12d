//! `reprise experiment`: the paper's Table I reproduced on the simulator.

use anyhow::Result;
use indicatif::{ProgressBar, ProgressStyle};
use reprise_cell::experiment::{self, ExperimentOptions, Progress};
use reprise_learn::Method;
use std::io::IsTerminal;
use std::path::PathBuf;

/// Reproduce the paper's Table I on the simulator.
///
/// For each experiment and seed the simulated operator records the takes by teleoperation through
/// the runtime (loop, supervisor, recorder on virtual time), every method learns from the same
/// takes, every skill runs on the simulated slave through the supervisor's autonomous mode from
/// the same start (above hole 0), and the scorer counts the holes entered. Prints Table I (median
/// and range over seeds) with the phase-recovery, dip-bottom, reproduction-fidelity (the learned
/// cycle against the takes' phase-aligned median) and trajectory errors beside it; writes
/// DIR/results.json, DIR/table.md and the figures of the first seed under DIR/figures/.
///
/// Experiments: 1 = temporal and spatial variation; 2 = each take starts and ends above a
/// different hole; 3 = the takes of 1 with all but the reference clipped to 40–70 %;
/// 4 = realistic mix: 4–6 takes from random holes, segments timed independently (±40 %),
/// insertions held 0.25–1 s, uneven hovers and pauses, 2–5 mm wander, 1–3 takes clipped to
/// 30–80 %, timestamp jitter.
///
/// Example:
///
///   reprise experiment --seeds 5 --out experiment
///
///   reprise experiment --experiments 2 --methods em-dmp,dtw-gmr --seeds 3 --json
#[derive(Debug, clap::Args)]
#[command(verbatim_doc_comment)]
pub struct Args {
    /// Experiments to run, comma-separated (1, 2, 3, 4).
    #[arg(long, value_delimiter = ',', default_values_t = [1u8, 2, 3, 4])]
    pub experiments: Vec<u8>,
    /// Methods, comma-separated (em-dmp, em-dmp-paper, dtw-gmr, dtw-dmp).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "em-dmp,em-dmp-paper,dtw-gmr,dtw-dmp"
    )]
    pub methods: Vec<String>,
    /// Number of seeds (seeds FIRST..FIRST+N).
    #[arg(long, value_name = "N", default_value_t = 5)]
    pub seeds: u64,
    /// First seed.
    #[arg(long, value_name = "FIRST", default_value_t = 0)]
    pub first_seed: u64,
    /// Takes per experiment.
    #[arg(long, default_value_t = 4)]
    pub takes: usize,
    /// The simulated operator's nominal cycle period, s.
    #[arg(long, value_name = "S", default_value_t = 8.0)]
    pub period: f64,
    /// Cycles each skill runs on the slave.
    #[arg(long, default_value_t = 1)]
    pub cycles: u32,
    /// Output directory (JSON, Markdown table, figures, logs with --keep-logs).
    #[arg(long, value_name = "DIR", default_value = "experiment")]
    pub out: PathBuf,
    /// Print the full report as JSON instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Do not write figures.
    #[arg(long)]
    pub no_figures: bool,
    /// Keep the recorded logs under DIR/logs.
    #[arg(long)]
    pub keep_logs: bool,
}

/// Runs `reprise experiment`.
pub fn run(args: Args) -> Result<()> {
    let methods = args
        .methods
        .iter()
        .map(|m| m.trim().parse::<Method>().map_err(anyhow::Error::from))
        .collect::<Result<Vec<Method>>>()?;
    let opts = ExperimentOptions {
        experiments: args.experiments.clone(),
        methods,
        seeds: args.seeds,
        first_seed: args.first_seed,
        takes: args.takes,
        cycle_period_s: args.period,
        run_cycles: args.cycles,
        out_dir: args.out.clone(),
        figures: !args.no_figures,
        keep_logs: args.keep_logs,
    };
    let bar = if std::io::stderr().is_terminal() {
        ProgressBar::new(0)
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let started = std::time::Instant::now();
    let report = experiment::run(&opts, &mut |p| match p {
        Progress::Total(n) => bar.set_length(n),
        Progress::Step(m) => {
            bar.inc(1);
            bar.set_message(m);
        }
    })?;
    bar.finish_and_clear();
    let (json, md) = experiment::write_outputs(&report, &args.out)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", experiment::table_markdown(&report));
        println!(
            "\n{} trial(s) in {:.1} s; wrote {} and {}",
            report.trials.len(),
            started.elapsed().as_secs_f64(),
            json.display(),
            md.display()
        );
    }
    Ok(())
}
