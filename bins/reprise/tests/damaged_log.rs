//! A log with a flipped byte at 10 %: `inspect` and `export` (and `replay`, through the same
//! reader and warning) read past the damage and
//! say so loudly on stderr, with the counts (before: the rest of the log was silently dropped
//! and every verb exited 0 as if the log were whole).
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::{assert_ok, reprise};

#[test]
fn inspect_and_export_warn_about_a_damaged_log_and_keep_its_rest() {
    let dir = tempfile::tempdir().unwrap();
    let out = reprise()
        .args(["record", "--duration", "3", "--out"])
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
    for verb in [
        vec!["inspect".to_owned()],
        vec![
            "export".to_owned(),
            "--mcap".to_owned(),
            dir.path().join("x.mcap").display().to_string(),
        ],
    ] {
        let o = reprise().args(&verb).arg(&bad).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            err.contains("WARNING") && err.contains("damaged log"),
            "{verb:?}: {err}"
        );
    }
}
