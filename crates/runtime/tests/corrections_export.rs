//! A run with takeovers: every correction (takeover until hand-back) and every take is exported
//! as demonstration CSV with a manifest, and reads back as the frames it came from.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use reprise_hal::{DeviceInfo, ImpedanceCommand, MasterCommand, SlaveCommand, Vec3, VirtualTime};
use reprise_learn::Demonstration;
use reprise_runtime::clock::VirtualClock;
use reprise_runtime::config::LoopConfig;
use reprise_runtime::export::csv::Signal;
use reprise_runtime::export::takes::{export_takes, SegmentKind};
use reprise_runtime::fake::fake_pair_on;
use reprise_runtime::log::{read_log, CorrectionEnd, LogHeader};
use reprise_runtime::{
    Cause, ControlLoop, Event, Events, Mode, Recorder, RecorderConfig, RunLimit, TickHandler,
    TickInput, TickOutput,
};
use std::path::Path;

/// Autonomous, except from each takeover tick to the tick before its hand-back; a take over
/// `take`.
struct Script {
    takeovers: Vec<(u64, u64)>,
    take: (u64, u64),
    last: Mode,
}

impl TickHandler for Script {
    fn tick(&mut self, i: &TickInput, events: &mut Events) -> TickOutput {
        let teleop = self
            .takeovers
            .iter()
            .any(|&(a, b)| i.tick >= a && i.tick < b);
        let mode = if teleop {
            Mode::TeleopEngaged
        } else {
            Mode::AutoRunning
        };
        if mode != self.last {
            let cause = if teleop {
                Cause::Takeover
            } else {
                Cause::Command
            };
            events.push(Event::ModeChanged {
                from: self.last,
                to: mode,
                cause,
            });
            self.last = mode;
        }
        if i.tick == self.take.0 {
            events.push(Event::TakeStarted);
        }
        if i.tick == self.take.1 {
            events.push(Event::TakeStopped);
        }
        let cmd =
            ImpedanceCommand::hold(i.master.position_m, Vec3::repeat(300.0), Vec3::repeat(3.0));
        TickOutput {
            slave: SlaveCommand::Impedance(cmd),
            master: MasterCommand::zero(),
            mode,
        }
    }
}

fn record(path: &Path, ticks: u64, script: Script) {
    let time = VirtualTime::new();
    let (m, s) = fake_pair_on(&time);
    let header = LogHeader::new(
        DeviceInfo::phantom_omni("m", "fake"),
        DeviceInfo::phantom_premium_15a("s", "fake"),
        1000.0,
        "virtual",
    );
    let (rec, sink) = Recorder::create(path, &header, &RecorderConfig::default()).unwrap();
    let mut lp = ControlLoop::new(
        m,
        s,
        script,
        Box::new(VirtualClock::with_time(time)),
        LoopConfig::default(),
    )
    .with_recorder(sink);
    let stats = lp.run(RunLimit::duration_s(ticks as f64 / 1000.0));
    rec.finish(Some(stats.summary())).unwrap();
}

#[test]
fn every_correction_and_take_is_exported_as_a_demonstration_with_its_provenance() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.rlog");
    record(
        &path,
        1_500,
        Script {
            takeovers: vec![(200, 450), (900, 1_500)],
            take: (300, 400),
            last: Mode::AutoRunning,
        },
    );
    let log = read_log(&path).unwrap();
    let corrections = log.corrections();
    assert_eq!(corrections.len(), 2);
    assert_eq!(
        (corrections[0].span.start_tick, corrections[0].span.end_tick),
        (200, 449)
    );
    assert_eq!(corrections[0].ended_by, CorrectionEnd::HandBack);
    assert_eq!(corrections[1].ended_by, CorrectionEnd::LogEnd);

    let out = dir.path().join("takes");
    let m = export_takes(&log, &path, Signal::SlavePosition, &out, false).unwrap();
    let kinds: Vec<(SegmentKind, usize)> = m.segments.iter().map(|s| (s.kind, s.index)).collect();
    assert_eq!(
        kinds,
        vec![
            (SegmentKind::Take, 0),
            (SegmentKind::Correction, 0),
            (SegmentKind::Correction, 1)
        ]
    );
    for (seg, c) in m.segments[1..].iter().zip(&corrections) {
        let file = out.join(seg.file.as_deref().unwrap());
        let bytes = std::fs::read(&file).unwrap();
        let demo = Demonstration::from_csv_bytes(&file, &bytes).unwrap();
        let frames = log.correction_frames(c).unwrap();
        assert_eq!(demo.len(), frames.len());
        assert_eq!(seg.rows, frames.len());
        assert_eq!(seg.blake3.as_deref(), Some(demo.content_hash.as_str()));
        assert_eq!(seg.ticks, (c.span.start_tick, c.span.end_tick));
    }
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("run-takes.json")).unwrap()).unwrap();
    assert_eq!(manifest["segments"][2]["ended_by"], "log-end");
    // A second export into the same place is refused unless asked to overwrite.
    assert!(export_takes(&log, &path, Signal::SlavePosition, &out, false).is_err());
    assert!(export_takes(&log, &path, Signal::SlavePosition, &out, true).is_ok());
}
