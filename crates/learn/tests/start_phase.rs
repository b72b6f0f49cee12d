//! Start-phase inference measured against the truth: states on the nominal cycle at known
//! phases, at rest (how the robot is found when the skill starts). Prints both methods'
//! errors; the default (posterior) must be the more reliable one.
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
    for i in 0..48 {
        let phi = TAU * (i as f64 + 0.5) / 48.0;
        let expected = TAU * refr.warp_inv(phi / TAU); // the skill's phase of true phase φ
        let x = nominal(phi);
        for (m, method) in [
            StartPhaseMethod::Posterior,
            StartPhaseMethod::LeastAcceleration,
        ]
        .into_iter()
        .enumerate()
        {
            let s = st.infer_start_phase(&x, None, method);
            errs[m].push(wrap_pi(s - expected).abs());
            if std::env::var_os("START_PHASE_DEBUG").is_some() {
                println!("phi {phi:.2} method {m} expected {expected:.2} got {s:.2}");
            }
        }
    }
    let summary = |e: &Vec<f64>| {
        let mut v = e.clone();
        v.sort_by(f64::total_cmp);
        let within = v.iter().filter(|&&x| x < 0.3).count() as f64 / v.len() as f64;
        (v[v.len() / 2], within)
    };
    let (pm, pw) = summary(&errs[0]);
    let (am, aw) = summary(&errs[1]);
    println!(
        "posterior: median error {pm:.3} rad, {:.0} % within 0.3 rad",
        pw * 100.0
    );
    println!(
        "least acceleration: median error {am:.3} rad, {:.0} % within 0.3 rad",
        aw * 100.0
    );
    assert!(pm < 0.15, "posterior median error {pm}");
    assert!(pw >= aw, "posterior less reliable than least acceleration");
}
