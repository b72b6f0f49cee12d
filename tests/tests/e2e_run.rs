//! End to end on the simulator: record takes by teleoperation, learn, run the skill
//! for several cycles on the slave through the supervisor; every complete cycle enters all four
//! holes; the operator takes over mid-cycle and the slave follows the operator without a jump.
//!
//! The recording goes through `reprise_cell::session::record_takes` (the path `reprise record` →
//! `reprise export` takes), learning through `reprise_learn::learn`, the run through the
//! demo's hand-over session; every figure asserted is computed here from the run's log.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use reprise_cell::demo::{self, DemoOptions};
use reprise_cell::session::{self, SimCell};
use reprise_hal::{SlaveCommand, Vec3};
use reprise_learn::{learn, Demonstration, Method};
use reprise_runtime::log::{read_log, Frame};
use reprise_runtime::{Cause, Event, Mode};
use reprise_sim::{score_trajectory, Action, ScoreConfig};

fn setpoint(f: &Frame) -> Option<Vec3> {
    match f.slave_cmd {
        SlaveCommand::Impedance(c) => Some(c.position_m),
        SlaveCommand::Idle => None,
    }
}

fn is_auto(m: Mode) -> bool {
    matches!(
        m,
        Mode::AutoStarting | Mode::AutoRunning | Mode::AutoFinishing
    )
}

#[test]
fn a_learned_skill_enters_every_hole_each_cycle_and_the_operator_takes_over_without_a_jump() {
    let dir = tempfile::tempdir().unwrap();
    let cell = SimCell {
        seed: 11,
        ..SimCell::default()
    };
    // Four takes of the kind the paper describes (the demo's script): uneven, one from another
    // hole, one aborted; the last (the reference) a full one from hole 0.
    let mut script = vec![Action::Idle(3.0)];
    for (_, a) in demo::record_script(4) {
        script.push(a);
        script.push(Action::Idle(1.0));
    }
    let rec = session::record_takes(&cell, script, &dir.path().join("rec.rlog")).unwrap();
    assert_eq!(rec.takes.len(), 4);
    let demos: Vec<Demonstration> = rec.takes.iter().map(|t| t.demo.clone()).collect();
    let learned = learn(
        &demos,
        &reprise_cell::experiment::learn_options(Method::EmDmp, 3),
        &mut |_| {},
    )
    .unwrap();
    let skill = learned.skill;
    let period_s = skill.reference_period_s;

    // Two cycles asked: the operator takes over half way through the first, and the skill is
    // restarted from there for two more.
    let opts = DemoOptions {
        cycles: 2,
        network: false,
        ..DemoOptions::default()
    };
    let log_path = dir.path().join("run.rlog");
    demo::handover_session(
        &cell.config,
        cell.world,
        cell.operator,
        cell.seed + 1,
        &opts,
        &skill,
        &log_path,
        &mut |_| {},
    )
    .unwrap();
    let log = read_log(&log_path).unwrap();
    let frames = &log.frames;

    // The switches, from the events.
    let mut takeover_at = None;
    let mut worst_jump_m: f64 = 0.0;
    let mut switches = 0;
    for (i, f) in frames.iter().enumerate().skip(1) {
        for e in f.events.iter() {
            if let Event::ModeChanged { to, cause, .. } = *e {
                assert!(
                    !matches!(cause, Cause::Trip(_)),
                    "a trip at tick {}",
                    f.tick
                );
                if cause == Cause::Takeover {
                    assert_eq!(to, Mode::TeleopEngaged);
                    takeover_at.get_or_insert(i);
                }
                if let (Some(a), Some(b)) = (setpoint(&frames[i - 1]), setpoint(f)) {
                    worst_jump_m = worst_jump_m.max((b - a).norm());
                    switches += 1;
                }
            }
        }
    }
    let takeover_at = takeover_at.expect("the operator took over");
    assert!(
        switches >= 4,
        "engage, start, takeover, restart, finish: {switches}"
    );
    println!(
        "worst commanded-position jump over {switches} switches: {:.4} mm",
        worst_jump_m * 1e3
    );
    assert!(worst_jump_m < 1e-3, "jump {worst_jump_m} m");

    // The takeover came part-way through the first cycle (the script grabs at
    // `TAKEOVER_PHASE` of it; the detector needs a few ticks more).
    let first_auto = frames.iter().position(|f| is_auto(f.mode)).unwrap();
    let into_s = (frames[takeover_at].time_ns - frames[first_auto].time_ns) as f64 * 1e-9;
    assert!(
        into_s > 0.25 * period_s && into_s < 0.9 * period_s,
        "takeover {into_s} s into a {period_s} s cycle"
    );

    // After the takeover the slave follows the operator: past the transfer blend, the slave
    // setpoint is the teleoperation map of the master, `o + s·p_m` (default map: no rotation),
    // with one offset `o` captured at the switch — while the operator's push moves the master.
    let blend_ns = (cell.config.supervisor.transfer_blend_s * 1e9) as u64 + 10_000_000;
    let t_take = frames[takeover_at].time_ns;
    let teleop: Vec<&Frame> = frames[takeover_at..]
        .iter()
        .take_while(|f| f.mode == Mode::TeleopEngaged)
        .filter(|f| f.time_ns >= t_take + blend_ns)
        .collect();
    assert!(
        teleop.len() > 200,
        "{} teleoperation ticks after the takeover",
        teleop.len()
    );
    assert_eq!(cell.config.teleop.rotation_rpy_rad, [0.0; 3]);
    let s = cell.config.teleop.scale;
    let residual = |f: &Frame| setpoint(f).unwrap() - s * f.master.position_m;
    let r0 = residual(teleop[0]);
    let drift_m = teleop
        .iter()
        .map(|f| (residual(f) - r0).norm())
        .fold(0.0, f64::max);
    let p0 = teleop[0].master.position_m;
    let moved_m = teleop
        .iter()
        .map(|f| (f.master.position_m - p0).norm())
        .fold(0.0, f64::max);
    println!(
        "after the takeover: master moved {:.1} mm, slave setpoint off the map by {:.3} mm",
        moved_m * 1e3,
        drift_m * 1e3
    );
    assert!(
        drift_m < 1e-3,
        "the slave setpoint left the teleoperation map by {drift_m} m"
    );

    // Every complete cycle of each hand-over enters all four holes.
    let runs = reprise_cell::analysis::autonomous_runs(frames);
    assert_eq!(runs.len(), 2, "two hand-overs");
    assert_eq!(runs[0].ended_by, "takeover");
    assert_eq!(runs[1].ended_by, "finished");
    let second = &runs[1].frames;
    let t0 = second[0].time_ns;
    let t: Vec<f64> = second
        .iter()
        .map(|f| (f.time_ns - t0) as f64 * 1e-9)
        .collect();
    let p: Vec<Vec3> = second.iter().map(|f| f.slave.position_m).collect();
    let mut cycles = 0;
    for k in 0..2 {
        let (a, b) = (k as f64 * period_s, (k + 1) as f64 * period_s);
        let idx: Vec<usize> = (0..t.len()).filter(|&i| t[i] >= a && t[i] < b).collect();
        let tw: Vec<f64> = idx.iter().map(|&i| t[i]).collect();
        let pw: Vec<Vec3> = idx.iter().map(|&i| p[i]).collect();
        let sc = score_trajectory(&tw, &pw, &cell.world, &ScoreConfig::default()).unwrap();
        assert_eq!(
            sc.distinct_holes, 4,
            "cycle {k} after the restart entered {:?}",
            sc.order
        );
        cycles += 1;
    }
    assert_eq!(cycles, 2);
}
