//! A whole log to MCAP (<https://mcap.dev/spec>), the container Foxglove and other robotics
//! viewers open. This writes the small subset a viewer needs, by hand (no C build): header,
//! one JSON-schema `Schema` and one `Channel` per topic, one `Message` per topic per frame (JSON
//! message encoding), `DataEnd` with the data-section CRC, a summary section (schemas, channels,
//! statistics) with summary offsets and its CRC, and the footer. Messages are not chunked, so
//! there are no chunk or message indexes: viewers read the file sequentially.
//!
//! Topics (log time = frame time, plus the recording's wall-clock start when the header has one):
//! `/reprise/master`, `/reprise/slave`, `/reprise/command`, `/reprise/mode`, `/reprise/aux`, and
//! `/reprise/events` on ticks that have events.

use super::ExportError;
use crate::log::{Frame, LogHeader, LogReader, Record};
use reprise_hal::{SlaveCommand, Vec3};
use serde_json::{json, Value};
use std::io::{Read, Write};

/// MCAP magic bytes (file start and end).
pub const MAGIC: [u8; 8] = [0x89, b'M', b'C', b'A', b'P', b'0', b'\r', b'\n'];

const OP_HEADER: u8 = 0x01;
const OP_FOOTER: u8 = 0x02;
const OP_SCHEMA: u8 = 0x03;
const OP_CHANNEL: u8 = 0x04;
const OP_MESSAGE: u8 = 0x05;
const OP_STATISTICS: u8 = 0x0B;
const OP_SUMMARY_OFFSET: u8 = 0x0E;
const OP_DATA_END: u8 = 0x0F;

/// The topics, in channel-id order (ids start at 1).
pub const TOPICS: [&str; 6] = [
    "/reprise/master",
    "/reprise/slave",
    "/reprise/command",
    "/reprise/mode",
    "/reprise/aux",
    "/reprise/events",
];

/// What an export wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct McapReport {
    /// Frames read from the log.
    pub frames: u64,
    /// Messages written.
    pub messages: u64,
    /// Bytes written.
    pub bytes: u64,
    /// How much of the log was usable (damaged ranges skipped).
    pub recovery: crate::log::Recovery,
}

/// Writes and counts bytes, keeping a CRC of everything written.
struct Counted<W> {
    w: W,
    n: u64,
    crc: crc32fast::Hasher,
}

impl<W: Write> Counted<W> {
    fn put(&mut self, b: &[u8]) -> std::io::Result<()> {
        self.w.write_all(b)?;
        self.crc.update(b);
        self.n += b.len() as u64;
        Ok(())
    }
    fn record(&mut self, op: u8, body: &[u8]) -> std::io::Result<()> {
        self.put(&[op])?;
        self.put(&(body.len() as u64).to_le_bytes())?;
        self.put(body)
    }
}

fn put_str(b: &mut Vec<u8>, s: &str) {
    b.extend_from_slice(&(s.len() as u32).to_le_bytes());
    b.extend_from_slice(s.as_bytes());
}

fn schema_body(id: u16, name: &str, schema: &Value) -> Vec<u8> {
    let mut b = Vec::new();
    b.extend_from_slice(&id.to_le_bytes());
    put_str(&mut b, name);
    put_str(&mut b, "jsonschema");
    let data = schema.to_string();
    put_str(&mut b, &data); // `bytes` field: u32 length + bytes, same layout as a string
    b
}

fn channel_body(id: u16, topic: &str) -> Vec<u8> {
    let mut b = Vec::new();
    b.extend_from_slice(&id.to_le_bytes());
    b.extend_from_slice(&id.to_le_bytes()); // schema id = channel id
    put_str(&mut b, topic);
    put_str(&mut b, "json");
    b.extend_from_slice(&0u32.to_le_bytes()); // empty metadata map
    b
}

fn vec3_schema() -> Value {
    json!({"type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}}})
}

fn schemas() -> [(&'static str, Value); 6] {
    let v = vec3_schema;
    let num = || json!({"type": "number"});
    [
        (
            "reprise.MasterState",
            json!({"type": "object", "properties": {
            "tick": num(), "fresh": {"type": "boolean"}, "seq": num(),
            "position_m": v(), "velocity_mps": v(), "force_n": v(),
            "orientation": {"type": "object", "properties": {"x": num(), "y": num(), "z": num(), "w": num()}},
            "buttons": num(), "in_inkwell": {"type": "boolean"}}}),
        ),
        (
            "reprise.SlaveState",
            json!({"type": "object", "properties": {
            "tick": num(), "fresh": {"type": "boolean"}, "seq": num(),
            "position_m": v(), "velocity_mps": v(), "contact_force_n": v(), "applied_force_n": v(),
            "joint_rad": {"type": "array", "items": num()},
            "joint_velocity_radps": {"type": "array", "items": num()},
            "saturated": {"type": "boolean"}}}),
        ),
        (
            "reprise.Commands",
            json!({"type": "object", "properties": {
            "tick": num(), "slave_kind": {"type": "string"}, "position_m": v(), "velocity_mps": v(),
            "stiffness_n_per_m": v(), "damping_ns_per_m": v(), "feedforward_n": v(),
            "master_force_n": v(), "slave_ok": {"type": "boolean"}, "master_ok": {"type": "boolean"}}}),
        ),
        (
            "reprise.Mode",
            json!({"type": "object", "properties": {
            "tick": num(), "mode": {"type": "string"}, "in_take": {"type": "boolean"}}}),
        ),
        (
            "reprise.Aux",
            json!({"type": "object", "properties": {
            "tick": num(), "values": {"type": "array", "items": num()},
            "names": {"type": "array", "items": {"type": "string"}}}}),
        ),
        (
            "reprise.Events",
            json!({"type": "object", "properties": {
            "tick": num(), "events": {"type": "array", "items": {"type": "string"}}}}),
        ),
    ]
}

fn v3(v: &Vec3) -> Value {
    json!({"x": v.x, "y": v.y, "z": v.z})
}

/// JSON cannot hold NaN or infinities: they become `null`.
fn messages(f: &Frame, h: &LogHeader) -> [Option<Value>; 6] {
    let m = &f.master;
    let q = m.orientation.quaternion();
    let s = &f.slave;
    let zero = Vec3::zeros();
    let (kind, c) = match &f.slave_cmd {
        SlaveCommand::Idle => ("idle", None),
        SlaveCommand::Impedance(c) => ("impedance", Some(c)),
    };
    let cv = |g: fn(&reprise_hal::ImpedanceCommand) -> Vec3| v3(&c.map(g).unwrap_or(zero));
    let events: Vec<String> = f.events.iter().map(|e| format!("{e:?}")).collect();
    [
        Some(
            json!({"tick": f.tick, "fresh": f.master_fresh, "seq": m.stamp.seq,
            "position_m": v3(&m.position_m), "velocity_mps": v3(&m.velocity_mps), "force_n": v3(&m.force_n),
            "orientation": {"x": q.i, "y": q.j, "z": q.k, "w": q.w},
            "buttons": m.buttons.0, "in_inkwell": m.in_inkwell}),
        ),
        Some(
            json!({"tick": f.tick, "fresh": f.slave_fresh, "seq": s.stamp.seq,
            "position_m": v3(&s.position_m), "velocity_mps": v3(&s.velocity_mps),
            "contact_force_n": v3(&s.contact_force_n), "applied_force_n": v3(&s.applied_force_n),
            "joint_rad": s.joint_rad, "joint_velocity_radps": s.joint_velocity_radps,
            "saturated": s.saturated}),
        ),
        Some(json!({"tick": f.tick, "slave_kind": kind,
            "position_m": cv(|c| c.position_m), "velocity_mps": cv(|c| c.velocity_mps),
            "stiffness_n_per_m": cv(|c| c.stiffness_n_per_m), "damping_ns_per_m": cv(|c| c.damping_ns_per_m),
            "feedforward_n": cv(|c| c.feedforward_n),
            "master_force_n": v3(&f.master_cmd.force_n), "slave_ok": f.slave_cmd_ok, "master_ok": f.master_cmd_ok})),
        Some(json!({"tick": f.tick, "mode": f.mode.as_str(), "in_take": f.in_take})),
        Some(json!({"tick": f.tick, "values": f.aux, "names": h.aux_names})),
        (!events.is_empty()).then(|| json!({"tick": f.tick, "events": events})),
    ]
}

/// Convert the log read from `log` into MCAP written to `out`.
pub fn write_mcap<R: Read, W: Write>(log: R, out: W) -> Result<McapReport, ExportError> {
    let mut reader = LogReader::new(log)?;
    let header = reader.header().clone();
    let base_ns = header.start_time_unix_ns.unwrap_or(0);
    let mut o = Counted {
        w: std::io::BufWriter::new(out),
        n: 0,
        crc: crc32fast::Hasher::new(),
    };
    o.put(&MAGIC)?;
    let mut hb = Vec::new();
    put_str(&mut hb, "");
    put_str(&mut hb, &header.software);
    o.record(OP_HEADER, &hb)?;
    let schemas = schemas();
    let mut schema_bodies = Vec::new();
    let mut channel_bodies = Vec::new();
    for (i, ((name, schema), topic)) in schemas.iter().zip(TOPICS).enumerate() {
        let id = (i + 1) as u16;
        schema_bodies.push(schema_body(id, name, schema));
        channel_bodies.push(channel_body(id, topic));
    }
    for (s, c) in schema_bodies.iter().zip(&channel_bodies) {
        o.record(OP_SCHEMA, s)?;
        o.record(OP_CHANNEL, c)?;
    }
    let mut counts = [0u64; TOPICS.len()];
    let (mut first_ns, mut last_ns) = (u64::MAX, 0u64);
    let mut frames = 0u64;
    let mut body = Vec::with_capacity(4096);
    while let Some(rec) = reader.next_record()? {
        let Record::Frame(f) = rec else { continue };
        frames += 1;
        let t = base_ns.saturating_add(f.time_ns);
        first_ns = first_ns.min(t);
        last_ns = last_ns.max(t);
        for (i, msg) in messages(&f, &header).into_iter().enumerate() {
            let Some(msg) = msg else { continue };
            let Some(count) = counts.get_mut(i) else {
                continue;
            };
            body.clear();
            body.extend_from_slice(&((i + 1) as u16).to_le_bytes());
            body.extend_from_slice(&(*count as u32).to_le_bytes());
            body.extend_from_slice(&t.to_le_bytes());
            body.extend_from_slice(&t.to_le_bytes());
            serde_json::to_writer(&mut body, &msg)
                .map_err(|e| ExportError::Encode(e.to_string()))?;
            o.record(OP_MESSAGE, &body)?;
            *count += 1;
        }
    }
    let data_crc = o.crc.clone().finalize();
    o.record(OP_DATA_END, &data_crc.to_le_bytes())?;
    // Summary section: schemas, channels, statistics; then one summary offset per group.
    o.crc = crc32fast::Hasher::new();
    let summary_start = o.n;
    let mut groups = Vec::new();
    for (op, bodies) in [(OP_SCHEMA, &schema_bodies), (OP_CHANNEL, &channel_bodies)] {
        let start = o.n;
        for b in bodies.iter() {
            o.record(op, b)?;
        }
        groups.push((op, start, o.n - start));
    }
    let messages_total: u64 = counts.iter().sum();
    let mut st = Vec::new();
    st.extend_from_slice(&messages_total.to_le_bytes());
    st.extend_from_slice(&(TOPICS.len() as u16).to_le_bytes());
    st.extend_from_slice(&(TOPICS.len() as u32).to_le_bytes());
    st.extend_from_slice(&0u32.to_le_bytes()); // attachments
    st.extend_from_slice(&0u32.to_le_bytes()); // metadata
    st.extend_from_slice(&0u32.to_le_bytes()); // chunks
    let (first, last) = if messages_total == 0 {
        (0, 0)
    } else {
        (first_ns, last_ns)
    };
    st.extend_from_slice(&first.to_le_bytes());
    st.extend_from_slice(&last.to_le_bytes());
    st.extend_from_slice(&((TOPICS.len() * 10) as u32).to_le_bytes());
    for (i, c) in counts.iter().enumerate() {
        st.extend_from_slice(&((i + 1) as u16).to_le_bytes());
        st.extend_from_slice(&c.to_le_bytes());
    }
    let start = o.n;
    o.record(OP_STATISTICS, &st)?;
    groups.push((OP_STATISTICS, start, o.n - start));
    let summary_offset_start = o.n;
    for (op, start, len) in groups {
        let mut b = vec![op];
        b.extend_from_slice(&start.to_le_bytes());
        b.extend_from_slice(&len.to_le_bytes());
        o.record(OP_SUMMARY_OFFSET, &b)?;
    }
    // Footer: the summary CRC covers the summary section up to and including summary_offset_start.
    o.put(&[OP_FOOTER])?;
    o.put(&20u64.to_le_bytes())?;
    o.put(&summary_start.to_le_bytes())?;
    o.put(&summary_offset_start.to_le_bytes())?;
    let summary_crc = o.crc.clone().finalize();
    o.put(&summary_crc.to_le_bytes())?;
    o.put(&MAGIC)?;
    o.w.flush()?;
    Ok(McapReport {
        frames,
        messages: messages_total,
        bytes: o.n,
        recovery: reader.recovery().clone(),
    })
}
