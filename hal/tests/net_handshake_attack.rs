//! Attacks on the handshake with captured Hellos, from an ordinary socket with no key: a replayed
//! or spoofed Hello opens no session, displaces no established session, locks no new client out,
//! and is never answered with more bytes than it carried.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod net_support;

use net_support::{
    nonblocking_socket, relay, test_key, track, FakeMaster, FakeSlave, Server, StopOnDrop,
};
use reprise_hal::net::{ClientConfig, MessageKind, NetLink, Roles, ServerConfig};
use reprise_hal::{Device, MonotonicTime, Slave, Vec3};
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};

fn slave_server(time: &MonotonicTime) -> reprise_hal::net::ServerHandle<FakeMaster, FakeSlave> {
    let mut cfg = ServerConfig::new(test_key());
    cfg.watchdog_ns = 500_000_000;
    Server::bind(cfg, None, Some(FakeSlave::new(time.shared())))
        .unwrap()
        .spawn()
        .unwrap()
}

fn is_hello(d: &[u8]) -> bool {
    d.get(5) == Some(&(MessageKind::Hello as u8))
}

/// Everything waiting on `s`: (datagrams, bytes, kinds seen).
fn drain(s: &UdpSocket) -> (u64, u64, Vec<u8>) {
    let mut buf = [0u8; 2048];
    let (mut n, mut bytes, mut kinds) = (0, 0, Vec::new());
    while let Ok((len, _)) = s.recv_from(&mut buf) {
        n += 1;
        bytes += len as u64;
        if let Some(k) = buf.get(5) {
            if !kinds.contains(k) {
                kinds.push(*k);
            }
        }
    }
    (n, bytes, kinds)
}

/// `connects` handshakes through a relay; every datagram the clients sent is returned.
fn capture_handshakes(server: SocketAddr, connects: usize) -> Vec<Vec<u8>> {
    let (client_side, server_side) = (nonblocking_socket(), nonblocking_socket());
    let relay_addr = client_side.local_addr().unwrap();
    let capture = Mutex::new(Vec::new());
    let stop = AtomicBool::new(false);
    std::thread::scope(|s| {
        s.spawn(|| relay(&client_side, &server_side, server, &capture, &stop));
        let _stop = StopOnDrop(&stop);
        for _ in 0..connects {
            let link =
                NetLink::connect(ClientConfig::new(relay_addr, test_key(), Roles::Slave)).unwrap();
            drop(link);
        }
    });
    capture.into_inner().unwrap()
}

/// Cycling ~70 captured Hellos at ~1 700/s from another socket: before the cookie round trip
/// every one with a nonce that had left the 64-entry memory opened a session for the attacker's
/// address (which then received States) and replaced the pending session of any real client, so
/// new clients could not connect.
#[test]
fn cycling_captured_hellos_opens_nothing_and_locks_no_client_out() {
    let time = MonotonicTime::new();
    let server = slave_server(&time);
    let addr = server.local_addr();
    let hellos: Vec<Vec<u8>> = capture_handshakes(addr, 70)
        .into_iter()
        .filter(|d| is_hello(d))
        .collect();
    assert!(hellos.len() >= 70, "{} Hellos captured", hellos.len());

    let attacker = nonblocking_socket();
    let stop = AtomicBool::new(false);
    let (sent_bytes, connected) = std::thread::scope(|s| {
        let flood = s.spawn(|| {
            let mut sent = 0u64;
            let mut i = 0usize;
            while !stop.load(Ordering::Acquire) {
                let d = &hellos[i % hellos.len()];
                if attacker.send_to(d, addr).is_ok() {
                    sent += d.len() as u64;
                }
                i += 1;
                std::thread::sleep(Duration::from_micros(580));
            }
            sent
        });
        let _stop = StopOnDrop(&stop);
        let mut connected = 0;
        for _ in 0..5 {
            let mut cfg = ClientConfig::new(addr, test_key(), Roles::Slave);
            cfg.connect_timeout_ns = 1_000_000_000;
            if let Ok(link) = NetLink::connect(cfg) {
                // The State stream goes on while the flood does.
                let mut slave = link.slave().unwrap();
                let before = link.stats().states;
                for _ in 0..20 {
                    let _ = slave.read();
                    std::thread::sleep(Duration::from_millis(1));
                }
                if !link.is_lost() && link.stats().states > before + 10 {
                    connected += 1;
                }
            }
        }
        stop.store(true, Ordering::Release);
        (flood.join().unwrap(), connected)
    });
    std::thread::sleep(Duration::from_millis(20));
    let (n, got_bytes, kinds) = drain(&attacker);
    let st = server.stop().unwrap().stats();
    println!(
        "attacker sent {sent_bytes} B, got {n} datagrams ({got_bytes} B, kinds {kinds:?}); {st:?}"
    );
    assert_eq!(connected, 5, "new clients locked out");
    assert_eq!(
        st.sessions_opened,
        70 + 5,
        "only the real clients opened sessions"
    );
    assert!(
        !kinds.contains(&(MessageKind::Welcome as u8))
            && !kinds.contains(&(MessageKind::State as u8)),
        "the attacker was let into a session: kinds {kinds:?}"
    );
    assert!(
        got_bytes <= sent_bytes,
        "amplified: {got_bytes} B for {sent_bytes} B"
    );
}

/// Hellos captured from a client (its earlier sessions) and replayed from its own address — a
/// spoofed source — while it is in a session: before, a Hello whose nonce had left the memory
/// replaced the client's session and its State stream stopped.
#[test]
fn hellos_spoofed_from_the_peer_address_do_not_displace_its_session() {
    let time = MonotonicTime::new();
    let server = slave_server(&time);
    let addr = server.local_addr();
    let (client_side, server_side) = (nonblocking_socket(), nonblocking_socket());
    let relay_addr = client_side.local_addr().unwrap();
    let capture = Mutex::new(Vec::new());
    let stop = AtomicBool::new(false);
    std::thread::scope(|s| {
        s.spawn(|| relay(&client_side, &server_side, addr, &capture, &stop));
        let _stop = StopOnDrop(&stop);
        // Earlier sessions of the client, all through the relay's address.
        for _ in 0..70 {
            drop(
                NetLink::connect(ClientConfig::new(relay_addr, test_key(), Roles::Slave)).unwrap(),
            );
        }
        let mut cfg = ClientConfig::new(relay_addr, test_key(), Roles::Slave);
        cfg.watchdog_ns = 500_000_000;
        let link = NetLink::connect(cfg).unwrap();
        let session = link.session_id();
        let mut slave = link.slave().unwrap();
        slave.start().unwrap();
        let hellos: Vec<Vec<u8>> = capture
            .lock()
            .unwrap()
            .iter()
            .filter(|d| is_hello(d))
            .cloned()
            .collect();
        // The handle's counters lag by up to 16 ticks.
        std::thread::sleep(Duration::from_millis(40));
        let opened = server.stats().sessions_opened;
        assert_eq!(opened, 71);
        for d in &hellos {
            // From the relay's server-side socket: the peer's own address.
            let _ = server_side.send_to(d, addr);
        }
        let states_before = link.stats().states;
        for _ in 0..100 {
            let _ = slave.read();
            slave.command(&track(Vec3::new(0.0, 0.01, 0.0))).unwrap();
            std::thread::sleep(Duration::from_millis(1));
        }
        assert!(!link.is_lost());
        std::thread::sleep(Duration::from_millis(40));
        assert_eq!(
            server.stats().sessions_opened,
            opened,
            "a replayed Hello opened a session"
        );
        assert_eq!(link.session_id(), session);
        assert!(
            link.stats().states > states_before + 50,
            "the State stream stopped: {} -> {}",
            states_before,
            link.stats().states
        );
    });
}

/// A Hello sent to a freshly started server (whose memory of nonces is empty) from the address
/// of a victim: the reply is no larger than the Hello, no session opens and no States are streamed
/// (before: ~2 000 States, 150 KB, to the victim).
#[test]
fn a_replayed_hello_is_not_amplified_towards_a_spoofed_victim() {
    let time = MonotonicTime::new();
    let first = slave_server(&time);
    let captured = capture_handshakes(first.local_addr(), 1);
    drop(first);
    let second = slave_server(&time);
    let victim = nonblocking_socket();
    let mut sent = 0u64;
    for d in captured.iter().filter(|d| is_hello(d)) {
        victim.send_to(d, second.local_addr()).unwrap();
        sent += d.len() as u64;
    }
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_millis(200) {
        std::thread::sleep(Duration::from_millis(5));
    }
    let (n, got, kinds) = drain(&victim);
    let st = second.stop().unwrap().stats();
    assert_eq!(st.sessions_opened, 0, "{st:?}");
    assert!(
        got <= sent,
        "{n} datagrams, {got} B back for {sent} B; kinds {kinds:?}"
    );
}
