//! Recording with the loop, reading back, recovering cut-off files, reproducibility, exports (MCAP: `mcap_export.rs`).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use reprise_hal::{DeviceInfo, ImpedanceCommand, MasterCommand, SlaveCommand, Vec3, VirtualTime};
use reprise_runtime::clock::VirtualClock;
use reprise_runtime::config::LoopConfig;
use reprise_runtime::export::csv::{write_take_csv, Signal};
use reprise_runtime::fake::fake_pair_on;
use reprise_runtime::log::{read_log, LogHeader, LogReader, StopReason};
use reprise_runtime::{
    ControlLoop, Event, Events, Mode, Recorder, RecorderConfig, RunLimit, TickHandler, TickInput,
    TickOutput,
};
use std::path::Path;

/// Follows the master; a take runs from tick `take.0` to the tick before `take.1`.
struct Follow {
    take: (u64, u64),
}

impl TickHandler for Follow {
    fn tick(&mut self, i: &TickInput, events: &mut Events) -> TickOutput {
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
            mode: Mode::TeleopEngaged,
        }
    }
}

/// Record `ticks` ticks of the fake devices on a virtual clock into `path`.
fn record(path: &Path, ticks: u64, take: (u64, u64)) {
    let time = VirtualTime::new();
    let (m, s) = fake_pair_on(&time);
    let mut header = LogHeader::new(
        DeviceInfo::phantom_omni("m", "fake"),
        DeviceInfo::phantom_premium_15a("s", "fake"),
        1000.0,
        "virtual",
    );
    header.aux_names[0] = "slave-x".into();
    let (rec, sink) = Recorder::create(path, &header, &RecorderConfig::default()).unwrap();
    let mut lp = ControlLoop::new(
        m,
        s,
        Follow { take },
        Box::new(VirtualClock::with_time(time)),
        LoopConfig::default(),
    )
    .with_recorder(sink)
    .with_probe(|i: &TickInput, _: &TickOutput| [i.slave.position_m.x, 0.0, 0.0, 0.0]);
    let stats = lp.run(RunLimit::duration_s(ticks as f64 / 1000.0));
    assert_eq!(stats.ticks, ticks);
    rec.finish(Some(stats.summary())).unwrap();
}

#[test]
fn a_recorded_run_reads_back_every_tick_with_its_take_and_statistics() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.rlog");
    record(&path, 2_000, (100, 600));
    let log = read_log(&path).unwrap();
    assert!(log.recovery.is_clean(), "{:?}", log.recovery);
    assert_eq!(log.frames.len(), 2_000);
    for (k, f) in log.frames.iter().enumerate() {
        assert_eq!(f.tick, k as u64);
        assert_eq!(
            f.time_ns,
            k as u64 * 1_000_000,
            "virtual time is exactly one period per tick"
        );
        assert!(f.master_fresh && f.slave_fresh && f.slave_cmd_ok);
        assert_eq!(f.aux[0].to_bits(), f.slave.position_m.x.to_bits());
    }
    assert_eq!(log.takes.len(), 1);
    let t = &log.takes[0];
    assert_eq!(
        (t.start_tick, t.end_tick, t.stopped, t.frames_missing),
        (100, 599, true, 0)
    );
    assert!((t.duration_s() - 0.499).abs() < 1e-12);
    let trailer = log.trailer.unwrap();
    assert_eq!(trailer.frames_written, 2_000);
    let stats = trailer.stats.unwrap();
    assert_eq!(
        (stats.ticks, stats.overruns, stats.frames_dropped),
        (2_000, 0, 0)
    );
    assert_eq!(stats.period.max_ns, 1_000_000);
    assert_eq!(log.header.aux_names[0], "slave-x");
}

#[test]
fn a_file_cut_at_any_byte_gives_back_every_complete_frame_and_counts_the_rest() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.rlog");
    record(&path, 50, (10, 20));
    let bytes = std::fs::read(&path).unwrap();
    // Offsets of record ends, from a clean read.
    let mut ends = Vec::new();
    let mut r = LogReader::new(&bytes[..]).unwrap();
    let header_len = r.recovery().bytes_valid;
    while r.next_record().unwrap().is_some() {
        ends.push(r.recovery().bytes_valid);
    }
    assert_eq!(ends.len(), 51, "50 frames and the trailer");
    for cut in (header_len as usize..bytes.len())
        .step_by(7)
        .chain([bytes.len() - 1])
    {
        let mut r = LogReader::new(&bytes[..cut]).unwrap();
        let mut frames = 0;
        while let Some(rec) = r.next_record().unwrap() {
            if matches!(rec, reprise_runtime::log::Record::Frame(_)) {
                frames += 1;
            }
        }
        let complete = ends.iter().filter(|&&e| e <= cut as u64).count();
        assert_eq!(frames, complete.min(50), "cut at {cut}");
        let rec = r.recovery();
        assert_eq!(rec.bytes_valid + rec.bytes_dropped, cut as u64);
        let at_boundary = cut as u64 == header_len || ends.contains(&(cut as u64));
        assert_eq!(
            rec.stop == StopReason::End,
            at_boundary,
            "cut at {cut}: {rec:?}"
        );
        if !at_boundary {
            assert_eq!(rec.stop, StopReason::Truncated);
        }
    }
}

/// Before: one flipped byte stopped the reader there and the rest of the log was lost (90 % of a
/// recording with the byte at 10 %), with `inspect`, `export` and `replay` exiting 0.
#[test]
fn a_flipped_bit_loses_only_the_damaged_frame_and_the_skipped_range_is_reported() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.rlog");
    record(&path, 100, (0, 0));
    let mut bytes = std::fs::read(&path).unwrap();
    let mut r = LogReader::new(&bytes[..]).unwrap();
    let mut starts = Vec::new();
    for _ in 0..41 {
        starts.push(r.recovery().bytes_valid);
        r.next_record().unwrap();
    }
    let (frame40, frame41) = (starts[40], r.recovery().bytes_valid);
    let at = frame40 as usize + 100; // inside frame 40's payload
    bytes[at] ^= 0x10;
    let mut r = LogReader::new(&bytes[..]).unwrap();
    let mut frames = Vec::new();
    while let Some(rec) = r.next_record().unwrap() {
        if let reprise_runtime::log::Record::Frame(f) = rec {
            frames.push(f.tick);
        }
    }
    // Every frame but the damaged one, and the trailer.
    assert_eq!(frames.len(), 99);
    assert!(!frames.contains(&40) && frames.contains(&41) && frames.contains(&99));
    let rec = r.recovery();
    assert_eq!(rec.stop, StopReason::End);
    assert!(!rec.is_clean());
    assert_eq!(rec.skipped.len(), 1, "{rec:?}");
    assert_eq!(
        (rec.skipped[0].start, rec.skipped[0].end),
        (frame40, frame41)
    );
    assert_eq!(rec.skipped[0].reason, StopReason::BadChecksum);
    assert_eq!(rec.bytes_valid + rec.bytes_dropped, bytes.len() as u64);
    assert!(rec.damage_summary().unwrap().contains("1 skipped range"));
}

/// Garbage overwriting several records, and a wrong length field: the reader skips each damaged
/// range and resumes at the next valid record.
#[test]
fn overwritten_ranges_and_a_bad_length_are_skipped_and_reading_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.rlog");
    record(&path, 200, (0, 0));
    let mut bytes = std::fs::read(&path).unwrap();
    let mut r = LogReader::new(&bytes[..]).unwrap();
    let mut starts = Vec::new();
    while r.next_record().unwrap().is_some() {
        starts.push(r.recovery().bytes_valid);
    }
    let total = bytes.len();
    // Garbage over frames ~50-52 (from inside 50 to inside 53).
    let (a, b) = (starts[49] as usize + 3, starts[52] as usize + 5);
    for (i, x) in bytes[a..b].iter_mut().enumerate() {
        *x = (i as u8).wrapping_mul(37).wrapping_add(11);
    }
    // A length field of frame 120 claiming more than the file holds.
    let l = starts[119] as usize;
    bytes[l..l + 4].copy_from_slice(&(15u32 << 20).to_le_bytes());
    let mut r = LogReader::new(&bytes[..]).unwrap();
    let mut n = 0;
    while let Some(rec) = r.next_record().unwrap() {
        n += usize::from(matches!(rec, reprise_runtime::log::Record::Frame(_)));
    }
    let rec = r.recovery();
    assert_eq!(rec.skipped.len(), 2, "{rec:?}");
    assert_eq!(n, 200 - 4 - 1, "{rec:?}");
    assert_eq!(rec.bytes_valid + rec.bytes_dropped, total as u64);
    assert_eq!(rec.stop, StopReason::End);
}

#[test]
fn two_runs_of_the_same_simulated_setup_write_byte_identical_logs() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a.rlog"), dir.path().join("b.rlog"));
    record(&a, 3_000, (500, 2_500));
    record(&b, 3_000, (500, 2_500));
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
}

#[test]
fn an_exported_take_is_a_demonstration_the_learner_reads_back_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.rlog");
    record(&path, 1_000, (200, 700));
    let log = read_log(&path).unwrap();
    let frames = log.take_frames(0).unwrap();
    let mut csv = Vec::new();
    let report = write_take_csv(frames, 0, Signal::SlavePosition, &mut csv).unwrap();
    assert_eq!(report.rows, 500);
    let demo = reprise_learn::Demonstration::from_csv_bytes("take0.csv", &csv).unwrap();
    assert_eq!(demo.dof_names, ["x", "y", "z"]);
    assert_eq!(demo.len(), 500);
    assert_eq!(demo.t_s[0], 0.0);
    assert!((demo.t_s[499] - 0.499).abs() < 1e-12);
    for (i, f) in frames.iter().enumerate() {
        for d in 0..3 {
            assert_eq!(
                demo.columns[d][i].to_bits(),
                f.slave.position_m[d].to_bits()
            );
        }
    }
    assert!(log.take_frames(1).is_err());
}
