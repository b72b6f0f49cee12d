//! A device that keeps answering but whose samples stopped advancing (stamp and position frozen)
//! trips the supervisor to Hold within `safety.stale_ticks` ticks, on a local device and through
//! the network backend (a device server whose device froze); Hold is left only by an engage once
//! the samples advance again. Before, such a device was taken as fresh: teleoperation stayed
//! engaged and commands went on being sent.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod supervisor_common;

use reprise_hal::net::{ClientConfig, DeviceServer, Key, NetLink, NoDevice, Roles, ServerConfig};
use reprise_hal::{Device, Master, MonotonicTime, Slave, Vec3};
use reprise_runtime::fake::{FakeMaster, FakeSlave};
use reprise_runtime::supervisor::{Command, Supervisor};
use reprise_runtime::{Cause, Config, Events, Mode, RunLimit, TickHandler, TickInput, TripReason};
use supervisor_common::fake_cell_in_teleop;

#[test]
fn a_frozen_local_slave_trips_to_hold_as_stale_within_the_limit() {
    let (mut lp, sender) = fake_cell_in_teleop();
    let cfg = Config::default();
    lp.slave_mut().set_frozen(true);
    let limit = u64::from(cfg.safety.stale_ticks);
    lp.run(RunLimit::ticks(limit + 1));
    assert_eq!(lp.handler().mode(), Mode::Hold);
    assert_eq!(
        lp.handler().status().hold_cause,
        Some(Cause::Trip(TripReason::Stale))
    );
    // Refused while the samples stay frozen.
    sender.send(Command::Engage).unwrap();
    lp.run(RunLimit::ticks(50));
    assert_eq!(lp.handler().mode(), Mode::Hold);
    // Thawed, an engage brings teleoperation back.
    lp.slave_mut().set_frozen(false);
    lp.run(RunLimit::ticks(5));
    sender.send(Command::Engage).unwrap();
    lp.run(RunLimit::ticks(5));
    assert_ne!(lp.handler().mode(), Mode::Hold);
}

/// Through a device server on loopback whose slave froze: the server goes on streaming States,
/// authenticated and in sequence, but with the device's frozen stamp.
#[test]
fn a_slave_frozen_behind_a_device_server_trips_to_hold_as_stale() {
    let time = MonotonicTime::new();
    let key = Key::from_bytes(*b"reprise test key, not a secret!!");
    let mut fake = FakeSlave::new(time.shared());
    fake.set_position(Vec3::new(0.0, -0.03, 0.0));
    let mut scfg = ServerConfig::new(key.clone());
    scfg.watchdog_ns = 500_000_000;
    let server = DeviceServer::<NoDevice, _>::slave_only(scfg, fake)
        .unwrap()
        .spawn_with(time.shared(), {
            let mut ticks = 0u64;
            move |srv, _| {
                ticks += 1;
                // Frozen after 300 ms of serving.
                if ticks == 300 {
                    if let Some(s) = srv.slave_mut() {
                        s.set_frozen(true);
                    }
                }
            }
        })
        .unwrap();
    let mut ccfg = ClientConfig::new(server.local_addr(), key, Roles::Slave);
    ccfg.watchdog_ns = 500_000_000;
    let link = NetLink::connect(ccfg).unwrap();
    let mut slave = link.slave().unwrap();
    slave.start().unwrap();
    let mut master = FakeMaster::new(time.shared());
    master.start().unwrap();
    // On the wall clock of a loaded machine the States can pause for a few ms; 50 ticks keeps
    // this test about the frozen device, not about the machine's stalls.
    let mut cfg = Config::default();
    cfg.safety.stale_ticks = 50;
    let mut sup = Supervisor::new(cfg.sections(), master.info(), slave.info()).unwrap();
    let mut events = Events::default();
    let mut last_s = slave.read().unwrap();
    let (mut hold_at, mut stale, mut first_cause) = (None, false, None);
    // A hand-driven 1 kHz loop on the wall clock (the device server runs on its own thread).
    for tick in 0..800u64 {
        std::thread::sleep(std::time::Duration::from_millis(1));
        let (slave_fresh, s) = match slave.read() {
            Ok(s) => (true, s),
            Err(_) => (false, last_s),
        };
        last_s = s;
        let input = TickInput {
            tick,
            t_s: tick as f64 * 1e-3,
            dt_s: 1e-3,
            master: master.read().unwrap(),
            slave: s,
            master_fresh: true,
            slave_fresh,
        };
        events.clear();
        let out = sup.tick(&input, &mut events);
        let _ = slave.command(&out.slave);
        let _ = master.command(&out.master);
        if out.mode == Mode::Hold && hold_at.is_none() {
            hold_at = Some(tick);
            stale = sup.status().hold_cause == Some(Cause::Trip(TripReason::Stale));
            first_cause = sup.status().hold_cause;
        }
    }
    drop(server);
    let hold_at = hold_at.expect("the frozen remote slave was taken as fresh");
    assert!(stale, "held, but not for stale state: {:?}", sup.status());
    assert!(
        hold_at > 200,
        "held at tick {hold_at}, before the freeze: {:?}",
        first_cause
    );
}
