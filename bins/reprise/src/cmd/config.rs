//! `reprise config`: the configuration file.

use anyhow::{bail, Context, Result};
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
    // The device-dependent checks (force limit within the slave's rating, safety box inside its
    // workspace, gains within its maximum) against the simulated devices' descriptions when
    // they are configured; with other backends they run when the devices are opened.
    if matches!(cfg.slave, reprise_cell::config::DeviceConfig::Sim(_)) {
        reprise_runtime::supervisor::Supervisor::new(
            cfg.sections(),
            &reprise_hal::DeviceInfo::phantom_omni("sim", "sim"),
            &reprise_hal::DeviceInfo::phantom_premium_15a("sim", "sim"),
        )
        .map(drop)
        .with_context(|| format!("{}", path.display()))?;
    }
    print!("{}", toml::to_string(&cfg)?);
    Ok(())
}
