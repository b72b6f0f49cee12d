//! `reprise keygen`: write a new random pre-shared key for the network backend.

use anyhow::Context;
use reprise_hal::net::Key;
use std::path::PathBuf;

/// Write a new random 32-byte key (64 hex digits) from the OS random source to a new file with
/// mode 0600. Give the same file to `reprise serve --key-file` and to the client's configuration.
/// An existing file is never overwritten.
///
/// Example: `reprise keygen --out reprise.key`, then `reprise serve --key-file reprise.key`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The key file to create (must not exist).
    #[arg(long)]
    pub out: PathBuf,
    /// Print the result as JSON (`{"path": ..., "fingerprint": ...}`).
    #[arg(long)]
    pub json: bool,
}

/// Generate and write the key; print its fingerprint (never the key).
pub fn run(args: Args) -> anyhow::Result<()> {
    let key = Key::generate().context("generating a key")?;
    key.write_new_file(&args.out).with_context(|| {
        format!(
            "writing the key (remove {} first to replace it)",
            args.out.display()
        )
    })?;
    if args.json {
        println!(
            "{}",
            serde_json::json!({ "path": args.out.display().to_string(), "fingerprint": key.fingerprint() })
        );
    } else {
        println!(
            "wrote a new key to {} (mode 0600), fingerprint {}",
            args.out.display(),
            key.fingerprint()
        );
    }
    Ok(())
}
