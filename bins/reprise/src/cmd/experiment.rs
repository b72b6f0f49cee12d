//! `reprise experiment` (not built yet).

/// Not built yet.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Not built yet: fails with a clear message.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`reprise experiment` is not built yet")
}
