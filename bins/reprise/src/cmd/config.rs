//! `reprise config`: the configuration file.

use anyhow::{bail, Result};
use reprise_cell::Config;
use std::path::PathBuf;

/// Print the default configuration with comments (`--default`), or check a configuration file
/// and print it with every default filled in (`--check FILE`).
///
/// Example: `reprise config --default > cell.toml`
///
/// Example: `reprise config --check cell.toml`
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Print the default configuration, commented.
    #[arg(long, conflicts_with = "check")]
    pub default: bool,
    /// Check FILE and print the configuration it gives.
    #[arg(long, value_name = "FILE")]
    pub check: Option<PathBuf>,
}

/// Run `reprise config`.
pub fn run(args: Args) -> Result<()> {
    if args.default {
        print!("{}", Config::default_toml());
        return Ok(());
    }
    let Some(path) = args.check else {
        bail!("give --default or --check FILE")
    };
    let cfg = Config::load(&path)?;
    print!("{}", toml::to_string(&cfg)?);
    Ok(())
}
