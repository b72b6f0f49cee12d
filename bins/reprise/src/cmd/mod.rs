//! One module per verb: each has its `Args` (clap) and `run`.
pub mod config;
pub mod demo;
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
