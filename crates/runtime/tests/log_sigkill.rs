//! A recording process killed with SIGKILL mid-run leaves a log whose every flushed frame is
//! recovered. The test re-runs its own binary as the child (selected by an environment
//! variable); the child records on the monotonic clock at 1 kHz with a 20 ms flush interval and
//! prints how many frames the writer has flushed; the parent kills it and reads the log.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use reprise_hal::{DeviceInfo, MasterCommand, SlaveCommand, VirtualTime};
use reprise_runtime::clock::MonotonicClock;
use reprise_runtime::config::{LoopConfig, Pacing};
use reprise_runtime::fake::fake_pair_on;
use reprise_runtime::log::{read_log, LogHeader};
use reprise_runtime::{
    ControlLoop, Events, Mode, Recorder, RecorderConfig, RunLimit, TickHandler, TickInput,
    TickOutput,
};
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::Duration;

const CHILD_ENV: &str = "REPRISE_SIGKILL_CHILD_LOG";

struct Idle;
impl TickHandler for Idle {
    fn tick(&mut self, _: &TickInput, _: &mut Events) -> TickOutput {
        TickOutput {
            slave: SlaveCommand::Idle,
            master: MasterCommand::zero(),
            mode: Mode::Disabled,
        }
    }
}

/// The child: record until killed (at most 30 s), reporting flushed frames on stdout.
#[test]
fn sigkill_child() {
    let Ok(path) = std::env::var(CHILD_ENV) else {
        return;
    };
    let (m, s) = fake_pair_on(&VirtualTime::new());
    let header = LogHeader::new(
        DeviceInfo::phantom_omni("m", "fake"),
        DeviceInfo::phantom_premium_15a("s", "fake"),
        1000.0,
        "sleep",
    );
    let cfg = RecorderConfig {
        flush_interval: Duration::from_millis(20),
        queue_capacity: 4096,
    };
    let (rec, sink) = Recorder::create(std::path::Path::new(&path), &header, &cfg).unwrap();
    let loop_cfg = LoopConfig {
        pacing: Pacing::Sleep,
        ..LoopConfig::default()
    };
    let lp = ControlLoop::new(m, s, Idle, Box::new(MonotonicClock::new(0)), loop_cfg)
        .with_recorder(sink);
    let th = lp.spawn(RunLimit::duration_s(30.0)).unwrap();
    let mut last = 0;
    while !th.is_finished() {
        let flushed = rec.progress().frames_flushed;
        if flushed != last {
            println!("flushed {flushed}");
            last = flushed;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}

#[test]
fn a_recording_killed_with_sigkill_keeps_every_flushed_frame() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("killed.rlog");
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "sigkill_child",
            "--nocapture",
            "--test-threads=1",
        ])
        .env(CHILD_ENV, &path)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let mut last_flushed = 0u64;
    for line in BufReader::new(stdout).lines() {
        let line = line.unwrap();
        if let Some(n) = line.strip_prefix("flushed ") {
            last_flushed = n.trim().parse().unwrap();
            if last_flushed >= 300 {
                break;
            }
        }
    }
    assert!(last_flushed >= 300, "the child never flushed 300 frames");
    // SIGKILL on Unix (TerminateProcess on Windows): the child gets no chance to finish the log.
    child.kill().unwrap();
    let status = child.wait().unwrap();
    assert!(!status.success());
    let log = read_log(&path).unwrap();
    assert!(log.trailer.is_none(), "a killed run has no trailer");
    assert!(
        log.frames.len() as u64 >= last_flushed,
        "recovered {} frames, {} were flushed before the kill",
        log.frames.len(),
        last_flushed
    );
    for (k, f) in log.frames.iter().enumerate() {
        assert_eq!(f.tick, k as u64, "frames are contiguous from tick 0");
    }
    assert_eq!(
        log.recovery.bytes_valid + log.recovery.bytes_dropped,
        std::fs::metadata(&path).unwrap().len()
    );
}
