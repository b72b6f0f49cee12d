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

/// `--live [ADDR]`: the live view of a session (docs/viewing.md).
#[derive(Debug, Clone, clap::Args)]
pub struct LiveArgs {
    /// Serve the session live to Foxglove (WebSocket, subprotocol foxglove.websocket.v1) on
    /// ADDR (default 127.0.0.1:8765). Only loopback addresses unless --live-allow-remote.
    #[arg(long, value_name = "ADDR", num_args = 0..=1,
        default_missing_value = reprise_runtime::viz::LiveOptions::DEFAULT_ADDR)]
    pub live: Option<String>,
    /// Let --live listen on an address other than loopback (the protocol has no
    /// authentication: anyone who reaches the port sees the cell).
    #[arg(long, requires = "live")]
    pub live_allow_remote: bool,
    /// Rate of the live view's decimated channels, Hz of loop time.
    #[arg(long, value_name = "HZ", default_value_t = 30.0, requires = "live")]
    pub live_rate: f64,
}

impl LiveArgs {
    /// Start the live view for sessions of `cfg` when `--live` was given; prints where it is.
    pub fn start(&self, cfg: &Config) -> Result<Option<reprise_runtime::viz::LiveServer>> {
        let Some(addr) = &self.live else {
            return Ok(None);
        };
        let mut o = reprise_runtime::viz::LiveOptions::at(addr)?;
        o.allow_remote = self.live_allow_remote;
        o.rate_hz = self.live_rate;
        let server = reprise_cell::viewing::start_live(cfg, &o)?;
        eprintln!(
            "live view on ws://{} (Foxglove: Open connection > Foxglove WebSocket)",
            server.local_addr()
        );
        Ok(Some(server))
    }
}

/// Stop a live view and say what it served.
pub fn finish_live(server: Option<reprise_runtime::viz::LiveServer>) {
    if let Some(s) = server {
        let st = s.stop();
        eprintln!(
            "live view: {} client(s), {} frames seen, {} dropped by the loop's queue, {} messages sent, {} dropped for slow clients",
            st.clients_total, st.frames_received, st.frames_dropped, st.messages_queued, st.messages_dropped
        );
    }
}
