//! Hot swap of skill versions: a version offered while the skill runs takes over at the next
//! cycle boundary, seeded from the measured state and blended like any switch (no jump in the
//! commanded position, the velocity jump within the bound every switch keeps); offered while no
//! skill runs it is loaded at once; a new offer waits until the retired version is collected.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod supervisor_common;

use reprise_hal::Vec3;
use reprise_runtime::executor::Circle;
use reprise_runtime::supervisor::{Command, SkillOffer};
use reprise_runtime::{Config, Event, Events, Mode};
use supervisor_common::*;

/// The velocity-jump bound of every switch (`bumpless_transfer.rs`), m/s.
const MAX_VELOCITY_JUMP_MPS: f64 = 0.05;

fn swapped(ev: &Events) -> Option<u32> {
    ev.iter().find_map(|e| match e {
        Event::SkillSwapped { version, .. } => Some(*version),
        _ => None,
    })
}

fn circle_offer(version: u32, centre: Vec3) -> SkillOffer {
    SkillOffer {
        version,
        primitive: Box::new(Circle::horizontal(centre, 0.02, 1.0)),
        method: reprise_runtime::tick::SkillMethod::ReRegister,
    }
}

#[test]
fn a_version_offered_during_a_run_takes_over_at_the_next_cycle_boundary_without_a_jump() {
    let cfg = Config::default();
    let centre = Vec3::new(0.0, -0.03, 0.0);
    let mut sup = supervisor_with_circle(&cfg, centre, 0.02, 1.0);
    sup.set_skill_version(1);
    let slot = sup.skill_slot();
    let mut plant = Plant::new(Vec3::new(0.02, -0.03, 0.0), Vec3::zeros());
    assert!(run_until(&mut sup, &mut plant, Mode::TeleopEngaged, 400));
    sup.submit(Command::Start { cycles: Some(3) }).unwrap();
    let map = *sup.teleop().map();
    let mut prev: Option<(Vec3, Vec3)> = None;
    let mut offered = false;
    let mut swaps = Vec::new();
    let mut finished = false;
    for _ in 0..20_000 {
        plant.move_master_to(map.inverse_position(&plant.slave.position_m));
        let cycles = sup.status().cycles_completed;
        if !offered && sup.mode() == Mode::AutoRunning && cycles > 0.3 {
            // The plate moved: the new version circles 5 mm away.
            assert!(slot
                .offer(circle_offer(2, centre + Vec3::new(0.004, 0.0, 0.003)))
                .is_none());
            offered = true;
        }
        let (out, ev) = step(&mut sup, &mut plant);
        let sp = setpoint(&out);
        if let Some(v) = swapped(&ev) {
            let (p0, v0) = prev.unwrap();
            let (p1, v1) = sp.unwrap();
            let done = sup.executor().unwrap().cycles_completed();
            swaps.push((v, cycles, done, (p1 - p0).norm(), (v1 - v0).norm()));
        }
        prev = sp;
        if mode_changes(&ev).any(|(_, to)| to == Mode::TeleopAligning) {
            finished = true;
            break;
        }
    }
    assert!(finished, "the run ended");
    assert_eq!(swaps.len(), 1, "{swaps:?}");
    let (version, before, after, dx_m, dv_mps) = swaps[0];
    println!(
        "swap to version {version} after {before:.4} cycles: position jump {:.4} mm, velocity jump {dv_mps:.4} m/s",
        dx_m * 1e3
    );
    assert_eq!(version, 2);
    // At the first cycle boundary after the offer, within one tick of it.
    assert!(
        (1.0..1.0 + 2e-3).contains(&before),
        "swapped at {before} cycles"
    );
    assert!(
        (after - before).abs() < 2e-3,
        "cycles carried over: {after}"
    );
    assert!(dx_m < 1e-3, "position jump {dx_m} m");
    assert!(dv_mps < MAX_VELOCITY_JUMP_MPS, "velocity jump {dv_mps} m/s");
    assert_eq!(sup.status().skill_version, 2);
    assert_eq!(sup.status().skill_swaps, 1);
    assert!(sup.status().cycles_completed >= 3.0 - 1e-9);
    assert_eq!(sup.safety_stats().trips, 0);
    // The old version comes back out of the loop to be dropped there.
    assert_eq!(slot.take_retired().map(|r| r.version), Some(1));
}

#[test]
fn while_no_skill_runs_a_version_loads_at_once_and_the_next_waits_for_the_retired_one() {
    let cfg = Config::default();
    let centre = Vec3::new(0.0, -0.03, 0.0);
    let mut sup = supervisor_with_circle(&cfg, centre, 0.02, 1.0);
    let slot = sup.skill_slot();
    let mut plant = Plant::new(Vec3::new(0.02, -0.03, 0.0), Vec3::zeros());
    assert!(run_until(&mut sup, &mut plant, Mode::TeleopEngaged, 400));
    slot.offer(circle_offer(5, centre));
    let (_, ev) = step(&mut sup, &mut plant);
    assert_eq!(swapped(&ev), Some(5));
    assert_eq!(sup.mode(), Mode::TeleopEngaged, "teleoperation goes on");
    slot.offer(circle_offer(6, centre));
    for _ in 0..10 {
        let (_, ev) = step(&mut sup, &mut plant);
        assert_eq!(
            swapped(&ev),
            None,
            "version 5's predecessor is not collected yet"
        );
    }
    assert!(slot.pending());
    assert_eq!(slot.take_retired().map(|r| r.version), Some(0));
    let (_, ev) = step(&mut sup, &mut plant);
    assert_eq!(swapped(&ev), Some(6));
    assert_eq!(sup.status().skill_version, 6);
}
