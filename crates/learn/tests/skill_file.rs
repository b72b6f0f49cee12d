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
        json.replace(
            &format!("\"format_version\": {FORMAT_VERSION}"),
            "\"format_version\": 99",
        )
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
        .contains("`dmp.goal` has 2 values"));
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

fn fixture(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

/// Positions of a trajectory CSV written by `Trajectory::to_csv` (full precision, so exact).
fn csv_rows(text: &str) -> Vec<Vec<f64>> {
    text.lines()
        .skip(1)
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect()
}

#[test]
fn format_version_1_files_still_load_and_roll_out_exactly_as_they_did() {
    use reprise_learn::RolloutLength;
    for (file, rollout, length, rate) in [
        (
            "v1-rhythmic.skill",
            "v1-rhythmic-rollout.csv",
            RolloutLength::Cycles(1.0),
            20.0,
        ),
        (
            "v1-rhythmic.json",
            "v1-rhythmic-rollout.csv",
            RolloutLength::Cycles(1.0),
            20.0,
        ),
        (
            "v1-discrete.skill",
            "v1-discrete-rollout.csv",
            RolloutLength::Cycles(1.5),
            50.0,
        ),
    ] {
        let skill = Skill::load(fixture(file)).unwrap();
        let traj = skill.rollout(None, length, rate).unwrap();
        let want = csv_rows(&std::fs::read_to_string(fixture(rollout)).unwrap());
        let got = csv_rows(&traj.to_csv());
        assert_eq!(got.len(), want.len(), "{file}");
        // Binary files hold the exact bits: the rollout is bit-identical. JSON numbers are
        // parsed to within an ulp or so (as version 1 parsed them).
        let tol = if file.ends_with(".json") { 1e-12 } else { 0.0 };
        let worst = got
            .iter()
            .flatten()
            .zip(want.iter().flatten())
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f64, f64::max);
        assert!(worst <= tol, "{file}: rollout differs by {worst}");
        // Re-saved, it is a version-2 file that loads to the same skill.
        let again = decode(Path::new(file), &encode(&skill, Format::Binary).unwrap()).unwrap();
        assert_eq!(again, skill);
    }
}

/// The JSON of a valid skill as a value, to damage one field at a time.
fn json_value() -> serde_json::Value {
    serde_json::from_slice(&encode(&skill(), Format::Json).unwrap()).unwrap()
}

fn decode_value(v: &serde_json::Value) -> Result<Skill, String> {
    decode(Path::new("x.json"), &serde_json::to_vec(v).unwrap()).map_err(|e| e.to_string())
}

/// One way of damaging a skill's JSON.
type Damage = Box<dyn Fn(&mut serde_json::Value)>;

#[test]
fn every_damaged_field_is_an_error_naming_it() {
    let cases: Vec<(&str, Damage, &str)> = vec![
        (
            "means shorter than K × dim",
            Box::new(|v| {
                v["skill"]["groups"][0]["means"]
                    .as_array_mut()
                    .unwrap()
                    .pop();
            }),
            "groups[0].means",
        ),
        (
            "a covariance that is not positive definite",
            Box::new(|v| v["skill"]["groups"][0]["covs"][0] = (-1.0).into()),
            "groups[0].gmm",
        ),
        (
            "omega = 0",
            Box::new(|v| v["skill"]["dmp"]["clock_rate"] = 0.0.into()),
            "dmp.canonical.omega",
        ),
        (
            "tau = 1e-300",
            Box::new(|v| v["skill"]["dmp"]["tau"] = 1e-300.into()),
            "dmp.tau",
        ),
        (
            "a goal of 1e308",
            Box::new(|v| v["skill"]["dmp"]["goal"][0] = 1e308.into()),
            "dmp.goal",
        ),
        (
            "a gain of 1e308",
            Box::new(|v| v["skill"]["dmp"]["alpha_x"] = 1e308.into()),
            "dmp.gains.alpha_x",
        ),
        (
            "a negative gain",
            Box::new(|v| v["skill"]["dmp"]["beta_x"] = (-2.0).into()),
            "dmp.gains.beta_x",
        ),
        (
            "an amplitude of 0",
            Box::new(|v| v["skill"]["dmp"]["amplitude"][0] = 0.0.into()),
            "dmp.amplitude",
        ),
        (
            "a period of 1e-300",
            Box::new(|v| v["skill"]["reference_period_s"] = 1e-300.into()),
            "reference_period_s",
        ),
        (
            "an unknown scaling",
            Box::new(|v| v["skill"]["dmp"]["scaling"] = "huge".into()),
            "dmp.scaling",
        ),
        (
            "a DOF out of range",
            Box::new(|v| v["skill"]["groups"][0]["dofs"][0] = 5.into()),
            "groups[0].dofs",
        ),
        (
            "a phase dimension out of range",
            Box::new(|v| v["skill"]["groups"][0]["phase_dim"] = 9.into()),
            "groups[0].phase_dim",
        ),
        (
            "a start phase outside the cycle",
            Box::new(|v| v["skill"]["reference_start_phase"] = 7.0.into()),
            "reference_start_phase",
        ),
        (
            "no groups",
            Box::new(|v| v["skill"]["groups"] = serde_json::json!([])),
            "model.groups",
        ),
    ];
    assert!(decode_value(&json_value()).is_ok());
    for (what, damage, field) in cases {
        let mut v = json_value();
        damage(&mut v);
        let e = decode_value(&v).expect_err(what);
        assert!(e.contains(field), "{what}: `{e}` does not name `{field}`");
    }
}

#[test]
fn a_huge_string_in_a_skill_file_is_not_echoed_whole() {
    let mut v = json_value();
    v["skill"]["kind"] = "k".repeat(1 << 20).into();
    let e = decode_value(&v).unwrap_err();
    assert!(e.contains("kind") && e.len() < 300, "{} bytes", e.len());
}

#[test]
fn a_file_that_is_not_regular_or_too_large_is_refused_before_reading() {
    let dir = tempfile::tempdir().unwrap();
    let e = Skill::load(dir.path()).unwrap_err().to_string();
    assert!(e.contains("not a regular file"), "{e}");
    let big = dir.path().join("big.skill");
    let f = std::fs::File::create(&big).unwrap();
    f.set_len(reprise_learn::skill_file::MAX_FILE_BYTES + 1)
        .unwrap();
    let e = Skill::load(&big).unwrap_err().to_string();
    assert!(e.contains("more than a skill file may have"), "{e}");
}

/// Damages `v` at a random leaf: a number replaced by an extreme, an array shortened or
/// lengthened, a string changed.
fn damage(v: &mut serde_json::Value, choice: &mut impl Iterator<Item = u64>) {
    use serde_json::Value;
    let mut pick = |n: usize| (choice.next().unwrap_or(0) % n.max(1) as u64) as usize;
    let mut cur = v;
    loop {
        let n = match cur {
            Value::Object(m) => m.len(),
            Value::Array(a) => a.len(),
            _ => 0,
        };
        let descend = n > 0 && pick(4) != 0;
        if !descend {
            break;
        }
        let i = pick(n);
        cur = match cur {
            Value::Object(m) => m.values_mut().nth(i).unwrap(),
            Value::Array(a) => &mut a[i],
            _ => unreachable!(),
        };
    }
    const EXTREMES: [f64; 9] = [0.0, -0.0, -1.0, 1e-300, 1e300, -1e300, f64::MAX, 0.5, 3.0];
    match cur {
        Value::Number(_) | Value::Bool(_) | Value::Null => {
            *cur = match pick(3) {
                0 => EXTREMES[pick(EXTREMES.len())].into(),
                1 => (pick(1000) as u64).into(),
                _ => Value::Null,
            }
        }
        Value::Array(a) => match pick(3) {
            0 => {
                a.pop();
            }
            1 => a.push(EXTREMES[pick(EXTREMES.len())].into()),
            _ => a.clear(),
        },
        Value::String(s) => *s = ["", "discrete", "similarity", "none", "x"][pick(5)].into(),
        Value::Object(m) => {
            let k = m.keys().next().cloned();
            if let Some(k) = k {
                m.remove(&k);
            }
        }
    }
}

/// What a loaded skill must satisfy: a stepper for it produces only finite samples.
fn check_loaded(s: &Skill) {
    let Ok(mut st) = reprise_learn::SkillStepper::new(s) else {
        return;
    };
    let x0 = s.reference_start.clone();
    st.reset(s.reference_start_phase, &x0, &vec![0.0; x0.len()])
        .unwrap();
    for _ in 0..200 {
        let out = st.step(1e-3, None);
        assert!(out
            .x
            .iter()
            .chain(out.xdot)
            .chain(out.xddot)
            .all(|v| v.is_finite()));
    }
}

fn fuzz_case(seed: u64, binary: bool) {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let loaded = if binary {
        // Valid header and checksum around a damaged payload: the decoder and the checks run.
        let good = encode(&skill(), Format::Binary).unwrap();
        let mut payload = good[20..good.len() - 32].to_vec();
        for _ in 0..rng.random_range(1..4) {
            match rng.random_range(0..3) {
                0 => {
                    let i = rng.random_range(0..payload.len());
                    payload[i] = rng.random();
                }
                1 => payload.truncate(rng.random_range(0..payload.len())),
                _ => {
                    let i = rng.random_range(0..=payload.len());
                    payload.insert(i, rng.random());
                }
            }
            if payload.is_empty() {
                break;
            }
        }
        let mut b = MAGIC.to_vec();
        b.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        b.extend_from_slice(&(payload.len() as u64).to_le_bytes());
        b.extend_from_slice(&payload);
        b.extend_from_slice(blake3::hash(&payload).as_bytes());
        decode(Path::new("x"), &b).ok()
    } else {
        let mut v = json_value();
        let mut choices = std::iter::from_fn(|| Some(rng.random::<u64>()));
        for _ in 0..1 + choices.next().unwrap() % 3 {
            damage(&mut v, &mut choices);
        }
        decode_value(&v).ok()
    };
    if let Some(s) = loaded {
        check_loaded(&s);
    }
}

#[test]
fn damaged_skill_files_never_panic_the_loader_or_the_stepper() {
    for seed in 0..3_000 {
        fuzz_case(seed, seed % 2 == 0);
    }
}

/// The long run documented in the README ("Longer checks"): a million damaged files.
#[test]
#[ignore = "long: about two minutes in release; run with --ignored"]
fn a_million_damaged_skill_files_never_panic_the_loader_or_the_stepper() {
    for seed in 0..1_000_000u64 {
        fuzz_case(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15), seed % 2 == 0);
    }
}

#[test]
fn the_learning_options_are_recorded_and_read_back() {
    use reprise_learn::synth::{draw_takes, sample_takes, SynthOptions};
    use reprise_learn::{learn, LearnOptions, Method};
    let demos = sample_takes(&draw_takes(&SynthOptions::default(), 1), 50.0, 1).unwrap();
    let mut opts = LearnOptions::for_method(Method::DtwDmp, SkillKind::Rhythmic);
    opts.em.components = reprise_learn::ComponentChoice::Fixed(8);
    let skill = learn(&demos, &opts, &mut |_| {}).unwrap().skill;
    let again = decode(Path::new("s"), &encode(&skill, Format::Binary).unwrap()).unwrap();
    assert_eq!(again.learn_options().unwrap(), opts);
    // Version 1 recorded the options in the same shape.
    let v1 = Skill::load(fixture("v1-rhythmic.skill")).unwrap();
    assert_eq!(v1.learn_options().unwrap().method, Method::EmDmp);
}
