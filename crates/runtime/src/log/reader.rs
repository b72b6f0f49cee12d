//! Reading logs, including logs cut off mid-write.
//!
//! [`LogReader`] streams records. It stops at the first record that is incomplete (the file was
//! cut off), fails its checksum or has an implausible length, and [`LogReader::recovery`] says
//! where and how many bytes it left unread. Every complete record before that point is returned.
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

/// Why reading stopped.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StopReason {
    /// Still reading.
    NotYet,
    /// The file ended exactly after a record: nothing lost.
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

/// How much of the file was usable.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Recovery {
    /// Bytes of the header and every complete, valid record.
    pub bytes_valid: u64,
    /// Bytes after the last valid record that were not used (a partial or corrupt record and
    /// anything after it).
    pub bytes_dropped: u64,
    /// Valid records read.
    pub records: u64,
    /// Why reading stopped.
    pub stop: StopReason,
}

impl Recovery {
    /// Whether the file was read to its end with nothing dropped.
    pub fn is_clean(&self) -> bool {
        self.stop == StopReason::End && self.bytes_dropped == 0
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

/// A streaming reader of records.
#[derive(Debug)]
pub struct LogReader<R> {
    r: R,
    header: LogHeader,
    recovery: Recovery,
    payload: Vec<u8>,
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
            },
            payload: Vec::with_capacity(codec::FRAME_MAX_LEN),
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

    fn stop(&mut self, reason: StopReason, consumed: u64) -> Result<Option<Record>, LogError> {
        let mut rest = 0u64;
        if reason != StopReason::End {
            rest = std::io::copy(&mut self.r, &mut std::io::sink())?;
        }
        self.recovery.bytes_dropped = consumed + rest;
        self.recovery.stop = reason;
        Ok(None)
    }

    /// The next valid record, `None` at the end or at the first damaged record. Only I/O errors
    /// other than the end of the file are errors.
    pub fn next_record(&mut self) -> Result<Option<Record>, LogError> {
        if self.recovery.stop != StopReason::NotYet {
            return Ok(None);
        }
        let mut env = [0u8; ENVELOPE_LEN];
        let n = read_full(&mut self.r, &mut env)?;
        if n == 0 {
            return self.stop(StopReason::End, 0);
        }
        if n < ENVELOPE_LEN {
            return self.stop(StopReason::Truncated, n as u64);
        }
        let len = u32::from_le_bytes([env[0], env[1], env[2], env[3]]);
        let crc = u32::from_le_bytes([env[4], env[5], env[6], env[7]]);
        if len == 0 || len > MAX_PAYLOAD_LEN {
            return self.stop(StopReason::BadLength, n as u64);
        }
        self.payload.resize(len as usize, 0);
        let got = read_full(&mut self.r, &mut self.payload)?;
        if got < len as usize {
            return self.stop(StopReason::Truncated, (n + got) as u64);
        }
        let consumed = (ENVELOPE_LEN + got) as u64;
        if crc32fast::hash(&self.payload) != crc {
            return self.stop(StopReason::BadChecksum, consumed);
        }
        let rec = match self.payload.first().copied() {
            Some(KIND_FRAME) => {
                codec::decode_frame(&self.payload).map(|f| Record::Frame(Box::new(f)))
            }
            Some(KIND_TRAILER) => {
                serde_json::from_slice::<Trailer>(self.payload.get(1..).unwrap_or_default())
                    .map(|t| Record::Trailer(Box::new(t)))
                    .map_err(|_| DecodeError::UnknownCode {
                        what: "trailer",
                        code: KIND_TRAILER,
                    })
            }
            Some(code) => Err(DecodeError::UnknownCode {
                what: "record kind",
                code,
            }),
            None => Err(DecodeError::Short),
        };
        match rec {
            Ok(r) => {
                self.recovery.bytes_valid += consumed;
                self.recovery.records += 1;
                Ok(Some(r))
            }
            Err(e) => self.stop(StopReason::Undecodable(e.to_string()), consumed),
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
