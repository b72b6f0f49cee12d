//! Sanity of the baselines: on takes with no temporal or spatial variation our method and
//! both DTW baselines must enter all four holes. A baseline that fails here is broken, not beaten.
//!
//! The paper's form as written (`em-dmp-paper`) is deliberately not in this test: with its 20
//! components per DOF the averaged dips of this cycle stay too shallow or off the 1.5 mm hole
//! tolerance even when learning from the reference alone (no alignment at all), and its per-sample
//! phase update drifts on identical takes because one position axis cannot tell the holes apart
//! (`docs/results.md` reports what it reaches, and why).
//!
//! The takes are the simulator's nominal cycle itself (`reprise_sim::nominal_cycle`), four
//! identical one-cycle takes at the nominal 8 s period; each skill is rolled out for one cycle
//! from rest above hole 0 (where the cycle starts) and scored by `reprise_sim::score_trajectory`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use reprise_hal::Vec3;
use reprise_learn::{
    learn, ComponentChoice, Demonstration, LearnOptions, Method, RolloutLength, SkillKind,
};
use reprise_sim::{nominal_cycle, score_trajectory, ScoreConfig, WorldConfig};

const PERIOD_S: f64 = 8.0;
const RATE_HZ: f64 = 100.0;

fn nominal_takes(world: &WorldConfig, n_takes: usize) -> Vec<Demonstration> {
    let samples = (PERIOD_S * RATE_HZ) as usize;
    // One closed cycle: the samples at 2π i/n, plus the first again at 2π.
    let mut cycle = nominal_cycle(world, samples);
    cycle.push(cycle[0]);
    (0..n_takes)
        .map(|j| {
            let t: Vec<f64> = (0..cycle.len()).map(|i| i as f64 / RATE_HZ).collect();
            let col = |k: usize| cycle.iter().map(|c| c.position_m[k]).collect::<Vec<f64>>();
            Demonstration::new(
                format!("nominal-{j}"),
                vec!["x".into(), "y".into(), "z".into()],
                t,
                vec![col(0), col(1), col(2)],
            )
            .unwrap()
        })
        .collect()
}

fn options(method: Method) -> LearnOptions {
    let mut o = match method {
        Method::EmDmpPaper => LearnOptions::paper(),
        _ => LearnOptions::new(SkillKind::Rhythmic),
    };
    o.method = method;
    o
}

#[test]
fn every_method_enters_all_four_holes_on_takes_without_variation() {
    let world = WorldConfig::default();
    let demos = nominal_takes(&world, 4);
    let start = demos[0].position(0).unwrap();
    for method in [Method::EmDmp, Method::DtwGmr, Method::DtwDmp] {
        let learned = learn(&demos, &options(method), &mut |_| {}).unwrap();
        let traj = learned
            .skill
            .rollout(Some(&start), RolloutLength::Cycles(1.0), 200.0)
            .unwrap();
        let pos: Vec<Vec3> = traj.x.iter().map(|x| Vec3::new(x[0], x[1], x[2])).collect();
        let score = score_trajectory(&traj.t_s, &pos, &world, &ScoreConfig::default()).unwrap();
        assert_eq!(
            score.distinct_holes,
            4,
            "{}: entered {:?} (margins {:?} m), K = {:?}",
            method.as_str(),
            score.order,
            score.hole_margin_m,
            learned.skill.summary.components
        );
    }
}

#[test]
fn the_baselines_recover_the_identity_alignment_on_identical_takes() {
    let world = WorldConfig::default();
    let demos = nominal_takes(&world, 3);
    for method in [Method::DtwGmr, Method::DtwDmp] {
        let mut o = options(method);
        o.em.components = ComponentChoice::Fixed(20);
        let learned = learn(&demos, &o, &mut |_| {}).unwrap();
        for take in &learned.report.takes {
            let prog = &take.progress[0];
            let n = prog.len();
            for (i, u) in prog.iter().enumerate() {
                // Ties are possible only where the cycle stands still (dwell, rest): 1.5 % of it.
                assert!(
                    (u - i as f64 / (n - 1) as f64).abs() < 0.02,
                    "{}: sample {i} at {u}",
                    method.as_str()
                );
            }
        }
    }
}
