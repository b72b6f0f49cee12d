//! What a log says happened: the supervisor's switches (with the commanded-position jump across
//! each), the autonomous runs and how each ended, the holes entered in each complete cycle of
//! a run, the safety layer's clamps. `reprise run` and `reprise demo` report these; anyone can
//! compute them from a log file ([`reprise_runtime::log::read_log`]).

use crate::error::Result;
use reprise_hal::{SlaveCommand, Vec3};
use reprise_runtime::log::Frame;
use reprise_runtime::{Event, Mode};
use reprise_sim::{score_trajectory, ScoreConfig, WorldConfig};
use serde::{Deserialize, Serialize};

/// One supervisor switch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SwitchSummary {
    /// Time from the start of the run, s.
    pub t_s: f64,
    /// Mode before.
    pub from: String,
    /// Mode after.
    pub to: String,
    /// Why.
    pub cause: String,
    /// Jump of the commanded slave position across the switch (this tick against the
    /// previous), m; `None` when either tick commanded no setpoint.
    pub jump_m: Option<f64>,
    /// Jump of the commanded slave velocity across the switch, m/s; `None` as for `jump_m`.
    #[serde(default)]
    pub velocity_jump_mps: Option<f64>,
    /// Largest step of the commanded slave position over the blend that follows
    /// (transfer blend + 50 ms), m.
    pub blend_step_max_m: Option<f64>,
}

fn setpoint(c: &SlaveCommand) -> Option<Vec3> {
    match c {
        SlaveCommand::Impedance(i) => Some(i.position_m),
        SlaveCommand::Idle => None,
    }
}

fn velocity_setpoint(c: &SlaveCommand) -> Option<Vec3> {
    match c {
        SlaveCommand::Impedance(i) => Some(i.velocity_mps),
        SlaveCommand::Idle => None,
    }
}

/// Every supervisor switch of `frames`, with the commanded-position jump across it.
pub fn switches(frames: &[Frame], blend_s: f64) -> Vec<SwitchSummary> {
    let t0 = frames.first().map(|f| f.time_ns).unwrap_or(0);
    let mut out = Vec::new();
    for (i, f) in frames.iter().enumerate() {
        for e in f.events.iter() {
            let Event::ModeChanged { from, to, cause } = *e else {
                continue;
            };
            let prev = i.checked_sub(1).and_then(|j| frames.get(j));
            let jump_m = match (
                prev.and_then(|p| setpoint(&p.slave_cmd)),
                setpoint(&f.slave_cmd),
            ) {
                (Some(a), Some(b)) => Some((b - a).norm()),
                _ => None,
            };
            let velocity_jump_mps = match (
                prev.and_then(|p| velocity_setpoint(&p.slave_cmd)),
                velocity_setpoint(&f.slave_cmd),
            ) {
                (Some(a), Some(b)) => Some((b - a).norm()),
                _ => None,
            };
            let end_ns = f.time_ns + ((blend_s + 0.05) * 1e9) as u64;
            let mut step_max: Option<f64> = None;
            let mut last = setpoint(&f.slave_cmd);
            for g in frames
                .iter()
                .skip(i + 1)
                .take_while(|g| g.time_ns <= end_ns)
            {
                let p = setpoint(&g.slave_cmd);
                if let (Some(a), Some(b)) = (last, p) {
                    let d = (b - a).norm();
                    step_max = Some(step_max.map_or(d, |m| m.max(d)));
                }
                last = p;
            }
            out.push(SwitchSummary {
                t_s: f.time_ns.saturating_sub(t0) as f64 * 1e-9,
                from: from.as_str().into(),
                to: to.as_str().into(),
                cause: cause.describe(),
                jump_m,
                velocity_jump_mps,
                blend_step_max_m: step_max,
            });
        }
    }
    out
}

/// One autonomous run of a log: from the supervisor's entering the autonomous modes to its
/// leaving them.
#[derive(Debug, Clone)]
pub struct AutonomousRun<'a> {
    /// The frames of the skill's own part (starting, running; not the approach to the rest
    /// point).
    pub frames: Vec<&'a Frame>,
    /// How the run ended: the cause of the switch out of it ("finished", "takeover",
    /// "trip: ..."), or "time limit" when the log ends in it.
    pub ended_by: String,
}

/// The autonomous runs of `frames`, in order.
pub fn autonomous_runs(frames: &[Frame]) -> Vec<AutonomousRun<'_>> {
    let mut runs = Vec::new();
    let mut cur: Option<Vec<&Frame>> = None;
    for f in frames {
        if f.mode.is_autonomous() {
            let c = cur.get_or_insert_with(Vec::new);
            if matches!(f.mode, Mode::AutoStarting | Mode::AutoRunning) {
                c.push(f);
            }
        } else if let Some(c) = cur.take() {
            let ended = f
                .events
                .iter()
                .find_map(|e| match e {
                    Event::ModeChanged { cause, .. } => Some(cause.describe()),
                    _ => None,
                })
                .unwrap_or_else(|| "unknown".into());
            runs.push(AutonomousRun {
                frames: c,
                ended_by: ended,
            });
        }
    }
    if let Some(c) = cur {
        runs.push(AutonomousRun {
            frames: c,
            ended_by: "time limit".into(),
        });
    }
    runs
}

/// Distinct holes entered in each complete window of `period_s` of `frames` (times from the
/// first frame). A window is complete when the frames reach at least 95 % of it.
pub fn holes_per_window(
    frames: &[&Frame],
    period_s: f64,
    world: &WorldConfig,
) -> Result<Vec<usize>> {
    let Some(first) = frames.first() else {
        return Ok(Vec::new());
    };
    let t: Vec<f64> = frames
        .iter()
        .map(|f| f.time_ns.saturating_sub(first.time_ns) as f64 * 1e-9)
        .collect();
    let p: Vec<Vec3> = frames.iter().map(|f| f.slave.position_m).collect();
    let span = t.last().copied().unwrap_or(0.0);
    let n = ((span / period_s) + 0.05).floor().max(0.0) as usize;
    let mut out = Vec::with_capacity(n);
    for k in 0..n {
        let (a, b) = (k as f64 * period_s, (k + 1) as f64 * period_s);
        let lo = t.partition_point(|v| *v < a);
        let hi = t.partition_point(|v| *v < b);
        let (tw, pw) = match (t.get(lo..hi), p.get(lo..hi)) {
            (Some(tw), Some(pw)) => (tw, pw),
            _ => (&[][..], &[][..]),
        };
        let s = score_trajectory(tw, pw, world, &ScoreConfig::default())?;
        out.push(s.distinct_holes);
    }
    Ok(out)
}

/// An autonomous run's figures: where it started, how long the skill had the slave, how it
/// ended, and (with the world it ran in) the holes each complete cycle entered.
#[derive(Debug, Clone, PartialEq)]
pub struct Segment {
    /// Where the slave was when the skill started, m.
    pub start_m: [f64; 3],
    /// How the run ended ([`AutonomousRun::ended_by`]).
    pub ended_by: String,
    /// Duration of the skill's own part (starting, running), s.
    pub skill_s: f64,
    /// Distinct holes entered in each complete cycle of `period_s` ([`holes_per_window`]);
    /// `None` without a world to score in.
    pub holes_per_cycle: Option<Vec<usize>>,
}

/// The [`Segment`] of each autonomous run of `frames` (cycles of `period_s`, scored in `world`
/// when given).
pub fn segments(
    frames: &[Frame],
    period_s: f64,
    world: Option<&WorldConfig>,
) -> Result<Vec<Segment>> {
    autonomous_runs(frames)
        .iter()
        .map(|run| {
            let start = run
                .frames
                .first()
                .map(|f| f.slave.position_m)
                .unwrap_or_default();
            let skill_s = match (run.frames.first(), run.frames.last()) {
                (Some(a), Some(b)) => b.time_ns.saturating_sub(a.time_ns) as f64 * 1e-9,
                _ => 0.0,
            };
            Ok(Segment {
                start_m: [start.x, start.y, start.z],
                ended_by: run.ended_by.clone(),
                skill_s,
                holes_per_cycle: match world {
                    Some(w) => Some(holes_per_window(&run.frames, period_s, w)?),
                    None => None,
                },
            })
        })
        .collect()
}

/// What the switches of a session add up to.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SwitchCounts {
    /// Takeovers by the operator.
    pub takeovers: usize,
    /// Safety trips.
    pub trips: usize,
    /// Worst commanded-position jump at a switch between two commanding controllers (not the
    /// loop's start), m.
    pub worst_jump_m: f64,
    /// Worst commanded-velocity jump at such a switch, m/s.
    pub worst_velocity_jump_mps: f64,
}

/// Counts `switches`.
pub fn switch_counts(switches: &[SwitchSummary]) -> SwitchCounts {
    let commanding = || switches.iter().filter(|s| s.cause != "startup");
    SwitchCounts {
        takeovers: switches.iter().filter(|s| s.cause == "takeover").count(),
        trips: switches
            .iter()
            .filter(|s| s.cause.starts_with("trip"))
            .count(),
        worst_jump_m: commanding().filter_map(|s| s.jump_m).fold(0.0, f64::max),
        worst_velocity_jump_mps: commanding()
            .filter_map(|s| s.velocity_jump_mps)
            .fold(0.0, f64::max),
    }
}

/// How often the safety layer clamped each limit in `frames` (indexed by the limit's number
/// in `Event::Clamped`).
pub fn clamps(frames: &[Frame]) -> [u64; 4] {
    let mut clamps = [0u64; 4];
    for f in frames {
        for e in f.events.iter() {
            if let Event::Clamped { limit } = e {
                if let Some(c) = clamps.get_mut(usize::from(*limit)) {
                    *c += 1;
                }
            }
        }
    }
    clamps
}
