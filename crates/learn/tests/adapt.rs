//! Re-registration: a skill moved by a rigid transform rolls out the moved path exactly, and one
//! correction through a moved plate gives back the plate's motion.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use rand::SeedableRng;
use reprise_learn::adapt::{
    register_correction, transform_demonstration, transform_skill, PlanarRigid, RegisterOptions,
};
use reprise_learn::synth::{
    correction_take, draw_takes, hole, sample_takes, SynthOptions, Take, HOVER_Y_M,
};
use reprise_learn::{learn, Demonstration, LearnOptions, RolloutLength, Skill};

fn skill(seed: u64) -> Skill {
    let takes = draw_takes(&SynthOptions::default(), seed);
    let demos = sample_takes(&takes, 100.0, seed).unwrap();
    learn(&demos, &LearnOptions::default(), &mut |_| {})
        .unwrap()
        .skill
}

/// The plate's motion: turned by `deg` about its centre, pushed by `shift`.
fn plate_motion(deg: f64, shift_m: [f64; 3]) -> PlanarRigid {
    PlanarRigid::about(1, deg.to_radians(), [0.0, HOVER_Y_M, 0.0], shift_m)
}

/// `take` performed over the plate moved by `t`, sampled at 100 Hz.
fn moved_take(take: &Take, t: &PlanarRigid, seed: u64) -> Demonstration {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let d = take.sample("correction", 100.0, &mut rng).unwrap();
    transform_demonstration(&d, t).unwrap()
}

/// Largest horizontal distance between where `a` and `b` put the four holes, m.
fn hole_error_m(a: &PlanarRigid, b: &PlanarRigid) -> f64 {
    (0..4)
        .map(|q| {
            let (x, z) = hole(q);
            let p = [x, HOVER_Y_M, z];
            let (pa, pb) = (a.apply(p), b.apply(p));
            ((pa[0] - pb[0]).powi(2) + (pa[2] - pb[2]).powi(2)).sqrt()
        })
        .fold(0.0, f64::max)
}

#[test]
fn a_transformed_skill_rolls_out_the_transformed_path() {
    let s = skill(3);
    let t = plate_motion(3.0, [0.004, 0.0, -0.002]);
    let moved = transform_skill(&s, &t).unwrap();
    let x0 = s.reference_start.clone();
    let x0m = t.apply([x0[0], x0[1], x0[2]]).to_vec();
    let a = s
        .rollout(Some(&x0), RolloutLength::Cycles(1.0), 100.0)
        .unwrap();
    let b = moved
        .rollout(Some(&x0m), RolloutLength::Cycles(1.0), 100.0)
        .unwrap();
    assert_eq!(a.x.len(), b.x.len());
    let mut worst = 0.0f64;
    for (p, q) in a.x.iter().zip(&b.x) {
        let m = t.apply([p[0], p[1], p[2]]);
        for i in 0..3 {
            worst = worst.max((m[i] - q[i]).abs());
        }
    }
    // The DMP is exactly equivariant; what remains is the start-phase inference's grid and
    // rounding.
    assert!(worst < 1e-6, "rollouts differ by {worst} m");
}

#[test]
fn one_correction_through_the_moved_plate_recovers_its_motion_within_a_third_of_a_millimetre() {
    let s = skill(5);
    let truth = plate_motion(3.0, [0.004, 0.0, 0.0]);
    // The operator guides the peg from above hole 1 through hole 3 (three quarters of a
    // cycle at their own pace) over the moved plate. Guiding a peg into holes with 1 mm of
    // clearance leaves little room to wander: 0.15 mm (the demonstrations the skill was learned
    // from wander 0.7 mm; a correction that wanders as much leaves about that much bias, which
    // no estimate from one segment can remove).
    let take = correction_take(11, 0.15e-3);
    let corr = moved_take(&take, &truth, 12);
    let reg = register_correction(&s, &corr, &[], &RegisterOptions::default()).unwrap();
    let est = reg.fit.transform;
    // The same correction over the plate where it was: what the registration finds is the
    // skill's own error (its learned path sits a little off the demonstrations' mean height).
    let still = moved_take(&take, &PlanarRigid::identity(1), 12);
    let own = register_correction(&s, &still, &[], &RegisterOptions::default())
        .unwrap()
        .fit
        .transform;
    let dy_m = (est.translation_m[1] - own.translation_m[1]).abs();
    let err_m = hole_error_m(&est, &truth);
    let err_deg = (est.angle_rad - truth.angle_rad).to_degrees().abs();
    println!(
        "estimated {:.3}° ({:.3}, {:.3}, {:.3}) mm, truth {:.3}° ({:.3}, {:.3}, {:.3}) mm: \
         holes off by {:.3} mm, angle by {err_deg:.3}°, rms {:.3} mm, {} iterations; \
         height {:.3} mm, {:.3} mm without the move",
        est.angle_rad.to_degrees(),
        est.translation_m[0] * 1e3,
        est.translation_m[1] * 1e3,
        est.translation_m[2] * 1e3,
        truth.angle_rad.to_degrees(),
        truth.translation_m[0] * 1e3,
        truth.translation_m[1] * 1e3,
        truth.translation_m[2] * 1e3,
        err_m * 1e3,
        reg.fit.rms_m * 1e3,
        reg.iterations,
        est.translation_m[1] * 1e3,
        own.translation_m[1] * 1e3
    );
    assert!(err_m < 0.3e-3, "holes off by {} mm", err_m * 1e3);
    assert!(err_deg < 0.3, "angle off by {err_deg}°");
    // The plate did not move vertically: the height found is the skill's own.
    assert!(dy_m < 0.3e-3, "height differs by {} mm", dy_m * 1e3);
}

/// Mean horizontal distance, m, from each dip of a two-cycle rollout of `s` to the nearest
/// hole of the plate moved by `t`, and the number of dips.
fn dip_error_m(s: &Skill, t: &PlanarRigid) -> (f64, usize) {
    let traj = s.rollout(None, RolloutLength::Cycles(2.0), 100.0).unwrap();
    let cols: Vec<Vec<f64>> = (0..3)
        .map(|a| traj.x.iter().map(|p| p[a]).collect())
        .collect();
    let demo = Demonstration::new("rollout", s.dof_names.clone(), traj.t_s.clone(), cols).unwrap();
    let dips = reprise_learn::synth::dips(&demo, 1, 0.01);
    let holes: Vec<[f64; 3]> = (0..4)
        .map(|q| {
            let (x, z) = hole(q);
            t.apply([x, HOVER_Y_M, z])
        })
        .collect();
    let errs: Vec<f64> = dips
        .iter()
        .map(|d| {
            holes
                .iter()
                .map(|h| ((d.across[0] - h[0]).powi(2) + (d.across[1] - h[2]).powi(2)).sqrt())
                .fold(f64::INFINITY, f64::min)
        })
        .collect();
    (
        errs.iter().sum::<f64>() / errs.len().max(1) as f64,
        errs.len(),
    )
}

#[test]
fn the_weighted_relearn_follows_a_changed_task_where_the_unweighted_one_averages_it_away() {
    let seed = 7;
    let mut demos = sample_takes(&draw_takes(&SynthOptions::default(), seed), 100.0, seed).unwrap();
    let originals = demos.len();
    // The task changed: the plate is now 6 mm to the right. Two full-cycle corrections.
    let moved = plate_motion(0.0, [0.006, 0.0, 0.0]);
    for (i, mut take) in draw_takes(&SynthOptions::default(), 40)
        .into_iter()
        .skip(1)
        .take(2)
        .enumerate()
    {
        take.span = 1.0;
        take.duration_s = 10.0;
        demos.push(moved_take(&take, &moved, 50 + i as u64));
    }
    let plain = learn(&demos, &LearnOptions::default(), &mut |_| {})
        .unwrap()
        .skill;
    let weighted_opts = LearnOptions {
        take_weights: reprise_learn::adapt::RecencyWeights::default()
            .weights(originals, demos.len() - originals),
        ..LearnOptions::default()
    };
    let weighted = learn(&demos, &weighted_opts, &mut |_| {}).unwrap().skill;
    let (e_plain, n_plain) = dip_error_m(&plain, &moved);
    let (e_weighted, n_weighted) = dip_error_m(&weighted, &moved);
    println!(
        "dips off the moved holes: unweighted {:.2} mm ({n_plain} dips), weighted {:.2} mm \
         ({n_weighted} dips)",
        e_plain * 1e3,
        e_weighted * 1e3
    );
    assert!(n_weighted >= 8, "the weighted skill lost dips");
    // Four originals (about three cycles' worth, weight 1) against two corrections (two
    // cycles, weights 4 and 8): the unweighted mean sits about 3/5 of the way back to the old
    // plate (3.6 mm off); the weighted one at 3/15 (1.2 mm).
    assert!(e_plain > 2.5e-3, "unweighted {e_plain} m");
    assert!(e_weighted < 2.0e-3, "weighted {e_weighted} m");
    assert!(e_weighted < 0.5 * e_plain);
}

#[test]
fn equal_take_weights_learn_exactly_the_unweighted_skill() {
    let seed = 2;
    let demos = sample_takes(&draw_takes(&SynthOptions::default(), seed), 100.0, seed).unwrap();
    let a = learn(&demos, &LearnOptions::default(), &mut |_| {})
        .unwrap()
        .skill;
    let opts = LearnOptions {
        take_weights: vec![1.0; demos.len()],
        ..LearnOptions::default()
    };
    let b = learn(&demos, &opts, &mut |_| {}).unwrap().skill;
    assert_eq!(a.model, b.model);
    assert_eq!(a.dmp, b.dmp);
}

#[test]
fn a_candidate_pushed_outside_the_envelope_or_too_far_is_refused_and_says_why() {
    use reprise_learn::adapt::{check_candidate, AcceptOptions, Envelope, Refusal};
    let s = skill(3);
    let start = s.reference_start.clone();
    let envelope = Envelope {
        min_m: [-0.08, -0.06, -0.08],
        max_m: [0.08, 0.03, 0.08],
        max_speed_mps: 1.0,
    };
    let opts = AcceptOptions::default();
    // A small move of the plate is accepted: every phase stays within 10 mm.
    let small = transform_skill(&s, &plate_motion(3.0, [0.004, 0.0, 0.0])).unwrap();
    let v = check_candidate(&s, &small, &start, &envelope, &[], &opts).unwrap();
    assert!(v.accepted(), "{v:?}");
    assert!(v.max_deviation_m > 0.003 && v.max_deviation_m < 0.01);
    assert!(v.compared > 100);
    // 60 mm to the side leaves the box.
    let out = transform_skill(&s, &plate_motion(0.0, [0.06, 0.0, 0.0])).unwrap();
    let v = check_candidate(&s, &out, &start, &envelope, &[], &opts).unwrap();
    assert!(
        matches!(v.refusal, Some(Refusal::OutsideEnvelope { .. })),
        "{v:?}"
    );
    // 15 mm stays in the box but moves the path too far from the last good one...
    let far = transform_skill(&s, &plate_motion(0.0, [0.015, 0.0, 0.0])).unwrap();
    let v = check_candidate(&s, &far, &start, &envelope, &[], &opts).unwrap();
    match v.refusal {
        Some(Refusal::TooFarFromLastGood { distance_m, .. }) => {
            assert!((distance_m - 0.015).abs() < 0.005, "{distance_m}")
        }
        other => panic!("expected too far, got {other:?}"),
    }
    // ... unless the corrections covered every phase where it moved.
    let everywhere = [(0.0, std::f64::consts::TAU - 1e-9)];
    let v = check_candidate(&s, &far, &start, &envelope, &everywhere, &opts).unwrap();
    assert!(v.accepted() && v.compared == 0, "{v:?}");
}
