//! The command socket over a real Unix socket and a real loopback TCP connection: commands reach
//! the supervisor, the status comes back, subscribers get a stream; the Unix socket is 0600, TCP
//! wants the token first, a line that is no request (HTTP, garbage) ends the connection, and a
//! command split over two reads of a subscribed connection is obeyed.
//!
//! The Unix-socket tests run on Unix only; TCP with its token (the default on Windows) is tested
//! everywhere.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod supervisor_common;

use reprise_hal::Vec3;
use reprise_runtime::command_socket::{CommandSocket, CommandSocketConfig};
use reprise_runtime::{Config, Mode};
#[cfg(unix)]
use std::os::unix::fs::PermissionsExt;
use std::time::Duration;
use supervisor_common::*;
use tokio::io::{AsyncBufReadExt, AsyncReadExt, AsyncWriteExt, BufReader};

#[cfg(unix)]
#[test]
fn commands_and_status_go_through_the_socket() {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap();
    let (mut sup, mut plant) = engaged();
    let dir = tempfile::tempdir().unwrap();
    let cfg = CommandSocketConfig {
        listen: format!("unix:{}", dir.path().join("cmd.sock").display()),
        status_interval_ms: 10,
        token_file: None,
    };
    let server = CommandSocket::new(
        sup.command_sender(),
        sup.status_board(),
        cfg.status_interval_ms,
    );
    let listener = rt.block_on(CommandSocket::bind(&cfg, dir.path())).unwrap();
    let path = listener.unix_path().unwrap().to_path_buf();
    let mode = std::fs::metadata(&path).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode, 0o600, "the socket is only for the operator's account");
    rt.spawn(server.serve(listener));

    let stream = rt.block_on(tokio::net::UnixStream::connect(&path)).unwrap();
    let (rd, mut wr) = stream.into_split();
    let mut rd = BufReader::new(rd).lines();
    let mut ask = |req: &str| -> serde_json::Value {
        rt.block_on(async {
            wr.write_all(req.as_bytes()).await.unwrap();
            wr.write_all(b"\n").await.unwrap();
            serde_json::from_str(&rd.next_line().await.unwrap().unwrap()).unwrap()
        })
    };
    let r = ask(r#"{"cmd":"status"}"#);
    assert_eq!(r["ok"], true);
    assert_eq!(r["status"]["mode"], "TeleopEngaged");
    let r = ask(r#"{"cmd":"start","cycles":2}"#);
    assert_eq!(r["queued"], "start");

    // The loop applies the queued command at its next tick and publishes.
    for _ in 0..20 {
        step(&mut sup, &mut plant);
    }
    // 20 ticks after a start the executor is still in its 150 ms starting phase.
    assert_eq!(sup.mode(), Mode::AutoStarting);
    let r = ask(r#"{"cmd":"status"}"#);
    assert_eq!(r["status"]["cycles_target"], 2);
    assert_eq!(r["status"]["mode"], "AutoStarting");

    // A subscriber sees the status change.
    let r = ask(r#"{"cmd":"subscribe"}"#);
    assert_eq!(r["subscribed"], true);
    let map = *sup.teleop().map();
    for _ in 0..300 {
        // The hand follows the guidance (otherwise the operator would be taking over).
        plant.move_master_to(map.inverse_position(&plant.slave.position_m));
        step(&mut sup, &mut plant);
    }
    // The stream sends the latest status whenever it changed; the newest soon says running.
    let seen_running = rt.block_on(async {
        for _ in 0..10 {
            let next =
                tokio::time::timeout(std::time::Duration::from_secs(5), rd.next_line()).await;
            let Ok(next) = next else { return false };
            let line: serde_json::Value = serde_json::from_str(&next.unwrap().unwrap()).unwrap();
            if line["status"]["mode"] == "AutoRunning" {
                return true;
            }
        }
        false
    });
    assert!(seen_running);
}

/// A supervisor in teleoperation with its plant.
fn engaged() -> (reprise_runtime::supervisor::Supervisor, Plant) {
    let mut sup = supervisor_with_circle(&Config::default(), Vec3::new(0.0, -0.04, 0.0), 0.02, 1.0);
    let mut plant = Plant::new(Vec3::new(0.0, -0.03, 0.0), Vec3::zeros());
    assert!(run_until(&mut sup, &mut plant, Mode::TeleopEngaged, 500));
    (sup, plant)
}

/// Serve `sup`'s command socket on a Unix socket in a new temporary directory.
#[cfg(unix)]
fn serve_unix(
    rt: &tokio::runtime::Runtime,
    sup: &reprise_runtime::supervisor::Supervisor,
) -> (tempfile::TempDir, std::path::PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let cfg = CommandSocketConfig {
        listen: format!("unix:{}", dir.path().join("cmd.sock").display()),
        status_interval_ms: 10,
        token_file: None,
    };
    let server = CommandSocket::new(sup.command_sender(), sup.status_board(), 10);
    let listener = rt.block_on(CommandSocket::bind(&cfg, dir.path())).unwrap();
    let path = listener.unix_path().unwrap().to_path_buf();
    rt.spawn(server.serve(listener));
    (dir, path)
}

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap()
}

/// Everything the server sends until it closes the connection (or 5 s pass).
async fn read_to_close<R: tokio::io::AsyncRead + Unpin>(rd: &mut R) -> (String, bool) {
    let mut out = Vec::new();
    let closed = tokio::time::timeout(Duration::from_secs(5), rd.read_to_end(&mut out))
        .await
        .is_ok();
    (String::from_utf8_lossy(&out).into_owned(), closed)
}

/// The modes of the next three ticks: whether a queued command was applied.
fn queued_commands(
    sup: &mut reprise_runtime::supervisor::Supervisor,
    plant: &mut Plant,
) -> Vec<Mode> {
    let mut modes = Vec::new();
    for _ in 0..3 {
        step(sup, plant);
        modes.push(sup.mode());
    }
    modes
}

/// The status tick used to win the `select!` while half a line was read, and the half was lost:
/// `{"cmd":` then, 250 ms later, `"hold"}` got an error and the slave was not held.
#[cfg(unix)]
#[test]
fn a_hold_split_over_two_reads_of_a_subscribed_connection_is_obeyed() {
    let rt = runtime();
    let (mut sup, mut plant) = engaged();
    let (_dir, path) = serve_unix(&rt, &sup);
    let replies = rt.block_on(async {
        let s = tokio::net::UnixStream::connect(&path).await.unwrap();
        let (rd, mut wr) = s.into_split();
        let mut rd = BufReader::new(rd).lines();
        wr.write_all(b"{\"cmd\":\"subscribe\"}\n").await.unwrap();
        wr.write_all(b"{\"cmd\":").await.unwrap();
        tokio::time::sleep(Duration::from_millis(250)).await;
        wr.write_all(b"\"hold\"}\n").await.unwrap();
        let mut replies = Vec::new();
        while let Ok(Ok(Some(l))) =
            tokio::time::timeout(Duration::from_millis(300), rd.next_line()).await
        {
            replies.push(l);
        }
        replies
    });
    let answers: Vec<&String> = replies.iter().filter(|l| l.contains("\"ok\"")).collect();
    assert_eq!(answers.len(), 2, "{replies:?}");
    assert!(answers[1].contains("\"queued\":\"hold\""), "{replies:?}");
    assert!(queued_commands(&mut sup, &mut plant).contains(&Mode::Hold));
}

/// An HTTP request (what a web page's `fetch` sends to a local port) and garbage are no
/// requests: the connection is closed at the first such line, before the body that would have
/// been a command is read.
#[cfg(unix)]
#[test]
fn a_line_that_is_no_request_ends_the_connection_before_anything_is_obeyed() {
    let rt = runtime();
    let (mut sup, mut plant) = engaged();
    let (_dir, path) = serve_unix(&rt, &sup);
    for first in [
        "POST / HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: text/plain\r\n\r\n{\"cmd\":\"hold\"}\n",
        "\u{1b}garbage\n{\"cmd\":\"hold\"}\n",
        "{\"cmd\":\"fly\"}\n{\"cmd\":\"hold\"}\n",
    ] {
        let (text, closed) = rt.block_on(async {
            let mut s = tokio::net::UnixStream::connect(&path).await.unwrap();
            s.write_all(first.as_bytes()).await.unwrap();
            read_to_close(&mut s).await
        });
        assert!(closed, "{first:?}: still open");
        assert!(!text.contains("queued"), "{first:?} was obeyed: {text}");
        assert!(text.contains("\"ok\":false"), "{text}");
    }
    assert!(!queued_commands(&mut sup, &mut plant).contains(&Mode::Hold));
}

/// TCP is an option only with a token from a 0600 file (Unix; on Windows any token file, and
/// the default one when none is configured); the first line must carry it.
#[test]
fn tcp_wants_the_token_first_and_a_private_token_file() {
    let rt = runtime();
    let (mut sup, mut plant) = engaged();
    let dir = tempfile::tempdir().unwrap();
    let token = "0123456789abcdef0123456789abcdef";
    let token_file = dir.path().join("token");
    std::fs::write(&token_file, format!("{token}\n")).unwrap();
    let mut cfg = CommandSocketConfig {
        listen: "tcp:127.0.0.1:0".into(),
        status_interval_ms: 10,
        token_file: None,
    };
    #[cfg(unix)]
    {
        let e = rt
            .block_on(CommandSocket::bind(&cfg, dir.path()))
            .unwrap_err();
        assert!(e.to_string().contains("token_file"), "{e}");
        cfg.token_file = Some(token_file.clone());
        std::fs::set_permissions(&token_file, std::fs::Permissions::from_mode(0o644)).unwrap();
        let e = rt
            .block_on(CommandSocket::bind(&cfg, dir.path()))
            .unwrap_err();
        assert!(e.to_string().contains("chmod 600"), "{e}");
        std::fs::set_permissions(&token_file, std::fs::Permissions::from_mode(0o600)).unwrap();
    }
    cfg.token_file = Some(token_file.clone());
    let server = CommandSocket::new(sup.command_sender(), sup.status_board(), 10);
    let listener = rt.block_on(CommandSocket::bind(&cfg, dir.path())).unwrap();
    let addr = listener.tcp_addr().unwrap();
    rt.spawn(server.serve(listener));
    // Without the token: closed, nothing obeyed.
    let (text, closed) = rt.block_on(async {
        let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
        s.write_all(b"{\"cmd\":\"hold\"}\n").await.unwrap();
        read_to_close(&mut s).await
    });
    assert!(closed && !text.contains("queued"), "{text}");
    let (text, closed) = rt.block_on(async {
        let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
        s.write_all(b"{\"cmd\":\"auth\",\"token\":\"0123456789abcdef0123456789abcdeX\"}\n{\"cmd\":\"hold\"}\n")
            .await
            .unwrap();
        read_to_close(&mut s).await
    });
    assert!(closed && !text.contains("queued"), "{text}");
    assert!(!queued_commands(&mut sup, &mut plant).contains(&Mode::Hold));
    // With it: obeyed.
    let text = rt.block_on(async {
        let s = tokio::net::TcpStream::connect(addr).await.unwrap();
        let (rd, mut wr) = s.into_split();
        let mut rd = BufReader::new(rd).lines();
        wr.write_all(
            format!("{{\"cmd\":\"auth\",\"token\":\"{token}\"}}\n{{\"cmd\":\"hold\"}}\n")
                .as_bytes(),
        )
        .await
        .unwrap();
        let a = rd.next_line().await.unwrap().unwrap();
        let b = rd.next_line().await.unwrap().unwrap();
        format!("{a}\n{b}")
    });
    assert!(text.contains("\"queued\":\"hold\""), "{text}");
    assert!(queued_commands(&mut sup, &mut plant).contains(&Mode::Hold));
}

/// The default is a Unix socket in the run's directory (so runs in different directories do not
/// collide), and a stale socket file of a run that is gone is replaced.
#[cfg(unix)]
#[test]
fn the_default_is_a_unix_socket_and_a_stale_file_is_replaced() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = CommandSocketConfig::default();
    let ep = cfg.endpoint(dir.path()).unwrap();
    assert_eq!(
        ep,
        reprise_runtime::command_socket::Endpoint::Unix(dir.path().join("reprise-command.sock"))
    );
    let rt = runtime();
    let path = dir.path().join("stale.sock");
    drop(std::os::unix::net::UnixListener::bind(&path).unwrap());
    assert!(path.exists());
    let cfg = CommandSocketConfig {
        listen: format!("unix:{}", path.display()),
        ..CommandSocketConfig::default()
    };
    let l = rt.block_on(CommandSocket::bind(&cfg, dir.path())).unwrap();
    // A second run on the same path is refused while the first listens.
    assert!(rt.block_on(CommandSocket::bind(&cfg, dir.path())).is_err());
    drop(l);
    assert!(
        !path.exists(),
        "the socket file is removed when the listener is dropped"
    );
}

/// On Windows the default is TCP on the loopback address with the token file in the user's local
/// application data directory; a Unix socket is refused at validation, naming the key.
#[cfg(windows)]
#[test]
fn the_default_on_windows_is_loopback_tcp_with_a_token_in_the_profile() {
    use reprise_runtime::command_socket::{Endpoint, DEFAULT_TCP_ADDR};
    let dir = tempfile::tempdir().unwrap();
    let cfg = CommandSocketConfig::default();
    let ep = cfg.endpoint(dir.path()).unwrap();
    assert_eq!(ep, Endpoint::Tcp(DEFAULT_TCP_ADDR.parse().unwrap()));
    if let Some(base) = std::env::var_os("LOCALAPPDATA") {
        assert_eq!(
            cfg.token_path(),
            Some(
                std::path::PathBuf::from(base)
                    .join("Reprise")
                    .join("command-token")
            )
        );
        cfg.validate().unwrap();
    }
    let unix = CommandSocketConfig {
        listen: "unix:C:\\reprise.sock".into(),
        ..CommandSocketConfig::default()
    };
    let e = unix.validate().unwrap_err();
    assert!(e.to_string().contains("supervisor.socket.listen"), "{e}");
}
