//! The decoder is fuzzed: arbitrary bytes, and arbitrary payloads behind a valid header and tag
//! (what a holder of the key could send), never make it panic; and authenticated Hellos with a
//! cookie the server did not issue never open a session nor earn an answer larger than themselves.
//!
//! Default run: 256 cases per property (`PROPTEST_CASES=N` changes it). A million cases:
//! `PROPTEST_CASES=1000000 cargo test -p reprise-hal --release --test net_fuzz -- --ignored`
//! (a few minutes in release on one core; the third million are forged-cookie Hellos sent to one
//! server on loopback).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};
use reprise_hal::net::auth::{tag, TAG_LEN};
use reprise_hal::net::codec::{decode, open, MAX_DATAGRAM};
use reprise_hal::net::header::{Header, HEADER_LEN};
use reprise_hal::net::message::*;
use reprise_hal::net::Key;

fn key() -> Key {
    Key::from_bytes([0x5a; 32])
}

fn decode_every_kind(p: &[u8]) {
    let _ = decode::<Hello>(p);
    let _ = decode::<Welcome>(p);
    let _ = decode::<Reject>(p);
    let _ = decode::<StateMsg>(p);
    let _ = decode::<CommandMsg>(p);
    let _ = decode::<LifecycleRequest>(p);
    let _ = decode::<LifecycleReply>(p);
    let _ = decode::<Bye>(p);
    let _ = decode::<Heartbeat>(p);
    let _ = decode::<Challenge>(p);
}

/// Arbitrary bytes through `open`, and through every decoder.
fn raw(bytes: &[u8]) {
    if let Ok((_, p)) = open(&key(), bytes) {
        decode_every_kind(p);
    }
    decode_every_kind(bytes);
}

/// An arbitrary payload behind a valid header and tag: `open` accepts it, decoders must not panic.
fn authenticated(kind: u8, payload: &[u8]) {
    let n = payload.len().min(MAX_DATAGRAM - HEADER_LEN - TAG_LEN);
    let mut h = Header::new(MessageKind::State, 7, 1, 1);
    h.kind = kind;
    h.payload_len = n as u16;
    let mut buf = vec![0u8; HEADER_LEN + n + TAG_LEN];
    let mut hb = [0u8; HEADER_LEN];
    h.write(&mut hb);
    buf[..HEADER_LEN].copy_from_slice(&hb);
    buf[HEADER_LEN..HEADER_LEN + n].copy_from_slice(&payload[..n]);
    let t = tag(&key(), &buf[..HEADER_LEN + n]);
    buf[HEADER_LEN + n..].copy_from_slice(&t);
    let (h2, p) = open(&key(), &buf).unwrap();
    assert_eq!(h2.kind, kind);
    decode_every_kind(p);
}

use reprise_hal::net::{MessageKind, Roles};
use reprise_hal::TimeSource;

mod net_support;

/// A device server on loopback, on a virtual clock, that forged Hellos are sent to.
struct HelloProbe {
    vt: reprise_hal::VirtualTime,
    server: net_support::Server,
    /// Microseconds to wait between polls (0: none; Linux loopback delivers within `send_to`).
    wait_us: u64,
}

impl HelloProbe {
    fn new(wait_us: u64) -> Self {
        use reprise_hal::net::ServerConfig;
        let vt = reprise_hal::VirtualTime::new();
        vt.advance_to(5_000_000_000);
        let server = net_support::Server::bind(
            ServerConfig::new(net_support::test_key()),
            None,
            Some(net_support::FakeSlave::new(vt.shared())),
        )
        .unwrap();
        Self {
            vt,
            server,
            wait_us,
        }
    }

    /// An authenticated Hello with an arbitrary nonce, roles, name and cookie (what a key holder,
    /// or a replay, could send from another address) and arbitrary trailing bytes, from a fresh
    /// socket: it never opens a session, and nothing sent back is larger than what was received.
    fn forged_hello(&mut self, nonce: u64, roles: u8, name: &str, cookie: [u8; 24], extra: &[u8]) {
        use reprise_hal::net::codec::seal;
        let sock = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        sock.set_nonblocking(true).unwrap();
        let roles = match roles % 3 {
            0 => Roles::Master,
            1 => Roles::Slave,
            _ => Roles::Both,
        };
        let hello = Hello {
            nonce,
            roles,
            watchdog_ns: 20_000_000,
            client_name: name.to_string(),
            cookie,
        };
        let mut buf = [0u8; MAX_DATAGRAM];
        let mut h = Header::new(MessageKind::Hello, 0, 1, 1);
        let n = seal(&net_support::test_key(), &mut h, &hello, &mut buf).unwrap();
        let mut sent = Vec::new();
        sent.push(buf[..n].to_vec());
        // The same Hello with trailing bytes after the payload (malformed once re-sealed).
        if !extra.is_empty() && n + extra.len() <= MAX_DATAGRAM {
            let mut raw = buf[..n - TAG_LEN].to_vec();
            raw.extend_from_slice(extra);
            let len = (raw.len() - HEADER_LEN) as u16;
            raw[6..8].copy_from_slice(&len.to_le_bytes());
            let t = tag(&net_support::test_key(), &raw);
            raw.extend_from_slice(&t);
            sent.push(raw);
        }
        for d in &sent {
            sock.send_to(d, self.server.local_addr()).unwrap();
        }
        let smallest = sent.iter().map(Vec::len).min().unwrap_or(0);
        for _ in 0..5 {
            if self.wait_us > 0 {
                std::thread::sleep(std::time::Duration::from_micros(self.wait_us));
            }
            self.vt.advance_by(1_000_000);
            self.server.poll_once(self.vt.now_ns());
        }
        assert_eq!(self.server.stats().sessions_opened, 0);
        let mut rx = [0u8; 2048];
        while let Ok((len, _)) = sock.recv_from(&mut rx) {
            assert!(len <= smallest, "{len} B answered a {smallest} B Hello");
            assert_eq!(rx[5], MessageKind::Challenge as u8);
        }
    }
}

fn forged_hello_strategy() -> impl Strategy<Value = (u64, u8, String, [u8; 24], Vec<u8>)> {
    (
        any::<u64>(),
        any::<u8>(),
        "[ -~]{0,40}",
        any::<[u8; 24]>(),
        proptest::collection::vec(any::<u8>(), 0..8),
    )
}

proptest! {
    #[test]
    fn arbitrary_bytes_never_panic_the_decoder(bytes in proptest::collection::vec(any::<u8>(), 0..1300)) {
        raw(&bytes);
    }

    #[test]
    fn an_authenticated_hello_with_a_cookie_the_server_did_not_issue_opens_nothing(
        (nonce, roles, name, cookie, extra) in forged_hello_strategy(),
    ) {
        // A fresh server per case, waiting between polls: nothing carries over between cases.
        HelloProbe::new(200).forged_hello(nonce, roles, &name, cookie, &extra);
    }

    #[test]
    fn arbitrary_authenticated_payloads_never_panic_the_decoder(kind in any::<u8>(), payload in proptest::collection::vec(any::<u8>(), 0..1200)) {
        authenticated(kind, &payload);
    }
}

#[test]
#[ignore = "long: a million cases; run with --ignored (see the module docs)"]
fn a_million_fuzz_cases_never_panic_the_decoder() {
    let cases = std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1_000_000);
    let mut runner = TestRunner::new(Config {
        cases,
        ..Config::default()
    });
    runner
        .run(&proptest::collection::vec(any::<u8>(), 0..1300), |b| {
            raw(&b);
            Ok(())
        })
        .unwrap();
    let mut runner = TestRunner::new(Config {
        cases,
        ..Config::default()
    });
    runner
        .run(
            &(any::<u8>(), proptest::collection::vec(any::<u8>(), 0..600)),
            |(k, p)| {
                authenticated(k, &p);
                Ok(())
            },
        )
        .unwrap();
    // One server for all the cases (a fresh one per case would dominate the run), a fresh client
    // socket per case so that no answer is taken for another case's.
    let probe = std::cell::RefCell::new(HelloProbe::new(0));
    let mut runner = TestRunner::new(Config {
        cases,
        ..Config::default()
    });
    runner
        .run(
            &forged_hello_strategy(),
            |(nonce, roles, name, cookie, extra)| {
                probe
                    .borrow_mut()
                    .forged_hello(nonce, roles, &name, cookie, &extra);
                Ok(())
            },
        )
        .unwrap();
    // Every forged Hello reached the server and was turned down (not silently lost on the way).
    let st = probe.borrow().server.stats();
    println!(
        "forged Hellos: {} bad cookies, {} challenges, {} too short to answer, {} rejected",
        st.bad_cookies,
        st.challenges_sent,
        st.hellos_too_short,
        st.link.rejected.total()
    );
    assert!(st.bad_cookies >= u64::from(cases), "{st:?}");
    println!("{cases} cases of each property passed");
}
