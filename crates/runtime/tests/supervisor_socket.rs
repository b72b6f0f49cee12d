//! The command socket over a real loopback TCP connection: commands reach the supervisor, the
//! status comes back, subscribers get a stream, malformed requests get an error, not a hang-up.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod supervisor_common;

use reprise_hal::Vec3;
use reprise_runtime::command_socket::{CommandSocket, CommandSocketConfig};
use reprise_runtime::{Config, Mode};
use supervisor_common::*;
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};

#[test]
fn commands_and_status_go_through_the_socket() {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap();
    let mut sup = supervisor_with_circle(&Config::default(), Vec3::new(0.0, -0.04, 0.0), 0.02, 1.0);
    let mut plant = Plant::new(Vec3::new(0.0, -0.03, 0.0), Vec3::zeros());
    assert!(run_until(&mut sup, &mut plant, Mode::TeleopEngaged, 500));
    let cfg = CommandSocketConfig {
        listen: "127.0.0.1:0".into(),
        status_interval_ms: 10,
    };
    let server = CommandSocket::new(
        sup.command_sender(),
        sup.status_board(),
        cfg.status_interval_ms,
    );
    let listener = rt.block_on(CommandSocket::bind(&cfg)).unwrap();
    let addr = listener.local_addr().unwrap();
    rt.spawn(server.serve(listener));

    let stream = rt.block_on(tokio::net::TcpStream::connect(addr)).unwrap();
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
    let r = ask(r#"{"cmd":"fly"}"#);
    assert_eq!(r["ok"], false);
    assert!(r["error"].as_str().unwrap().contains("engage"));
    let r = ask("not json");
    assert_eq!(r["ok"], false);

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
