//! The cell's adaptation on synthetic corrections: a moved plate is re-registered and the new
//! version offered; a correction that would push the skill out of the envelope is refused and
//! recorded; a correction no rigid motion explains is re-learned.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use reprise_cell::adapt::{AdaptConfig, AdaptMode, Adapter, Method, Outcome};
use reprise_learn::adapt::{transform_demonstration, Envelope, PlanarRigid, Refusal};
use reprise_learn::synth::{correction_take, draw_takes, sample_takes, SynthOptions, HOVER_Y_M};
use reprise_learn::{learn, Demonstration, LearnOptions};
use reprise_runtime::skill_versions::SkillVersions;
use reprise_runtime::supervisor::SkillSlot;
use std::sync::Arc;

fn envelope() -> Envelope {
    Envelope {
        min_m: [-0.08, -0.06, -0.08],
        max_m: [0.08, 0.03, 0.08],
        max_speed_mps: 1.0,
    }
}

/// Three quarters of a cycle from above hole 1 over the plate moved by `t`, little wander.
fn correction(t: &PlanarRigid, seed: u64, name: &str) -> Demonstration {
    let d = sample_takes(&[correction_take(seed, 0.14e-3)], 100.0, seed)
        .unwrap()
        .pop()
        .unwrap();
    let mut moved = transform_demonstration(&d, t).unwrap();
    moved.name = name.into();
    moved
}

fn setup(mode: AdaptMode, dir: &std::path::Path) -> (Adapter, Arc<SkillVersions>, Arc<SkillSlot>) {
    let demos = sample_takes(&draw_takes(&SynthOptions::default(), 4), 100.0, 4).unwrap();
    let opts = LearnOptions::default();
    let skill = learn(&demos, &opts, &mut |_| {}).unwrap().skill;
    let slot = Arc::new(SkillSlot::new());
    let versions =
        Arc::new(SkillVersions::new(&dir.join("run.rlog"), slot.clone(), &skill, vec![]).unwrap());
    let cfg = AdaptConfig {
        mode,
        ..AdaptConfig::default()
    };
    let adapter = Adapter::new(cfg, demos, opts, versions.clone(), 1, envelope()).unwrap();
    (adapter, versions, slot)
}

#[test]
fn a_moved_plate_is_re_registered_and_the_new_version_offered() {
    let dir = tempfile::tempdir().unwrap();
    let (mut adapter, versions, slot) = setup(AdaptMode::Auto, dir.path());
    let truth = PlanarRigid::about(
        1,
        3f64.to_radians(),
        [0.0, HOVER_Y_M, 0.0],
        [0.004, 0.0, 0.0],
    );
    let out = adapter
        .correct(correction(&truth, 11, "corr0"), [0.03, 0.0, 0.03])
        .unwrap();
    match out {
        Outcome::Accepted {
            version: 2,
            method: Method::ReRegister { transform, .. },
            ..
        } => {
            assert!((transform.angle_rad - truth.angle_rad).abs() < 0.3f64.to_radians());
        }
        other => panic!("expected a re-registration, got {other:?}"),
    }
    assert_eq!(adapter.current(), 2);
    assert!(slot.pending());
    assert_eq!(versions.list()[1].method, "re-register");
    assert!(dir.path().join("run.skill-v2.rskill").exists());
}

#[test]
fn a_correction_that_would_push_the_skill_out_of_the_envelope_is_refused_and_recorded() {
    let dir = tempfile::tempdir().unwrap();
    let (mut adapter, versions, slot) = setup(AdaptMode::ReRegister, dir.path());
    let far = PlanarRigid::about(1, 0.0, [0.0; 3], [0.0, 0.0, 0.07]);
    let out = adapter
        .correct(correction(&far, 12, "corr0"), [0.03, 0.0, 0.03])
        .unwrap();
    assert!(
        matches!(
            out,
            Outcome::Refused {
                refusal: Refusal::OutsideEnvelope { .. },
                ..
            }
        ),
        "{out:?}"
    );
    assert_eq!(adapter.current(), 1);
    assert!(!slot.pending());
    assert_eq!(versions.list().len(), 1);
    let h = versions.history();
    assert_eq!(h.last().unwrap().action, "refused");
    assert!(h
        .last()
        .unwrap()
        .reason
        .as_deref()
        .unwrap()
        .contains("outside-envelope"));
}

#[test]
fn off_changes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let (mut adapter, versions, _) = setup(AdaptMode::Off, dir.path());
    let out = adapter
        .correct(
            correction(&PlanarRigid::identity(1), 13, "c"),
            [0.03, 0.0, 0.03],
        )
        .unwrap();
    assert!(matches!(out, Outcome::Ignored { .. }));
    assert_eq!(versions.list().len(), 1);
}
