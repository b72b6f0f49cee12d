//! Corrections: the segments of a log during which the operator had taken the slave back from
//! the skill.
//!
//! A correction starts at the tick whose frame carries a
//! [`ModeChanged`](crate::Event::ModeChanged) event with cause
//! [`Takeover`](crate::tick::Cause::Takeover) (the operator moved or pushed the master while the
//! skill ran) and runs over every following frame in teleoperation (engaged, clutched or
//! aligning). It ends at the last teleoperation frame before the supervisor leaves
//! teleoperation: the hand-back to the skill (an autonomous mode), a hold, or anything else
//! ([`CorrectionEnd`]); a correction still open when the log ends is kept. A correction is
//! exported exactly like a demonstration take (`reprise export --takes`).

use super::takes::{Take, TakeScanner};
use super::Frame;
use crate::tick::{Cause, Event, Mode};
use serde::{Deserialize, Serialize};

/// How a correction ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CorrectionEnd {
    /// The slave was handed back to the skill.
    HandBack,
    /// The supervisor went to hold (a trip, a command).
    Hold,
    /// The supervisor left teleoperation for another mode (disabled, replay).
    Other,
    /// The log ended during the correction.
    LogEnd,
}

/// One correction: its span of frames (as a take's: numbered among the corrections, `stopped`
/// false only when the log ended first) and how it ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Correction {
    /// Frames, ticks and times, as for a take.
    pub span: Take,
    /// How it ended.
    pub ended_by: CorrectionEnd,
}

/// Whether `mode` is one of teleoperation's modes.
fn is_teleop(mode: Mode) -> bool {
    matches!(
        mode,
        Mode::TeleopEngaged | Mode::TeleopClutched | Mode::TeleopAligning
    )
}

/// Whether the frame's events include a takeover.
pub fn is_takeover(f: &Frame) -> bool {
    f.events.iter().any(|e| {
        matches!(
            e,
            Event::ModeChanged {
                cause: Cause::Takeover,
                ..
            }
        )
    })
}

/// Finds corrections in a stream of frames.
#[derive(Debug, Default)]
pub struct CorrectionScanner {
    spans: TakeScanner,
    ends: Vec<CorrectionEnd>,
    open: bool,
}

impl CorrectionScanner {
    /// A scanner that has seen nothing.
    pub fn new() -> Self {
        Self::default()
    }

    /// Feed the frame at position `index` of the log.
    pub fn push(&mut self, index: usize, f: &Frame) {
        if is_takeover(f) {
            self.open = true;
        } else if self.open && !is_teleop(f.mode) {
            self.open = false;
            self.ends.push(match f.mode {
                Mode::AutoStarting | Mode::AutoRunning | Mode::AutoFinishing => {
                    CorrectionEnd::HandBack
                }
                Mode::Hold => CorrectionEnd::Hold,
                _ => CorrectionEnd::Other,
            });
        }
        self.spans.push_marked(index, f, self.open);
    }

    /// The corrections found; one still open at the end has `ended_by = LogEnd`.
    pub fn finish(self) -> Vec<Correction> {
        let mut ends = self.ends.into_iter();
        self.spans
            .finish()
            .into_iter()
            .map(|span| Correction {
                ended_by: if span.stopped {
                    ends.next().unwrap_or(CorrectionEnd::Other)
                } else {
                    CorrectionEnd::LogEnd
                },
                span,
            })
            .collect()
    }
}

/// Every correction in `frames` (a log's frames, in order).
pub fn find_corrections(frames: &[Frame]) -> Vec<Correction> {
    let mut s = CorrectionScanner::new();
    for (i, f) in frames.iter().enumerate() {
        s.push(i, f);
    }
    s.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(tick: u64, mode: Mode, takeover: bool) -> Frame {
        let mut f = Frame {
            tick,
            time_ns: tick * 1_000_000,
            mode,
            ..Frame::default()
        };
        if takeover {
            f.events.push(Event::ModeChanged {
                from: Mode::AutoRunning,
                to: mode,
                cause: Cause::Takeover,
            });
        }
        f
    }

    #[test]
    fn a_correction_runs_from_the_takeover_to_the_last_teleop_frame_before_the_hand_back() {
        use Mode::*;
        let seq = [
            (TeleopEngaged, false),
            (AutoRunning, false),
            (AutoRunning, false),
            (TeleopEngaged, true),
            (TeleopEngaged, false),
            (TeleopClutched, false),
            (TeleopEngaged, false),
            (AutoStarting, false),
            (AutoRunning, false),
            (TeleopEngaged, true),
            (TeleopEngaged, false),
            (Hold, false),
            (TeleopEngaged, false),
            (AutoRunning, false),
            (TeleopEngaged, true),
        ];
        let frames: Vec<Frame> = seq
            .iter()
            .enumerate()
            .map(|(i, (m, t))| frame(i as u64, *m, *t))
            .collect();
        let c = find_corrections(&frames);
        assert_eq!(c.len(), 3);
        assert_eq!(
            (c[0].span.first_frame, c[0].span.last_frame, c[0].ended_by),
            (3, 6, CorrectionEnd::HandBack)
        );
        assert_eq!(c[0].span.frames, 4);
        assert_eq!(
            (c[1].span.first_frame, c[1].span.last_frame, c[1].ended_by),
            (9, 10, CorrectionEnd::Hold)
        );
        assert_eq!(
            (
                c[2].span.first_frame,
                c[2].span.last_frame,
                c[2].ended_by,
                c[2].span.index
            ),
            (14, 14, CorrectionEnd::LogEnd, 2)
        );
    }

    #[test]
    fn teleoperation_without_a_takeover_is_no_correction() {
        let frames: Vec<Frame> = (0..5)
            .map(|i| frame(i, Mode::TeleopEngaged, false))
            .collect();
        assert!(find_corrections(&frames).is_empty());
    }
}
