//! Reading logs, including logs cut off mid-write.
//!
//! [`LogReader`] streams records. At a record that fails its checksum, has an implausible length
//! or does not decode it resynchronises on the next valid record and reports the skipped range;
//! a record cut off by the end of the file ends the read. [`LogReader::recovery`] says what was
//! kept, what was dropped and where. Every valid record is returned.
//! [`read_log`] reads a whole file into memory, with its takes.

use super::codec::{self, DecodeError, ENVELOPE_LEN, KIND_FRAME, KIND_TRAILER, MAX_PAYLOAD_LEN};
use super::error::LogError;
use super::frame::Frame;
use super::header::LogHeader;
use super::takes::{Take, TakeScanner};
use super::trailer::Trailer;
use serde::{Deserialize, Serialize};
use std::io::{BufReader, Read};
use std::path::Path;

/// One record of a log.
#[derive(Debug, Clone, PartialEq)]
pub enum Record {
    /// One tick.
    Frame(Box<Frame>),
    /// The end-of-run trailer.
    Trailer(Box<Trailer>),
}

/// Why reading stopped, or why a range of the file was skipped.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StopReason {
    /// Still reading.
    NotYet,
    /// The file ended exactly after a record: nothing lost at the end.
    End,
    /// The file ends inside a record (cut off mid-write).
    Truncated,
    /// A record's checksum does not match its payload.
    BadChecksum,
    /// A record claims an implausible length.
    BadLength,
    /// A record with a valid checksum could not be decoded (written by another version?).
    Undecodable(String),
}

/// A damaged range of the file that the reader skipped to resynchronise on the next valid record.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SkippedRange {
    /// File offset of the first skipped byte.
    pub start: u64,
    /// File offset just after the last skipped byte (where the next valid record starts).
    pub end: u64,
    /// What was wrong at `start`.
    pub reason: StopReason,
}

/// How much of the file was usable.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Recovery {
    /// Bytes of the header and every complete, valid record.
    pub bytes_valid: u64,
    /// Bytes not used: every skipped range and a partial or damaged tail.
    pub bytes_dropped: u64,
    /// Valid records read.
    pub records: u64,
    /// Why reading stopped: `End`, or what was wrong with the tail that was dropped.
    pub stop: StopReason,
    /// Damaged ranges inside the file, each followed by a valid record the reader resumed at.
    pub skipped: Vec<SkippedRange>,
}

impl Recovery {
    /// Whether the file was read to its end with nothing dropped.
    pub fn is_clean(&self) -> bool {
        self.stop == StopReason::End && self.bytes_dropped == 0 && self.skipped.is_empty()
    }

    /// A one-line account of the damage for a warning, `None` for a clean file.
    pub fn damage_summary(&self) -> Option<String> {
        if self.is_clean() {
            return None;
        }
        let skipped: u64 = self.skipped.iter().map(|r| r.end - r.start).sum();
        let mut s = format!(
            "damaged log: {} bytes dropped ({} in {} skipped range(s){}), {} valid records kept",
            self.bytes_dropped,
            skipped,
            self.skipped.len(),
            match self.stop {
                StopReason::End => String::new(),
                ref r => format!(", the tail: {r:?}"),
            },
            self.records
        );
        for r in self.skipped.iter().take(8) {
            s.push_str(&format!("; bytes {}..{} ({:?})", r.start, r.end, r.reason));
        }
        if self.skipped.len() > 8 {
            s.push_str(&format!("; and {} more ranges", self.skipped.len() - 8));
        }
        Some(s)
    }
}

/// Read into `buf` until it is full or the input ends; returns the bytes read.
fn read_full(r: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match r.read(buf.get_mut(n..).unwrap_or_default()) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(n)
}

/// Bytes read from the input at a time.
const CHUNK: usize = 1 << 16;

/// A streaming reader of records that resynchronises after damage: at a record that fails
/// its length, checksum or decoding it scans forward byte by byte for the next offset where a
/// complete record with a known kind and a matching checksum decodes, reports the range it
/// skipped ([`Recovery::skipped`]) and goes on from there. A record that runs past the end of
/// the file with nothing valid after it is a cut-off tail ([`StopReason::Truncated`]).
#[derive(Debug)]
pub struct LogReader<R> {
    r: R,
    header: LogHeader,
    recovery: Recovery,
    buf: Vec<u8>,
    head: usize,
    eof: bool,
    /// File offset of `buf[head]`.
    pos: u64,
    /// The damaged range being skipped: its start and what was wrong there.
    skipping: Option<(u64, StopReason)>,
}

impl LogReader<BufReader<std::fs::File>> {
    /// Open the log at `path` and read its header.
    pub fn open(path: &Path) -> Result<Self, LogError> {
        let f = std::fs::File::open(path).map_err(|source| LogError::File {
            path: path.to_owned(),
            source,
        })?;
        Self::new(BufReader::with_capacity(1 << 16, f))
    }
}

impl<R: Read> LogReader<R> {
    /// Read the header from `r`.
    pub fn new(mut r: R) -> Result<Self, LogError> {
        let (header, n) = LogHeader::read_from(&mut r)?;
        Ok(Self {
            r,
            header,
            recovery: Recovery {
                bytes_valid: n,
                bytes_dropped: 0,
                records: 0,
                stop: StopReason::NotYet,
                skipped: Vec::new(),
            },
            buf: Vec::with_capacity(2 * CHUNK),
            head: 0,
            eof: false,
            pos: n,
            skipping: None,
        })
    }

    /// The header.
    pub fn header(&self) -> &LogHeader {
        &self.header
    }

    /// What has been read so far and why reading stopped.
    pub fn recovery(&self) -> &Recovery {
        &self.recovery
    }

    /// Make at least `n` bytes available from the current position unless the input ends first;
    /// returns how many are.
    fn fill(&mut self, n: usize) -> std::io::Result<usize> {
        while self.buf.len() - self.head < n && !self.eof {
            if self.head > 0 && self.head >= self.buf.len() / 2 {
                self.buf.drain(..self.head);
                self.head = 0;
            }
            let want = CHUNK.max(n - (self.buf.len() - self.head));
            let old = self.buf.len();
            self.buf.resize(old + want, 0);
            let got = read_full(&mut self.r, self.buf.get_mut(old..).unwrap_or_default())?;
            self.buf.truncate(old + got);
            if got < want {
                self.eof = true;
            }
        }
        Ok(self.buf.len() - self.head)
    }

    fn consume(&mut self, n: usize) {
        self.head += n;
        self.pos += n as u64;
    }

    /// Damage at the current position: open a skipped range (if none is open) and move one
    /// byte on.
    fn damaged(&mut self, reason: StopReason) {
        if self.skipping.is_none() {
            self.skipping = Some((self.pos, reason));
        }
        self.consume(1);
    }

    /// A valid record starts here: close the skipped range, if any.
    fn resynchronised(&mut self) {
        if let Some((start, reason)) = self.skipping.take() {
            let reason = match reason {
                // It did not run past the end after all: its length was wrong.
                StopReason::Truncated => StopReason::BadLength,
                r => r,
            };
            self.recovery.bytes_dropped += self.pos - start;
            self.recovery.skipped.push(SkippedRange {
                start,
                end: self.pos,
                reason,
            });
        }
    }

    /// The input ended: drop what is left and stop.
    fn finish(&mut self) -> Result<Option<Record>, LogError> {
        let rest = (self.buf.len() - self.head) as u64;
        self.consume(self.buf.len() - self.head);
        match self.skipping.take() {
            Some((start, reason)) => {
                self.recovery.bytes_dropped += self.pos - start;
                self.recovery.stop = reason;
            }
            None if rest > 0 => {
                self.recovery.bytes_dropped += rest;
                self.recovery.stop = StopReason::Truncated;
            }
            None => self.recovery.stop = StopReason::End,
        }
        Ok(None)
    }

    /// The next valid record, `None` at the end. Damaged ranges are skipped and reported in
    /// [`Self::recovery`]; only I/O errors are errors.
    pub fn next_record(&mut self) -> Result<Option<Record>, LogError> {
        loop {
            if self.recovery.stop != StopReason::NotYet {
                return Ok(None);
            }
            if self.fill(ENVELOPE_LEN)? < ENVELOPE_LEN {
                return self.finish();
            }
            let env = self
                .buf
                .get(self.head..self.head + ENVELOPE_LEN)
                .unwrap_or_default();
            let word = |i: usize| {
                u32::from_le_bytes([
                    env.get(i).copied().unwrap_or(0),
                    env.get(i + 1).copied().unwrap_or(0),
                    env.get(i + 2).copied().unwrap_or(0),
                    env.get(i + 3).copied().unwrap_or(0),
                ])
            };
            let (len, crc) = (word(0), word(4));
            if len == 0 || len > MAX_PAYLOAD_LEN {
                self.damaged(StopReason::BadLength);
                continue;
            }
            let need = ENVELOPE_LEN + len as usize;
            if self.fill(need)? < need {
                // Runs past the end of the file: a cut-off tail, unless a valid record follows.
                self.damaged(StopReason::Truncated);
                continue;
            }
            let payload = self
                .buf
                .get(self.head + ENVELOPE_LEN..self.head + need)
                .unwrap_or_default();
            let kind = payload.first().copied();
            if !matches!(kind, Some(KIND_FRAME | KIND_TRAILER)) || crc32fast::hash(payload) != crc {
                self.damaged(StopReason::BadChecksum);
                continue;
            }
            let rec = match kind {
                Some(KIND_FRAME) => {
                    codec::decode_frame(payload).map(|f| Record::Frame(Box::new(f)))
                }
                _ => serde_json::from_slice::<Trailer>(payload.get(1..).unwrap_or_default())
                    .map(|t| Record::Trailer(Box::new(t)))
                    .map_err(|_| DecodeError::UnknownCode {
                        what: "trailer",
                        code: KIND_TRAILER,
                    }),
            };
            match rec {
                Ok(r) => {
                    self.resynchronised();
                    self.consume(need);
                    self.recovery.bytes_valid += need as u64;
                    self.recovery.records += 1;
                    return Ok(Some(r));
                }
                Err(e) => {
                    // A sound record of an unknown layout: skip it whole.
                    self.resynchronised();
                    let start = self.pos;
                    self.consume(need);
                    self.recovery.bytes_dropped += need as u64;
                    self.recovery.skipped.push(SkippedRange {
                        start,
                        end: self.pos,
                        reason: StopReason::Undecodable(e.to_string()),
                    });
                }
            }
        }
    }
}

/// A whole log in memory.
#[derive(Debug, Clone)]
pub struct Log {
    /// The header.
    pub header: LogHeader,
    /// Every valid frame, in file order.
    pub frames: Vec<Frame>,
    /// The trailer, when the run ended cleanly.
    pub trailer: Option<Trailer>,
    /// The demonstration takes.
    pub takes: Vec<Take>,
    /// How much of the file was usable.
    pub recovery: Recovery,
}

impl Log {
    /// The frames of take `index` (0-based).
    pub fn take_frames(&self, index: usize) -> Result<&[Frame], LogError> {
        let take = self.takes.get(index).ok_or(LogError::NoSuchTake {
            index,
            count: self.takes.len(),
        })?;
        self.frames
            .get(take.first_frame..=take.last_frame)
            .ok_or(LogError::NoSuchTake {
                index,
                count: self.takes.len(),
            })
    }
}

impl Log {
    /// The operator's corrections (takeover until hand-back), in order.
    pub fn corrections(&self) -> Vec<super::corrections::Correction> {
        super::corrections::find_corrections(&self.frames)
    }

    /// The frames of `correction` (one of [`Log::corrections`]).
    pub fn correction_frames(
        &self,
        correction: &super::corrections::Correction,
    ) -> Result<&[Frame], LogError> {
        self.frames
            .get(correction.span.first_frame..=correction.span.last_frame)
            .ok_or(LogError::NoSuchCorrection {
                index: correction.span.index,
            })
    }
}

/// Read the whole log at `path`, recovering what a cut-off file holds.
pub fn read_log(path: &Path) -> Result<Log, LogError> {
    let mut r = LogReader::open(path)?;
    let mut frames = Vec::new();
    let mut trailer = None;
    let mut takes = TakeScanner::new();
    while let Some(rec) = r.next_record()? {
        match rec {
            Record::Frame(f) => {
                takes.push(frames.len(), &f);
                frames.push(*f);
            }
            Record::Trailer(t) => trailer = Some(*t),
        }
    }
    Ok(Log {
        header: r.header().clone(),
        frames,
        trailer,
        takes: takes.finish(),
        recovery: r.recovery().clone(),
    })
}
