//! `reprise learn` and `reprise reproduce` end to end on the committed example demonstrations.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;

fn demos() -> Vec<PathBuf> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../examples/demos");
    (1..=4).map(|i| root.join(format!("take{i}.csv"))).collect()
}

mod common;
use common::{assert_ok, reprise};

#[test]
fn learn_then_reproduce_writes_a_skill_and_a_trajectory() {
    let dir = tempfile::tempdir().unwrap();
    let skill = dir.path().join("peg.skill");
    let out = reprise()
        .args([
            "learn",
            "--kind",
            "rhythmic",
            "--components",
            "30",
            "--json",
            "--out",
        ])
        .arg(&skill)
        .args(demos())
        .output()
        .unwrap();
    assert_ok(&out);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["components"][0], 30);
    assert_eq!(v["demonstrations"].as_array().unwrap().len(), 4);
    let span2 = v["demonstrations"][1]["phase_span_cycles"]
        .as_f64()
        .unwrap();
    assert!(span2 < 0.7, "take2 is clipped; estimated span {span2}");

    let traj = dir.path().join("traj.csv");
    let st = reprise()
        .args(["reproduce", "--skill"])
        .arg(&skill)
        .args(["--cycles", "2", "--rate", "50", "--out"])
        .arg(&traj)
        .status()
        .unwrap();
    assert!(st.success());
    let text = std::fs::read_to_string(&traj).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("t,x,y,z"));
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|f| f.parse().unwrap()).collect())
        .collect();
    let period = v["reference_period_s"].as_f64().unwrap();
    let last_t = rows.last().unwrap()[0];
    assert!(
        (last_t - 2.0 * period).abs() < 0.05,
        "two cycles: {last_t} vs {}",
        2.0 * period
    );
    // It starts where the reference started.
    let first = std::fs::read_to_string(&demos()[0]).unwrap();
    let r0: Vec<f64> = first
        .lines()
        .nth(1)
        .unwrap()
        .split(',')
        .map(|f| f.parse().unwrap())
        .collect();
    for d in 1..4 {
        assert!(
            (rows[0][d] - r0[d]).abs() < 0.002,
            "start DOF {d}: {} vs {}",
            rows[0][d],
            r0[d]
        );
    }

    let st = reprise()
        .args(["reproduce", "--skill"])
        .arg(&skill)
        .args(["--start", "-0.03,0.0,0.03", "--duration", "3", "--out"])
        .arg(&traj)
        .status()
        .unwrap();
    assert!(st.success());
}

#[test]
fn bad_inputs_fail_with_a_message_naming_the_problem() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.csv");
    std::fs::write(&bad, "t,x\n0,1\n0,2\n").unwrap();
    let out = reprise()
        .args(["learn", "--kind", "rhythmic", "--out"])
        .arg(dir.path().join("s.skill"))
        .arg(&bad)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("bad.csv:3") && err.contains("does not increase"),
        "{err}"
    );

    let out = reprise()
        .args(["learn", "--kind", "rhythmic", "--method", "bogus", "--out"])
        .arg(dir.path().join("s.skill"))
        .args(demos())
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("em-dmp"),
        "lists the valid methods"
    );

    let junk = dir.path().join("junk.skill");
    std::fs::write(&junk, b"RPRSKILL\x01\x00\x00\x00garbage").unwrap();
    let out = reprise()
        .args(["reproduce", "--skill"])
        .arg(&junk)
        .args(["--out"])
        .arg(dir.path().join("t.csv"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("junk.skill"));
}

#[test]
fn a_discrete_skill_reproduced_towards_a_new_goal_ends_there() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("reach.csv");
    let mut text = String::from("t,x,y\n");
    for i in 0..=200 {
        let u = i as f64 / 200.0;
        let s = 10.0 * u.powi(3) - 15.0 * u.powi(4) + 6.0 * u.powi(5);
        let bow = 0.01 * (std::f64::consts::PI * s).sin();
        text.push_str(&format!("{},{},{}\n", 2.0 * u, 0.08 * s, bow));
    }
    std::fs::write(&csv, text).unwrap();
    let skill = dir.path().join("reach.json");
    let st = reprise()
        .args(["learn", "--kind", "discrete", "--format", "json", "--out"])
        .arg(&skill)
        .arg(&csv)
        .status()
        .unwrap();
    assert!(st.success());
    let traj = dir.path().join("traj.csv");
    let out = reprise()
        .args(["reproduce", "--skill"])
        .arg(&skill)
        .args([
            "--start",
            "0.01,0.02",
            "--goal",
            "0.05,-0.06",
            "--cycles",
            "1.5",
            "--out",
        ])
        .arg(&traj)
        .output()
        .unwrap();
    assert_ok(&out);
    let text = std::fs::read_to_string(&traj).unwrap();
    let last: Vec<f64> = text
        .lines()
        .last()
        .unwrap()
        .split(',')
        .map(|f| f.parse().unwrap())
        .collect();
    assert!(
        (last[1] - 0.05).abs() < 1e-4 && (last[2] + 0.06).abs() < 1e-4,
        "ends at {last:?}"
    );

    // A damaged skill file: a non-zero exit naming the field, and nothing written.
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&skill).unwrap()).unwrap();
    v["skill"]["groups"][0]["means"]
        .as_array_mut()
        .unwrap()
        .pop();
    std::fs::write(&skill, serde_json::to_vec(&v).unwrap()).unwrap();
    let bad = dir.path().join("bad.csv");
    let out = reprise()
        .args(["reproduce", "--skill"])
        .arg(&skill)
        .arg("--out")
        .arg(&bad)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("groups[0].means"), "{err}");
    assert!(!bad.exists());
}
