//! `reprise` — teach a robot a repetitive teleoperation task from a few demonstrations.
//!
//! The command line is a thin layer over the library crates; each verb lives in `cmd/<verb>.rs`.

use clap::{Parser, Subcommand};
use std::process::ExitCode;

mod cmd;
mod stop_signal;

/// Teach a robot a repetitive teleoperation task from a few sloppy demonstrations, then let it
/// repeat the task alone, with the operator able to take over at any instant.
///
/// Start with `reprise demo`: the whole pipeline on the simulator.
#[derive(Debug, Parser)]
#[command(name = "reprise", version, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    Learn(cmd::learn::Args),
    Reproduce(cmd::reproduce::Args),
    Record(cmd::record::Args),
    Replay(cmd::replay::Args),
    Export(cmd::export::Args),
    Inspect(cmd::inspect::Args),
    Config(cmd::config::Args),
    Run(cmd::run::Args),
    Serve(cmd::serve::Args),
    Devices(cmd::devices::Args),
    Keygen(cmd::keygen::Args),
    Experiment(cmd::experiment::Args),
    Plot(cmd::plot::Args),
    Demo(cmd::demo::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    init_tracing();
    let result = match cli.command {
        Command::Learn(a) => cmd::learn::run(a),
        Command::Reproduce(a) => cmd::reproduce::run(a),
        Command::Record(a) => cmd::record::run(a),
        Command::Replay(a) => cmd::replay::run(a),
        Command::Export(a) => cmd::export::run(a),
        Command::Inspect(a) => cmd::inspect::run(a),
        Command::Config(a) => cmd::config::run(a),
        Command::Run(a) => cmd::run::run(a),
        Command::Serve(a) => cmd::serve::run(a),
        Command::Devices(a) => cmd::devices::run(a),
        Command::Keygen(a) => cmd::keygen::run(a),
        Command::Experiment(a) => cmd::experiment::run(a),
        Command::Plot(a) => cmd::plot::run(a),
        Command::Demo(a) => cmd::demo::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// `tracing` logs go to stderr, filtered by `RUST_LOG` (default: warnings).
fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}
