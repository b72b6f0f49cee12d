//! The decoder is fuzzed: arbitrary bytes, and arbitrary payloads behind a valid header and tag
//! (what a holder of the key could send), never make it panic.
//!
//! Default run: 256 cases per property (`PROPTEST_CASES=N` changes it). A million cases:
//! `PROPTEST_CASES=1000000 cargo test -p reprise-hal --release --test net_fuzz -- --ignored`
//! (about a minute in release on one core).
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

use reprise_hal::net::MessageKind;

proptest! {
    #[test]
    fn arbitrary_bytes_never_panic_the_decoder(bytes in proptest::collection::vec(any::<u8>(), 0..1300)) {
        raw(&bytes);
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
    println!("{cases} cases of each property passed");
}
