//! Loopback round-trip measurements for `docs/performance.md` (ignored: they time things).
//! `cargo test -p reprise-hal --release --test net_rtt -- --ignored --nocapture --test-threads 1`
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod net_support;

use net_support::{test_key, track, FakeMaster, FakeSlave, Server};
use reprise_hal::net::codec::{decode, open, seal, MAX_DATAGRAM};
use reprise_hal::net::header::Header;
use reprise_hal::net::message::{CommandMsg, DeviceReport, StateMsg};
use reprise_hal::net::{ClientConfig, MessageKind, NetLink, Roles, ServerConfig};
use reprise_hal::{Device, DeviceStatus, MonotonicTime, Slave, SlaveState, TimeSource, Vec3};
use std::net::UdpSocket;
use std::time::{Duration, Instant};

fn summary(name: &str, mut v: Vec<u64>) {
    v.sort_unstable();
    let q = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
    println!(
        "{name}: n={} p50={:.1} us p99={:.1} us max={:.1} us",
        v.len(),
        q(0.5) as f64 / 1e3,
        q(0.99) as f64 / 1e3,
        *v.last().unwrap() as f64 / 1e3
    );
}

/// One Command out, one State back, both sealed and opened: the cost of the protocol stack plus
/// two loopback syscall round trips and a thread wake-up, nothing else.
#[test]
#[ignore = "measurement"]
fn loopback_round_trip_of_one_sealed_exchange() {
    let key = test_key();
    let server = UdpSocket::bind("127.0.0.1:0").unwrap();
    let client = UdpSocket::bind("127.0.0.1:0").unwrap();
    server
        .set_read_timeout(Some(Duration::from_secs(2)))
        .unwrap();
    client
        .set_read_timeout(Some(Duration::from_secs(2)))
        .unwrap();
    let (saddr, n) = (server.local_addr().unwrap(), 20_000);
    let k2 = key.clone();
    let echo = std::thread::spawn(move || {
        let (mut rx, mut tx) = ([0u8; MAX_DATAGRAM + 1], [0u8; MAX_DATAGRAM]);
        let report = DeviceReport {
            status: DeviceStatus::Enabled,
            state: Ok(SlaveState::default()),
            held: false,
            command_error: None,
        };
        let msg = StateMsg {
            master: None,
            slave: Some(report),
        };
        for seq in 1..=n {
            let Ok((len, from)) = server.recv_from(&mut rx) else {
                return;
            };
            let (h, p) = open(&k2, &rx[..len]).unwrap();
            let _c: CommandMsg = decode(p).unwrap();
            let mut out = Header::new(MessageKind::State, 1, seq, 0);
            out.echo_ns = h.sent_ns;
            let m = seal(&k2, &mut out, &msg, &mut tx).unwrap();
            server.send_to(&tx[..m], from).unwrap();
        }
    });
    let t = Instant::now();
    let (mut rx, mut tx) = ([0u8; MAX_DATAGRAM + 1], [0u8; MAX_DATAGRAM]);
    let cmd = CommandMsg {
        master: None,
        slave: Some(track(Vec3::zeros())),
    };
    let mut samples = Vec::with_capacity(n as usize);
    for seq in 1..=n {
        let sent = t.elapsed().as_nanos() as u64;
        let mut h = Header::new(MessageKind::Command, 1, seq, sent);
        let m = seal(&key, &mut h, &cmd, &mut tx).unwrap();
        client.send_to(&tx[..m], saddr).unwrap();
        let (len, _) = client.recv_from(&mut rx).unwrap();
        let (h, p) = open(&key, &rx[..len]).unwrap();
        let _s: StateMsg = decode(p).unwrap();
        assert_eq!(h.echo_ns, sent);
        samples.push(t.elapsed().as_nanos() as u64 - sent);
    }
    echo.join().unwrap();
    summary("sealed command/state exchange on loopback", samples);
}

/// The real thing at 1 kHz: `DeviceServer::spawn` and a `NetSlave` reading and commanding every
/// millisecond. The echo RTT includes the wait of a command in the server's socket until its
/// next tick (up to one period), which is what the loop actually sees.
#[test]
#[ignore = "measurement"]
fn round_trip_through_server_and_client_at_1khz() {
    let time = MonotonicTime::new();
    let h = Server::bind(
        ServerConfig::new(test_key()),
        None::<FakeMaster>,
        Some(FakeSlave::new(time.shared())),
    )
    .unwrap()
    .spawn()
    .unwrap();
    let mut cfg = ClientConfig::new(h.local_addr(), test_key(), Roles::Slave);
    cfg.watchdog_ns = 1_000_000_000;
    let link = NetLink::connect(cfg).unwrap();
    let mut slave = link.slave().unwrap();
    slave.start().unwrap();
    let mut samples = Vec::new();
    let mut last = None;
    let mut next = Instant::now();
    let clock = MonotonicTime::new();
    let start = clock.now_ns();
    while clock.now_ns() - start < 10_000_000_000 {
        let _ = slave.read();
        slave.command(&track(Vec3::zeros())).unwrap();
        let r = link.last_rtt_ns();
        if r != last {
            if let Some(r) = r {
                samples.push(r);
            }
            last = r;
        }
        next += Duration::from_millis(1);
        if let Some(d) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(d);
        }
    }
    let st = link.stats();
    println!("client: {}", st.link);
    summary(
        "1 kHz command→state echo RTT through DeviceServer + NetSlave",
        samples,
    );
    let server = h.stop().unwrap();
    println!("server: {}", server.stats().link);
}
