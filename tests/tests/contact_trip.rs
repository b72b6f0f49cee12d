//! The push trip end to end on the simulator (direct devices, virtual clock). The simulated
//! Premium reports the contact estimate (`−F_applied`, no force sensor) as the hardware does, so
//! the estimate never exceeds the motors' limit; what trips is the force the active controller's
//! command asks for at the measured state before the force limit, above `trip_push_force_n`
//! (20 N) with the slave standing still (slower than `trip_push_speed_mps`, 1 cm/s), for
//! `trip_push_time_ms` (100 ms). Blocked in teleoperation (the operator drives the slave 35 mm
//! into the plate) and in autonomous execution (the plate raised 15 mm under the skill, its
//! holes blocked),
//! the supervisor goes to Hold with cause `Force` 100 ms after the push began, and no other trip
//! comes first.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use reprise_cell::experiment::{learn_options, script};
use reprise_cell::session::{self, SimCell};
use reprise_hal::{SlaveCommand, Vec3};
use reprise_learn::{learn, Demonstration, Method};
use reprise_runtime::log::read_log;
use reprise_runtime::{Cause, Event, Mode, TripReason};
use reprise_sim::{Action, CyclePath, WorldConfig};
use std::path::Path;

/// The push threshold and time of the default `[safety]`.
const PUSH_N: f64 = 20.0;
const PUSH_S: f64 = 0.1;
const STILL_MPS: f64 = 0.01;

/// From a session's log, whose controller commands the slave with stiffness `k_n_per_m` (the
/// same on every axis): the trips to Hold (time s, reason), and when the push that led to the
/// first one began — the first frame of the unbroken run, up to that trip, of frames whose
/// command asked for more than `PUSH_N` of a slave slower than `STILL_MPS`. The force asked for
/// before the limit is recovered from the logged (limited) command: the force clamp scales
/// `K`, `D` and `F_ff` by one factor, `K_logged / K`.
fn push_and_trips(log: &Path, k_n_per_m: f64) -> (Option<f64>, Vec<(f64, TripReason)>) {
    let log = read_log(log).unwrap();
    let mut push = None;
    let mut trips = Vec::new();
    for f in &log.frames {
        let t = f.time_ns as f64 * 1e-9;
        for e in f.events.iter() {
            if let Event::ModeChanged {
                to: Mode::Hold,
                cause: Cause::Trip(r),
                ..
            } = *e
            {
                trips.push((t, r));
            }
        }
        if !trips.is_empty() {
            continue;
        }
        let asked = match f.slave_cmd {
            SlaveCommand::Impedance(c) if c.stiffness_n_per_m.y > 0.0 => {
                c.force_at(&f.slave.position_m, &f.slave.velocity_mps) * k_n_per_m
                    / c.stiffness_n_per_m.y
            }
            _ => Vec3::zeros(),
        };
        let asked_n = asked.norm();
        if asked_n > PUSH_N && f.slave.velocity_mps.norm() < STILL_MPS {
            push.get_or_insert(t);
        } else {
            push = None;
        }
    }
    (push, trips)
}

fn assert_force_trip_after_the_push_time(log: &Path, k_n_per_m: f64) {
    let (push, trips) = push_and_trips(log, k_n_per_m);
    let &(t, reason) = trips.first().expect("a trip to Hold");
    assert_eq!(reason, TripReason::Force, "{trips:?}");
    let push = push.expect("a push before the trip");
    println!(
        "pushing from {push:.3} s, tripped ({reason:?}) {:.0} ms later",
        (t - push) * 1e3
    );
    // The trip tick's own frame is already the safe command, so the push recovered from the
    // log ends one tick before the trip.
    assert!(
        (PUSH_S - 0.0025..=PUSH_S + 0.0025).contains(&(t - push)),
        "push from {push} s, trip at {t} s"
    );
}

#[test]
fn an_operator_driving_the_slave_into_the_plate_trips_force() {
    let dir = tempfile::tempdir().unwrap();
    let cell = SimCell {
        seed: 5,
        ..SimCell::default()
    };
    let top = cell.world.plate_top_y_m();
    // The plate's centre, between the holes: 20 mm above it, then 35 mm into it.
    let c = cell.world.plate.top_centre_m;
    let script = vec![
        Action::Idle(3.0),
        Action::MoveTo(Vec3::new(c.x, top + 0.02, c.z)),
        Action::MoveTo(Vec3::new(c.x, top - 0.035, c.z)),
        Action::Idle(1.0),
    ];
    let log = dir.path().join("push.rlog");
    session::record_takes(&cell, script, &log).unwrap();
    assert_force_trip_after_the_push_time(&log, cell.config.teleop.stiffness_n_per_m[1]);
}

#[test]
fn a_skill_whose_dips_end_on_an_obstacle_trips_force() {
    let dir = tempfile::tempdir().unwrap();
    // Two takes on the default plate, learned with the default method.
    let cell = SimCell {
        seed: 7,
        ..SimCell::default()
    };
    let rec = session::record_takes(&cell, script(1, 2), &dir.path().join("rec.rlog")).unwrap();
    let demos: Vec<Demonstration> = rec.takes.iter().map(|t| t.demo.clone()).collect();
    let learned = learn(&demos, &learn_options(Method::EmDmp, 1), &mut |_| {}).unwrap();
    // The skill under an obstacle: the plate 15 mm higher than the one it learned on, its
    // holes blocked 2 mm below the top. The traverses (20 mm above the old top) still clear
    // it; every dip, demonstrated 18 mm into the old plate, ends on the blockage 31 mm above
    // its bottom and asks for 1200 N/m × 31 mm ≈ 37 N with the peg standing on it.
    let mut world = WorldConfig::default();
    world.plate.top_centre_m.y += 0.015;
    world.plate.hole_depth_m = 0.002;
    let blocked = SimCell { world, ..cell };
    let start = CyclePath::new(blocked.world, blocked.operator.cycle).position_at(0.0);
    let log = dir.path().join("run.rlog");
    let run = session::run_skill(&blocked, &learned.skill, start, 1, &log).unwrap();
    assert!(!run.completed);
    assert_eq!(run.final_mode, Mode::Hold);
    let k = blocked.config.supervisor.executor.stiffness_n_per_m[1];
    assert_force_trip_after_the_push_time(&log, k);
}
