//! Property test over random sequences of operator actions, socket commands, link losses and
//! limit violations, checked at every tick:
//!
//! - one commander: the active controller is the one the mode names;
//! - every slave command passes `SlaveCommand::validate`, keeps its setpoint inside the safety box
//!   and asks at most the force limit at the measured state; every master force is within the
//!   master's peak;
//! - every trip ends in Hold (the tick that reports it already commands as Hold);
//! - Hold is never left without an engage command.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod supervisor_common;

use proptest::prelude::*;
use reprise_hal::{SlaveCommand, Vec3};
use reprise_runtime::supervisor::{ActiveController, Command, ENGAGE_WAIT_S};
use reprise_runtime::{Config, Event, Events, Mode, TickHandler};
use supervisor_common::*;

#[derive(Debug, Clone)]
enum Action {
    /// Move the master at this velocity, m/s.
    Move(f64, f64, f64),
    /// Hold these stylus buttons.
    Buttons(u8),
    /// Send a command.
    Send(Command),
    /// The slave link is silent.
    SlaveSilent,
    /// The master link is silent.
    MasterSilent,
    /// The master reports NaN.
    NanMaster,
    /// The slave reports NaN.
    NanSlave,
    /// The slave reports a position outside the workspace.
    SlaveOutside(f64),
    /// The slave reports a speed above the trip speed.
    SlaveFast,
    /// The slave reports a contact force spike.
    ContactSpike,
    /// The hand follows the guidance (does nothing special).
    Follow,
}

fn command() -> impl Strategy<Value = Command> {
    prop_oneof![
        Just(Command::Engage),
        Just(Command::Disengage),
        (proptest::option::of(1u32..3)).prop_map(|cycles| Command::Start { cycles }),
        Just(Command::Stop),
        Just(Command::Hold),
        Just(Command::Replay),
    ]
}

fn action() -> impl Strategy<Value = Action> {
    prop_oneof![
        4 => (-0.3f64..0.3, -0.3f64..0.3, -0.3f64..0.3).prop_map(|(x, y, z)| Action::Move(x, y, z)),
        2 => (0u8..4).prop_map(Action::Buttons),
        4 => command().prop_map(Action::Send),
        1 => Just(Action::SlaveSilent),
        1 => Just(Action::MasterSilent),
        1 => Just(Action::NanMaster),
        1 => Just(Action::NanSlave),
        1 => (0.03f64..0.5).prop_map(Action::SlaveOutside),
        1 => Just(Action::SlaveFast),
        1 => Just(Action::ContactSpike),
        3 => Just(Action::Follow),
    ]
}

fn expected_active(mode: Mode) -> ActiveController {
    match mode {
        Mode::Disabled => ActiveController::None,
        Mode::Hold => ActiveController::Hold,
        Mode::TeleopAligning | Mode::TeleopEngaged | Mode::TeleopClutched => {
            ActiveController::Teleop
        }
        Mode::AutoStarting | Mode::AutoRunning | Mode::AutoFinishing => ActiveController::Executor,
        Mode::Replay => ActiveController::Replay,
    }
}

fn run(actions: Vec<(Action, u32)>) -> Result<Vec<Mode>, TestCaseError> {
    let mut visited = Vec::new();
    let (master_info, slave_info) = infos();
    let mut sup =
        supervisor_with_circle(&Config::default(), Vec3::new(0.0, -0.04, 0.0), 0.025, 1.2);
    let mut plant = Plant::new(Vec3::new(0.0, -0.03, 0.0), Vec3::zeros());
    let (lo, hi) = sup.safety().safety_box_m();
    let f_max = sup.safety().max_force_n();
    let mut prev_mode = Mode::Disabled;
    // Global tick of the latest engage sent (an engage refused by a lasting trip condition
    // waits up to ENGAGE_WAIT_S for it to clear).
    let mut tick: u64 = 0;
    let mut last_engage: Option<u64> = None;
    let wait_ticks = (ENGAGE_WAIT_S / plant.dt_s).ceil() as u64 + 1;
    for (action, ticks) in actions {
        if let Action::Send(cmd) = action {
            let _ = sup.submit(cmd);
            if cmd == Command::Engage {
                last_engage = Some(tick);
            }
        }
        for _ in 0..ticks {
            tick += 1;
            let map = *sup.teleop().map();
            match action {
                Action::Move(x, y, z) => {
                    let p = plant.master.position_m + Vec3::new(x, y, z) * plant.dt_s;
                    let p = p
                        .sup(&master_info.workspace_min_m)
                        .inf(&master_info.workspace_max_m);
                    plant.move_master_to(p);
                }
                Action::Buttons(b) => plant.set_buttons(b),
                _ => {
                    let p = map.inverse_position(&plant.slave.position_m);
                    let p = p
                        .sup(&master_info.workspace_min_m)
                        .inf(&master_info.workspace_max_m);
                    plant.move_master_to(p);
                }
            }
            let mut input = plant.input();
            match action {
                Action::SlaveSilent => input.slave_fresh = false,
                Action::MasterSilent => input.master_fresh = false,
                Action::NanMaster => input.master.position_m.y = f64::NAN,
                Action::NanSlave => input.slave.velocity_mps.x = f64::NAN,
                Action::SlaveOutside(d) => input.slave.position_m.x = hi.x + d,
                Action::SlaveFast => input.slave.velocity_mps = Vec3::new(0.0, 3.0, 0.0),
                Action::ContactSpike => input.slave.contact_force_n = Vec3::new(0.0, 40.0, 0.0),
                _ => {}
            }
            let mut ev = Events::default();
            let out = sup.tick(&input, &mut ev);
            plant.apply(&out);

            // One commander, and it is the one the mode names.
            prop_assert_eq!(sup.active_controller(), expected_active(out.mode));
            prop_assert_eq!(out.mode, sup.mode());
            // Limits.
            prop_assert!(out.slave.validate(&slave_info).is_ok(), "{:?}", out.slave);
            prop_assert!(
                out.master.validate(&master_info).is_ok(),
                "{:?}",
                out.master
            );
            if let SlaveCommand::Impedance(c) = out.slave {
                let p = c.position_m;
                prop_assert!(
                    (0..3).all(|i| p[i] >= lo[i] && p[i] <= hi[i]),
                    "setpoint {:?} outside the box",
                    p
                );
                let (x, v) = (input.slave.position_m, input.slave.velocity_mps);
                if x.iter().chain(v.iter()).all(|a| a.is_finite()) {
                    let f = c.force_at(&x, &v).norm();
                    prop_assert!(f <= f_max * (1.0 + 1e-9), "force {} N above {} N", f, f_max);
                }
            }
            // Every trip ends in Hold.
            if ev.iter().any(|e| matches!(e, Event::Tripped(_))) {
                prop_assert_eq!(out.mode, Mode::Hold);
            }
            // Hold is left only by an engage (sent at most ENGAGE_WAIT_S before this tick).
            if prev_mode == Mode::Hold && out.mode != Mode::Hold {
                prop_assert!(
                    last_engage.is_some_and(|e| tick - e <= wait_ticks),
                    "left Hold for {:?} without an engage",
                    out.mode
                );
                last_engage = None;
            }
            prev_mode = out.mode;
            if !visited.contains(&out.mode) {
                visited.push(out.mode);
            }
        }
    }
    Ok(visited)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, max_shrink_iters: 2000, ..ProptestConfig::default() })]

    #[test]
    fn no_sequence_of_actions_breaks_the_supervisor_invariants(
        actions in proptest::collection::vec((action(), 1u32..250), 1..50)
    ) {
        run(actions)?;
    }
}

#[test]
fn a_long_fixed_sequence_visits_every_mode_with_the_invariants_intact() {
    let seq = vec![
        (Action::Follow, 300),
        (Action::Move(0.05, 0.0, 0.0), 200),
        (Action::Buttons(2), 50),
        (Action::Buttons(0), 50),
        (Action::Send(Command::Start { cycles: Some(1) }), 3000),
        (Action::Send(Command::Start { cycles: None }), 500),
        (Action::Move(0.3, 0.0, 0.0), 100),
        (Action::Send(Command::Start { cycles: None }), 500),
        (Action::SlaveSilent, 100),
        (Action::Send(Command::Engage), 300),
        (Action::ContactSpike, 5),
        (Action::Send(Command::Engage), 300),
        (Action::Send(Command::Disengage), 10),
    ];
    let visited = run(seq).unwrap();
    for m in [
        Mode::TeleopAligning,
        Mode::TeleopEngaged,
        Mode::TeleopClutched,
        Mode::AutoStarting,
        Mode::AutoRunning,
        Mode::AutoFinishing,
        Mode::Hold,
        Mode::Disabled,
    ] {
        assert!(visited.contains(&m), "{m:?} not visited: {visited:?}");
    }
}
