//! The MCAP export read back with the `mcap` crate's own reader: chunks, compression, indexes,
//! summary and schemas; every signal of the log round-trips; two exports are identical.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use reprise_hal::{
    DeviceInfo, DeviceRole, ErrorKind, ImpedanceCommand, MasterCommand, MasterState, SlaveCommand,
    SlaveState, Vec3,
};
use reprise_runtime::export::mcap::{write_mcap, write_mcap_with};
use reprise_runtime::log::{read_log, Frame, LogHeader};
use reprise_runtime::viz::{Channel, Plate, VizOptions};
use reprise_runtime::{Cause, Event, Mode, Recorder, RecorderConfig, TripReason};
use serde_json::Value;
use std::collections::BTreeMap;
use std::io::Cursor;
use std::path::Path;

const MODES: [Mode; 5] = [
    Mode::TeleopAligning,
    Mode::TeleopEngaged,
    Mode::AutoStarting,
    Mode::AutoRunning,
    Mode::Hold,
];

/// A log of `n` frames whose every field varies (seeded arithmetic, no two frames alike), with
/// events of every kind and a mode change every 500 ticks.
fn write_log(path: &Path, n: u64) {
    let mut header = LogHeader::new(
        DeviceInfo::phantom_omni("m", "fake"),
        DeviceInfo::phantom_premium_15a("s", "fake"),
        1000.0,
        "virtual",
    );
    header.aux_names = [
        "operator-phase-rad".into(),
        String::new(),
        "x".into(),
        String::new(),
    ];
    header.notes = "mcap test".into();
    header.config = serde_json::json!({"recording": {"notes": "cfg"}});
    let (rec, mut sink) = Recorder::create(path, &header, &RecorderConfig::default()).unwrap();
    sink.set_wait_when_full(true);
    for k in 0..n {
        let x = k as f64;
        let v = |a: f64| {
            Vec3::new(
                (x * a).sin() * 0.05,
                (x * a * 0.7).cos() * 0.03,
                x * a * 1e-4,
            )
        };
        let mut f = Frame {
            tick: k,
            time_ns: k * 1_000_000 + (k % 7) * 13,
            master: MasterState {
                position_m: v(0.011),
                velocity_mps: v(0.013),
                force_n: v(0.017),
                orientation: nalgebra::UnitQuaternion::from_euler_angles(x * 1e-3, 0.2, -0.1),
                buttons: reprise_hal::Buttons((k % 4) as u8),
                in_inkwell: k.is_multiple_of(3),
                ..MasterState::default()
            },
            slave: SlaveState {
                position_m: v(0.019),
                velocity_mps: v(0.023),
                joint_rad: [x * 1e-3, -x * 2e-3, 0.5],
                joint_velocity_radps: [0.1, x * 1e-4, -0.2],
                contact_force_n: v(0.029),
                applied_force_n: v(0.031),
                saturated: k.is_multiple_of(5),
                ..SlaveState::default()
            },
            master_fresh: !k.is_multiple_of(11),
            slave_fresh: !k.is_multiple_of(13),
            master_cmd: MasterCommand { force_n: v(0.037) },
            slave_cmd: if k.is_multiple_of(9) {
                SlaveCommand::Idle
            } else {
                SlaveCommand::Impedance(ImpedanceCommand {
                    position_m: v(0.041),
                    velocity_mps: v(0.043),
                    stiffness_n_per_m: Vec3::new(900.0, 800.0 + x, 700.0),
                    damping_ns_per_m: Vec3::new(14.0, 13.0, 12.0),
                    feedforward_n: v(0.047),
                })
            },
            master_cmd_ok: !k.is_multiple_of(17),
            slave_cmd_ok: !k.is_multiple_of(19),
            in_take: (200..700).contains(&k),
            mode: MODES[(k / 500) as usize % MODES.len()],
            aux: [x * 1e-3, 0.0, -x, 0.25],
            ..Frame::default()
        };
        f.master.stamp.seq = k;
        f.master.stamp.device_time_ns = k * 999_000;
        f.slave.stamp.seq = k + 5;
        f.slave.stamp.device_time_ns = k * 1_001_000;
        if k.is_multiple_of(500) && k > 0 {
            f.events.push(Event::ModeChanged {
                from: MODES[(k / 500 - 1) as usize % MODES.len()],
                to: f.mode,
                cause: Cause::Trip(TripReason::Speed),
            });
        }
        match k {
            200 => f.events.push(Event::TakeStarted),
            700 => f.events.push(Event::TakeStopped),
            333 => {
                f.events.push(Event::Clamped { limit: 2 });
                f.events.push(Event::Tripped(TripReason::Watchdog));
                f.events.push(Event::DeviceError {
                    role: DeviceRole::Slave,
                    kind: ErrorKind::CommunicationLost,
                });
                f.events_dropped = 3;
            }
            _ => {}
        }
        assert!(sink.push(&f));
    }
    rec.finish(None).unwrap();
}

fn export(
    path: &Path,
    plate: Option<Plate>,
) -> (Vec<u8>, reprise_runtime::export::mcap::McapReport) {
    let mut out = Cursor::new(Vec::new());
    let r = write_mcap_with(std::fs::File::open(path).unwrap(), &mut out, |h| {
        let mut o = VizOptions::for_header(h)?;
        o.plate = plate;
        Ok(o)
    })
    .unwrap();
    (out.into_inner(), r)
}

fn plate() -> Plate {
    let c = Vec3::new(0.0, -0.05, 0.0);
    Plate {
        top_centre_m: c,
        thickness_m: 0.03,
        half_size_m: 0.1,
        hole_centres_m: [(1.0, 1.0), (1.0, -1.0), (-1.0, -1.0), (-1.0, 1.0)]
            .map(|(a, b)| c + Vec3::new(0.03 * a, 0.0, 0.03 * b)),
        hole_radius_m: 0.005,
        hole_depth_m: 0.025,
        peg_radius_m: 0.004,
    }
}

#[test]
fn the_export_is_chunked_lz4_compressed_indexed_and_every_message_has_its_schema() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.rlog");
    write_log(&path, 3_000);
    let (bytes, report) = export(&path, Some(plate()));
    assert_eq!(report.frames, 3_000);
    assert_eq!(report.bytes, bytes.len() as u64);
    let summary = mcap::Summary::read(&bytes)
        .unwrap()
        .expect("a summary section");
    let stats = summary.stats.as_ref().expect("statistics");
    assert_eq!(stats.message_count, report.messages);
    assert_eq!(stats.channel_count as usize, Channel::ALL.len());
    assert_eq!(stats.metadata_count, 3);
    assert!(summary.chunk_indexes.len() > 1, "several chunks");
    for ci in &summary.chunk_indexes {
        assert_eq!(ci.compression, "lz4");
        assert!(ci.compressed_size < ci.uncompressed_size);
        let idx = summary.read_message_indexes(&bytes, ci).unwrap();
        assert!(!idx.is_empty(), "every chunk has message indexes");
    }
    let names: Vec<&str> = summary
        .metadata_indexes
        .iter()
        .map(|m| m.name.as_str())
        .collect();
    assert_eq!(
        names,
        ["reprise.header", "reprise.devices", "reprise.config"]
    );
    let header = mcap::read::metadata(&bytes, &summary.metadata_indexes[0]).unwrap();
    assert_eq!(header.metadata["notes"], "mcap test");
    assert_eq!(header.metadata["clock"], "virtual");
    for c in Channel::ALL {
        let ch = &summary.channels[&c.id()];
        assert_eq!(ch.topic, c.spec().topic);
        assert_eq!(ch.message_encoding, "json");
        let schema = ch.schema.as_ref().expect("every channel has a schema");
        assert_eq!(schema.name, c.spec().schema_name);
        assert_eq!(schema.encoding, "jsonschema");
        let _: Value = serde_json::from_slice(&schema.data).unwrap();
    }
    let mut per_channel: BTreeMap<u16, u64> = BTreeMap::new();
    let mut last_time = 0;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        assert!(m.channel.schema.is_some());
        let _: Value = serde_json::from_slice(&m.data).unwrap();
        assert!(m.log_time >= last_time, "messages in log-time order");
        last_time = m.log_time;
        *per_channel.entry(m.channel.id).or_default() += 1;
    }
    for (i, c) in Channel::ALL.iter().enumerate() {
        assert_eq!(
            per_channel.get(&c.id()).copied().unwrap_or(0),
            report.per_channel[i]
        );
        assert_eq!(stats.channel_message_counts[&c.id()], report.per_channel[i]);
    }
    // Seeking: a message in the middle is found through the indexes alone.
    let ci = &summary.chunk_indexes[summary.chunk_indexes.len() / 2];
    let idx = summary.read_message_indexes(&bytes, ci).unwrap();
    let (chan, entries) = idx.iter().next().unwrap();
    let m = summary.seek_message(&bytes, ci, &entries[0]).unwrap();
    assert_eq!(m.channel.id, chan.id);
    assert_eq!(m.log_time, entries[0].log_time);
}

fn of<T: serde::de::DeserializeOwned>(v: &Value) -> T {
    serde_json::from_value(v.clone()).unwrap()
}

#[test]
fn every_signal_of_the_log_round_trips_through_the_raw_channels() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.rlog");
    write_log(&path, 1_200);
    let log = read_log(&path).unwrap();
    let (bytes, _) = export(&path, None);
    let mut got: BTreeMap<u64, Frame> = BTreeMap::new();
    let mut text_events = 0;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let v: Value = serde_json::from_slice(&m.data).unwrap();
        let Some(c) = Channel::from_id(u64::from(m.channel.id)) else {
            panic!("unknown channel {}", m.channel.id)
        };
        if c == Channel::Log {
            text_events += 1;
            continue;
        }
        let Some(tick) = v["tick"].as_u64() else {
            continue;
        };
        let f = got.entry(tick).or_default();
        f.tick = tick;
        f.time_ns = v["time_ns"].as_u64().unwrap();
        assert_eq!(
            m.log_time, f.time_ns,
            "virtual-time log: log time is loop time"
        );
        match c {
            Channel::Master => {
                f.master_fresh = v["fresh"].as_bool().unwrap();
                f.master = of(&v["state"]);
            }
            Channel::Slave => {
                f.slave_fresh = v["fresh"].as_bool().unwrap();
                f.slave = of(&v["state"]);
            }
            Channel::Command => {
                f.slave_cmd = of(&v["slave"]);
                f.master_cmd = of(&v["master"]);
                f.slave_cmd_ok = v["slave_ok"].as_bool().unwrap();
                f.master_cmd_ok = v["master_ok"].as_bool().unwrap();
            }
            Channel::Mode => {
                f.mode = MODES
                    .into_iter()
                    .find(|md| md.as_str() == v["mode"])
                    .unwrap();
                f.in_take = v["in_take"].as_bool().unwrap();
            }
            Channel::Aux => f.aux = of(&v["values"]),
            Channel::Events => {
                for e in v["events"].as_array().unwrap() {
                    f.events.push(of(e));
                }
                f.events_dropped = of(&v["dropped"]);
            }
            _ => {}
        }
    }
    assert_eq!(got.len(), log.frames.len());
    for (a, b) in log.frames.iter().zip(got.values()) {
        assert_eq!(a.tick, b.tick);
        assert_eq!(a.time_ns, b.time_ns);
        assert_eq!(a.master, b.master, "tick {}", a.tick);
        assert_eq!(a.slave, b.slave, "tick {}", a.tick);
        assert_eq!(
            (a.master_fresh, a.slave_fresh),
            (b.master_fresh, b.slave_fresh)
        );
        assert_eq!(a.master_cmd, b.master_cmd);
        assert_eq!(a.slave_cmd, b.slave_cmd, "tick {}", a.tick);
        assert_eq!(
            (a.master_cmd_ok, a.slave_cmd_ok),
            (b.master_cmd_ok, b.slave_cmd_ok)
        );
        assert_eq!((a.mode, a.in_take), (b.mode, b.in_take));
        assert_eq!(a.aux.map(f64::to_bits), b.aux.map(f64::to_bits));
        assert_eq!(
            a.events.iter().collect::<Vec<_>>(),
            b.events.iter().collect::<Vec<_>>()
        );
        assert_eq!(a.events_dropped, b.events_dropped);
    }
    let events: usize = log.frames.iter().map(|f| f.events.len()).sum();
    let dropped_notes = log.frames.iter().filter(|f| f.events_dropped > 0).count();
    assert_eq!(
        text_events,
        events + dropped_notes,
        "one /log line per event"
    );
}

#[test]
fn two_exports_of_one_log_are_byte_identical() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.rlog");
    write_log(&path, 1_500);
    let (a, _) = export(&path, Some(plate()));
    let (b, _) = export(&path, Some(plate()));
    assert_eq!(a, b);
    let mut c = Cursor::new(Vec::new());
    write_mcap(std::fs::File::open(&path).unwrap(), &mut c).unwrap();
    let mut d = Cursor::new(Vec::new());
    write_mcap(std::fs::File::open(&path).unwrap(), &mut d).unwrap();
    assert_eq!(c.into_inner(), d.into_inner());
}

#[test]
fn the_scene_has_the_plate_the_tip_and_the_master_and_frames_for_the_three_d_panel() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.rlog");
    write_log(&path, 2_100);
    let (bytes, report) = export(&path, Some(plate()));
    let mut ids: BTreeMap<String, u64> = BTreeMap::new();
    let mut children = BTreeMap::new();
    let mut holes = 0;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let v: Value = serde_json::from_slice(&m.data).unwrap();
        match Channel::from_id(u64::from(m.channel.id)) {
            Some(Channel::Scene) => {
                for e in v["entities"].as_array().unwrap() {
                    let id = e["id"].as_str().unwrap().to_string();
                    if id == "plate" {
                        holes = e["cylinders"].as_array().unwrap().len();
                    }
                    assert_eq!(e["frame_id"], "slave_base");
                    *ids.entry(id).or_default() += 1;
                }
            }
            Some(Channel::Transforms) => {
                *children
                    .entry(v["child_frame_id"].as_str().unwrap().to_string())
                    .or_insert(0u64) += 1;
            }
            _ => {}
        }
    }
    assert_eq!(holes, 4);
    // 2.1 s of log: the still parts on the first frame and then every second (0, 1, 2 s).
    assert_eq!(ids["plate"], 3);
    assert_eq!(children["slave_base"], 3);
    // The moving parts at 30 Hz of log time: one per 33.3 ms over 2.1 s, rounded up.
    let expected = (2.1f64 / (1.0 / 30.0)).ceil() as u64;
    assert!(
        ids["tip"].abs_diff(expected) <= 1,
        "{} tip updates",
        ids["tip"]
    );
    assert_eq!(ids["tip"], ids["master"]);
    assert_eq!(children["tip"], ids["tip"]);
    // The raw channels and the signals carry every frame.
    assert_eq!(report.per_channel[Channel::Slave as usize], 2_100);
    assert_eq!(report.per_channel[Channel::Signals as usize], 2_100);
}

/// Every `value` path of the layout (`/topic.field.field`) names a channel and a field that the
/// export's messages on that channel have.
#[test]
fn the_shipped_foxglove_layout_plots_only_channels_and_fields_the_export_has() {
    let layout: Value = serde_json::from_str(
        &std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/foxglove-layout.json"),
        )
        .unwrap(),
    )
    .unwrap();
    fn paths(v: &Value, out: &mut Vec<String>) {
        match v {
            Value::Object(m) => {
                for (k, x) in m {
                    match x.as_str() {
                        Some(s) if k == "value" && s.starts_with('/') => out.push(s.to_string()),
                        _ => paths(x, out),
                    }
                }
            }
            Value::Array(a) => a.iter().for_each(|x| paths(x, out)),
            _ => {}
        }
    }
    let mut wanted = Vec::new();
    paths(&layout["configById"], &mut wanted);
    assert!(wanted.len() >= 8, "{wanted:?}");
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.rlog");
    write_log(&path, 600);
    let (bytes, _) = export(&path, Some(plate()));
    let mut by_topic: BTreeMap<String, Vec<Value>> = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        by_topic
            .entry(m.channel.topic.clone())
            .or_default()
            .push(serde_json::from_slice(&m.data).unwrap());
    }
    for p in &wanted {
        let (topic, fields) = p.split_once('.').unwrap();
        let msgs = by_topic
            .get(topic)
            .unwrap_or_else(|| panic!("{p}: no channel {topic}"));
        let found = msgs.iter().any(|v| {
            fields
                .split('.')
                .try_fold(v, |v, f| v.as_object().and_then(|o| o.get(f)))
                .is_some()
        });
        assert!(found, "{p}: no message on {topic} has {fields}");
    }
}
