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
