//! Watchdogs at both ends, stepped on a virtual clock: a cut of the link holds the slave within
//! the watchdog time plus one tick; the client reports the link lost; both latch until an
//! explicit re-engage (`enable`).
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod net_support;

use net_support::{track, Rig};
use reprise_hal::net::impair::Cut;
use reprise_hal::net::{Impairment, NetError, Target, DEFAULT_WATCHDOG_NS};
use reprise_hal::{
    Device, DeviceStatus, Error, ErrorKind, ImpedanceCommand, Slave, SlaveCommand, Vec3,
};

const TICK_NS: u64 = 1_000_000;

#[test]
fn cut_of_the_link_holds_the_slave_within_watchdog_plus_one_tick() {
    let cut_start_ns = 100 * TICK_NS;
    let mut rig = Rig::new(
        |_| {},
        |c| {
            c.impairment = Impairment {
                cut: Some(Cut {
                    start_ns: cut_start_ns,
                    duration_ns: 300 * TICK_NS,
                }),
                ..Impairment::none()
            };
        },
    );
    let t0 = rig.now();
    let target = Vec3::new(0.02, 0.0, 0.0);
    let mut held_at = None;
    for _ in 0..200 {
        let _ = rig.tick(Some(track(target)));
        if held_at.is_none() && rig.server.is_held(Target::Slave) {
            held_at = Some(rig.now());
        }
    }
    let held_at = held_at.expect("the server never held the slave");
    let stats = rig.server.stats();
    let silence = stats.last_trip_silence_ns.unwrap();
    println!(
        "link cut: slave held {:.1} ms after the last command received (limit: watchdog {} ms + one tick {} ms); trip at tick {} of the run",
        silence as f64 * 1e-6,
        DEFAULT_WATCHDOG_NS / TICK_NS,
        TICK_NS / TICK_NS,
        (held_at - t0) / TICK_NS
    );
    assert!(
        silence > DEFAULT_WATCHDOG_NS && silence <= DEFAULT_WATCHDOG_NS + TICK_NS,
        "{silence}"
    );
    assert_eq!(stats.watchdog_trips, 1);

    // The slave holds where it was measured, with the configured hold gains.
    let fake = rig.server.slave().unwrap();
    let SlaveCommand::Impedance(hold) = fake.last_command.unwrap() else {
        panic!("not an impedance hold")
    };
    assert_eq!(
        hold,
        ImpedanceCommand::hold(fake.position_m, Vec3::repeat(500.0), Vec3::repeat(10.0))
    );
    // The master's force was zeroed too (it was never commanded, so it is not watched: no trip).
    assert!(!rig.server.is_held(Target::Master));

    // The client sees the hold: the slave reports a fault and refuses commands.
    assert_eq!(
        rig.slave.status(),
        DeviceStatus::Fault(ErrorKind::CommunicationLost)
    );
    let e = rig.slave.command(&track(target)).unwrap_err();
    assert!(matches!(e, NetError::Held) && e.kind() == ErrorKind::CommunicationLost);

    // After the cut is over the hold stays (latched) ...
    for _ in 0..250 {
        let _ = rig.tick(Some(track(target)));
    }
    assert!(rig.server.is_held(Target::Slave));
    // ... until an explicit re-engage.
    rig.pumped(|_, s| s.enable()).unwrap();
    assert!(!rig.server.is_held(Target::Slave));
    assert_eq!(rig.slave.status(), DeviceStatus::Enabled);
    for _ in 0..5 {
        rig.tick(Some(track(target))).unwrap();
    }
    assert_eq!(
        rig.server.slave().unwrap().last_command,
        Some(track(target))
    );
}

#[test]
fn client_reports_the_link_lost_after_the_watchdog_time_and_stays_lost_until_reengaged() {
    let mut rig = Rig::new(|_| {}, |_| {});
    for _ in 0..10 {
        rig.tick(Some(track(Vec3::zeros()))).unwrap();
    }
    // The server goes silent: time moves, nobody polls it.
    let mut lost_after = None;
    for i in 1..=40u64 {
        rig.vt.advance_by(TICK_NS);
        match rig.slave.read() {
            Ok(_) => {}
            Err(e) => {
                assert_eq!(e.kind(), ErrorKind::CommunicationLost);
                lost_after = Some(i);
                break;
            }
        }
    }
    let lost_after = lost_after.expect("the client never noticed");
    // The state of the last poll is seen by the first silent read (1 ms later); the link is lost
    // at the first read more than the watchdog time after that.
    println!(
        "client reported the link lost {} ms after the last state it saw",
        lost_after - 1
    );
    assert_eq!(lost_after, 1 + DEFAULT_WATCHDOG_NS / TICK_NS + 1);
    assert!(rig.link.is_lost());
    // States flow again, but the loss is latched.
    for _ in 0..5 {
        let r = rig.tick(None);
        assert!(matches!(r, Err(NetError::LinkLost)));
    }
    assert_eq!(
        rig.slave.status(),
        DeviceStatus::Fault(ErrorKind::CommunicationLost)
    );
    assert!(rig.slave.command(&SlaveCommand::Idle).is_err());
    // Re-engage.
    rig.pumped(|_, s| s.enable()).unwrap();
    for _ in 0..3 {
        rig.tick(Some(track(Vec3::zeros()))).unwrap();
    }
    assert!(!rig.link.is_lost());
    assert_eq!(rig.link.stats().links_lost, 1);
}

#[test]
fn server_that_hears_nothing_for_the_session_timeout_ends_the_session_and_reconnect_recovers() {
    let mut rig = Rig::new(
        |s| s.session_timeout_ns = 50 * TICK_NS,
        |c| c.heartbeat_ns = u64::MAX,
    );
    for _ in 0..5 {
        rig.tick(Some(track(Vec3::zeros()))).unwrap();
    }
    // The client stops sending anything; the server keeps ticking.
    for _ in 0..60 {
        rig.vt.advance_by(TICK_NS);
        rig.server.poll_once(rig.now());
    }
    assert_eq!(rig.server.peer(), None);
    assert!(
        rig.server.is_held(Target::Slave),
        "commanded slave held when the session ended"
    );
    let e = rig.slave.read().unwrap_err();
    assert!(matches!(e, NetError::SessionEnded(_)), "{e:?}");
    let link = rig.link.clone();
    rig.pumped(|_, s| {
        link.reconnect()?;
        s.enable()
    })
    .unwrap();
    rig.tick(Some(track(Vec3::zeros()))).unwrap();
    rig.tick(Some(track(Vec3::zeros()))).unwrap();
    assert_eq!(rig.server.stats().sessions_opened, 2);
    assert!(!rig.server.is_held(Target::Slave));
}
