//! A log with a flipped byte at 10 %: `inspect`, `export` and `replay` read past the damage and
//! say so loudly on stderr, with the counts (before: the rest of the log was silently dropped
//! and every verb exited 0 as if the log were whole; `replay` played a second of a take).
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::{assert_ok, reprise};

#[test]
fn inspect_export_and_replay_warn_about_a_damaged_log_and_keep_its_rest() {
    let dir = tempfile::tempdir().unwrap();
    let out = reprise()
        .args(["record", "--duration", "12", "--out"])
        .arg(dir.path())
        .output()
        .unwrap();
    assert_ok(&out);
    let log = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|e| e == "rlog"))
        .unwrap();
    let frames = |p: &std::path::Path| -> u64 {
        let o = reprise()
            .args(["inspect", "--json"])
            .arg(p)
            .output()
            .unwrap();
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        v["recovery"]["records"].as_u64().unwrap()
    };
    let clean = frames(&log);
    let mut bytes = std::fs::read(&log).unwrap();
    let at = bytes.len() / 10;
    bytes[at] ^= 0x5a;
    let bad = dir.path().join("damaged.rlog");
    std::fs::write(&bad, &bytes).unwrap();
    let kept = frames(&bad);
    assert!(
        kept + 3 >= clean && kept < clean,
        "{kept} of {clean} records kept"
    );
    // The take (from 3.8 s on, past the damage) is replayed whole, as from the clean log.
    let replayed = |p: &std::path::Path| -> String {
        let o = reprise().arg("replay").arg(p).output().unwrap();
        assert_ok(&o);
        String::from_utf8_lossy(&o.stdout)
            .lines()
            .next()
            .unwrap_or_default()
            .replace(&p.display().to_string(), "LOG")
    };
    let whole = replayed(&log);
    assert!(whole.starts_with("replaying take 0 ("), "{whole}");
    assert_eq!(replayed(&bad), whole);
    for verb in [
        vec!["inspect".to_owned()],
        vec![
            "export".to_owned(),
            "--mcap".to_owned(),
            dir.path().join("x.mcap").display().to_string(),
        ],
        vec!["replay".to_owned()],
    ] {
        let o = reprise().args(&verb).arg(&bad).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            err.contains("WARNING") && err.contains("damaged log"),
            "{verb:?}: {err}"
        );
        assert!(
            err.contains("record") && err.contains("skipped"),
            "{verb:?} gives no counts: {err}"
        );
    }
}
