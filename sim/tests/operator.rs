//! The simulated operator, coupled to the slave through the simplest position mapping, performs
//! the peg-in-hole takes its script asks for.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use reprise_hal::{
    Device, ImpedanceCommand, Master, MasterToSlave, Slave, SlaveCommand, Vec3, VirtualTime,
};
use reprise_sim::{
    score_trajectory, Action, CyclePath, OperatorConfig, ScoreConfig, SimMaster, SimMasterConfig,
    SimOperator, SimSlave, SimSlaveConfig, TakeSpec, WorldConfig,
};
use std::f64::consts::TAU;

/// One recorded take: from a primary-button press to the next.
#[derive(Debug, Clone, PartialEq)]
struct Take {
    t_s: Vec<f64>,
    p_m: Vec<Vec3>,
    end_progress_rad: f64,
}

impl Take {
    fn duration_s(&self) -> f64 {
        self.t_s.last().unwrap() - self.t_s[0]
    }
}

/// Operator → master → (slave setpoint = map(master position)) → slave, no force feedback.
/// Takes are cut at rising edges of the primary button, as the runtime's recorder does.
fn run(cfg: OperatorConfig, script: Vec<Action>, seed: u64, max_s: f64) -> Vec<Take> {
    run_with_map(cfg, script, seed, max_s, MasterToSlave::default())
}

fn run_with_map(
    cfg: OperatorConfig,
    script: Vec<Action>,
    seed: u64,
    max_s: f64,
    map: MasterToSlave,
) -> Vec<Take> {
    let vt = VirtualTime::new();
    let world = WorldConfig::default();
    let mut slave = SimSlave::new(SimSlaveConfig::default(), world, vt.shared()).unwrap();
    let op = SimOperator::new(cfg, world, slave.view(), script, seed);
    let truth = op.truth();
    let mut master = SimMaster::new(SimMasterConfig::default(), vt.shared())
        .unwrap()
        .with_driver(Box::new(op));
    master.start().unwrap();
    slave.start().unwrap();
    let info = slave.info().clone();
    let (mut takes, mut current): (Vec<Take>, Option<Take>) = (Vec::new(), None);
    let mut was_pressed = false;
    for tick in 0..(max_s * 1000.0) as u64 {
        vt.advance_by(1_000_000);
        let m = master.read().unwrap();
        let s = slave.read().unwrap();
        let sp = map
            .map_position(&m.position_m)
            .sup(&info.workspace_min_m)
            .inf(&info.workspace_max_m);
        let cmd = ImpedanceCommand::hold(sp, Vec3::repeat(800.0), Vec3::repeat(8.0));
        slave.command(&SlaveCommand::Impedance(cmd)).unwrap();
        let pressed = m.buttons.primary();
        if pressed && !was_pressed {
            match current.take() {
                Some(mut t) => {
                    t.end_progress_rad = truth.take_progress_rad();
                    takes.push(t);
                }
                None => {
                    current = Some(Take {
                        t_s: vec![],
                        p_m: vec![],
                        end_progress_rad: 0.0,
                    })
                }
            }
        }
        was_pressed = pressed;
        if let Some(t) = current.as_mut() {
            t.t_s.push(tick as f64 * 1e-3);
            t.p_m.push(s.position_m);
        }
        if truth.finished() {
            break;
        }
    }
    takes
}

fn take(start_hole: usize, cycles: u32) -> Action {
    Action::Take(TakeSpec {
        start_hole,
        cycles,
        ..TakeSpec::default()
    })
}

#[test]
fn full_takes_enter_all_four_holes_every_cycle_counter_clockwise_from_the_start_hole() {
    let script = vec![take(0, 1), Action::Idle(0.5), take(2, 1), take(3, 2)];
    let takes = run(OperatorConfig::default(), script, 11, 80.0);
    assert_eq!(takes.len(), 3);
    let world = WorldConfig::default();
    for (take, (start, cycles)) in takes.iter().zip([(0usize, 1usize), (2, 1), (3, 2)]) {
        let s = score_trajectory(&take.t_s, &take.p_m, &world, &ScoreConfig::default()).unwrap();
        let expected: Vec<usize> = (0..4 * cycles).map(|i| (start + i) % 4).collect();
        // The take ends above its start hole, without entering it again.
        assert_eq!(s.order, expected, "take from hole {start}: {s:?}");
        assert_eq!(s.holes_per_cycle, vec![4; cycles]);
        assert!(s.smallest_entry_margin_m.unwrap() > 0.0);
        assert!((take.end_progress_rad - TAU * cycles as f64).abs() < 1e-9);
    }
}

#[test]
fn an_aborted_take_stops_where_it_was_told() {
    let abort_at = 0.4;
    let script = vec![Action::Take(TakeSpec {
        start_hole: 1,
        cycles: 1,
        abort_at: Some(abort_at),
        speed: None,
    })];
    let cfg = OperatorConfig::default();
    let takes = run(cfg, script, 5, 30.0);
    assert_eq!(takes.len(), 1);
    let t = &takes[0];
    assert!((t.end_progress_rad - abort_at * TAU).abs() < 1e-9);
    let world = WorldConfig::default();
    let s = score_trajectory(&t.t_s, &t.p_m, &world, &ScoreConfig::default()).unwrap();
    // 0.4 of a cycle = 1.6 quarters: hole 1 done, hole 2 entered and left, hole 3 never reached.
    assert_eq!(s.order, vec![1, 2]);
    let path = CyclePath::new(world, cfg.cycle);
    let end = path.position_at(CyclePath::hole_phase_rad(1) + abort_at * TAU);
    let last = *t.p_m.last().unwrap();
    assert!(
        (last - end).norm() < 0.004,
        "stopped at {last:?}, told {end:?}"
    );
}

#[test]
fn takes_differ_with_the_seed_as_the_parameters_say_and_repeat_for_the_same_seed() {
    let script = vec![take(0, 1)];
    let a = run(OperatorConfig::default(), script.clone(), 1, 40.0);
    let a2 = run(OperatorConfig::default(), script.clone(), 1, 40.0);
    let b = run(OperatorConfig::default(), script.clone(), 2, 40.0);
    assert_eq!(a, a2, "same seed, same take");
    let deviation = |x: &Take, y: &Take| {
        // Compare the paths at equal fractions of the take.
        (0..200)
            .map(|i| {
                let at = |t: &Take| t.p_m[(i * (t.p_m.len() - 1)) / 199];
                (at(x) - at(y)).norm()
            })
            .fold(0.0, f64::max)
    };
    assert!((a[0].duration_s() - b[0].duration_s()).abs() > 0.05);
    assert!(deviation(&a[0], &b[0]) > 0.002);

    // Without wander and with the speed fixed, seeds differ only by tremor, camera noise and
    // alignment pauses: the paths agree to a millimetre or two.
    let calm = OperatorConfig {
        wander_m: 0.0,
        within_take_speed_sigma: 0.0,
        learning_gain: 0.0,
        ..OperatorConfig::default()
    };
    let fixed = |speed| {
        vec![Action::Take(TakeSpec {
            start_hole: 0,
            cycles: 1,
            abort_at: None,
            speed: Some(speed),
        })]
    };
    let c1 = run(calm, fixed(1.0), 1, 40.0);
    let c2 = run(calm, fixed(1.0), 2, 40.0);
    assert!(
        deviation(&c1[0], &c2[0]) < 0.0025,
        "{}",
        deviation(&c1[0], &c2[0])
    );
    // Twice the speed halves the moving time T = 8 s: the take is 4 s shorter, up to the
    // alignment pauses (at most 0.5 s in all here).
    let fast = run(calm, fixed(2.0), 1, 40.0);
    let saved = c1[0].duration_s() - fast[0].duration_s();
    assert!((saved - 4.0).abs() < 0.5, "saved {saved} s");
}

#[test]
fn the_operator_lets_go_grabs_pushes_and_presses_scripted_buttons() {
    let vt = VirtualTime::new();
    let world = WorldConfig::default();
    let slave = SimSlave::new(SimSlaveConfig::default(), world, vt.shared()).unwrap();
    let push = Vec3::new(0.0, 0.0, -1.5);
    let script = vec![
        Action::PressButton {
            mask: reprise_hal::Buttons::SECONDARY,
            duration_s: 0.2,
        },
        Action::Release,
        Action::Idle(0.5),
        Action::Grab {
            push_n: push,
            push_s: 0.3,
        },
        Action::Idle(1.0),
    ];
    let op = SimOperator::new(OperatorConfig::default(), world, slave.view(), script, 3);
    let truth = op.truth();
    let mut master = SimMaster::new(SimMasterConfig::default(), vt.shared())
        .unwrap()
        .with_driver(Box::new(op));
    master.start().unwrap();
    let step = |m: &mut SimMaster, ms: u64| {
        vt.advance_by(ms * 1_000_000);
        m.read().unwrap()
    };
    assert!(step(&mut master, 100).buttons.secondary());
    assert!(!step(&mut master, 150).buttons.secondary());
    assert!(!truth.gripping());
    // Hand off: a force moves the free stylus (45 g) and nothing holds it back.
    master
        .command(&reprise_hal::MasterCommand {
            force_n: Vec3::new(0.2, 0.0, 0.0),
        })
        .unwrap();
    let before = master.true_position_m();
    step(&mut master, 100);
    master.command(&reprise_hal::MasterCommand::zero()).unwrap();
    assert!(master.true_position_m().x - before.x > 0.002);
    // Grab and push: the stylus moves by about push / K_h against the hand's own stiffness.
    step(&mut master, 400);
    assert!(truth.gripping());
    let grabbed = master.true_position_m();
    step(&mut master, 250);
    let dz = master.true_position_m().z - grabbed.z;
    let k_h = SimMasterConfig::default().hand_stiffness_n_per_m;
    assert!(dz < 0.5 * push.z / k_h, "moved {dz} m");
    step(&mut master, 1500);
    assert!(truth.finished());
}

#[test]
fn the_operator_copes_with_a_clutch_offset_it_does_not_know_about() {
    // The coupling's offset is 25 mm off in x and 10 mm in y from the map the operator believes.
    let map = MasterToSlave {
        offset_m: MasterToSlave::default().offset_m + Vec3::new(0.025, 0.01, 0.0),
        ..MasterToSlave::default()
    };
    let takes = run_with_map(OperatorConfig::default(), vec![take(1, 1)], 21, 40.0, map);
    assert_eq!(takes.len(), 1);
    let s = score_trajectory(
        &takes[0].t_s,
        &takes[0].p_m,
        &WorldConfig::default(),
        &ScoreConfig::default(),
    )
    .unwrap();
    assert_eq!(s.order, vec![1, 2, 3, 0], "{:#?}", s.entries);
}
