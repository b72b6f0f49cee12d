//! Discrete skills are DMPs: they converge to their goal from any start by construction, they
//! generalise to a new start and goal by the similarity of `g − x₀`, and from the reference's
//! start they reproduce the reference. Data: 2-D handwriting-like strokes (a minimum-jerk
//! progress along a curved, looping path), several takes with their own timing and noise.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use reprise_learn::{
    learn, Demonstration, LearnOptions, RolloutLength, RolloutStart, Skill, SkillKind,
    SkillStepper, StartPhase,
};
use std::f64::consts::PI;

/// Sensor noise of the synthetic takes, m.
const NOISE_M: f64 = 5e-5;

fn min_jerk(u: f64) -> f64 {
    let u = u.clamp(0.0, 1.0);
    10.0 * u.powi(3) - 15.0 * u.powi(4) + 6.0 * u.powi(5)
}

/// A stroke from `x0` to `g` (m): the chord, a bow of `bow` m to its left and a loop.
fn stroke(x0: [f64; 2], g: [f64; 2], bow: f64, p: f64) -> [f64; 2] {
    let d = [g[0] - x0[0], g[1] - x0[1]];
    let n = [-d[1], d[0]];
    let len = (d[0] * d[0] + d[1] * d[1]).sqrt();
    let side = bow * (PI * p).sin() + 0.3 * bow * (3.0 * PI * p).sin();
    let along = p - 0.08 * (2.0 * PI * p).sin();
    [
        x0[0] + along * d[0] + side * n[0] / len,
        x0[1] + along * d[1] + side * n[1] / len,
    ]
}

/// `takes` demonstrations at 100 Hz: durations 1.6–2.4 s with a smooth monotone time warp,
/// starts within ±2 mm of (0.02, 0.01), goal (0.09, 0.05), sensor noise `NOISE_M`; take 0 (the
/// reference) is unwarped and lasts 2 s. Returns the takes and the reference's noise-free path.
fn handwriting(takes: usize, seed: u64) -> (Vec<Demonstration>, Vec<[f64; 2]>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let noise = Normal::new(0.0, NOISE_M).unwrap();
    let goal = [0.09, 0.05];
    let mut clean = Vec::new();
    let demos = (0..takes)
        .map(|j| {
            let (dur, warp, x0) = if j == 0 {
                (2.0, 0.0, [0.02, 0.01])
            } else {
                (
                    rng.random_range(1.6..2.4),
                    rng.random_range(-0.08..0.08),
                    [
                        0.02 + rng.random_range(-0.002..0.002),
                        0.01 + rng.random_range(-0.002..0.002),
                    ],
                )
            };
            // Half a second at rest at each end, as a person holds the pen before and after.
            let n = ((dur + 1.0) * 100.0) as usize + 1;
            let t: Vec<f64> = (0..n).map(|i| i as f64 / 100.0).collect();
            let mut cols = vec![Vec::with_capacity(n), Vec::with_capacity(n)];
            for &ti in &t {
                let u = ((ti - 0.5) / dur).clamp(0.0, 1.0);
                let u = u + warp * (2.0 * PI * u).sin() / (2.0 * PI);
                let p = stroke(x0, goal, 0.012, min_jerk(u));
                if j == 0 {
                    clean.push(p);
                }
                for d in 0..2 {
                    cols[d].push(p[d] + noise.sample(&mut rng));
                }
            }
            Demonstration::new(format!("stroke{j}"), vec!["x".into(), "y".into()], t, cols).unwrap()
        })
        .collect();
    (demos, clean)
}

fn learned(takes: usize, seed: u64) -> (Skill, Vec<[f64; 2]>) {
    let (demos, clean) = handwriting(takes, seed);
    let l = learn(&demos, &LearnOptions::new(SkillKind::Discrete), &mut |_| {}).unwrap();
    (l.skill, clean)
}

fn dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// RMS distance of a rollout to the clean reference, sample by sample over their common length.
fn rms_from(x: &[Vec<f64>], clean: &[[f64; 2]]) -> f64 {
    let n = x.len().min(clean.len());
    (x[..n]
        .iter()
        .zip(clean)
        .map(|(x, c)| dist(x, c).powi(2))
        .sum::<f64>()
        / n as f64)
        .sqrt()
}

#[test]
fn from_twenty_random_starts_and_goals_a_discrete_skill_ends_within_a_tenth_of_a_millimetre() {
    let (skill, _) = learned(4, 7);
    let t_end = 1.5 * skill.reference_period_s;
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut worst: f64 = 0.0;
    for _ in 0..20 {
        let start: Vec<f64> = skill
            .reference_start
            .iter()
            .map(|x| x + rng.random_range(-0.05..0.05))
            .collect();
        let goal: Vec<f64> = skill
            .dmp
            .goal
            .iter()
            .map(|x| x + rng.random_range(-0.05..0.05))
            .collect();
        let traj = skill
            .rollout_from(
                &RolloutStart {
                    x: Some(&start),
                    goal: Some(&goal),
                    phase: StartPhase::Auto,
                },
                RolloutLength::Duration(t_end),
                100.0,
            )
            .unwrap();
        assert_eq!(traj.phase[0], 1.0, "a new movement starts at s = 1");
        worst = worst.max(dist(traj.x.last().unwrap(), &goal));
    }
    assert!(worst < 1e-4, "worst final error {worst} m");
}

#[test]
fn a_constant_forcing_term_no_longer_displaces_the_discrete_attractor() {
    // GMR that never vanishes (F ≡ 50): ungated, the fixed point would be g + F/(α_x β_x) = g + 2 cm.
    let skill = common::constant_forcing_skill(SkillKind::Discrete, 0.25, 50.0);
    let mut st = SkillStepper::new(&skill).unwrap();
    st.reset(1.0, &[-0.1], &[0.0]).unwrap();
    for _ in 0..10_000 {
        st.step(1e-3, None);
    }
    assert!(
        (st.position()[0] - 0.25).abs() < 1e-9,
        "x = {}",
        st.position()[0]
    );
}

#[test]
fn from_the_references_start_the_rollout_starts_at_s_1_and_follows_the_reference_within_its_noise()
{
    let (skill, clean) = learned(4, 3);
    for start in [None, Some(skill.reference_start.clone())] {
        let traj = skill
            .rollout(start.as_deref(), RolloutLength::Cycles(1.0), 100.0)
            .unwrap();
        assert_eq!(traj.phase[0], 1.0);
        let rms = rms_from(&traj.x, &clean);
        // Measured 0.135 mm: the model averages four takes whose starts differ by up to 2 mm
        // and whose timing differs; the bound is four standard deviations of the sensor noise.
        assert!(
            rms < 4.0 * NOISE_M,
            "rms {rms} m from the reference ({start:?})"
        );
    }
}

#[test]
fn start_phase_inference_stays_available_and_finds_the_start_of_the_reference() {
    let (skill, _) = learned(1, 5);
    let traj = skill
        .rollout_from(
            &RolloutStart {
                x: Some(&skill.reference_start),
                goal: None,
                phase: StartPhase::Infer,
            },
            RolloutLength::Cycles(1.0),
            100.0,
        )
        .unwrap();
    let u0 = skill.dmp.canonical.progress(traj.phase[0]);
    // The reference rests for 0.5 s of its 3 s, where the posterior is flat: the earliest of
    // the equally likely phases is taken, the start of the movement.
    assert!(u0 < 0.02, "inferred progress {u0} at the reference's start");
    // Mid-movement, the posterior is peaked and the inferred progress is where the state is.
    let path = skill
        .rollout(None, RolloutLength::Cycles(1.0), 100.0)
        .unwrap();
    let mid = path.x.len() / 2;
    let u_mid = skill.dmp.canonical.progress(path.phase[mid]);
    let mut st = SkillStepper::new(&skill).unwrap();
    let s = st.infer_start_phase(&path.x[mid], None, skill.start_phase_method);
    let u = skill.dmp.canonical.progress(s);
    assert!((u - u_mid).abs() < 0.05, "inferred {u}, true {u_mid}");
}

#[test]
fn a_new_goal_moves_the_movement_by_the_similarity_that_maps_g_minus_x0() {
    // The DMP with A = sR (the rotation and scale of g − x₀) has the solution
    // x'(t) = x₀' + A (x(t) − x₀): the new movement is the old one rotated and scaled.
    let (skill, _) = learned(1, 9);
    let x0 = skill.reference_start.clone();
    let g = skill.dmp.goal.clone();
    let base = skill
        .rollout(None, RolloutLength::Cycles(1.2), 100.0)
        .unwrap();
    // Rotate g − x₀ by 90° and halve it, from a start 3 cm away.
    let (th, sc) = (PI / 2.0, 0.5);
    let (c, s) = (th.cos(), th.sin());
    let a = |v: [f64; 2]| [sc * (c * v[0] - s * v[1]), sc * (s * v[0] + c * v[1])];
    let x0n = vec![x0[0] + 0.03, x0[1] - 0.01];
    let dg = a([g[0] - x0[0], g[1] - x0[1]]);
    let gn = vec![x0n[0] + dg[0], x0n[1] + dg[1]];
    let moved = skill
        .rollout_from(
            &RolloutStart {
                x: Some(&x0n),
                goal: Some(&gn),
                phase: StartPhase::Auto,
            },
            RolloutLength::Cycles(1.2),
            100.0,
        )
        .unwrap();
    // Both start at rest at s = 1, but the reference started with its own velocity: compare
    // against a base rollout that also started at rest.
    let base_rest = skill
        .rollout_from(
            &RolloutStart {
                x: Some(&x0),
                goal: None,
                phase: StartPhase::Auto,
            },
            RolloutLength::Cycles(1.2),
            100.0,
        )
        .unwrap();
    assert_eq!(base.x.len(), moved.x.len());
    let mut worst: f64 = 0.0;
    for (b, m) in base_rest.x.iter().zip(&moved.x) {
        let e = a([b[0] - x0[0], b[1] - x0[1]]);
        worst = worst.max(dist(m, &[x0n[0] + e[0], x0n[1] + e[1]]));
    }
    assert!(
        worst < 1e-9,
        "largest deviation from the similarity transform {worst} m"
    );
}

#[test]
fn a_rhythmic_skills_goal_moves_the_centre_of_its_cycle() {
    let skill = common::constant_forcing_skill(SkillKind::Rhythmic, 0.1, 3.0);
    let base = skill
        .rollout(None, RolloutLength::Cycles(2.0), 100.0)
        .unwrap();
    let moved = skill
        .rollout_from(
            &RolloutStart {
                x: None,
                goal: Some(&[0.13]),
                phase: StartPhase::Auto,
            },
            RolloutLength::Cycles(2.0),
            100.0,
        )
        .unwrap();
    for (b, m) in base.x.iter().zip(&moved.x) {
        assert!((m[0] - (b[0] + 0.03)).abs() < 1e-12, "{} vs {}", m[0], b[0]);
    }
}

/// A discrete skill may encode the takes' mean path (not the default for strokes,
/// docs/method.md, "Mean-path forcing terms"): the rows even in the movement's progress, the
/// least-squares regression and the robust average work on the open interval as on the cycle,
/// and the attractor still ends at the goal.
#[test]
fn a_discrete_skill_on_the_mean_path_follows_the_reference_and_ends_at_its_goal() {
    use reprise_learn::ForcingTargets;
    let (demos, clean) = handwriting(4, 3);
    let mut opts = LearnOptions::new(SkillKind::Discrete);
    opts.forcing = ForcingTargets::MEAN_PATH;
    let skill = learn(&demos, &opts, &mut |_| {}).unwrap().skill;
    let traj = skill
        .rollout(None, RolloutLength::Cycles(1.5), 100.0)
        .unwrap();
    let rms = rms_from(&traj.x, &clean);
    let end = dist(traj.x.last().unwrap(), &skill.dmp.goal);
    println!("rms {rms} m from the reference, {end} m from the goal at 1.5 T");
    assert!(rms < 0.0005, "rms {rms} m from the reference");
    assert!(end < 1e-4, "final error {end} m");
}
