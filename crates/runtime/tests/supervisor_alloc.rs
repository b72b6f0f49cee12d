//! The supervisor's tick does not allocate: not in teleoperation, not in autonomous execution,
//! not at switches, trips or commands. Counted with a global allocator that counts while armed,
//! on the ticking thread only.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod supervisor_common;

use reprise_hal::{Buttons, Vec3};
use reprise_runtime::supervisor::Command;
use reprise_runtime::{Config, Events, Mode, TickHandler};
use reprise_test_support::{allocations, arm, disarm, CountingAlloc};
use supervisor_common::*;

#[global_allocator]
static A: CountingAlloc = CountingAlloc;

#[test]
fn no_tick_allocates_through_a_whole_session() {
    let mut sup = supervisor_with_circle(&Config::default(), Vec3::new(0.0, -0.04, 0.0), 0.02, 1.0);
    let tx = sup.command_sender();
    let mut plant = Plant::new(Vec3::new(0.01, -0.03, 0.0), Vec3::zeros());
    let mut ev = Events::default();
    let mut ticks = 0u64;
    let mut tick = |sup: &mut reprise_runtime::supervisor::Supervisor,
                    plant: &mut Plant,
                    n: u32,
                    follow: bool| {
        for _ in 0..n {
            if follow {
                let p = sup.teleop().map().inverse_position(&plant.slave.position_m);
                plant.move_master_to(p);
            }
            ev.clear();
            let input = plant.input();
            arm();
            let out = sup.tick(&input, &mut ev);
            disarm();
            plant.apply(&out);
            ticks += 1;
        }
    };
    tick(&mut sup, &mut plant, 300, false);
    assert_eq!(sup.mode(), Mode::TeleopEngaged);
    plant.set_buttons(Buttons::PRIMARY | Buttons::SECONDARY);
    tick(&mut sup, &mut plant, 20, false);
    plant.set_buttons(0);
    tick(&mut sup, &mut plant, 20, false);
    tx.send(Command::Start { cycles: Some(1) }).unwrap();
    tick(&mut sup, &mut plant, 2500, true);
    tx.send(Command::Start { cycles: None }).unwrap();
    tick(&mut sup, &mut plant, 300, true);
    plant.master.position_m.y += 0.03; // takeover
    tick(&mut sup, &mut plant, 50, false);
    plant.slave_fresh = false; // watchdog trip
    tick(&mut sup, &mut plant, 50, false);
    plant.slave_fresh = true;
    tx.send(Command::Engage).unwrap();
    tick(&mut sup, &mut plant, 50, false);
    tx.send(Command::Disengage).unwrap();
    tick(&mut sup, &mut plant, 10, false);
    assert!(sup.status().takeovers >= 1 && sup.status().trips >= 1);
    assert_eq!(allocations(), 0, "allocations in {ticks} ticks");
}
