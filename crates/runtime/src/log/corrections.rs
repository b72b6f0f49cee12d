//! Corrections: the segments of a log during which the operator had taken the slave back from
//! the skill.
//!
//! A correction starts at the tick whose frame carries a
//! [`ModeChanged`](crate::Event::ModeChanged) event with cause
//! [`Takeover`](crate::tick::Cause::Takeover) (the operator moved or pushed the master while the
//! skill ran), or at the tick that engages teleoperation (after its alignment) out of a Hold
//! the safety layer tripped into while the skill ran (the operator, having seen the skill trip,
//! engaged to put it right), and runs over every following frame in teleoperation (engaged,
//! clutched or aligning). It ends at the last teleoperation frame before the supervisor leaves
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

/// Decides, frame by frame, where corrections start (module docs): at a takeover, or where
/// teleoperation engages (aligned) out of a Hold that a trip during autonomous execution
/// caused.
#[derive(Debug, Default, Clone)]
pub struct CorrectionStarts {
    /// In a Hold that a trip caused while the skill ran.
    after_auto_trip: bool,
}

impl CorrectionStarts {
    /// Whether a correction starts at `f` (the frames fed in order).
    pub fn starts_at(&mut self, f: &Frame) -> bool {
        let mut starts = false;
        for e in f.events.iter() {
            if let Event::ModeChanged { from, to, cause } = *e {
                match cause {
                    Cause::Takeover => starts = true,
                    Cause::Trip(_) if from.is_autonomous() && to == Mode::Hold => {
                        self.after_auto_trip = true;
                    }
                    // Aligning is not yet the operator's motion: the slave waits for the
                    // master there.
                    _ if to == Mode::TeleopEngaged && self.after_auto_trip => {
                        starts = true;
                        self.after_auto_trip = false;
                    }
                    _ => {}
                }
                if !(to == Mode::Hold || to == Mode::TeleopAligning) {
                    self.after_auto_trip = false;
                }
            }
        }
        starts
    }
}

/// Finds corrections in a stream of frames.
#[derive(Debug, Default)]
pub struct CorrectionScanner {
    spans: TakeScanner,
    ends: Vec<CorrectionEnd>,
    open: bool,
    starts: CorrectionStarts,
}

impl CorrectionScanner {
    /// A scanner that has seen nothing.
    pub fn new() -> Self {
        Self::default()
    }

    /// Feed the frame at position `index` of the log.
    pub fn push(&mut self, index: usize, f: &Frame) {
        if self.starts.starts_at(f) {
            self.open = true;
        } else if self.open && !f.mode.is_teleop() {
            self.open = false;
            self.ends.push(match f.mode {
                m if m.is_autonomous() => CorrectionEnd::HandBack,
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

    /// A frame of `to` with the mode change into it from `from` by `cause`.
    fn change(tick: u64, from: Mode, to: Mode, cause: Cause) -> Frame {
        let mut f = frame(tick, to, false);
        f.events.push(Event::ModeChanged { from, to, cause });
        f
    }

    #[test]
    fn an_engage_out_of_a_hold_the_skill_tripped_into_starts_a_correction_once_aligned() {
        use crate::tick::TripReason;
        use Mode::*;
        let trip = Cause::Trip(TripReason::Force);
        let frames = vec![
            frame(0, AutoRunning, false),
            change(1, AutoRunning, Hold, trip),
            frame(2, Hold, false),
            change(3, Hold, TeleopAligning, Cause::Command),
            // Tripped again while aligning: still the skill's trip being put right.
            change(4, TeleopAligning, Hold, trip),
            change(5, Hold, TeleopAligning, Cause::Command),
            change(6, TeleopAligning, TeleopEngaged, Cause::Aligned),
            frame(7, TeleopEngaged, false),
            change(8, TeleopEngaged, AutoStarting, Cause::Command),
            // A trip in teleoperation, and the engage after it, are not the skill's.
            change(9, AutoStarting, TeleopEngaged, Cause::Takeover),
            change(10, TeleopEngaged, Hold, trip),
            change(11, Hold, TeleopAligning, Cause::Command),
            change(12, TeleopAligning, TeleopEngaged, Cause::Aligned),
            frame(13, TeleopEngaged, false),
        ];
        let c = find_corrections(&frames);
        assert_eq!(c.len(), 2, "{c:?}");
        assert_eq!(
            (c[0].span.first_frame, c[0].span.last_frame, c[0].ended_by),
            (6, 7, CorrectionEnd::HandBack)
        );
        assert_eq!(
            (c[1].span.first_frame, c[1].span.last_frame, c[1].ended_by),
            (9, 9, CorrectionEnd::Hold)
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
