//! A whole log to MCAP (<https://mcap.dev/spec>), the container Foxglove and other robotics
//! viewers open, written with the `mcap` crate: chunked, every chunk lz4-compressed, with message
//! indexes, chunk indexes, statistics and a summary (schemas, channels, metadata index) so a
//! viewer seeks instead of reading the file from the start.
//!
//! - Channels: those of [`crate::viz::Channel`], in its id order, JSON messages with JSON Schemas
//!   (the raw `/reprise/*` records of every frame, `/reprise/signals` for plots, and Foxglove's
//!   well-known `/scene`, `/tf` and `/log`), built by [`FrameEncoder`] — the same messages the
//!   live view serves.
//! - Metadata records: `reprise.header` (software, start time, rate, clock, aux names, notes),
//!   `reprise.devices` (master and slave descriptions, JSON), `reprise.config` (the session's
//!   configuration, JSON) and, when a skill is given, `reprise.skill` (kind, method, provenance).
//! - Deterministic: nothing in the file depends on when or where it was written, so two exports
//!   of one log with the same options are byte-identical.

use super::ExportError;
use crate::log::{LogHeader, LogReader, Record};
use crate::viz::{Channel, FrameEncoder, Message, VizOptions};
use mcap::records::{MessageHeader, Metadata};
use mcap::{Compression, WriteOptions};
use std::collections::BTreeMap;
use std::io::{Read, Seek, SeekFrom, Write};

/// MCAP magic bytes (file start and end).
pub const MAGIC: [u8; 8] = [0x89, b'M', b'C', b'A', b'P', b'0', b'\r', b'\n'];

/// Uncompressed bytes per chunk (before lz4).
pub const CHUNK_SIZE: u64 = 1 << 20;

/// What an export wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct McapReport {
    /// Frames read from the log.
    pub frames: u64,
    /// Messages written.
    pub messages: u64,
    /// Messages written per channel, in channel id order.
    pub per_channel: [u64; Channel::ALL.len()],
    /// Bytes written.
    pub bytes: u64,
    /// How much of the log was usable (damaged ranges skipped).
    pub recovery: crate::log::Recovery,
}

fn mcap_err(e: mcap::McapError) -> ExportError {
    ExportError::Encode(e.to_string())
}

fn header_metadata(h: &LogHeader, opts: &VizOptions) -> Vec<Metadata> {
    let mut header = BTreeMap::new();
    header.insert("software".into(), h.software.clone());
    header.insert(
        "start_time_unix_ns".into(),
        h.start_time_unix_ns
            .map_or("null".into(), |t| t.to_string()),
    );
    header.insert("rate_hz".into(), h.rate_hz.to_string());
    header.insert("clock".into(), h.clock.clone());
    header.insert(
        "aux_names".into(),
        serde_json::to_string(&h.aux_names).unwrap_or_default(),
    );
    header.insert("notes".into(), h.notes.clone());
    let mut devices = BTreeMap::new();
    devices.insert(
        "master".into(),
        serde_json::to_string(&h.master).unwrap_or_default(),
    );
    devices.insert(
        "slave".into(),
        serde_json::to_string(&h.slave).unwrap_or_default(),
    );
    let mut config = BTreeMap::new();
    config.insert("json".into(), h.config.to_string());
    let mut out = vec![
        Metadata {
            name: "reprise.header".into(),
            metadata: header,
        },
        Metadata {
            name: "reprise.devices".into(),
            metadata: devices,
        },
        Metadata {
            name: "reprise.config".into(),
            metadata: config,
        },
    ];
    if let Some(s) = &opts.skill {
        let mut skill = BTreeMap::new();
        skill.insert("kind".into(), format!("{:?}", s.kind).to_lowercase());
        skill.insert(
            "method".into(),
            serde_json::to_string(&s.method).unwrap_or_default(),
        );
        skill.insert(
            "provenance".into(),
            serde_json::to_string(&s.provenance).unwrap_or_default(),
        );
        out.push(Metadata {
            name: "reprise.skill".into(),
            metadata: skill,
        });
    }
    out
}

/// Convert the log read from `log` into MCAP written to `out`, with the default viewer options
/// for its header (no plate, no skill).
pub fn write_mcap<R: Read, W: Write + Seek>(log: R, out: W) -> Result<McapReport, ExportError> {
    write_mcap_with(log, out, |h| Ok(VizOptions::for_header(h)?))
}

/// Convert the log read from `log` into MCAP written to `out`, with the viewer options that
/// `options` makes from the log's header (e.g. [`VizOptions::for_header`] plus a plate and a
/// skill).
pub fn write_mcap_with<R: Read, W: Write + Seek>(
    log: R,
    out: W,
    options: impl FnOnce(&LogHeader) -> Result<VizOptions, ExportError>,
) -> Result<McapReport, ExportError> {
    let mut reader = LogReader::new(log)?;
    let header = reader.header().clone();
    let mut opts = options(&header)?;
    opts.raw_every_frame = true;
    let metadata = header_metadata(&header, &opts);
    let mut encoder = FrameEncoder::new(&header, opts)?;
    let mut w = WriteOptions::new()
        .compression(Some(Compression::Lz4))
        .chunk_size(Some(CHUNK_SIZE))
        .profile("")
        .library(header.software.clone())
        .create(out)
        .map_err(mcap_err)?;
    // Metadata first: written later, each record would close the open chunk early.
    for m in &metadata {
        w.write_metadata(m).map_err(mcap_err)?;
    }
    let mut ids = [0u16; Channel::ALL.len()];
    for (slot, c) in ids.iter_mut().zip(Channel::ALL) {
        let spec = c.spec();
        let schema = c.schema().to_string();
        let sid = w
            .add_schema(spec.schema_name, "jsonschema", schema.as_bytes())
            .map_err(mcap_err)?;
        *slot = w
            .add_channel(sid, spec.topic, "json", &BTreeMap::new())
            .map_err(mcap_err)?;
    }
    let mut counts = [0u64; Channel::ALL.len()];
    let mut frames = 0u64;
    let mut msgs: Vec<Message> = Vec::new();
    while let Some(rec) = reader.next_record()? {
        let Record::Frame(f) = rec else { continue };
        frames += 1;
        msgs.clear();
        encoder.encode(&f, &mut msgs)?;
        for m in &msgs {
            let i = m.channel as usize;
            let (Some(&channel_id), Some(count)) = (ids.get(i), counts.get_mut(i)) else {
                continue;
            };
            let head = MessageHeader {
                channel_id,
                sequence: u32::try_from(*count).unwrap_or(u32::MAX),
                log_time: m.log_time_ns,
                publish_time: m.log_time_ns,
            };
            w.write_to_known_channel(&head, &m.data).map_err(mcap_err)?;
            *count += 1;
        }
    }
    w.finish().map_err(mcap_err)?;
    let mut out = w.into_inner();
    let bytes = out.seek(SeekFrom::End(0))?;
    out.flush()?;
    Ok(McapReport {
        frames,
        messages: counts.iter().sum(),
        per_channel: counts,
        bytes,
        recovery: reader.recovery().clone(),
    })
}
