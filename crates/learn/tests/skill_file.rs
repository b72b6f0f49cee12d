//! Skill files: round trips, and every kind of damage is a clear error, never a panic.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use proptest::prelude::*;
use reprise_learn::skill_file::{decode, encode, FORMAT_VERSION, MAGIC};
use reprise_learn::{Format, Skill, SkillKind};
use std::path::Path;

fn skill() -> Skill {
    common::constant_forcing_skill(SkillKind::Rhythmic, 0.1, 2.0)
}

#[test]
fn binary_and_json_round_trip_through_atomic_save() {
    let dir = tempfile::tempdir().unwrap();
    for (f, name) in [(Format::Binary, "a.skill"), (Format::Json, "a.json")] {
        let p = dir.path().join(name);
        skill().save(&p, f).unwrap();
        assert_eq!(Skill::load(&p).unwrap(), skill());
    }
    // No temporary files left behind.
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 2);
}

#[test]
fn corrupt_truncated_future_and_foreign_files_are_clear_errors() {
    let p = Path::new("s.skill");
    let good = encode(&skill(), Format::Binary).unwrap();
    let mut flipped = good.clone();
    let mid = good.len() / 2;
    flipped[mid] ^= 0x40;
    assert!(decode(p, &flipped)
        .unwrap_err()
        .to_string()
        .contains("checksum mismatch"));
    let e = decode(p, &good[..good.len() - 10]).unwrap_err().to_string();
    assert!(e.contains("truncated"), "{e}");
    let mut future = good.clone();
    future[8..12].copy_from_slice(&(FORMAT_VERSION + 1).to_le_bytes());
    let e = decode(p, &future).unwrap_err().to_string();
    assert!(e.contains("newer than this software"), "{e}");
    assert!(decode(p, b"t,x,y\n1,2,3\n")
        .unwrap_err()
        .to_string()
        .contains("bad magic"));
    assert!(decode(p, b"").is_err());
    let json = String::from_utf8(encode(&skill(), Format::Json).unwrap()).unwrap();
    let e = decode(
        p,
        json.replace("\"format_version\": 1", "\"format_version\": 99")
            .as_bytes(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("newer"), "{e}");
    let e = decode(p, json.replace("reprise-skill", "other").as_bytes()).unwrap_err();
    assert!(e.to_string().contains("magic"));
    assert!(decode(p, &json.as_bytes()[..json.len() / 2]).is_err());
    assert!(Skill::load("/nonexistent/x.skill")
        .unwrap_err()
        .to_string()
        .contains("/nonexistent/x.skill"));
}

#[test]
fn a_payload_that_decodes_but_is_inconsistent_is_refused() {
    let mut s = skill();
    s.dmp.goal.push(1.0);
    let bytes = encode(&s, Format::Binary).unwrap();
    assert!(decode(Path::new("s"), &bytes)
        .unwrap_err()
        .to_string()
        .contains("inconsistent"));
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]
    #[test]
    fn arbitrary_bytes_never_panic_the_loader(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
        let _ = decode(Path::new("x"), &bytes);
    }

    #[test]
    fn arbitrary_payload_behind_a_valid_header_never_panics(payload in proptest::collection::vec(any::<u8>(), 0..400)) {
        let mut b = MAGIC.to_vec();
        b.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        b.extend_from_slice(&(payload.len() as u64).to_le_bytes());
        b.extend_from_slice(&payload);
        b.extend_from_slice(blake3::hash(&payload).as_bytes());
        let _ = decode(Path::new("x"), &b);
    }

    #[test]
    fn flipping_any_byte_of_a_good_file_is_detected(pos in 0usize..10_000, bit in 0u8..8) {
        let good = encode(&skill(), Format::Binary).unwrap();
        let mut b = good.clone();
        let i = pos % b.len();
        b[i] ^= 1 << bit;
        prop_assert!(decode(Path::new("x"), &b).is_err());
    }
}
