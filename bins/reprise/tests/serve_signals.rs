//! `reprise serve` stops the same way on SIGTERM and SIGINT, with or without `--duration-s`:
//! the client gets a Bye, the commanded slave is held, the final statistics are printed (before,
//! SIGTERM killed the server outright and Ctrl-C was handled only without `--duration-s`). A
//! Hello for a role the server does not serve is counted in `--json`.
//!
//! Unix only: the signals are sent with `kill`. On Windows the same stop is Ctrl-C or Ctrl-Break
//! in the server's console, which a test cannot send to a child without sharing its console.
#![cfg(unix)]
#![allow(clippy::unwrap_used, clippy::expect_used)]

use reprise_hal::net::{ClientConfig, Key, NetError, NetLink, Roles};
use std::io::{BufRead, BufReader, Read};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn free_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn stop_with(signal: &str, duration: Option<&str>) {
    let dir = tempfile::tempdir().unwrap();
    let key_file = dir.path().join("k");
    let key = Key::generate().unwrap();
    key.write_new_file(&key_file).unwrap();
    let port = free_port();
    let listen = format!("127.0.0.1:{port}");
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_reprise"));
    cmd.args([
        "serve",
        "--backend",
        "sim",
        "--role",
        "slave",
        "--json",
        "--listen",
        &listen,
    ])
    .arg("--key-file")
    .arg(&key_file)
    .args(["--status-every-s", "0"]);
    if let Some(d) = duration {
        cmd.args(["--duration-s", d]);
    }
    let mut child = cmd
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut err = BufReader::new(child.stderr.take().unwrap());
    let mut line = String::new();
    err.read_line(&mut line).unwrap();
    assert!(line.contains("serving"), "{line}");
    // A refused Hello (no master here), then a real session commanding the slave.
    let addr = listen.parse().unwrap();
    assert!(NetLink::connect(ClientConfig::new(addr, key.clone(), Roles::Both)).is_err());
    let mut cfg = ClientConfig::new(addr, key, Roles::Slave);
    cfg.watchdog_ns = 2_000_000_000;
    let link = NetLink::connect(cfg).unwrap();
    let mut slave = link.slave().unwrap();
    use reprise_hal::{Device, Slave};
    slave.start().unwrap();
    let s = slave.read().unwrap();
    slave
        .command(&reprise_hal::SlaveCommand::Impedance(
            reprise_hal::ImpedanceCommand::hold(
                s.position_m,
                reprise_hal::Vec3::repeat(200.0),
                reprise_hal::Vec3::repeat(5.0),
            ),
        ))
        .unwrap();
    std::thread::sleep(Duration::from_millis(50));
    let status = Command::new("kill")
        .args([signal, &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let t0 = Instant::now();
    let exit = loop {
        if let Some(e) = child.try_wait().unwrap() {
            break e;
        }
        assert!(t0.elapsed() < Duration::from_secs(10), "still running");
        std::thread::sleep(Duration::from_millis(10));
    };
    let mut rest = String::new();
    err.read_to_string(&mut rest).unwrap();
    let mut out = String::new();
    child
        .stdout
        .take()
        .unwrap()
        .read_to_string(&mut out)
        .unwrap();
    assert!(exit.success(), "{signal}: {exit:?}\n{rest}");
    assert!(rest.contains("stopped ("), "{rest}");
    let json: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(json["hellos_refused_role"], 1, "{json}");
    // The client heard the Bye.
    let t0 = Instant::now();
    let ended = loop {
        match slave.read() {
            Err(NetError::SessionEnded(r)) => break Some(r),
            _ if t0.elapsed() > Duration::from_secs(2) => break None,
            _ => std::thread::sleep(Duration::from_millis(5)),
        }
    };
    assert_eq!(
        ended,
        Some(reprise_hal::net::message::ByeReason::ServerShutdown),
        "{signal}"
    );
}

#[test]
fn sigterm_stops_the_server_cleanly() {
    stop_with("-TERM", None);
}

#[test]
fn sigint_stops_the_server_cleanly_even_with_a_duration() {
    stop_with("-INT", Some("60"));
}
