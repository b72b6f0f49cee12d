//! Attacks on a live session, through a relay that captures the client's datagrams: replays,
//! truncations, bit flips, random bytes, a wrong key, and datagrams from another local port are
//! all dropped and counted by reason, and the server keeps serving the real peer.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod net_support;

use net_support::{
    nonblocking_socket, relay, test_key, track, FakeMaster, FakeSlave, Server, StopOnDrop,
};
use rand::{Rng, SeedableRng};
use reprise_hal::net::codec::{seal, MAX_DATAGRAM};
use reprise_hal::net::header::Header;
use reprise_hal::net::message::CommandMsg;
use reprise_hal::net::{
    ClientConfig, Key, MessageKind, NetError, NetLink, RejectReason, Roles, ServerConfig,
};
use reprise_hal::{Device, Error, ErrorKind, MonotonicTime, Slave, Vec3};

use std::sync::atomic::AtomicBool;
use std::sync::Mutex;
use std::time::Duration;

#[test]
fn replayed_truncated_random_forged_and_foreign_datagrams_are_dropped_and_the_peer_is_still_served()
{
    let time = MonotonicTime::new();
    let mut scfg = ServerConfig::new(test_key());
    // Generous watchdogs: this test runs on the wall clock of a loaded machine.
    scfg.watchdog_ns = 500_000_000;
    let server = Server::bind(
        scfg,
        Some(FakeMaster::new(time.shared())),
        Some(FakeSlave::new(time.shared())),
    )
    .unwrap()
    .spawn()
    .unwrap();
    let server_addr = server.local_addr();
    let (client_side, server_side) = (nonblocking_socket(), nonblocking_socket());
    let relay_addr = client_side.local_addr().unwrap();
    let capture = Mutex::new(Vec::new());
    let stop = AtomicBool::new(false);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(99);

    let injected = std::thread::scope(|s| {
        s.spawn(|| relay(&client_side, &server_side, server_addr, &capture, &stop));
        let _stop = StopOnDrop(&stop);
        let mut cfg = ClientConfig::new(relay_addr, test_key(), Roles::Slave);
        cfg.watchdog_ns = 500_000_000;
        let link = NetLink::connect(cfg).unwrap();
        let mut slave = link.slave().unwrap();
        slave.start().unwrap();
        let step = |slave: &mut reprise_hal::net::NetSlave, p: Vec3| {
            let _ = slave.read();
            slave.command(&track(p)).unwrap();
            std::thread::sleep(Duration::from_millis(1));
        };
        for i in 0..100 {
            step(&mut slave, Vec3::new(0.0001 * i as f64, 0.0, 0.0));
        }
        let captured: Vec<Vec<u8>> = capture.lock().unwrap().clone();
        assert!(captured.len() >= 100);
        let mut n = Injected::default();
        let foreign = nonblocking_socket();
        for (i, d) in captured.iter().enumerate() {
            // Replay from the peer's own address.
            let _ = server_side.send_to(d, server_addr);
            n.replayed += 1;
            if d.get(5) == Some(&(MessageKind::Hello as u8)) {
                n.replayed_hello += 1;
            }
            if i < 20 {
                let _ = server_side.send_to(&d[..10], server_addr);
                let _ = server_side.send_to(&d[..d.len() - 1], server_addr);
                let mut flipped = d.clone();
                let bit = rng.random_range(0..flipped.len() * 8);
                flipped[bit / 8] ^= 1 << (bit % 8);
                let _ = server_side.send_to(&flipped, server_addr);
                let _ = foreign.send_to(d, server_addr);
                n.truncated_short += 1;
                n.truncated_len += 1;
                n.flipped += 1;
                n.foreign += 1;
            }
            if i % 10 == 0 {
                step(&mut slave, Vec3::new(0.01, 0.0, 0.0));
            }
        }
        for _ in 0..50 {
            let len = rng.random_range(1..=MAX_DATAGRAM);
            let junk: Vec<u8> = (0..len).map(|_| rng.random()).collect();
            let _ = server_side.send_to(&junk, server_addr);
            let _ = foreign.send_to(&junk, server_addr);
            n.random += 1;
            n.random_long += u64::from(len >= 64);
            n.foreign += 1;
        }
        // Forged with the wrong key: current session, far-ahead sequence number. Accepted, it
        // would lock the real client out (its sequence numbers would all look stale).
        let wrong = Key::from_bytes([0x42; 32]);
        for k in 0..20u64 {
            let mut buf = [0u8; MAX_DATAGRAM];
            let mut h = Header::new(MessageKind::Command, link.session_id(), (1 << 40) + k, 1);
            let msg = CommandMsg {
                master: None,
                slave: Some(track(Vec3::new(-0.05, 0.0, 0.0))),
            };
            let len = seal(&wrong, &mut h, &msg, &mut buf).unwrap();
            let _ = server_side.send_to(&buf[..len], server_addr);
            n.wrong_key += 1;
        }
        // The real peer goes on.
        let fin = Vec3::new(0.0, 0.02, 0.0);
        for _ in 0..100 {
            step(&mut slave, fin);
        }
        std::thread::sleep(Duration::from_millis(20));
        let state = slave.read().unwrap();
        assert!(!link.is_lost());
        let st = link.stats();
        assert!(st.states > 150, "{}", st.link);
        let _ = state;
        n
    });

    let server = server.stop().unwrap();
    let st = server.stats();
    println!(
        "server after the attacks: {}\ninjected: {injected:?}",
        st.link
    );
    let r = &st.link.rejected;
    assert_eq!(st.watchdog_trips, 0);
    // A replayed Hello is answered with a Challenge (the first one, without a cookie, or one
    // whose cookie expired) or dropped as a replay (its nonce was admitted): it opens nothing.
    assert_eq!(st.sessions_opened, 1);
    assert_eq!(
        r.get(RejectReason::ReplayedHello) + st.challenges_sent - 1,
        injected.replayed_hello,
        "{st:?}"
    );
    assert!(
        st.link.duplicate + st.link.late + r.get(RejectReason::Stale)
            >= injected.replayed - injected.replayed_hello,
        "every in-session replay dropped"
    );
    assert!(r.get(RejectReason::TooShort) >= injected.truncated_short);
    assert!(r.get(RejectReason::BadLength) >= injected.truncated_len);
    assert!(
        r.get(RejectReason::BadTag) >= injected.wrong_key,
        "{}",
        st.link
    );
    // A flipped bit lands in the tag check, or earlier in the magic, reserved or length check.
    let flip_reasons = [
        RejectReason::BadTag,
        RejectReason::BadMagic,
        RejectReason::Reserved,
        RejectReason::BadLength,
    ];
    let flip_total: u64 = flip_reasons.iter().map(|x| r.get(*x)).sum();
    assert!(flip_total >= injected.flipped + injected.wrong_key + injected.truncated_len);
    assert!(r.get(RejectReason::BadMagic) + r.get(RejectReason::TooShort) >= injected.random);
    assert_eq!(r.get(RejectReason::ForeignPeer), injected.foreign);
    // The slave followed the real client's newest command, never a replayed or forged one, up
    // to the end (then the shutdown of the server put it in hold).
    let fake = server.slave().unwrap();
    assert_eq!(
        fake.previous_command,
        Some(track(Vec3::new(0.0, 0.02, 0.0)))
    );
    assert!(
        matches!(fake.last_command, Some(reprise_hal::SlaveCommand::Impedance(c)) if c.stiffness_n_per_m.x == 500.0)
    );
}

#[derive(Debug, Default)]
struct Injected {
    replayed: u64,
    replayed_hello: u64,
    truncated_short: u64,
    truncated_len: u64,
    flipped: u64,
    random: u64,
    random_long: u64,
    wrong_key: u64,
    foreign: u64,
}

#[test]
fn client_with_the_wrong_key_cannot_open_a_session() {
    let time = MonotonicTime::new();
    let server = Server::bind(
        ServerConfig::new(test_key()),
        None::<FakeMaster>,
        Some(FakeSlave::new(time.shared())),
    )
    .unwrap()
    .spawn()
    .unwrap();
    let mut cfg = ClientConfig::new(server.local_addr(), Key::from_bytes([1; 32]), Roles::Slave);
    cfg.connect_timeout_ns = 300_000_000;
    let e = NetLink::connect(cfg).unwrap_err();
    assert!(matches!(e, NetError::ConnectTimeout { .. }), "{e}");
    assert_eq!(e.kind(), ErrorKind::CommunicationLost);
    let server = server.stop().unwrap();
    let st = server.stats();
    assert!(
        st.link.rejected.get(RejectReason::BadTag) >= 2,
        "{}",
        st.link
    );
    assert_eq!(st.sessions_opened, 0);
}

#[test]
fn asking_for_a_device_the_server_does_not_have_is_refused() {
    let time = MonotonicTime::new();
    let server = Server::bind(
        ServerConfig::new(test_key()),
        None::<FakeMaster>,
        Some(FakeSlave::new(time.shared())),
    )
    .unwrap()
    .spawn()
    .unwrap();
    let e = NetLink::connect(ClientConfig::new(
        server.local_addr(),
        test_key(),
        Roles::Both,
    ))
    .unwrap_err();
    assert!(matches!(e, NetError::Rejected(_)), "{e}");
    assert_eq!(e.kind(), ErrorKind::Unavailable);
    drop(server);
}

/// The nonce memory does not survive a restart, but the cookie secret does not either: a Hello
/// captured from an earlier run and replayed to a freshly started server earns a Challenge and
/// opens nothing, and the real client connects at once.
#[test]
fn a_hello_replayed_to_a_restarted_server_does_not_lock_out_the_real_client() {
    let time = MonotonicTime::new();
    let slave_server = || {
        Server::bind(
            ServerConfig::new(test_key()),
            None::<FakeMaster>,
            Some(FakeSlave::new(time.shared())),
        )
        .unwrap()
        .spawn()
        .unwrap()
    };
    // First run: capture the client's Hello through the relay.
    let first = slave_server();
    let (client_side, server_side) = (nonblocking_socket(), nonblocking_socket());
    let relay_addr = client_side.local_addr().unwrap();
    let capture = Mutex::new(Vec::new());
    let stop = AtomicBool::new(false);
    std::thread::scope(|s| {
        s.spawn(|| {
            relay(
                &client_side,
                &server_side,
                first.local_addr(),
                &capture,
                &stop,
            )
        });
        let _stop = StopOnDrop(&stop);
        let link =
            NetLink::connect(ClientConfig::new(relay_addr, test_key(), Roles::Slave)).unwrap();
        let mut slave = link.slave().unwrap();
        let _ = slave.read();
    });
    let _ = first.stop().unwrap();
    let hello = capture
        .lock()
        .unwrap()
        .iter()
        .find(|d| d.get(5) == Some(&(MessageKind::Hello as u8)))
        .cloned()
        .expect("a Hello was captured");

    // Second run: the attacker replays the Hello first, then the real client connects.
    let second = slave_server();
    let attacker = nonblocking_socket();
    attacker.send_to(&hello, second.local_addr()).unwrap();
    let t0 = std::time::Instant::now();
    while second.stats().challenges_sent == 0 && t0.elapsed() < Duration::from_secs(2) {
        std::thread::sleep(Duration::from_millis(1));
    }
    assert_eq!(second.stats().challenges_sent, 1);
    assert_eq!(
        second.stats().sessions_opened,
        0,
        "the replayed Hello opened a session"
    );
    let mut cfg = ClientConfig::new(second.local_addr(), test_key(), Roles::Slave);
    cfg.connect_timeout_ns = 1_000_000_000;
    let link = NetLink::connect(cfg).expect("the real client is not locked out");
    let mut slave = link.slave().unwrap();
    slave.start().unwrap();
    for _ in 0..20 {
        let _ = slave.read();
        slave.command(&track(Vec3::new(0.0, 0.01, 0.0))).unwrap();
        std::thread::sleep(Duration::from_millis(1));
    }
    assert!(!link.is_lost());
    // Once established, the session is locked to the real client: the same replay is dropped.
    // (80 more ticks: the server's envelope ramps the setpoint at 1 m/s, 6 cm takes 60 ms.)
    attacker.send_to(&hello, second.local_addr()).unwrap();
    for _ in 0..80 {
        let _ = slave.read();
        slave.command(&track(Vec3::new(0.0, 0.01, 0.0))).unwrap();
        std::thread::sleep(Duration::from_millis(1));
    }
    assert!(!link.is_lost());
    let server = second.stop().unwrap();
    let st = server.stats();
    assert_eq!(st.sessions_opened, 1, "{st:?}");
    assert_eq!(
        st.link.rejected.get(RejectReason::ForeignPeer),
        1,
        "{}",
        st.link
    );
    assert_eq!(
        server.slave().unwrap().previous_command,
        Some(track(Vec3::new(0.0, 0.01, 0.0)))
    );
}

/// An authenticated but buggy client commands a 112 mm jump with K = 3 500 N/m and D = 0 (before:
/// applied as sent; on the simulated Premium the slave reached 4.6 m/s at its 8.5 N peak). The
/// server's envelope turns it into a ramp at its speed limit with damping, within the force
/// rating, whatever the client sends.
#[test]
fn an_authenticated_client_cannot_command_past_the_server_envelope() {
    use net_support::Rig;
    use reprise_hal::{ImpedanceCommand, SlaveCommand};
    let mut rig = Rig::new(|_| {}, |_| {});
    let info = rig.server.slave().unwrap().life.info.clone();
    let start = rig.server.slave().unwrap().position_m;
    let target = start + Vec3::new(0.112, 0.0, 0.0);
    let jump = SlaveCommand::Impedance(ImpedanceCommand::hold(
        target,
        Vec3::repeat(3500.0),
        Vec3::zeros(),
    ));
    let v_max = ServerConfig::new(test_key()).envelope.max_speed_mps;
    let mut prev = start;
    let mut applied = 0;
    for _ in 0..300 {
        rig.tick(Some(jump)).unwrap();
        let fake = rig.server.slave().unwrap();
        if let Some(SlaveCommand::Impedance(c)) = fake.last_command {
            let step = (c.position_m - prev).norm();
            assert!(step <= v_max * 1e-3 + 1e-9, "a step of {step} m in 1 ms");
            assert!(c.damping_ns_per_m.min() > 0.0, "undamped: {c:?}");
            assert!(c.force_at(&prev, &Vec3::zeros()).norm() <= info.peak_force_n + 1e-9);
            prev = c.position_m;
            applied += 1;
        }
    }
    assert!(applied > 100);
    assert!(
        (prev - target).norm() < 1e-9,
        "the ramp reaches the target: {prev:?}"
    );
    assert!(rig.server.stats().commands_limited > 100);
}
