//! `reprise demo` (not built yet).

/// Not built yet.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Not built yet: fails with a clear message.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`reprise demo` is not built yet")
}
