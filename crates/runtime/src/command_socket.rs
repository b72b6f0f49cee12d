//! The supervisor's command socket: newline-delimited JSON over TCP, loopback by default.
//!
//! Not real-time: it runs on tokio and talks to the loop only through the supervisor's
//! [`CommandSender`] (commands are queued, never waited for) and its [`StatusBoard`] (the latest
//! published status). The protocol is in `docs/command-socket.md`:
//!
//! ```text
//! → {"cmd":"status"}                 ← {"ok":true,"status":{...}}
//! → {"cmd":"engage"}                 ← {"ok":true,"queued":"engage"}
//! → {"cmd":"start","cycles":3}       ← {"ok":true,"queued":"start"}
//! → {"cmd":"subscribe"}              ← {"ok":true,"subscribed":true}, then {"status":{...}} lines
//! → anything else                    ← {"ok":false,"error":"..."}
//! ```
//!
//! A queued command is applied at the loop's next tick, if the supervisor's state allows it; the
//! status (`mode`, `commands_accepted`, `commands_rejected`) tells what happened.

use crate::command::{Command, CommandSender};
use crate::status::{Status, StatusBoard};
use serde::{Deserialize, Serialize};
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::net::{TcpListener, TcpStream};

/// Longest request line accepted, bytes.
pub const MAX_LINE_BYTES: usize = 4096;

/// `[supervisor.socket]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CommandSocketConfig {
    /// Address to listen on (default "127.0.0.1:47100": loopback only).
    pub listen: String,
    /// Interval of the status stream of `subscribe`, ms (default 100).
    pub status_interval_ms: u64,
}

impl Default for CommandSocketConfig {
    fn default() -> Self {
        Self {
            listen: "127.0.0.1:47100".to_owned(),
            status_interval_ms: 100,
        }
    }
}

/// The command socket failed.
#[derive(Debug, thiserror::Error)]
pub enum CommandSocketError {
    /// The listen address is not an address.
    #[error("supervisor.socket.listen = {addr:?} is not a socket address (e.g. 127.0.0.1:47100): {source}")]
    Address {
        /// What was configured.
        addr: String,
        /// Why it does not parse.
        source: std::net::AddrParseError,
    },
    /// Binding or accepting failed.
    #[error("command socket on {addr}: {source}")]
    Io {
        /// The address.
        addr: String,
        /// What the OS said.
        source: std::io::Error,
    },
}

#[derive(Debug, Deserialize)]
#[serde(tag = "cmd", rename_all = "kebab-case")]
enum Query {
    Status,
    Subscribe,
}

#[derive(Debug, Deserialize)]
#[serde(untagged)]
enum Request {
    Query(Query),
    Command(Command),
}

#[derive(Debug, Serialize)]
struct Reply<'a> {
    ok: bool,
    #[serde(skip_serializing_if = "Option::is_none")]
    status: Option<&'a Status>,
    #[serde(skip_serializing_if = "Option::is_none")]
    queued: Option<&'static str>,
    #[serde(skip_serializing_if = "Option::is_none")]
    subscribed: Option<bool>,
    #[serde(skip_serializing_if = "Option::is_none")]
    error: Option<String>,
}

impl Reply<'_> {
    fn error(e: String) -> Self {
        Reply {
            ok: false,
            status: None,
            queued: None,
            subscribed: None,
            error: Some(e),
        }
    }
}

#[derive(Debug, Serialize)]
struct StatusLine<'a> {
    status: &'a Status,
}

/// The command socket server: where commands go and where the status comes from.
#[derive(Debug, Clone)]
pub struct CommandSocket {
    sender: CommandSender,
    board: Arc<StatusBoard>,
    status_interval: Duration,
}

impl CommandSocket {
    /// A server feeding `sender` and reading `board`; subscribers get a status every
    /// `status_interval_ms`.
    pub fn new(sender: CommandSender, board: Arc<StatusBoard>, status_interval_ms: u64) -> Self {
        Self {
            sender,
            board,
            status_interval: Duration::from_millis(status_interval_ms.max(1)),
        }
    }

    /// Bind `cfg.listen`.
    pub async fn bind(cfg: &CommandSocketConfig) -> Result<TcpListener, CommandSocketError> {
        let addr: SocketAddr =
            cfg.listen
                .parse()
                .map_err(|source| CommandSocketError::Address {
                    addr: cfg.listen.clone(),
                    source,
                })?;
        TcpListener::bind(addr)
            .await
            .map_err(|source| CommandSocketError::Io {
                addr: cfg.listen.clone(),
                source,
            })
    }

    /// Serve connections on `listener` until the task is dropped. Each connection is its own
    /// task; a failing connection never stops the server.
    pub async fn serve(self, listener: TcpListener) -> Result<(), CommandSocketError> {
        let addr = listener
            .local_addr()
            .map_or_else(|_| "?".to_owned(), |a| a.to_string());
        tracing::info!(%addr, "command socket: listening");
        loop {
            let (stream, peer) =
                listener
                    .accept()
                    .await
                    .map_err(|source| CommandSocketError::Io {
                        addr: addr.clone(),
                        source,
                    })?;
            let me = self.clone();
            tokio::spawn(async move {
                if let Err(e) = me.connection(stream).await {
                    tracing::debug!(%peer, error = %e, "command socket: connection ended");
                }
            });
        }
    }

    /// Answer one request line; `Some(true)` when it subscribes.
    fn answer(&self, line: &str) -> (String, bool) {
        let reply = match serde_json::from_str::<Request>(line) {
            Ok(Request::Query(Query::Status)) => {
                let (s, _) = self.board.latest();
                to_line(&Reply {
                    ok: true,
                    status: Some(&s),
                    queued: None,
                    subscribed: None,
                    error: None,
                })
            }
            Ok(Request::Query(Query::Subscribe)) => {
                return (
                    to_line(&Reply {
                        ok: true,
                        status: None,
                        queued: None,
                        subscribed: Some(true),
                        error: None,
                    }),
                    true,
                )
            }
            Ok(Request::Command(cmd)) => match self.sender.send(cmd) {
                Ok(()) => to_line(&Reply {
                    ok: true,
                    status: None,
                    queued: Some(cmd.as_str()),
                    subscribed: None,
                    error: None,
                }),
                Err(e) => to_line(&Reply::error(e.to_string())),
            },
            Err(_) => to_line(&Reply::error(
                "expected one JSON object per line with \"cmd\" one of status, subscribe, engage, \
                 disengage, start (with optional \"cycles\"), stop, hold, replay"
                    .to_owned(),
            )),
        };
        (reply, false)
    }

    async fn connection(self, stream: TcpStream) -> std::io::Result<()> {
        let (rd, mut wr) = stream.into_split();
        let mut rd = BufReader::new(rd);
        let mut line = String::new();
        let mut subscribed = false;
        let mut last_version = u64::MAX;
        let mut interval = tokio::time::interval(self.status_interval);
        interval.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        loop {
            tokio::select! {
                n = read_line_bounded(&mut rd, &mut line) => {
                    match n? {
                        None => return Ok(()),
                        Some(false) => {
                            wr.write_all(to_line(&Reply::error(format!("request longer than {MAX_LINE_BYTES} bytes or not UTF-8"))).as_bytes()).await?;
                        }
                        Some(true) => {
                            let text = line.trim();
                            if !text.is_empty() {
                                let (reply, sub) = self.answer(text);
                                subscribed |= sub;
                                wr.write_all(reply.as_bytes()).await?;
                            }
                        }
                    }
                    line.clear();
                }
                _ = interval.tick(), if subscribed => {
                    let (s, v) = self.board.latest();
                    if v != last_version {
                        last_version = v;
                        wr.write_all(to_line(&StatusLine { status: &s }).as_bytes()).await?;
                    }
                }
            }
        }
    }
}

/// Read one line of at most [`MAX_LINE_BYTES`]: `None` at end of stream, `Some(false)` when the
/// line was too long (the rest of it is skipped), `Some(true)` for a line in `buf`.
async fn read_line_bounded<R: tokio::io::AsyncBufRead + Unpin>(
    rd: &mut R,
    buf: &mut String,
) -> std::io::Result<Option<bool>> {
    let mut bytes = Vec::new();
    let mut too_long = false;
    loop {
        let chunk = rd.fill_buf().await?;
        if chunk.is_empty() {
            return Ok(if bytes.is_empty() && !too_long {
                None
            } else {
                Some(!too_long && finish(buf, &bytes))
            });
        }
        let (take, done) = match chunk.iter().position(|&b| b == b'\n') {
            Some(i) => (i + 1, true),
            None => (chunk.len(), false),
        };
        if !too_long {
            let room = MAX_LINE_BYTES.saturating_sub(bytes.len());
            let slice = chunk.get(..take).unwrap_or(chunk);
            if slice.len() > room {
                too_long = true;
                bytes.clear();
            } else {
                bytes.extend_from_slice(slice);
            }
        }
        rd.consume(take);
        if done {
            return Ok(Some(!too_long && finish(buf, &bytes)));
        }
    }
}

fn finish(buf: &mut String, bytes: &[u8]) -> bool {
    match std::str::from_utf8(bytes) {
        Ok(s) => {
            buf.push_str(s);
            true
        }
        Err(_) => false,
    }
}

fn to_line<T: Serialize>(v: &T) -> String {
    let mut s =
        serde_json::to_string(v).unwrap_or_else(|e| format!("{{\"ok\":false,\"error\":\"{e}\"}}"));
    s.push('\n');
    s
}
