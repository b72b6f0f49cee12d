//! Every take and every correction of a log as demonstration CSV, with a manifest.
//!
//! A demonstration take (stylus button or command, [`crate::log::takes`]) and an operator's
//! correction (takeover until hand-back, [`crate::log::corrections`]) are both written with
//! [`write_take_csv`], so a correction is learned from exactly like a recorded take. Next to the
//! CSV files, `STEM-takes.json` ([`TakesManifest`]) records where each came from: the log, its
//! writer, the tick span, how it ended, and the blake3 of the CSV bytes (the hash a skill's
//! provenance records for each input).

use super::csv::{write_take_csv, Signal};
use super::ExportError;
use crate::log::{CorrectionEnd, Frame, Log};
use reprise_learn::Demonstration;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// What a segment of the log was.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SegmentKind {
    /// A demonstration take.
    Take,
    /// An operator's correction of the skill.
    Correction,
}

/// One exported segment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExportedSegment {
    /// Take or correction.
    pub kind: SegmentKind,
    /// Its number among the log's takes or corrections.
    pub index: usize,
    /// The CSV file name (in the manifest's directory); `None` when it was not written.
    pub file: Option<String>,
    /// Why it was not written (too short to learn from, no row with the signal).
    pub not_written: Option<String>,
    /// First and last tick.
    pub ticks: (u64, u64),
    /// Duration, s.
    pub duration_s: f64,
    /// Rows written.
    pub rows: usize,
    /// Ticks of the span the log has no frame for.
    pub frames_missing: u64,
    /// A take: whether `TakeStopped` ended it; a correction: how it ended.
    pub ended_by: String,
    /// blake3 of the CSV bytes, hex.
    pub blake3: Option<String>,
}

/// The manifest of an export of takes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TakesManifest {
    /// The log file.
    pub log: PathBuf,
    /// The software that wrote the log.
    pub log_software: String,
    /// The signal exported.
    pub signal: String,
    /// Every take, then every correction, in log order.
    pub segments: Vec<ExportedSegment>,
}

impl TakesManifest {
    /// The CSV files written, in the manifest's order.
    pub fn files(&self) -> impl Iterator<Item = &str> {
        self.segments.iter().filter_map(|s| s.file.as_deref())
    }
}

/// One segment's CSV bytes, checked to read back as a demonstration.
fn segment_csv(
    frames: &[Frame],
    index: usize,
    name: &str,
    signal: Signal,
) -> Result<(Vec<u8>, usize, String), String> {
    let mut csv = Vec::new();
    write_take_csv(frames, index, signal, &mut csv).map_err(|e| e.to_string())?;
    let demo = Demonstration::from_csv_bytes(name, &csv).map_err(|e| e.to_string())?;
    Ok((csv, demo.len(), demo.content_hash))
}

/// Writes every take and correction of `log` (read from `log_path`) as `DIR/STEM-takeN.csv` and
/// `DIR/STEM-correctionN.csv` (`STEM` the log's file stem) and the manifest
/// `DIR/STEM-takes.json`. A segment that cannot be learned from (fewer rows than a
/// demonstration needs) is listed with the reason and not written. Existing files are an error
/// unless `overwrite`.
pub fn export_takes(
    log: &Log,
    log_path: &Path,
    signal: Signal,
    dir: &Path,
    overwrite: bool,
) -> Result<TakesManifest, ExportError> {
    let stem = log_path
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("log")
        .to_owned();
    std::fs::create_dir_all(dir)?;
    let mut segments = Vec::new();
    let mut pending: Vec<(PathBuf, Vec<u8>)> = Vec::new();
    let mut add = |kind: SegmentKind,
                   index: usize,
                   frames: &[Frame],
                   ticks: (u64, u64),
                   duration_s: f64,
                   frames_missing: u64,
                   ended_by: String| {
        let tag = match kind {
            SegmentKind::Take => "take",
            SegmentKind::Correction => "correction",
        };
        let name = format!("{stem}-{tag}{index}.csv");
        let mut seg = ExportedSegment {
            kind,
            index,
            file: None,
            not_written: None,
            ticks,
            duration_s,
            rows: 0,
            frames_missing,
            ended_by,
            blake3: None,
        };
        match segment_csv(frames, index, &name, signal) {
            Ok((bytes, rows, hash)) => {
                seg.rows = rows;
                seg.blake3 = Some(hash);
                pending.push((dir.join(&name), bytes));
                seg.file = Some(name);
            }
            Err(why) => seg.not_written = Some(why),
        }
        segments.push(seg);
    };
    for t in &log.takes {
        let frames = log.take_frames(t.index)?;
        let ended = if t.stopped { "stopped" } else { "log-end" };
        add(
            SegmentKind::Take,
            t.index,
            frames,
            (t.start_tick, t.end_tick),
            t.duration_s(),
            t.frames_missing,
            ended.to_owned(),
        );
    }
    for c in log.corrections() {
        let frames = log.correction_frames(&c)?;
        let t = &c.span;
        let ended = match c.ended_by {
            CorrectionEnd::HandBack => "hand-back",
            CorrectionEnd::Hold => "hold",
            CorrectionEnd::Other => "other",
            CorrectionEnd::LogEnd => "log-end",
        };
        add(
            SegmentKind::Correction,
            t.index,
            frames,
            (t.start_tick, t.end_tick),
            t.duration_s(),
            t.frames_missing,
            ended.to_owned(),
        );
    }
    let manifest = TakesManifest {
        log: log_path.to_path_buf(),
        log_software: log.header.software.clone(),
        signal: signal.as_str().to_owned(),
        segments,
    };
    let json =
        serde_json::to_vec_pretty(&manifest).map_err(|e| ExportError::Encode(e.to_string()))?;
    pending.push((dir.join(format!("{stem}-takes.json")), json));
    if !overwrite {
        if let Some((p, _)) = pending.iter().find(|(p, _)| p.exists()) {
            return Err(ExportError::Exists(p.clone()));
        }
    }
    for (p, bytes) in &pending {
        std::fs::write(p, bytes)?;
    }
    Ok(manifest)
}
