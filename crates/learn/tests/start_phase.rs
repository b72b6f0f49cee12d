//! Start-phase inference measured against the truth: states on the nominal cycle at known
//! phases, at rest (how the robot is found when the skill starts). Prints both methods'
//! errors; the default (posterior) must be the more reliable one.
//!
//! At rest, a state is ambiguous where the cycle passes the same point twice (the hover before
//! and after a dip, the same height on its way down and up): there any phase at that point is
//! right. So each answer is scored against the nearest phase whose point is within 1 mm of the
//! state's.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use reprise_learn::circular::wrap_pi;
use reprise_learn::synth::{draw_takes, nominal, sample_takes, SynthOptions};
use reprise_learn::{learn, LearnOptions, SkillStepper, StartPhaseMethod};
use std::f64::consts::TAU;

#[test]
fn posterior_start_phase_is_more_reliable_than_least_acceleration() {
    let seed = 1;
    let takes = draw_takes(&SynthOptions::default(), seed);
    let demos = sample_takes(&takes, 100.0, seed).unwrap();
    let skill = learn(&demos, &LearnOptions::default(), &mut |_| {})
        .unwrap()
        .skill;
    let mut st = SkillStepper::new(&skill).unwrap();
    let refr = &takes[0];
    let mut errs = [Vec::new(), Vec::new()];
    let fine = 4096;
    for i in 0..48 {
        let phi = TAU * (i as f64 + 0.5) / 48.0;
        let x = nominal(phi);
        // The skill's phases of every true phase at the same point (φ itself among them).
        let same: Vec<f64> = (0..fine)
            .map(|k| TAU * k as f64 / fine as f64)
            .chain(std::iter::once(phi))
            .filter(|&psi| {
                let y = nominal(psi);
                (0..3).map(|a| (y[a] - x[a]).powi(2)).sum::<f64>().sqrt() < 1e-3
            })
            .map(|psi| TAU * refr.warp_inv(psi / TAU))
            .collect();
        let expected = TAU * refr.warp_inv(phi / TAU);
        for (m, method) in [
            StartPhaseMethod::Posterior,
            StartPhaseMethod::LeastAcceleration,
        ]
        .into_iter()
        .enumerate()
        {
            let s = st.infer_start_phase(&x, None, method);
            let err = same
                .iter()
                .map(|e| wrap_pi(s - e).abs())
                .fold(f64::INFINITY, f64::min);
            errs[m].push(err);
            if std::env::var_os("START_PHASE_DEBUG").is_some() {
                println!("phi {phi:.2} method {m} expected {expected:.2} got {s:.2}");
            }
        }
    }
    let summary = |e: &Vec<f64>| {
        let mut v = e.clone();
        v.sort_by(f64::total_cmp);
        let within = v.iter().filter(|&&x| x < 0.1).count() as f64 / v.len() as f64;
        (v[v.len() / 2], within)
    };
    let (pm, pw) = summary(&errs[0]);
    let (am, aw) = summary(&errs[1]);
    println!(
        "posterior: median error {pm:.3} rad, {:.0} % within 0.1 rad",
        pw * 100.0
    );
    println!(
        "least acceleration: median error {am:.3} rad, {:.0} % within 0.1 rad",
        aw * 100.0
    );
    assert!(pm < 0.05, "posterior median error {pm}");
    assert!(pw >= aw, "posterior less reliable than least acceleration");
}
