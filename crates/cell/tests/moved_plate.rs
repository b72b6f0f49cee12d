//! The simulated plate moved after learning: the skill misses; one correction over the moved
//! plate (the operator's guidance, recorded through the loop) is re-registered by the cell's
//! adapter, checked and recorded; the new version enters the moved holes.
//!
//! The motion here is a translation (`reprise demo --scenario moved-plate` also turns the plate).
//! `cargo test -p reprise-cell --test moved_plate -- --ignored --nocapture` measures ten seeds.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use reprise_cell::adapt::{
    envelope_of, AdaptConfig, AdaptMode, Adapter, Method as AdaptMethod, Outcome,
};
use reprise_cell::demo::record_script;
use reprise_cell::experiment::learn_options;
use reprise_cell::session::{record_takes, run_skill, SimCell};
use reprise_hal::{DeviceInfo, Vec3};
use reprise_learn::{Method, Skill};
use reprise_runtime::safety::Safety;
use reprise_runtime::skill_versions::SkillVersions;
use reprise_runtime::supervisor::SkillSlot;
use reprise_sim::{score_trajectory, Action, ScoreConfig, TakeSpec, WorldConfig};
use std::sync::Arc;

/// Holes entered in each complete cycle of a two-cycle run of `skill` in `cell`.
fn holes(cell: &SimCell, skill: &Skill, dir: &std::path::Path, name: &str) -> Vec<usize> {
    let start = Vec3::new(0.03, cell.world.plate_top_y_m() + 0.02, 0.03);
    let run = run_skill(cell, skill, start, 2, &dir.join(name)).unwrap();
    let (t, p) = run.skill_part();
    let period = skill.reference_period_s;
    (0..2)
        .map(|k| {
            let (a, b) = (k as f64 * period + 0.5, (k + 1) as f64 * period + 0.5);
            let lo = t.partition_point(|v| *v < a);
            let hi = t.partition_point(|v| *v < b);
            score_trajectory(&t[lo..hi], &p[lo..hi], &cell.world, &ScoreConfig::default())
                .unwrap()
                .distinct_holes
        })
        .collect()
}

/// `(holes before, holes after, outcome)` for one seed with the plate moved by `shift_m`.
fn scenario(seed: u64, shift_m: Vec3, mode: AdaptMode) -> (Vec<usize>, Vec<usize>, Outcome) {
    let dir = tempfile::tempdir().unwrap();
    let cell = SimCell {
        seed,
        ..SimCell::default()
    };
    let mut script = vec![Action::Idle(3.0)];
    for (_, a) in record_script(4) {
        script.push(a);
        script.push(Action::Idle(1.0));
    }
    let rec = record_takes(&cell, script, &dir.path().join("record.rlog")).unwrap();
    let demos: Vec<_> = rec.takes.iter().map(|t| t.demo.clone()).collect();
    let opts = learn_options(Method::EmDmp, demos.len() - 1);
    let skill = reprise_learn::learn(&demos, &opts, &mut |_| {})
        .unwrap()
        .skill;

    let mut world = WorldConfig::default();
    world.plate.top_centre_m += shift_m;
    let moved = SimCell {
        world,
        seed: seed + 1000,
        ..SimCell::default()
    };
    let before = holes(&moved, &skill, dir.path(), "before.rlog");

    // The operator guides the peg through the moved holes: one take over the moved plate.
    let corr = record_takes(
        &moved,
        vec![
            Action::Idle(3.0),
            Action::Take(TakeSpec {
                start_hole: 1,
                ..TakeSpec::default()
            }),
            Action::Idle(1.0),
        ],
        &dir.path().join("correction.rlog"),
    )
    .unwrap();
    let correction = corr.takes[0].demo.clone();

    let slot = Arc::new(SkillSlot::new());
    let versions =
        Arc::new(SkillVersions::new(&dir.path().join("run.rlog"), slot, &skill, vec![]).unwrap());
    let safety = Safety::new(
        &moved.config.safety,
        &DeviceInfo::phantom_premium_15a("slave", "sim"),
        &DeviceInfo::phantom_omni("master", "sim"),
    )
    .unwrap();
    let envelope = envelope_of(&safety, &moved.config.safety);
    let mut adapter = Adapter::new(
        AdaptConfig {
            mode,
            ..AdaptConfig::default()
        },
        demos,
        opts,
        versions.clone(),
        1,
        envelope,
    )
    .unwrap();
    let start = [0.03, moved.world.plate_top_y_m() + 0.02, 0.03];
    let outcome = adapter.correct(correction, start).unwrap();
    let after = match &outcome {
        Outcome::Accepted { version, .. } => {
            let s = versions.skill(*version).unwrap();
            holes(&moved, &s, dir.path(), "after.rlog")
        }
        _ => before.clone(),
    };
    (before, after, outcome)
}

#[test]
fn a_plate_moved_4_mm_is_found_again_after_one_correction() {
    let (before, after, outcome) = scenario(1, Vec3::new(0.004, 0.0, 0.0), AdaptMode::Auto);
    println!("holes per cycle before {before:?}, after {after:?}: {outcome:?}");
    assert!(matches!(outcome, Outcome::Accepted { .. }), "{outcome:?}");
    // The motion found from one correction through the loop: within 0.3 mm of the plate's
    // horizontal shift and 0.3° (measured 0.04 mm and 0.09°). The height is left out: it
    // carries the skill's own height error at the dips, the same on the unmoved plate.
    let Outcome::Accepted {
        method: AdaptMethod::ReRegister { transform, .. },
        ..
    } = &outcome
    else {
        panic!("re-registered: {outcome:?}");
    };
    let t = transform.translation_m;
    let horizontal = ((t[0] - 0.004).powi(2) + t[2].powi(2)).sqrt();
    assert!(horizontal < 3e-4, "translation {t:?}");
    assert!(
        transform.angle_rad.abs() < 0.3f64.to_radians(),
        "angle {} rad",
        transform.angle_rad
    );
    assert!(
        after.iter().sum::<usize>() > before.iter().sum::<usize>(),
        "before {before:?} after {after:?}"
    );
}

#[test]
#[ignore = "ten seeds, about a minute: the figures of docs/adaptation.md"]
fn recovery_over_ten_seeds() {
    let mut rows = Vec::new();
    for seed in 0..10 {
        let (before, after, outcome) = scenario(
            100 + seed,
            Vec3::new(0.004, 0.0, -0.002),
            match std::env::var("ADAPT_MODE").as_deref() {
                Ok("re-register") => AdaptMode::ReRegister,
                Ok("re-learn") => AdaptMode::ReLearn,
                _ => AdaptMode::Auto,
            },
        );
        let method = match &outcome {
            Outcome::Accepted { method, .. } => format!("{method:?}"),
            Outcome::Refused { refusal, method } => format!("refused {refusal:?} {method:?}"),
            Outcome::Ignored { reason } => format!("ignored: {reason}"),
        };
        println!("seed {seed}: before {before:?} after {after:?} ({method})");
        rows.push((before, after));
    }
    let mean = |after: bool| {
        let v: Vec<usize> = rows
            .iter()
            .flat_map(|(b, a)| if after { a.clone() } else { b.clone() })
            .collect();
        v.iter().sum::<usize>() as f64 / v.len().max(1) as f64
    };
    println!(
        "mean holes per cycle: before {:.2}, after {:.2}; seeds with 4/4 in every cycle after: {}/10",
        mean(false),
        mean(true),
        rows.iter().filter(|r| r.1.iter().all(|&h| h == 4)).count()
    );
}
