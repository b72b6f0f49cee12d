//! The supervisor's command socket: newline-delimited JSON over a Unix domain socket (mode 0600,
//! only the operator's account can connect), or TCP with a token.
//!
//! On Windows, which has no Unix domain sockets here, the default is TCP on the loopback address
//! ([`DEFAULT_TCP_ADDR`]) with a token read from a file in the user's local application data
//! directory ([`default_token_file`]), created with a fresh random token when missing.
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
//! → {"cmd":"skill","action":"list"}  ← {"ok":true,"skill_version":2,"skills":[{...},...]}
//! → {"cmd":"skill","action":"rollback","version":1}
//!                                    ← {"ok":true,"rollback":1}
//! → a JSON object that is no request ← {"ok":false,"error":"..."}
//! → anything that is not JSON        ← {"ok":false,"error":"..."}, and the connection is closed
//! ```
//!
//! Over TCP the first line must be `{"cmd":"auth","token":"..."}` with the token of the
//! configured token file; anything else closes the connection.
//!
//! A queued command is applied at the loop's next tick, if the supervisor's state allows it; the
//! status (`mode`, `commands_accepted`, `commands_rejected`) tells what happened.

use crate::command::{Command, CommandSender};
use crate::skill_versions::{SkillVersions, VersionRecord};
use crate::status::{Status, StatusBoard};
use serde::{Deserialize, Serialize};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;
use tokio::io::{AsyncBufRead, AsyncBufReadExt, AsyncRead, AsyncWrite, AsyncWriteExt, BufReader};
use tokio::net::TcpListener;
#[cfg(unix)]
use tokio::net::UnixListener;

/// Longest request line accepted, bytes.
pub const MAX_LINE_BYTES: usize = 4096;
/// Shortest token accepted, bytes (128 bits as hex).
pub const MIN_TOKEN_BYTES: usize = 32;
/// File name of the default Unix socket.
pub const DEFAULT_SOCKET_NAME: &str = "reprise-command.sock";
/// Longest Unix socket path accepted by the OS, bytes (`sun_path` is 108 with its terminator).
pub const MAX_SOCKET_PATH: usize = 107;
/// Where the command socket listens by default on Windows (loopback only).
pub const DEFAULT_TCP_ADDR: &str = "127.0.0.1:47100";
/// File name of the default token file (Windows), in `%LOCALAPPDATA%\Reprise`.
pub const DEFAULT_TOKEN_NAME: &str = "command-token";

/// The token file used when `token_file` is not set: on Windows
/// `%LOCALAPPDATA%\Reprise\command-token` (the user's own profile directory, whose inherited
/// access list admits the user, SYSTEM and Administrators); `None` elsewhere, where TCP needs an
/// explicit `token_file`, or when `LOCALAPPDATA` is not set.
pub fn default_token_file() -> Option<PathBuf> {
    if cfg!(windows) {
        std::env::var_os("LOCALAPPDATA")
            .filter(|d| !d.is_empty())
            .map(|d| PathBuf::from(d).join("Reprise").join(DEFAULT_TOKEN_NAME))
    } else {
        None
    }
}

/// `[supervisor.socket]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CommandSocketConfig {
    /// Where to listen: `""` (default) a Unix socket `reprise-command.sock` in the run's
    /// directory (in `$XDG_RUNTIME_DIR` when that path would be too long for a socket address),
    /// on Windows TCP on [`DEFAULT_TCP_ADDR`]; `unix:PATH` a Unix socket at PATH (Unix only);
    /// `tcp:ADDR` (or a bare `ADDR` such as `127.0.0.1:47100`) TCP, which needs a token file.
    pub listen: String,
    /// File holding the token a TCP client must send first (at least 32 characters; on Unix of
    /// mode 0600). Default: none on Unix (TCP then refuses to start), [`default_token_file`] on
    /// Windows.
    pub token_file: Option<PathBuf>,
    /// Interval of the status stream of `subscribe`, ms (default 100, range 1 to 60 000).
    pub status_interval_ms: u64,
}

impl Default for CommandSocketConfig {
    fn default() -> Self {
        Self {
            listen: String::new(),
            token_file: None,
            status_interval_ms: 100,
        }
    }
}

/// Where the command socket listens, resolved from [`CommandSocketConfig::listen`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Endpoint {
    /// A Unix domain socket at this path.
    Unix(PathBuf),
    /// TCP at this address.
    Tcp(SocketAddr),
}

impl CommandSocketConfig {
    /// Where to listen; `run_dir` is the default directory of the Unix socket when
    /// `$XDG_RUNTIME_DIR` is not set.
    pub fn endpoint(&self, run_dir: &Path) -> Result<Endpoint, CommandSocketError> {
        let l = self.listen.trim();
        if l.is_empty() && cfg!(windows) {
            return Ok(Endpoint::Tcp(DEFAULT_TCP_ADDR.parse().map_err(
                |source| CommandSocketError::Address {
                    addr: DEFAULT_TCP_ADDR.into(),
                    source,
                },
            )?));
        }
        if l.is_empty() {
            // The run's directory (one socket per run directory, so concurrent runs in
            // different directories do not collide), unless its path is too long for a Unix
            // socket address; then `$XDG_RUNTIME_DIR`.
            let in_run_dir = run_dir.join(DEFAULT_SOCKET_NAME);
            let too_long = in_run_dir.as_os_str().len() >= MAX_SOCKET_PATH;
            let dir = std::env::var_os("XDG_RUNTIME_DIR")
                .map(PathBuf::from)
                .filter(|d| too_long && d.is_dir());
            return Ok(Endpoint::Unix(match dir {
                Some(d) => d.join(DEFAULT_SOCKET_NAME),
                None => in_run_dir,
            }));
        }
        if let Some(p) = l.strip_prefix("unix:") {
            return Ok(Endpoint::Unix(PathBuf::from(p)));
        }
        let a = l.strip_prefix("tcp:").unwrap_or(l);
        a.parse()
            .map(Endpoint::Tcp)
            .map_err(|source| CommandSocketError::Address {
                addr: self.listen.clone(),
                source,
            })
    }

    /// The token file of a TCP endpoint: `token_file`, else [`default_token_file`].
    pub fn token_path(&self) -> Option<PathBuf> {
        self.token_file.clone().or_else(default_token_file)
    }

    /// Check the ranges: `status_interval_ms` in 1..=60 000, `listen` well formed (a Unix socket
    /// only on Unix), a token file for TCP.
    pub fn validate(&self) -> Result<(), CommandSocketError> {
        if !(1..=60_000).contains(&self.status_interval_ms) {
            return Err(CommandSocketError::Config(format!(
                "supervisor.socket.status_interval_ms = {} is outside 1 to 60000",
                self.status_interval_ms
            )));
        }
        let endpoint = self.endpoint(Path::new("."))?;
        if cfg!(not(unix)) && matches!(endpoint, Endpoint::Unix(_)) {
            return Err(CommandSocketError::Config(format!(
                "supervisor.socket.listen = {:?}: Unix domain sockets are not available on this \
                 platform; use tcp:{DEFAULT_TCP_ADDR} (or leave listen empty for that)",
                self.listen
            )));
        }
        if let Endpoint::Tcp(_) = endpoint {
            if self.token_path().is_none() {
                let (file, hint) = if cfg!(windows) {
                    (
                        "a file only your account can read",
                        "; LOCALAPPDATA is not set, so there is no default token file",
                    )
                } else {
                    (
                        "a file of mode 0600",
                        "; or leave listen empty for a Unix socket only your account can use",
                    )
                };
                return Err(CommandSocketError::Config(format!(
                    "supervisor.socket.listen = {:?} is TCP, which needs supervisor.socket.token_file \
                     ({file} holding at least {MIN_TOKEN_BYTES} characters){hint}",
                    self.listen
                )));
            }
        }
        Ok(())
    }
}

/// The command socket failed.
#[derive(Debug, thiserror::Error)]
pub enum CommandSocketError {
    /// The listen address is not an address.
    #[error("supervisor.socket.listen = {addr:?} is not a socket address (e.g. tcp:127.0.0.1:47100 or unix:/run/user/1000/reprise.sock): {source}")]
    Address {
        /// What was configured.
        addr: String,
        /// Why it does not parse.
        source: std::net::AddrParseError,
    },
    /// A setting is out of range or inconsistent.
    #[error("{0}")]
    Config(String),
    /// The token file cannot be used.
    #[error("supervisor.socket.token_file {path}: {reason}")]
    Token {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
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

/// Read a token file: a regular file of mode 0600 (no permission for group or others; Windows
/// has no modes, and the file's directory must protect it), at most 4 KiB, whose trimmed content
/// is at least [`MIN_TOKEN_BYTES`] printable characters.
pub fn read_token_file(path: &Path) -> Result<String, CommandSocketError> {
    let err = |reason: String| CommandSocketError::Token {
        path: path.to_path_buf(),
        reason,
    };
    let meta = std::fs::symlink_metadata(path).map_err(|e| err(e.to_string()))?;
    if !meta.file_type().is_file() {
        return Err(err("not a regular file".into()));
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        if meta.mode() & 0o077 != 0 {
            return Err(err(format!(
                "mode {:o} grants access to group or others; chmod 600 it",
                meta.mode() & 0o777
            )));
        }
    }
    if meta.len() > 4096 {
        return Err(err(format!("{} bytes, more than 4096", meta.len())));
    }
    let text = std::fs::read_to_string(path).map_err(|e| err(e.to_string()))?;
    let token = text.trim();
    if token.len() < MIN_TOKEN_BYTES || !token.bytes().all(|b| b.is_ascii_graphic()) {
        return Err(err(format!(
            "the token must be at least {MIN_TOKEN_BYTES} printable characters without spaces"
        )));
    }
    Ok(token.to_owned())
}

/// Make the default token file ([`default_token_file`]) if it does not exist: its directory,
/// then a new file holding 64 hex digits from the OS random source (created with mode 0600 on
/// Unix; on Windows it inherits its directory's access list). An existing file is left alone.
pub fn create_token_file_if_missing(path: &Path) -> Result<(), CommandSocketError> {
    let err = |reason: String| CommandSocketError::Token {
        path: path.to_path_buf(),
        reason,
    };
    if std::fs::symlink_metadata(path).is_ok() {
        return Ok(());
    }
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| err(format!("creating its directory: {e}")))?;
    }
    let key = reprise_hal::net::key::Key::generate().map_err(|e| err(e.to_string()))?;
    match key.write_new_file(path) {
        Ok(()) => {
            tracing::info!(path = %path.display(), "command socket: created a new token file");
            Ok(())
        }
        // Another run created it in the meantime: use that one.
        Err(reprise_hal::net::key::KeyError::Io { source, .. })
            if source.kind() == std::io::ErrorKind::AlreadyExists =>
        {
            Ok(())
        }
        Err(e) => Err(err(e.to_string())),
    }
}

/// A bound command socket. A Unix socket's file is removed when this is dropped.
#[derive(Debug)]
pub struct CommandListener {
    kind: ListenerKind,
    name: String,
}

#[derive(Debug)]
enum ListenerKind {
    #[cfg(unix)]
    Unix {
        listener: UnixListener,
        path: PathBuf,
        uid: u32,
    },
    Tcp {
        listener: TcpListener,
        token: Arc<str>,
        token_file: PathBuf,
    },
}

impl CommandListener {
    /// Where it listens: the socket's path, or the TCP address.
    pub fn describe(&self) -> &str {
        &self.name
    }

    /// The TCP address, when listening on TCP.
    pub fn tcp_addr(&self) -> Option<SocketAddr> {
        match &self.kind {
            ListenerKind::Tcp { listener, .. } => listener.local_addr().ok(),
            #[cfg(unix)]
            ListenerKind::Unix { .. } => None,
        }
    }

    /// The file of the token a TCP client must send, when listening on TCP.
    pub fn token_file(&self) -> Option<&Path> {
        match &self.kind {
            ListenerKind::Tcp { token_file, .. } => Some(token_file),
            #[cfg(unix)]
            ListenerKind::Unix { .. } => None,
        }
    }

    /// The Unix socket's path, when listening on one.
    pub fn unix_path(&self) -> Option<&Path> {
        match &self.kind {
            #[cfg(unix)]
            ListenerKind::Unix { path, .. } => Some(path),
            ListenerKind::Tcp { .. } => None,
        }
    }
}

impl Drop for CommandListener {
    fn drop(&mut self) {
        #[cfg(unix)]
        if let ListenerKind::Unix { path, .. } = &self.kind {
            let _ = std::fs::remove_file(path);
        }
    }
}

/// Bind a Unix socket at `path` with mode 0600. A socket file left by a run that is gone is
/// replaced; a live one (something answers) or a file that is not a socket is an error.
#[cfg(unix)]
fn bind_unix(path: &Path) -> Result<CommandListener, CommandSocketError> {
    use std::os::unix::fs::{FileTypeExt, MetadataExt, PermissionsExt};
    let io = |source| CommandSocketError::Io {
        addr: path.display().to_string(),
        source,
    };
    if let Ok(meta) = std::fs::symlink_metadata(path) {
        if !meta.file_type().is_socket() {
            return Err(io(std::io::Error::new(
                std::io::ErrorKind::AlreadyExists,
                "a file that is not a socket is in the way",
            )));
        }
        if std::os::unix::net::UnixStream::connect(path).is_ok() {
            return Err(io(std::io::Error::new(
                std::io::ErrorKind::AddrInUse,
                "another process is listening there",
            )));
        }
        std::fs::remove_file(path).map_err(io)?;
    }
    let listener = UnixListener::bind(path).map_err(io)?;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o600)).map_err(io)?;
    // Connections are also checked by the peer's uid (the socket file's owner is this process),
    // which closes the moment between bind and chmod.
    let uid = std::fs::symlink_metadata(path).map_err(io)?.uid();
    Ok(CommandListener {
        name: path.display().to_string(),
        kind: ListenerKind::Unix {
            listener,
            path: path.to_path_buf(),
            uid,
        },
    })
}

#[derive(Debug, Deserialize)]
#[serde(tag = "cmd", rename_all = "kebab-case")]
enum Query {
    Status,
    Subscribe,
    Skill {
        action: SkillAction,
        #[serde(default)]
        version: Option<u32>,
    },
}

#[derive(Debug, Deserialize)]
#[serde(rename_all = "kebab-case")]
enum SkillAction {
    List,
    Rollback,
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
    #[serde(skip_serializing_if = "Option::is_none")]
    skill_version: Option<u32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    skills: Option<Vec<VersionRecord>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    rollback: Option<u32>,
}

/// The error sent before closing a connection whose line is no request.
const NOT_A_REQUEST: &str = "expected one JSON object per line with \"cmd\" one of status, \
     subscribe, skill (with \"action\" list or rollback and \"version\"), engage, disengage, \
     start (with optional \"cycles\"), stop, hold, replay; closing";

impl Reply<'_> {
    fn authenticated() -> Self {
        Self::ok()
    }

    /// A success with nothing in it (the other fields are filled in with `..Reply::ok()`).
    fn ok() -> Self {
        Reply {
            ok: true,
            status: None,
            queued: None,
            subscribed: None,
            error: None,
            skill_version: None,
            skills: None,
            rollback: None,
        }
    }

    fn error(e: String) -> Self {
        Reply {
            ok: false,
            error: Some(e),
            ..Reply::ok()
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
    versions: Option<Arc<SkillVersions>>,
}

impl CommandSocket {
    /// A server feeding `sender` and reading `board`; subscribers get a status every
    /// `status_interval_ms`.
    pub fn new(sender: CommandSender, board: Arc<StatusBoard>, status_interval_ms: u64) -> Self {
        Self {
            sender,
            board,
            status_interval: Duration::from_millis(status_interval_ms.max(1)),
            versions: None,
        }
    }

    /// Also answer `skill` requests (list the run's skill versions, roll back to one) from
    /// `versions`.
    pub fn with_skill_versions(mut self, versions: Arc<SkillVersions>) -> Self {
        self.versions = Some(versions);
        self
    }

    fn skill_reply(&self, action: SkillAction, version: Option<u32>) -> String {
        let Some(v) = self.versions.as_ref() else {
            return to_line(&Reply::error(
                "this run keeps no skill versions (no skill loaded through the cell)".into(),
            ));
        };
        match (action, version) {
            (SkillAction::List, _) => to_line(&Reply {
                skill_version: Some(self.board.latest().0.skill_version),
                skills: Some(v.list()),
                ..Reply::ok()
            }),
            (SkillAction::Rollback, None) => to_line(&Reply::error(
                "rollback needs \"version\": the number of a listed version".into(),
            )),
            (SkillAction::Rollback, Some(n)) => match v.rollback(n) {
                Ok(()) => to_line(&Reply {
                    rollback: Some(n),
                    ..Reply::ok()
                }),
                Err(e) => to_line(&Reply::error(e.to_string())),
            },
        }
    }

    /// Bind what `cfg.listen` says (see [`CommandSocketConfig::endpoint`]); `run_dir` is the
    /// default directory of the Unix socket.
    pub async fn bind(
        cfg: &CommandSocketConfig,
        run_dir: &Path,
    ) -> Result<CommandListener, CommandSocketError> {
        cfg.validate()?;
        match cfg.endpoint(run_dir)? {
            #[cfg(unix)]
            Endpoint::Unix(path) => bind_unix(&path),
            #[cfg(not(unix))]
            Endpoint::Unix(path) => Err(CommandSocketError::Config(format!(
                "{}: Unix domain sockets are not available on this platform",
                path.display()
            ))),
            Endpoint::Tcp(addr) => {
                let token_file = match &cfg.token_file {
                    Some(f) => f.clone(),
                    None => {
                        let f = default_token_file().ok_or_else(|| {
                            CommandSocketError::Config(
                                "TCP needs supervisor.socket.token_file".into(),
                            )
                        })?;
                        create_token_file_if_missing(&f)?;
                        f
                    }
                };
                let token: Arc<str> = read_token_file(&token_file)?.into();
                let listener =
                    TcpListener::bind(addr)
                        .await
                        .map_err(|source| CommandSocketError::Io {
                            addr: addr.to_string(),
                            source,
                        })?;
                let name = listener
                    .local_addr()
                    .map_or_else(|_| addr.to_string(), |a| a.to_string());
                Ok(CommandListener {
                    name,
                    kind: ListenerKind::Tcp {
                        listener,
                        token,
                        token_file,
                    },
                })
            }
        }
    }

    /// Serve connections on `listener` until the task is dropped. Each connection is its own
    /// task; a failing connection never stops the server.
    pub async fn serve(self, listener: CommandListener) -> Result<(), CommandSocketError> {
        let addr = listener.name.clone();
        tracing::info!(%addr, "command socket: listening");
        let io = |source| CommandSocketError::Io {
            addr: addr.clone(),
            source,
        };
        loop {
            let me = self.clone();
            match &listener.kind {
                #[cfg(unix)]
                ListenerKind::Unix { listener, uid, .. } => {
                    let (stream, _) = listener.accept().await.map_err(io)?;
                    let peer_uid = stream.peer_cred().map(|c| c.uid()).ok();
                    if peer_uid != Some(*uid) {
                        tracing::warn!(
                            ?peer_uid,
                            "command socket: connection of another user refused"
                        );
                        continue;
                    }
                    tokio::spawn(async move {
                        let (rd, wr) = stream.into_split();
                        if let Err(e) = me.connection(rd, wr, None).await {
                            tracing::debug!(error = %e, "command socket: connection ended");
                        }
                    });
                }
                ListenerKind::Tcp {
                    listener, token, ..
                } => {
                    let (stream, peer) = listener.accept().await.map_err(io)?;
                    let token = token.clone();
                    tokio::spawn(async move {
                        let (rd, wr) = stream.into_split();
                        if let Err(e) = me.connection(rd, wr, Some(&token)).await {
                            tracing::debug!(%peer, error = %e, "command socket: connection ended");
                        }
                    });
                }
            }
        }
    }

    /// Answer one request line: the reply and whether it subscribes; `None` when the line is
    /// no request (the connection is then closed).
    fn answer(&self, line: &str) -> Option<(String, bool)> {
        let reply = match serde_json::from_str::<Request>(line) {
            Ok(Request::Query(Query::Status)) => {
                let (s, _) = self.board.latest();
                to_line(&Reply {
                    status: Some(&s),
                    ..Reply::ok()
                })
            }
            Ok(Request::Query(Query::Skill { action, version })) => {
                self.skill_reply(action, version)
            }
            Ok(Request::Query(Query::Subscribe)) => {
                return Some((
                    to_line(&Reply {
                        subscribed: Some(true),
                        ..Reply::ok()
                    }),
                    true,
                ))
            }
            Ok(Request::Command(cmd)) => match self.sender.send(cmd) {
                Ok(()) => to_line(&Reply {
                    queued: Some(cmd.as_str()),
                    ..Reply::ok()
                }),
                Err(e) => to_line(&Reply::error(e.to_string())),
            },
            Err(_) => return None,
        };
        Some((reply, false))
    }

    /// One connection: over TCP (`token` given) the first line must authenticate; a line that is
    /// not JSON (HTTP, garbage) ends the connection.
    async fn connection<R, W>(self, rd: R, mut wr: W, token: Option<&str>) -> std::io::Result<()>
    where
        R: AsyncRead + Unpin,
        W: AsyncWrite + Unpin,
    {
        let mut lines = LineReader::new(BufReader::new(rd));
        if let Some(token) = token {
            match lines.next_line().await? {
                Some(Ok(l)) if authenticates(&l, token) => {
                    wr.write_all(to_line(&Reply::authenticated()).as_bytes())
                        .await?;
                }
                Some(_) => {
                    wr.write_all(
                        to_line(&Reply::error(
                            "the first line must be {\"cmd\":\"auth\",\"token\":\"...\"} with the \
                             token of supervisor.socket.token_file; closing"
                                .to_owned(),
                        ))
                        .as_bytes(),
                    )
                    .await?;
                    return Ok(());
                }
                None => return Ok(()),
            }
        }
        let mut subscribed = false;
        let mut last_version = u64::MAX;
        let mut interval = tokio::time::interval(self.status_interval);
        interval.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        loop {
            tokio::select! {
                // `next_line` is cancel-safe: a line split over several reads survives the
                // status tick winning the select.
                l = lines.next_line() => {
                    match l? {
                        None => return Ok(()),
                        Some(Err(LineError::TooLong)) => {
                            wr.write_all(to_line(&Reply::error(format!("request longer than {MAX_LINE_BYTES} bytes; closing"))).as_bytes()).await?;
                            return Ok(());
                        }
                        Some(Err(LineError::NotUtf8)) => {
                            wr.write_all(to_line(&Reply::error("request not UTF-8; closing".to_owned())).as_bytes()).await?;
                            return Ok(());
                        }
                        Some(Ok(line)) => {
                            let text = line.trim();
                            if text.is_empty() {
                                continue;
                            }
                            let Some((reply, sub)) = self.answer(text) else {
                                wr.write_all(to_line(&Reply::error(NOT_A_REQUEST.to_owned())).as_bytes()).await?;
                                return Ok(());
                            };
                            subscribed |= sub;
                            wr.write_all(reply.as_bytes()).await?;
                        }
                    }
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

/// Whether `line` is `{"cmd":"auth","token":T}` with `T` equal to `token` (constant time in the
/// token's content).
fn authenticates(line: &str, token: &str) -> bool {
    #[derive(Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Auth {
        cmd: String,
        token: String,
    }
    let Ok(a) = serde_json::from_str::<Auth>(line.trim()) else {
        return false;
    };
    a.cmd == "auth"
        && a.token.len() == token.len()
        && a.token
            .bytes()
            .zip(token.bytes())
            .fold(0u8, |acc, (x, y)| acc | (x ^ y))
            == 0
}

/// Why a line was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LineError {
    /// Longer than [`MAX_LINE_BYTES`].
    TooLong,
    /// Not UTF-8.
    NotUtf8,
}

/// A line reader whose partial line lives in the reader, not in the future: dropping a
/// [`LineReader::next_line`] future (a `tokio::select!` branch that lost) loses nothing.
#[derive(Debug)]
pub struct LineReader<R> {
    rd: R,
    partial: Vec<u8>,
    too_long: bool,
}

impl<R: AsyncBufRead + Unpin> LineReader<R> {
    /// A reader of `rd`.
    pub fn new(rd: R) -> Self {
        Self {
            rd,
            partial: Vec::new(),
            too_long: false,
        }
    }

    /// The next line without its newline: `None` at the end of the stream (a last line without
    /// newline is returned first), `Some(Err)` for a line too long or not UTF-8. Cancel-safe:
    /// the only await is `fill_buf`, and bytes are taken from the buffer only once copied here.
    pub async fn next_line(&mut self) -> std::io::Result<Option<Result<String, LineError>>> {
        loop {
            let chunk = self.rd.fill_buf().await?;
            if chunk.is_empty() {
                if self.partial.is_empty() && !self.too_long {
                    return Ok(None);
                }
                return Ok(Some(self.finish()));
            }
            let (take, done) = match chunk.iter().position(|&b| b == b'\n') {
                Some(i) => (i + 1, true),
                None => (chunk.len(), false),
            };
            let slice = chunk.get(..take).unwrap_or(chunk);
            let body = if done {
                slice.get(..slice.len().saturating_sub(1)).unwrap_or(slice)
            } else {
                slice
            };
            if self.partial.len() + body.len() > MAX_LINE_BYTES {
                self.too_long = true;
                self.partial.clear();
            } else if !self.too_long {
                self.partial.extend_from_slice(body);
            }
            self.rd.consume(take);
            if done {
                return Ok(Some(self.finish()));
            }
            if self.too_long {
                // Nothing more of this line is wanted: report it now.
                return Ok(Some(self.finish()));
            }
        }
    }

    fn finish(&mut self) -> Result<String, LineError> {
        let too_long = std::mem::take(&mut self.too_long);
        let bytes = std::mem::take(&mut self.partial);
        if too_long {
            return Err(LineError::TooLong);
        }
        String::from_utf8(bytes).map_err(|_| LineError::NotUtf8)
    }
}

fn to_line<T: Serialize>(v: &T) -> String {
    let mut s =
        serde_json::to_string(v).unwrap_or_else(|e| format!("{{\"ok\":false,\"error\":\"{e}\"}}"));
    s.push('\n');
    s
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_token_file_is_created_readable_only_by_its_owner_and_then_kept() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("Reprise").join(DEFAULT_TOKEN_NAME);
        create_token_file_if_missing(&path).unwrap();
        // On Unix `read_token_file` also refuses a file group or others may read.
        let token = read_token_file(&path).unwrap();
        assert_eq!(token.len(), 64, "32 random bytes as hex");
        assert!(token.len() >= MIN_TOKEN_BYTES);
        create_token_file_if_missing(&path).unwrap();
        assert_eq!(read_token_file(&path).unwrap(), token, "never replaced");
    }

    #[test]
    fn the_default_token_file_exists_only_on_windows() {
        assert_eq!(
            default_token_file().is_some(),
            cfg!(windows) && std::env::var_os("LOCALAPPDATA").is_some_and(|d| !d.is_empty())
        );
    }
}
