//! Helpers shared by the command-line tests: run the built `reprise` binary and check it.
#![allow(dead_code)]

use std::process::{Command, Output};

/// The `reprise` binary of this build.
pub fn reprise() -> Command {
    Command::new(env!("CARGO_BIN_EXE_reprise"))
}

/// Fails the test with the command's stderr unless it exited with status 0.
pub fn assert_ok(out: &Output) {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
