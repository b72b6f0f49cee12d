//! Teleoperation traffic through an impaired link (5 % loss, 2 ms ± 1 ms delay both ways,
//! reordering and duplication): commands keep arriving, nothing trips, and the statistics see
//! what the impairment did.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod net_support;

use net_support::{track, Rig};
use reprise_hal::net::{Impairment, Target};
use reprise_hal::{Master, Slave, Vec3};

#[test]
fn lossy_jittery_link_still_delivers_the_newest_commands_without_tripping() {
    let spec_c: Impairment = "loss=0.05,delay=2ms,jitter=1ms,duplicate=0.01,seed=1"
        .parse()
        .unwrap();
    let spec_s: Impairment = "loss=0.05,delay=2ms,jitter=1ms,dist=normal,reorder=0.02,seed=2"
        .parse()
        .unwrap();
    let mut rig = Rig::new(|s| s.impairment = spec_s, |c| c.impairment = spec_c);
    let n = 3000u64;
    let mut last_target = Vec3::zeros();
    for i in 0..n {
        // A slow circle, 1 s period, 2 cm radius.
        let a = i as f64 * 1e-3 * std::f64::consts::TAU;
        last_target = Vec3::new(0.02 * a.cos(), 0.02 * a.sin(), 0.0);
        rig.tick(Some(track(last_target))).unwrap();
        let _ = rig.master.read().unwrap();
    }
    let s = rig.server.stats();
    let c = rig.link.stats();
    println!("server: {}\nclient: {}", s.link, c.link);
    assert_eq!(s.watchdog_trips, 0);
    assert!(!rig.link.is_lost());
    // The newest command applied is at most a few ticks (delay 3 ms max + a loss or two) old.
    let applied = rig.server.slave().unwrap().last_command.unwrap();
    let reprise_hal::SlaveCommand::Impedance(a) = applied else {
        panic!()
    };
    assert!(
        (a.position_m - last_target).norm() < 0.02 * std::f64::consts::TAU * 10e-3,
        "{:?}",
        a.position_m
    );
    // Loss seen at each end: 5 % of what the peer sent, within a wide margin.
    let client_sent = s.link.received + s.link.lost;
    assert!(
        s.link.lost * 100 > client_sent * 2 && s.link.lost * 100 < client_sent * 9,
        "{}",
        s.link
    );
    assert!(
        c.link.lost > 0 && c.link.late > 0,
        "jitter reorders states: {}",
        c.link
    );
    assert!(s.link.duplicate > 0 || s.link.late > 0);
    assert!(!rig.server.is_held(Target::Slave));
    let _ = rig.slave.read();
}

/// The master's and the slave's Commands share the client's sequence numbers; with jitter one
/// device's Command often arrives after the other device's newer one. Newest wins per device,
/// so one device's Commands are not dropped for the other's: 72 % of device-ticks get a fresh
/// Command with this seed (before per-device ordering: 53 %). The rest is the 5 % loss, ticks
/// that got two Commands of one device (the newer applied) and ticks that got none (jitter
/// bunches arrivals), and the device's own reordered Commands (superseded, counted).
#[test]
fn with_jitter_each_device_keeps_its_own_commands() {
    let spec: Impairment = "loss=0.05,delay=2ms,jitter=1ms,seed=3".parse().unwrap();
    let mut rig = Rig::new(|_| {}, |c| c.impairment = spec);
    let applied0 = rig.server.stats().commands_applied;
    let n = 2000u64;
    for i in 0..n {
        rig.vt.advance_by(1_000_000);
        let _ = rig.master.read();
        let _ = rig.slave.read();
        let f = reprise_hal::MasterCommand {
            force_n: Vec3::new(0.001 * (i % 10) as f64, 0.0, 0.0),
        };
        rig.master.command(&f).unwrap();
        rig.slave
            .command(&track(Vec3::new(1e-5 * i as f64, 0.0, 0.0)))
            .unwrap();
        let now = rig.now();
        rig.server.poll_once(now);
    }
    let s = rig.server.stats();
    println!("server: {}\n{s:?}", s.link);
    let applied = (s.commands_applied - applied0) as f64 / (2 * n) as f64;
    // At most one Command per device per server tick is applied; 5 % are lost; a tick whose
    // Command was delayed past the next one's is superseded, not applied.
    assert!(
        applied > 0.65,
        "applied {:.1} % of device-ticks",
        applied * 100.0
    );
    assert!(s.commands_superseded > 0, "{s:?}");
    assert!(s.link.late > 100, "jitter reorders: {}", s.link);
    assert!(!rig.link.is_lost());
}
