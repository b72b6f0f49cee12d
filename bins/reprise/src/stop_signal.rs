//! The operator's request to stop a verb that runs until stopped (`record`, `run`, `serve`).
//!
//! - Unix: SIGINT (Ctrl-C) or SIGTERM (`kill`, a service manager).
//! - Windows: Ctrl-C, Ctrl-Break, or the console window being closed (Windows then allows the
//!   process a few seconds to finish before it ends it).
//!
//! Every one of them stops the verb the same way: the loop ends at a tick boundary, devices are
//! held or disabled, the log is closed and the summary printed.

/// Wait until the operator asks to stop; the name of what arrived (`"SIGINT"`, `"Ctrl-Break"`,
/// ...). Fails only when a handler cannot be installed. The handlers are installed at the first
/// poll: create the future once and keep it (a fresh one per loop iteration could miss a signal).
#[cfg(unix)]
pub(crate) async fn requested() -> std::io::Result<&'static str> {
    use tokio::signal::unix::{signal, SignalKind};
    let mut term = signal(SignalKind::terminate())?;
    tokio::select! {
        r = tokio::signal::ctrl_c() => r.map(|()| "SIGINT"),
        _ = term.recv() => Ok("SIGTERM"),
    }
}

/// Wait until the operator asks to stop; the name of what arrived (`"SIGINT"`, `"Ctrl-Break"`,
/// ...). Fails only when a handler cannot be installed. The handlers are installed at the first
/// poll: create the future once and keep it (a fresh one per loop iteration could miss a signal).
#[cfg(windows)]
pub(crate) async fn requested() -> std::io::Result<&'static str> {
    use tokio::signal::windows::{ctrl_break, ctrl_c, ctrl_close};
    let mut c = ctrl_c()?;
    let mut brk = ctrl_break()?;
    let mut close = ctrl_close()?;
    tokio::select! {
        _ = c.recv() => Ok("Ctrl-C"),
        _ = brk.recv() => Ok("Ctrl-Break"),
        _ = close.recv() => Ok("console closed"),
    }
}

/// Wait until the operator asks to stop (Ctrl-C); the name of what arrived.
#[cfg(not(any(unix, windows)))]
pub(crate) async fn requested() -> std::io::Result<&'static str> {
    tokio::signal::ctrl_c().await.map(|()| "Ctrl-C")
}
