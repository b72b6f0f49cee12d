//! Demonstration takes: the segments of a log during which a take was running.
//!
//! A take starts at the tick whose frame carries [`Event::TakeStarted`](crate::Event::TakeStarted)
//! (the primary stylus button through the supervisor, or a command-line request through
//! [`LoopControl`](crate::control_loop::LoopControl)) and ends at the last tick before the one
//! carrying `TakeStopped`. The loop marks every frame of a take with `in_take`, so a take is a
//! maximal run of `in_take` frames; [`TakeScanner`] finds them in one pass.

use super::Frame;
use serde::{Deserialize, Serialize};

/// One take.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Take {
    /// Take number in the log, 0-based.
    pub index: usize,
    /// Index of its first frame among the log's frames.
    pub first_frame: usize,
    /// Index of its last frame among the log's frames.
    pub last_frame: usize,
    /// Tick of the first frame.
    pub start_tick: u64,
    /// Tick of the last frame.
    pub end_tick: u64,
    /// Loop time of the first frame, ns.
    pub start_time_ns: u64,
    /// Loop time of the last frame, ns.
    pub end_time_ns: u64,
    /// Frames in the take.
    pub frames: u64,
    /// Ticks in the take's span with no frame in the log (dropped by the recorder).
    pub frames_missing: u64,
    /// Whether a `TakeStopped` ended it (false: the log ended first).
    pub stopped: bool,
}

impl Take {
    /// End minus start, s.
    pub fn duration_s(&self) -> f64 {
        self.end_time_ns.saturating_sub(self.start_time_ns) as f64 * 1e-9
    }
}

/// Finds takes in a stream of frames.
#[derive(Debug, Default)]
pub struct TakeScanner {
    takes: Vec<Take>,
    open: Option<Take>,
}

impl TakeScanner {
    /// A scanner that has seen nothing.
    pub fn new() -> Self {
        Self::default()
    }

    /// Feed the frame at position `index` of the log.
    pub fn push(&mut self, index: usize, f: &Frame) {
        self.push_marked(index, f, f.in_take);
    }

    /// Feed the frame at position `index`, inside a segment when `on` (segments other than
    /// takes, such as corrections, are found with the same bookkeeping).
    pub fn push_marked(&mut self, index: usize, f: &Frame, on: bool) {
        match (&mut self.open, on) {
            (Some(t), true) => {
                t.last_frame = index;
                t.end_tick = f.tick;
                t.end_time_ns = f.time_ns;
                t.frames += 1;
            }
            (None, true) => {
                self.open = Some(Take {
                    index: self.takes.len(),
                    first_frame: index,
                    last_frame: index,
                    start_tick: f.tick,
                    end_tick: f.tick,
                    start_time_ns: f.time_ns,
                    end_time_ns: f.time_ns,
                    frames: 1,
                    frames_missing: 0,
                    stopped: false,
                });
            }
            (Some(_), false) => {
                if let Some(mut t) = self.open.take() {
                    t.stopped = true;
                    self.close(t);
                }
            }
            (None, false) => {}
        }
    }

    fn close(&mut self, mut t: Take) {
        let span = t.end_tick.saturating_sub(t.start_tick) + 1;
        t.frames_missing = span.saturating_sub(t.frames);
        self.takes.push(t);
    }

    /// The takes found; a take still open at the end has `stopped = false`.
    pub fn finish(mut self) -> Vec<Take> {
        if let Some(t) = self.open.take() {
            self.close(t);
        }
        self.takes
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(tick: u64, in_take: bool) -> Frame {
        Frame {
            tick,
            time_ns: tick * 1_000_000,
            in_take,
            ..Frame::default()
        }
    }

    #[test]
    fn takes_are_maximal_runs_of_in_take_frames() {
        let pattern = [false, true, true, true, false, false, true, true];
        let mut s = TakeScanner::new();
        for (i, &on) in pattern.iter().enumerate() {
            s.push(i, &frame(i as u64, on));
        }
        let takes = s.finish();
        assert_eq!(takes.len(), 2);
        assert_eq!(
            (takes[0].start_tick, takes[0].end_tick, takes[0].stopped),
            (1, 3, true)
        );
        assert!((takes[0].duration_s() - 0.002).abs() < 1e-12);
        assert_eq!(
            (takes[1].start_tick, takes[1].end_tick, takes[1].stopped),
            (6, 7, false)
        );
        assert_eq!(takes[1].index, 1);
    }

    #[test]
    fn ticks_missing_inside_a_take_are_counted() {
        let mut s = TakeScanner::new();
        for (i, t) in [10u64, 11, 15].iter().enumerate() {
            s.push(i, &frame(*t, true));
        }
        let takes = s.finish();
        assert_eq!(takes[0].frames, 3);
        assert_eq!(takes[0].frames_missing, 3);
    }
}
