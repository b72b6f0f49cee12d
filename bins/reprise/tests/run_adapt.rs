//! `reprise run` with `[adapt]` on, end to end through the binary on the simulator: the demo
//! records takes and learns a skill; `run` with that skill and its takes lets the scripted
//! operator take over mid-run; the takeover is written beside the log as a correction CSV,
//! adapted to on the adaptation thread, and the decision reaches the summary, the versions'
//! manifest and the log (an `Adapted` event; an accepted version also a `SkillSwapped` to it
//! before the next autonomous cycle).
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::{assert_ok, reprise};
use reprise_runtime::log::read_log;
use reprise_runtime::tick::{AdaptVerdict, SkillMethod};
use reprise_runtime::Event;
use std::path::{Path, PathBuf};

/// Runs the demo once into `dir` and returns its skill and its takes.
fn demo(dir: &Path) -> (PathBuf, Vec<PathBuf>) {
    let out = reprise()
        .args(["demo", "--no-network", "--out"])
        .arg(dir)
        .output()
        .unwrap();
    assert_ok(&out);
    let mut takes: Vec<PathBuf> = std::fs::read_dir(dir.join("takes"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "csv"))
        .collect();
    takes.sort();
    assert!(takes.len() >= 2, "the demo wrote {takes:?}");
    (dir.join("skill.rskill"), takes)
}

/// Runs `reprise run --json` with `[adapt] mode = MODE` into `out`; returns the summary.
fn run(dir: &Path, mode: &str, skill: &Path, takes: &[PathBuf], out: &Path) -> serde_json::Value {
    let cell = dir.join(format!("cell-{mode}.toml"));
    std::fs::write(&cell, format!("[adapt]\nmode = \"{mode}\"\n")).unwrap();
    let o = reprise()
        .args(["run", "--json", "--cycles", "2", "--config"])
        .arg(&cell)
        .arg("--skill")
        .arg(skill)
        .arg("--out")
        .arg(out)
        .arg("--takes")
        .args(takes)
        .output()
        .unwrap();
    assert_ok(&o);
    serde_json::from_slice(&o.stdout).unwrap()
}

fn events(log: &Path) -> Vec<Event> {
    let log = read_log(log).unwrap();
    log.frames
        .iter()
        .flat_map(|f| f.events.iter().copied())
        .collect()
}

#[test]
fn a_takeover_in_reprise_run_becomes_a_correction_that_is_adapted_to_recorded_and_logged() {
    let dir = tempfile::tempdir().unwrap();
    let (skill, takes) = demo(&dir.path().join("demo"));

    // Re-learn: the takeover (the scripted operator pushes the slave aside part-way through a
    // cycle) is learned together with the takes; the candidate stays near the last good path
    // outside the corrected phases, so it is accepted as version 2 and takes over.
    let out = dir.path().join("relearn");
    let s = run(dir.path(), "re-learn", &skill, &takes, &out);
    assert_eq!(s["adapt_mode"], "re-learn");
    assert_eq!(s["takeovers"], 1, "{s}");
    let decisions = s["adaptation"].as_array().unwrap();
    assert_eq!(decisions.len(), 1, "one correction, one decision: {s}");
    let d = &decisions[0];
    let csv = out.join(d["correction"].as_str().unwrap());
    let text = std::fs::read_to_string(&csv).unwrap();
    assert!(
        text.starts_with("t,x,y,z\n"),
        "{}",
        &text[..text.len().min(80)]
    );
    assert!(
        text.lines().count() > 1000,
        "a takeover of seconds at 1 kHz"
    );
    let ok = &d["outcome"]["Ok"];
    assert_eq!(ok["outcome"], "accepted", "{d}");
    assert_eq!(ok["version"], 2);
    assert_eq!(ok["method"]["method"], "re-learn");
    let weights = ok["method"]["weights"].as_array().unwrap();
    assert_eq!(
        weights.len(),
        takes.len() + 1,
        "the takes and the correction"
    );
    assert!(out.join("run-001.skill-v2.rskill").is_file());
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("run-001.skills.json")).unwrap())
            .unwrap();
    let v2 = &manifest["versions"][1];
    assert_eq!(v2["version"], 2);
    assert_eq!(v2["parent"], 1);
    assert_eq!(v2["method"], "re-learn");
    assert!(
        v2["inputs"]
            .as_array()
            .unwrap()
            .iter()
            .any(|i| i.as_str().unwrap().ends_with("correction0.csv")),
        "the provenance names the correction: {v2}"
    );
    let ev = events(&out.join("run-001.rlog"));
    let adapted = ev
        .iter()
        .position(|e| {
            matches!(
                e,
                Event::Adapted {
                    verdict: AdaptVerdict::Accepted,
                    version: 2,
                    method: SkillMethod::ReLearn
                }
            )
        })
        .expect("an Adapted event for version 2");
    let swapped = ev
        .iter()
        .position(|e| {
            matches!(
                e,
                Event::SkillSwapped {
                    version: 2,
                    method: SkillMethod::ReLearn
                }
            )
        })
        .expect("version 2 swapped in");
    assert!(adapted < swapped, "decided, then swapped in");
    // The adapted skill ran the remaining cycles and still entered every hole.
    let last = s["hand_overs"].as_array().unwrap().last().unwrap().clone();
    assert_eq!(last["holes_per_cycle"], serde_json::json!([4, 4]), "{s}");

    // Re-register: pushing the slave aside is no rigid motion of the task; the fitted motion
    // would move the path far from the last good one, so it is refused, reported and nothing
    // is swapped.
    let out = dir.path().join("reregister");
    let s = run(dir.path(), "re-register", &skill, &takes, &out);
    let d = &s["adaptation"][0]["outcome"]["Ok"];
    assert_eq!(d["outcome"], "refused", "{s}");
    assert_eq!(d["method"]["method"], "re-register");
    assert!(d["refusal"]["reason"].is_string(), "{d}");
    assert!(!out.join("run-001.skill-v2.rskill").exists());
    let ev = events(&out.join("run-001.rlog"));
    assert!(ev.iter().any(|e| matches!(
        e,
        Event::Adapted {
            verdict: AdaptVerdict::RefusedTooFar,
            version: 1,
            ..
        }
    )));
    assert!(!ev
        .iter()
        .any(|e| matches!(e, Event::SkillSwapped { version: 2, .. })));
}
