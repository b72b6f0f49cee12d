//! Bumpless transfer at every switch: engage (aligned), teleop → autonomous, operator takeover,
//! end of cycles. Over many randomized, seeded scenarios on a synthetic plant (a point-mass slave
//! under the commanded impedance, resting on a plate) the commanded slave position must not jump
//! (< 1 mm between consecutive ticks at a switch) and the commanded velocity jump must stay
//! bounded. The worst cases are printed (`cargo test -- --nocapture`).
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod supervisor_common;

use reprise_hal::Vec3;
use reprise_runtime::supervisor::Command;
use reprise_runtime::{Config, Mode};
use supervisor_common::*;

/// Largest commanded-velocity jump allowed at a switch, m/s. The blend makes the first blended
/// velocity equal the last one that went out, so what remains is one tick of the incoming
/// controller's acceleration plus the blend's own: well under the 0.6 m/s speed limit.
const MAX_VELOCITY_JUMP_MPS: f64 = 0.05;

#[derive(Default)]
struct Worst {
    switches: usize,
    dx_m: f64,
    dv_mps: f64,
    takeovers: usize,
    finishes: usize,
    takeover_latency_ticks: u64,
}

fn scenario(seed: u64, worst: &mut Worst) {
    let mut rng = Rng(seed);
    let cfg = Config::default();
    let slave0 = Vec3::new(
        rng.uniform(-0.04, 0.04),
        rng.uniform(-0.045, -0.01),
        rng.uniform(-0.04, 0.04),
    );
    let master0 = Vec3::new(
        rng.uniform(-0.03, 0.03),
        rng.uniform(-0.02, 0.02),
        rng.uniform(-0.02, 0.02),
    );
    let centre = Vec3::new(rng.uniform(-0.02, 0.02), -0.04, rng.uniform(-0.02, 0.02));
    let mut sup = supervisor_with_circle(
        &cfg,
        centre,
        rng.uniform(0.015, 0.03),
        rng.uniform(0.8, 1.6),
    );
    let mut plant = Plant::new(slave0, master0);
    let mut prev: Option<(Vec3, Vec3)> = None;
    let mut check =
        |out: &reprise_runtime::TickOutput, ev: &reprise_runtime::Events, worst: &mut Worst| {
            let sp = setpoint(out);
            let switched = mode_changes(ev).count() > 0;
            if let (true, Some((p0, v0)), Some((p1, v1))) = (switched, prev, sp) {
                worst.switches += 1;
                worst.dx_m = worst.dx_m.max((p1 - p0).norm());
                worst.dv_mps = worst.dv_mps.max((v1 - v0).norm());
            }
            prev = sp;
        };

    // Align and engage (startup → aligning → engaged).
    for _ in 0..400 {
        plant.master.velocity_mps = Vec3::zeros();
        let (out, ev) = step(&mut sup, &mut plant);
        check(&out, &ev, worst);
        if out.mode == Mode::TeleopEngaged {
            break;
        }
    }
    assert_eq!(sup.mode(), Mode::TeleopEngaged, "seed {seed}");

    // Teleoperate: a smooth random path, pressing down onto the plate sometimes (tracking error).
    let ticks = 300 + rng.below(700);
    let amp = Vec3::new(
        rng.uniform(0.0, 0.02),
        rng.uniform(0.0, 0.006),
        rng.uniform(0.0, 0.02),
    );
    let freq = rng.uniform(0.5, 1.5);
    let base = plant.master.position_m;
    let press = rng.uniform(0.0, 0.006);
    for k in 0..ticks {
        let t = k as f64 * 1e-3;
        let w = std::f64::consts::TAU * freq * t;
        let p = base
            + Vec3::new(
                amp.x * w.sin(),
                amp.y * (w.cos() - 1.0) - press * (t / 0.3).min(1.0),
                amp.z * (2.0 * w).sin(),
            );
        plant.move_master_to(p);
        let (out, ev) = step(&mut sup, &mut plant);
        check(&out, &ev, worst);
    }

    // Hand over to the skill; the master follows the slave (guidance) as a hand would.
    let cycles = 1 + rng.below(2) as u32;
    sup.submit(Command::Start {
        cycles: Some(cycles),
    })
    .unwrap();
    let take_over_at = if rng.below(2) == 0 {
        Some(200 + rng.below(1500))
    } else {
        None
    };
    let map = *sup.teleop().map();
    let mut pushing = Vec3::zeros();
    let dir = Vec3::new(
        rng.uniform(-1.0, 1.0),
        rng.uniform(-1.0, 1.0),
        rng.uniform(-1.0, 1.0),
    )
    .normalize();
    let mut crossed_at: Option<u64> = None;
    for k in 0..20_000u64 {
        // The hand lags the guidance target by one tick.
        let target = map.inverse_position(&plant.slave.position_m);
        if take_over_at.is_some_and(|t0| k >= t0) {
            pushing += dir * (0.15 * 1e-3); // the operator moves away at 0.15 m/s
        }
        plant.move_master_to(target + pushing);
        let in_auto = matches!(
            sup.mode(),
            Mode::AutoStarting | Mode::AutoRunning | Mode::AutoFinishing
        );
        if in_auto
            && crossed_at.is_none()
            && (plant.master.position_m - map.inverse_position(&plant.slave.position_m)).norm()
                > cfg.supervisor.takeover_distance_m
        {
            crossed_at = Some(plant.tick);
        }
        let (out, ev) = step(&mut sup, &mut plant);
        check(&out, &ev, worst);
        let changes: Vec<_> = mode_changes(&ev).collect();
        if changes.iter().any(|&(from, to)| {
            to == Mode::TeleopEngaged
                && from != Mode::TeleopClutched
                && from != Mode::TeleopAligning
        }) {
            worst.takeovers += 1;
            let crossed = crossed_at.expect("a takeover only after the threshold was crossed");
            worst.takeover_latency_ticks =
                worst.takeover_latency_ticks.max(plant.tick - 1 - crossed);
            break;
        }
        if changes.iter().any(|&(_, to)| to == Mode::TeleopAligning) {
            worst.finishes += 1;
            break;
        }
    }
    assert!(
        matches!(sup.mode(), Mode::TeleopEngaged | Mode::TeleopAligning),
        "seed {seed}: {:?} {:?} {:?}",
        sup.mode(),
        sup.status(),
        sup.safety_stats()
    );
    // A few more ticks after the switch, still continuous.
    for _ in 0..300 {
        let (out, ev) = step(&mut sup, &mut plant);
        check(&out, &ev, worst);
    }
    assert_eq!(
        sup.safety_stats().trips,
        0,
        "seed {seed}: {:?}",
        sup.safety_stats()
    );
    // Continuity comes from the seeding and the blend, not from the safety layer's rate limit.
    assert_eq!(
        sup.safety_stats().speed_clamps,
        0,
        "seed {seed}: {:?}",
        sup.safety_stats()
    );
}

#[test]
fn every_switch_is_bumpless_over_randomized_scenarios() {
    let mut worst = Worst::default();
    for seed in 0..40 {
        scenario(0x5EED_0000 + seed, &mut worst);
    }
    println!(
        "bumpless: {} switches ({} takeovers, {} ends of cycles); worst position jump {:.4} mm, worst velocity jump {:.4} m/s; worst takeover latency {} ticks after the threshold",
        worst.switches,
        worst.takeovers,
        worst.finishes,
        worst.dx_m * 1e3,
        worst.dv_mps,
        worst.takeover_latency_ticks
    );
    assert!(
        worst.takeovers > 5 && worst.finishes > 5,
        "both kinds of hand-back exercised"
    );
    assert!(worst.dx_m < 1e-3, "position jump {} m", worst.dx_m);
    assert!(
        worst.dv_mps < MAX_VELOCITY_JUMP_MPS,
        "velocity jump {} m/s",
        worst.dv_mps
    );
    assert!(worst.takeover_latency_ticks <= 3);
}
