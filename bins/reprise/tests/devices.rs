//! `reprise devices` and `reprise serve --config` against the stand-in HD library
//! (`reprise_test_support::fake_hd`).
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{assert_ok, reprise};
use reprise_test_support::fake_hd::{Fake, OMNI, PREMIUM};
use std::path::{Path, PathBuf};

fn cell_file(dir: &Path, fake: &Fake, master: &str, slave: &str) -> PathBuf {
    let lib = format!("{:?}", fake.path().display().to_string());
    let text = format!(
        "[loop]\npacing = \"sleep\"\n\
         [master]\nbackend = \"openhaptics\"\nname = \"{master}\"\n[master.hd]\nlibrary_path = {lib}\n\
         [slave]\nbackend = \"openhaptics\"\nname = \"{slave}\"\n[slave.hd]\nlibrary_path = {lib}\n"
    );
    let path = dir.join("cell.toml");
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn devices_lists_the_cells_devices_with_their_figures_and_a_passing_check() {
    let dir = tempfile::tempdir().unwrap();
    let fake = Fake::new(Path::new(env!("CARGO_TARGET_TMPDIR")), "bin-devices");
    let cfg = cell_file(dir.path(), &fake, OMNI, PREMIUM);
    let out = reprise()
        .args(["devices", "--check-s", "0.3", "--json", "--config"])
        .arg(&cfg)
        .output()
        .unwrap();
    assert_ok(&out);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let list = v.as_array().unwrap();
    assert_eq!(list.len(), 2, "{v}");
    let omni = &list[0]["probe"];
    assert_eq!(list[0]["role"], "master");
    assert_eq!(omni["report"]["model"], "PHANTOM Omni");
    assert_eq!(omni["report"]["calibration_styles"][0], "inkwell");
    assert_eq!(omni["report"]["input_dof"], 6);
    assert!(omni["servo_rate_hz"].as_f64().unwrap() > 0.0);
    assert!(omni["hd_error"].is_null());
    assert_eq!(
        list[1]["probe"]["report"]["calibration_styles"][0],
        "encoder-reset"
    );
    // The text form names what a technician checks.
    let out = reprise()
        .args(["devices", "--check-s", "0.2", "--config"])
        .arg(&cfg)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    for word in [
        "serial",
        "calibration",
        "peak",
        "workspace",
        "motor temperature",
        "servo",
    ] {
        assert!(text.contains(word), "{word}: {text}");
    }
}

#[test]
fn devices_fails_and_says_why_when_a_device_is_missing() {
    let fake = Fake::new(Path::new(env!("CARGO_TARGET_TMPDIR")), "bin-missing");
    let dir = tempfile::tempdir().unwrap();
    let cfg = cell_file(dir.path(), &fake, OMNI, "no-such-device");
    let out = reprise()
        .args(["devices", "--check-s", "0.1", "--config"])
        .arg(&cfg)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("NOT FOUND") && text.contains("Touch Setup"),
        "{text}"
    );
}

#[test]
fn serve_both_without_two_names_is_refused_with_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    let key = dir.path().join("k.key");
    assert_ok(
        &reprise()
            .args(["keygen", "--out"])
            .arg(&key)
            .output()
            .unwrap(),
    );
    let out = reprise()
        .args([
            "serve",
            "--backend",
            "openhaptics",
            "--role",
            "both",
            "--key-file",
        ])
        .arg(&key)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("two devices need two names"), "{err}");
}
