//! The recorder: the loop hands each tick's [`Frame`] to a [`RecorderSink`] (a copy into a
//! preallocated [`FrameQueue`], no allocation, no lock contention, no I/O); a writer thread
//! encodes the frames and appends them to the log file.
//!
//! - The header is written atomically before any frame: to a temporary file, synced, then
//!   hard-linked to the final name (which fails if the name exists: logs are never overwritten).
//! - Frames are appended to a file opened with `O_APPEND`. Buffered bytes are handed to the
//!   operating system at least every `flush_interval` (and whenever 1 MiB is buffered), so a
//!   process killed abruptly loses at most the last interval.
//! - A frame that finds the queue full is counted ([`FrameQueue::dropped`]) and reported in the
//!   loop statistics and the trailer. With a virtual clock the sink instead waits for room
//!   ([`RecorderSink::set_wait_when_full`]): nothing real is waiting on a simulated loop, and a
//!   simulated log must be complete to be reproducible.
//! - An observer ([`Recorder::set_observer`]) sees every frame on the writer thread, in order,
//!   after it is encoded: whatever reads the run while it runs (the online adaptation) works
//!   from exactly what the log holds, and never on the loop's thread.
//! - [`Recorder::finish`] drains the queue, writes the trailer, syncs the file and joins the writer.

use crate::frame_queue::FrameQueue;
use crate::log::codec::{self, FRAME_MAX_LEN, KIND_TRAILER};
use crate::log::{Frame, LogError, LogHeader, Trailer};
use crate::stats::StatsSummary;
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Bytes buffered before the writer hands them to the OS regardless of the interval.
const MAX_BUFFERED_BYTES: usize = 1 << 20;

/// Recorder settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RecorderConfig {
    /// Hand buffered frames to the OS at least this often.
    pub flush_interval: Duration,
    /// Frames queued between the loop and the writer.
    pub queue_capacity: usize,
}

impl Default for RecorderConfig {
    fn default() -> Self {
        Self::from(&crate::config::RecordingConfig::default())
    }
}

impl From<&crate::config::RecordingConfig> for RecorderConfig {
    fn from(c: &crate::config::RecordingConfig) -> Self {
        Self {
            flush_interval: Duration::from_millis(c.flush_interval_ms.max(1)),
            queue_capacity: c.queue_capacity.max(2),
        }
    }
}

/// The loop's end of the recorder.
#[derive(Debug)]
pub struct RecorderSink {
    queue: Arc<FrameQueue>,
    wait_when_full: bool,
}

impl RecorderSink {
    /// Queue a copy of `f`. Returns `false` when the frame was dropped (queue full, or the
    /// writer failed); drops are counted. Never allocates.
    pub fn push(&mut self, f: &Frame) -> bool {
        if self.wait_when_full {
            while !self.queue.has_room() && self.queue.consumer_alive() {
                std::thread::yield_now();
            }
        }
        self.queue.try_push(f)
    }

    /// Wait for room instead of dropping (virtual clocks); drop and count otherwise.
    pub fn set_wait_when_full(&mut self, wait: bool) {
        self.wait_when_full = wait;
    }

    /// Frames dropped so far.
    pub fn dropped(&self) -> u64 {
        self.queue.dropped()
    }
}

/// How far the writer has got (readable while recording).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RecorderProgress {
    /// Frames encoded.
    pub frames_written: u64,
    /// Frames handed to the operating system (they survive the process being killed).
    pub frames_flushed: u64,
    /// Bytes of the file handed to the operating system, header included.
    pub bytes_flushed: u64,
    /// Frames the loop could not queue.
    pub frames_dropped: u64,
}

/// What a finished recording wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecorderReport {
    /// The log file.
    pub path: PathBuf,
    /// Frames written.
    pub frames_written: u64,
    /// Frames the loop could not queue.
    pub frames_dropped: u64,
    /// Bytes in the file.
    pub bytes: u64,
}

#[derive(Debug, Default)]
struct Shared {
    finish: AtomicBool,
    stats: Mutex<Option<StatsSummary>>,
    frames_written: AtomicU64,
    frames_flushed: AtomicU64,
    bytes_flushed: AtomicU64,
}

/// Sees every frame the writer writes, on the writer thread ([`Recorder::set_observer`]).
pub type FrameObserver = Box<dyn FnMut(&Frame) + Send>;

type ObserverSlot = Arc<Mutex<Option<FrameObserver>>>;

/// The writer side of a recording.
pub struct Recorder {
    path: PathBuf,
    queue: Arc<FrameQueue>,
    shared: Arc<Shared>,
    observer: ObserverSlot,
    handle: Option<JoinHandle<Result<(), LogError>>>,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder")
            .field("path", &self.path)
            .field("queue", &self.queue)
            .finish_non_exhaustive()
    }
}

/// Write `bytes` to a new file at `path` atomically: temp file, sync, hard link, unlink.
fn create_with_header(path: &Path, bytes: &[u8]) -> Result<File, LogError> {
    let file_err = |source| LogError::File {
        path: path.to_owned(),
        source,
    };
    if path.exists() {
        return Err(LogError::Exists(path.to_owned()));
    }
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "log".into());
    let tmp = path.with_file_name(format!(".{name}.{}.header", std::process::id()));
    let result = (|| {
        let mut f = OpenOptions::new().write(true).create_new(true).open(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::hard_link(&tmp, path)
    })();
    let _ = std::fs::remove_file(&tmp);
    match result {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
            return Err(LogError::Exists(path.to_owned()))
        }
        Err(e) => return Err(file_err(e)),
    }
    OpenOptions::new().append(true).open(path).map_err(file_err)
}

impl Recorder {
    /// Create the log at `path` (which must not exist) with `header`, and start the writer
    /// thread. The sink goes to the loop ([`crate::control_loop::ControlLoop::with_recorder`]).
    pub fn create(
        path: &Path,
        header: &LogHeader,
        cfg: &RecorderConfig,
    ) -> Result<(Recorder, RecorderSink), LogError> {
        let head = header.to_bytes()?;
        let file = create_with_header(path, &head)?;
        let queue = Arc::new(FrameQueue::new(cfg.queue_capacity));
        let shared = Arc::new(Shared::default());
        shared
            .bytes_flushed
            .store(head.len() as u64, Ordering::Relaxed);
        let observer: ObserverSlot = Arc::new(Mutex::new(None));
        let (q, s, o, interval) = (
            queue.clone(),
            shared.clone(),
            observer.clone(),
            cfg.flush_interval,
        );
        let handle = std::thread::Builder::new()
            .name("reprise-log-writer".into())
            .spawn(move || {
                let r = write_loop(file, &q, &s, &o, interval);
                q.close_consumer();
                r
            })
            .map_err(|e| LogError::Writer(format!("cannot start the writer thread: {e}")))?;
        Ok((
            Recorder {
                path: path.to_owned(),
                queue: queue.clone(),
                shared,
                observer,
                handle: Some(handle),
            },
            RecorderSink {
                queue,
                wait_when_full: false,
            },
        ))
    }

    /// Let `observer` see every frame from now on, on the writer thread, after the frame is
    /// encoded (replacing an earlier observer). It runs between frames of the writer: a slow
    /// observer delays the writer (the queue absorbs it or counts drops), never the loop.
    pub fn set_observer(&self, observer: FrameObserver) {
        let mut g = self
            .observer
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        *g = Some(observer);
    }

    /// The log file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// How far the writer has got.
    pub fn progress(&self) -> RecorderProgress {
        RecorderProgress {
            frames_written: self.shared.frames_written.load(Ordering::Acquire),
            frames_flushed: self.shared.frames_flushed.load(Ordering::Acquire),
            bytes_flushed: self.shared.bytes_flushed.load(Ordering::Acquire),
            frames_dropped: self.queue.dropped(),
        }
    }

    /// Drain the queue, write the trailer (with `stats` when given), sync and close the file.
    /// Call after the loop has stopped pushing.
    pub fn finish(mut self, stats: Option<StatsSummary>) -> Result<RecorderReport, LogError> {
        if let Ok(mut g) = self.shared.stats.lock() {
            *g = stats;
        }
        self.shared.finish.store(true, Ordering::Release);
        let joined = self
            .handle
            .take()
            .map(|h| h.join())
            .unwrap_or_else(|| Ok(Err(LogError::Writer("writer already joined".into()))));
        match joined {
            Ok(r) => r?,
            Err(_) => return Err(LogError::Writer("the writer thread panicked".into())),
        }
        let p = self.progress();
        Ok(RecorderReport {
            path: self.path.clone(),
            frames_written: p.frames_written,
            frames_dropped: p.frames_dropped,
            bytes: p.bytes_flushed,
        })
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        if let Some(h) = self.handle.take() {
            self.shared.finish.store(true, Ordering::Release);
            let _ = h.join();
        }
    }
}

struct Out<'a> {
    file: File,
    buf: Vec<u8>,
    pending_frames: u64,
    shared: &'a Shared,
}

impl Out<'_> {
    fn flush(&mut self) -> Result<(), LogError> {
        if self.buf.is_empty() {
            return Ok(());
        }
        self.file.write_all(&self.buf)?;
        self.shared
            .bytes_flushed
            .fetch_add(self.buf.len() as u64, Ordering::AcqRel);
        self.shared
            .frames_flushed
            .fetch_add(self.pending_frames, Ordering::AcqRel);
        self.buf.clear();
        self.pending_frames = 0;
        Ok(())
    }

    fn record(&mut self, payload: &[u8]) {
        self.buf.extend_from_slice(&codec::envelope(payload));
        self.buf.extend_from_slice(payload);
    }
}

fn write_loop(
    file: File,
    q: &FrameQueue,
    s: &Shared,
    observer: &Mutex<Option<FrameObserver>>,
    interval: Duration,
) -> Result<(), LogError> {
    let mut out = Out {
        file,
        buf: Vec::with_capacity(MAX_BUFFERED_BYTES + FRAME_MAX_LEN * 2),
        pending_frames: 0,
        shared: s,
    };
    let mut frame = Frame::default();
    let mut enc = [0u8; FRAME_MAX_LEN];
    let mut last_flush = Instant::now();
    loop {
        let finishing = s.finish.load(Ordering::Acquire);
        let mut got = false;
        let mut watch = observer
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        while q.pop_into(&mut frame) {
            let n = codec::encode_frame(&frame, &mut enc);
            out.record(enc.get(..n).unwrap_or_default());
            out.pending_frames += 1;
            s.frames_written.fetch_add(1, Ordering::AcqRel);
            if let Some(o) = watch.as_mut() {
                o(&frame);
            }
            got = true;
            if out.buf.len() >= MAX_BUFFERED_BYTES {
                out.flush()?;
            }
        }
        drop(watch);
        if finishing {
            break;
        }
        if last_flush.elapsed() >= interval {
            out.flush()?;
            last_flush = Instant::now();
        }
        if !got {
            std::thread::sleep(interval.min(Duration::from_millis(1)));
        }
    }
    let stats = s.stats.lock().ok().and_then(|mut g| g.take());
    let trailer = Trailer {
        stats,
        frames_written: s.frames_written.load(Ordering::Acquire),
        frames_dropped: q.dropped(),
    };
    let mut payload = vec![KIND_TRAILER];
    serde_json::to_writer(&mut payload, &trailer).map_err(|e| LogError::Writer(e.to_string()))?;
    out.record(&payload);
    out.flush()?;
    out.file.sync_data()?;
    Ok(())
}
