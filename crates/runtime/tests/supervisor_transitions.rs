//! The supervisor's transitions on synthetic inputs: buttons, commands, events and trips.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod supervisor_common;

use reprise_hal::{Buttons, Vec3};
use reprise_runtime::supervisor::{ActiveController, Command, Supervisor};
use reprise_runtime::{Cause, Config, Event, Mode, TickHandler, TripReason};
use supervisor_common::*;

fn engaged() -> (Supervisor, Plant) {
    let mut sup = supervisor_with_circle(&Config::default(), Vec3::new(0.0, -0.04, 0.0), 0.02, 1.0);
    let mut plant = Plant::new(Vec3::new(0.01, -0.03, 0.0), Vec3::zeros());
    assert!(run_until(&mut sup, &mut plant, Mode::TeleopEngaged, 500));
    (sup, plant)
}

#[test]
fn startup_aligns_then_engages_without_moving_the_slave() {
    let mut sup = supervisor_with_circle(&Config::default(), Vec3::zeros(), 0.02, 1.0);
    let slave0 = Vec3::new(0.02, -0.02, 0.01);
    let mut plant = Plant::new(slave0, Vec3::new(-0.03, 0.01, 0.0));
    let (out, ev) = step(&mut sup, &mut plant);
    assert_eq!(out.mode, Mode::TeleopAligning);
    assert!(ev.iter().any(|e| matches!(
        e,
        Event::ModeChanged {
            from: Mode::Disabled,
            to: Mode::TeleopAligning,
            cause: Cause::Startup
        }
    )));
    let mut engaged_at = None;
    for k in 0..300 {
        let (out, ev) = step(&mut sup, &mut plant);
        assert!((setpoint(&out).unwrap().0 - slave0).norm() < 1e-9);
        if ev.iter().any(|e| {
            matches!(
                e,
                Event::ModeChanged {
                    to: Mode::TeleopEngaged,
                    cause: Cause::Aligned,
                    ..
                }
            )
        }) {
            engaged_at = Some(k);
            break;
        }
    }
    // align_time_s = 0.1 s of a still master.
    assert!(
        engaged_at.is_some_and(|k| (99..=102).contains(&k)),
        "{engaged_at:?}"
    );
}

#[test]
fn the_clutch_freezes_the_slave_and_reindexes_on_release() {
    let (mut sup, mut plant) = engaged();
    let p0 = plant.master.position_m;
    plant.move_master_to(p0 + Vec3::new(0.01, 0.0, 0.0));
    let (out, _) = step(&mut sup, &mut plant);
    let before = setpoint(&out).unwrap().0;
    plant.set_buttons(Buttons::SECONDARY);
    let (out, ev) = step(&mut sup, &mut plant);
    assert_eq!(out.mode, Mode::TeleopClutched);
    assert!(ev.iter().any(|e| matches!(
        e,
        Event::ModeChanged {
            to: Mode::TeleopClutched,
            cause: Cause::Button,
            ..
        }
    )));
    // Re-position the master 30 mm back while clutched.
    for k in 0..100 {
        plant.move_master_to(p0 + Vec3::new(0.01 - 0.0003 * f64::from(k), 0.0, 0.0));
        let (out, _) = step(&mut sup, &mut plant);
        assert!((setpoint(&out).unwrap().0 - before).norm() < 1e-12);
    }
    plant.set_buttons(0);
    plant.master.velocity_mps = Vec3::zeros();
    let (out, _) = step(&mut sup, &mut plant);
    assert_eq!(out.mode, Mode::TeleopEngaged);
    assert!(
        (setpoint(&out).unwrap().0 - before).norm() < 1e-12,
        "no jump at release"
    );
    let m = plant.master.position_m;
    plant.move_master_to(m + Vec3::new(0.0, 0.0, 0.0002));
    let (out, _) = step(&mut sup, &mut plant);
    // 0.2 mm on the master is 0.3 mm on the slave, from the frozen point.
    assert!((setpoint(&out).unwrap().0 - before - Vec3::new(0.0, 0.0, 0.0003)).norm() < 1e-9);
}

#[test]
fn the_primary_button_toggles_a_take_and_leaving_teleop_closes_it() {
    let (mut sup, mut plant) = engaged();
    plant.set_buttons(Buttons::PRIMARY);
    let (_, ev) = step(&mut sup, &mut plant);
    assert!(ev.iter().any(|e| *e == Event::TakeStarted));
    let (_, ev) = step(&mut sup, &mut plant);
    assert!(ev.is_empty(), "held is not pressed again");
    plant.set_buttons(0);
    step(&mut sup, &mut plant);
    assert!(sup.status().take_active);
    sup.submit(Command::Hold).unwrap();
    let (out, ev) = step(&mut sup, &mut plant);
    assert_eq!(out.mode, Mode::Hold);
    assert!(ev.iter().any(|e| *e == Event::TakeStopped));
    assert!(!sup.status().take_active);
}

#[test]
fn hold_is_left_only_by_an_engage() {
    let (mut sup, mut plant) = engaged();
    sup.submit(Command::Hold).unwrap();
    step(&mut sup, &mut plant);
    for cmd in [
        Command::Disengage,
        Command::Start { cycles: Some(1) },
        Command::Stop,
        Command::Replay,
        Command::Hold,
    ] {
        sup.submit(cmd).unwrap();
        let (out, _) = step(&mut sup, &mut plant);
        assert_eq!(out.mode, Mode::Hold, "{cmd:?}");
    }
    // Buttons do nothing in Hold.
    plant.set_buttons(Buttons::PRIMARY | Buttons::SECONDARY);
    for _ in 0..50 {
        assert_eq!(step(&mut sup, &mut plant).0.mode, Mode::Hold);
    }
    plant.set_buttons(0);
    sup.submit(Command::Engage).unwrap();
    let (out, ev) = step(&mut sup, &mut plant);
    assert_eq!(out.mode, Mode::TeleopAligning);
    assert!(ev.iter().any(|e| matches!(
        e,
        Event::ModeChanged {
            from: Mode::Hold,
            to: Mode::TeleopAligning,
            cause: Cause::Command
        }
    )));
    assert_eq!(sup.status().commands_rejected, 3);
}

#[test]
fn a_watchdog_trip_goes_to_hold_and_an_engage_is_refused_while_the_slave_is_silent() {
    let (mut sup, mut plant) = engaged();
    plant.slave_fresh = false;
    let mut tripped_at = None;
    for k in 0..100 {
        let (out, ev) = step(&mut sup, &mut plant);
        if ev
            .iter()
            .any(|e| *e == Event::Tripped(TripReason::Watchdog))
        {
            assert_eq!(out.mode, Mode::Hold);
            tripped_at = Some(k);
            break;
        }
    }
    // 20 ms deadline: the 21st silent tick trips.
    assert_eq!(tripped_at, Some(21));
    assert_eq!(
        sup.status().hold_cause,
        Some(Cause::Trip(TripReason::Watchdog))
    );
    // An engage while the slave is silent does not engage: it asks the loop to enable the
    // devices again (once) and waits for the slave to come back.
    sup.submit(Command::Engage).unwrap();
    assert_eq!(step(&mut sup, &mut plant).0.mode, Mode::Hold);
    assert!(sup.take_enable_request());
    assert!(!sup.take_enable_request());
    for _ in 0..50 {
        assert_eq!(step(&mut sup, &mut plant).0.mode, Mode::Hold);
    }
    plant.slave_fresh = true;
    let (out, ev) = step(&mut sup, &mut plant);
    assert_eq!(out.mode, Mode::TeleopAligning);
    assert!(ev.iter().any(|e| matches!(
        e,
        Event::ModeChanged {
            from: Mode::Hold,
            to: Mode::TeleopAligning,
            cause: Cause::Command
        }
    )));
}

#[test]
fn an_engage_waiting_for_a_silent_slave_is_refused_after_half_a_second() {
    let (mut sup, mut plant) = engaged();
    plant.slave_fresh = false;
    assert!(run_until(&mut sup, &mut plant, Mode::Hold, 100));
    let rejected = sup.status().commands_rejected;
    sup.submit(Command::Engage).unwrap();
    // ENGAGE_WAIT_S = 0.5 s of 1 ms ticks, then refused.
    for _ in 0..600 {
        assert_eq!(step(&mut sup, &mut plant).0.mode, Mode::Hold);
    }
    assert!(sup.take_enable_request());
    assert_eq!(sup.status().commands_rejected, rejected + 1);
    // The slave comes back: no late engage; Hold waits for a new one.
    plant.slave_fresh = true;
    for _ in 0..50 {
        assert_eq!(step(&mut sup, &mut plant).0.mode, Mode::Hold);
    }
    sup.submit(Command::Engage).unwrap();
    assert_eq!(step(&mut sup, &mut plant).0.mode, Mode::TeleopAligning);
}

#[test]
fn a_non_finite_master_trips_teleop_to_hold_in_the_same_tick() {
    let (mut sup, mut plant) = engaged();
    plant.master.position_m.x = f64::NAN;
    let (out, ev) = step(&mut sup, &mut plant);
    assert_eq!(out.mode, Mode::Hold);
    assert!(ev
        .iter()
        .any(|e| *e == Event::Tripped(TripReason::NonFinite)));
    assert!(out.slave.validate(&infos().1).is_ok());
}

#[test]
fn start_needs_teleop_and_a_skill_and_the_skill_ends_back_in_teleop() {
    let (m, s) = infos();
    let mut bare = Supervisor::new(Config::default().sections(), &m, &s).unwrap();
    let mut plant = Plant::new(Vec3::new(0.0, -0.03, 0.0), Vec3::zeros());
    assert!(run_until(&mut bare, &mut plant, Mode::TeleopEngaged, 500));
    bare.submit(Command::Start { cycles: Some(1) }).unwrap();
    assert_eq!(step(&mut bare, &mut plant).0.mode, Mode::TeleopEngaged);
    assert_eq!(bare.status().commands_rejected, 1);

    let (mut sup, mut plant) = engaged();
    sup.submit(Command::Start { cycles: Some(1) }).unwrap();
    let (out, _) = step(&mut sup, &mut plant);
    assert_eq!(out.mode, Mode::AutoStarting);
    assert_eq!(sup.active_controller(), ActiveController::Executor);
    let mut seen = vec![Mode::AutoStarting];
    let map = *sup.teleop().map();
    for _ in 0..5000 {
        plant.move_master_to(map.inverse_position(&plant.slave.position_m));
        let (out, _) = step(&mut sup, &mut plant);
        if seen.last() != Some(&out.mode) {
            seen.push(out.mode);
        }
        if out.mode == Mode::TeleopAligning {
            break;
        }
    }
    assert_eq!(
        seen,
        [
            Mode::AutoStarting,
            Mode::AutoRunning,
            Mode::AutoFinishing,
            Mode::TeleopAligning
        ]
    );
    assert!(sup.status().cycles_completed >= 1.0 - 1e-9);
}

#[test]
fn stop_finishes_at_the_rest_point_and_hold_on_finish_holds() {
    let mut cfg = Config::default();
    cfg.supervisor.on_finish = reprise_runtime::supervisor::OnFinish::Hold;
    let mut sup = supervisor_with_circle(&cfg, Vec3::new(0.0, -0.04, 0.0), 0.02, 1.0);
    let mut plant = Plant::new(Vec3::new(0.01, -0.03, 0.0), Vec3::zeros());
    assert!(run_until(&mut sup, &mut plant, Mode::TeleopEngaged, 500));
    sup.submit(Command::Start { cycles: None }).unwrap();
    let map = *sup.teleop().map();
    for _ in 0..400 {
        plant.move_master_to(map.inverse_position(&plant.slave.position_m));
        step(&mut sup, &mut plant);
    }
    assert_eq!(sup.mode(), Mode::AutoRunning);
    sup.submit(Command::Stop).unwrap();
    let (out, ev) = step(&mut sup, &mut plant);
    assert_eq!(out.mode, Mode::AutoFinishing);
    assert!(ev.iter().any(|e| matches!(
        e,
        Event::ModeChanged {
            to: Mode::AutoFinishing,
            cause: Cause::Command,
            ..
        }
    )));
    for _ in 0..5000 {
        plant.move_master_to(map.inverse_position(&plant.slave.position_m));
        if step(&mut sup, &mut plant).0.mode == Mode::Hold {
            break;
        }
    }
    assert_eq!(sup.mode(), Mode::Hold);
    assert_eq!(sup.status().hold_cause, Some(Cause::Finished));
}

#[test]
fn takeover_is_honoured_within_three_ticks_of_the_threshold() {
    let (mut sup, mut plant) = engaged();
    sup.submit(Command::Start { cycles: None }).unwrap();
    let map = *sup.teleop().map();
    for _ in 0..500 {
        plant.move_master_to(map.inverse_position(&plant.slave.position_m));
        step(&mut sup, &mut plant);
    }
    assert_eq!(sup.mode(), Mode::AutoRunning);
    // The operator grabs the stylus and pulls 20 mm away at once (beyond the 12 mm threshold).
    let mut latency = None;
    for k in 1..=20 {
        plant.move_master_to(
            map.inverse_position(&plant.slave.position_m) + Vec3::new(0.0, 0.02, 0.0),
        );
        let (out, ev) = step(&mut sup, &mut plant);
        if out.mode == Mode::TeleopEngaged {
            assert!(ev.iter().any(|e| matches!(
                e,
                Event::ModeChanged {
                    cause: Cause::Takeover,
                    ..
                }
            )));
            latency = Some(k);
            break;
        }
    }
    println!("takeover honoured on tick {latency:?} after the master crossed the threshold");
    assert_eq!(latency, Some(3), "takeover_ticks = 3");
    assert_eq!(sup.status().takeovers, 1);
}
