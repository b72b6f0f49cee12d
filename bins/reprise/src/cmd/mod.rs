//! One module per verb: each has its `Args` (clap) and `run`.
pub mod config;
pub mod demo;
pub mod devices;
pub mod experiment;
pub mod export;
pub mod inspect;
pub mod keygen;
pub mod learn;
pub mod plot;
pub mod record;
pub mod replay;
pub mod reproduce;
pub mod run;
pub mod serve;

use anyhow::{Context, Result};
use reprise_cell::Config;
use std::path::{Path, PathBuf};

/// The configuration in `path` (`--config FILE`), or the built-in defaults.
pub fn load_config(path: Option<&Path>) -> Result<Config> {
    Ok(match path {
        Some(p) => Config::load(p)?,
        None => Config::default(),
    })
}

/// Before opening devices whose encoders are reset when opened: print each prompt and wait for
/// Enter on a terminal (on a pipe, the prompt is printed and the command goes on, so scripted
/// runs do not hang).
pub fn confirm_encoder_reset(prompts: &[String]) -> Result<()> {
    use std::io::IsTerminal;
    if prompts.is_empty() {
        return Ok(());
    }
    for p in prompts {
        eprintln!("{p}");
    }
    if std::io::stdin().is_terminal() {
        eprintln!("Press Enter when the arm is at its reset pose (Ctrl-C to stop).");
        let mut line = String::new();
        std::io::stdin()
            .read_line(&mut line)
            .context("reading the confirmation")?;
    }
    Ok(())
}

/// `dir` (`--out`, else `[recording] out_dir`), created if missing, and the first
/// `PREFIX-NNN.rlog` that does not exist in it.
pub fn new_log_path(out: Option<&Path>, cfg: &Config, prefix: &str) -> Result<PathBuf> {
    let dir = out.map_or_else(|| cfg.recording.out_dir.clone(), Path::to_path_buf);
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    Ok((1..)
        .map(|n| dir.join(format!("{prefix}-{n:03}.rlog")))
        .find(|p| !p.exists())
        .unwrap_or_else(|| dir.join(format!("{prefix}.rlog"))))
}
