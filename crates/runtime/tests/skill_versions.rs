//! Skill versions of a run: each is written next to the log with its provenance, offered to
//! the supervisor, which swaps it in; the command socket lists them and rolls back to one.
//!
//! Unix only: it talks to the command socket over a Unix socket (the requests do not depend on
//! the transport; TCP, the default on Windows, is tested in `supervisor_socket.rs`).
#![cfg(unix)]
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod supervisor_common;

use reprise_learn::adapt::{transform_skill, PlanarRigid};
use reprise_learn::synth::{draw_takes, sample_takes, SynthOptions};
use reprise_learn::{learn, LearnOptions};
use reprise_runtime::command_socket::{CommandSocket, CommandSocketConfig};
use reprise_runtime::executor::LearnedSkill;
use reprise_runtime::skill_versions::SkillVersions;
use reprise_runtime::supervisor::Supervisor;
use reprise_runtime::{Config, Event, Mode};
use std::sync::Arc;
use supervisor_common::*;
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};

#[test]
fn versions_are_written_with_provenance_swapped_in_listed_and_rolled_back() {
    let takes = draw_takes(&SynthOptions::default(), 1);
    let demos = sample_takes(&takes, 100.0, 1).unwrap();
    let skill = learn(&demos, &LearnOptions::default(), &mut |_| {})
        .unwrap()
        .skill;
    let cfg = Config::default();
    let (m, s) = infos();
    let mut sup = Supervisor::new(cfg.sections(), &m, &s)
        .unwrap()
        .with_skill(Box::new(LearnedSkill::new(&skill).unwrap()))
        .unwrap();
    sup.set_skill_version(1);
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("run-001.rlog");
    let versions = Arc::new(
        SkillVersions::new(&log, sup.skill_slot(), &skill, vec!["take1.csv".into()]).unwrap(),
    );
    assert!(dir.path().join("run-001.skill-v1.rskill").exists());

    // A re-registered version, offered while the operator teleoperates: it loads at once.
    let moved = transform_skill(
        &skill,
        &PlanarRigid::about(1, 0.05, [0.0, 0.0, 0.0], [0.004, 0.0, 0.0]),
    )
    .unwrap();
    let v2 = versions
        .add(
            moved,
            1,
            "re-register",
            vec!["run-001-correction0.csv".into()],
            "2.9°, 4.0 mm".into(),
            None,
        )
        .unwrap();
    assert_eq!(v2, 2);
    let back = reprise_learn::skill_file::load(dir.path().join("run-001.skill-v2.rskill")).unwrap();
    assert_eq!(back.dmp.goal, versions.skill(2).unwrap().dmp.goal);
    let mut plant = Plant::new(reprise_hal::Vec3::new(0.0, -0.03, 0.0), Default::default());
    let mut swaps = Vec::new();
    for _ in 0..600 {
        plant.master.velocity_mps = Default::default();
        let (_, ev) = step(&mut sup, &mut plant);
        swaps.extend(ev.iter().filter_map(|e| match e {
            Event::SkillSwapped { version, .. } => Some(*version),
            _ => None,
        }));
    }
    assert_eq!(sup.mode(), Mode::TeleopEngaged);
    assert_eq!(swaps, vec![2]);

    // The socket lists both with their provenance and rolls back to version 1.
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap();
    let scfg = CommandSocketConfig {
        listen: format!("unix:{}", dir.path().join("cmd.sock").display()),
        status_interval_ms: 10,
        token_file: None,
    };
    let server = CommandSocket::new(sup.command_sender(), sup.status_board(), 10)
        .with_skill_versions(versions.clone());
    let listener = rt.block_on(CommandSocket::bind(&scfg, dir.path())).unwrap();
    let path = listener.unix_path().unwrap().to_path_buf();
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
    let r = ask(r#"{"cmd":"skill","action":"list"}"#);
    assert_eq!(r["ok"], true, "{r}");
    assert_eq!(r["skill_version"], 2);
    assert_eq!(r["skills"][1]["method"], "re-register");
    assert_eq!(r["skills"][1]["parent"], 1);
    assert_eq!(r["skills"][1]["inputs"][0], "run-001-correction0.csv");
    let r = ask(r#"{"cmd":"skill","action":"rollback","version":7}"#);
    assert_eq!(r["ok"], false);
    let r = ask(r#"{"cmd":"skill","action":"rollback","version":1}"#);
    assert_eq!(r["rollback"], 1, "{r}");
    let mut swaps = Vec::new();
    for _ in 0..10 {
        let (_, ev) = step(&mut sup, &mut plant);
        swaps.extend(ev.iter().filter_map(|e| match e {
            Event::SkillSwapped { version, .. } => Some(*version),
            _ => None,
        }));
    }
    assert_eq!(swaps, vec![1]);
    assert_eq!(sup.status().skill_version, 1);
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("run-001.skills.json")).unwrap())
            .unwrap();
    let actions: Vec<&str> = manifest["history"]
        .as_array()
        .unwrap()
        .iter()
        .map(|h| h["action"].as_str().unwrap())
        .collect();
    assert_eq!(actions, vec!["added", "added", "offered", "rollback"]);
}
