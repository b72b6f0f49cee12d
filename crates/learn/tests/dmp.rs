//! DMP closed forms: convergence to the goal/anchor, and reproduction of a known periodic signal
//! from its exact forcing term.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use reprise_learn::transform::{acceleration, forcing_target};
use reprise_learn::{
    learn, Amplitude, ComponentChoice, Demonstration, Gains, LearnOptions, RolloutLength,
    SkillKind, SkillStepper,
};
use std::f64::consts::TAU;

#[test]
fn unforced_discrete_dmp_converges_to_its_goal() {
    let skill = common::constant_forcing_skill(SkillKind::Discrete, 0.25, 0.0);
    let mut st = SkillStepper::new(&skill).unwrap();
    st.reset(1.0, &[-0.4], &[0.3]).unwrap();
    for _ in 0..20_000 {
        st.step(1e-3, None);
    }
    assert!(
        (st.position()[0] - 0.25).abs() < 1e-6,
        "x = {}",
        st.position()[0]
    );
    assert!(st.velocity()[0].abs() < 1e-6);
    assert_eq!(st.cycles_completed(), 1, "discrete phase reached its end");
}

#[test]
fn unforced_rhythmic_dmp_converges_to_its_anchor_and_constant_forcing_shifts_it_by_f_over_alpha_beta(
) {
    let skill = common::constant_forcing_skill(SkillKind::Rhythmic, -0.1, 0.0);
    let mut st = SkillStepper::new(&skill).unwrap();
    st.reset(0.0, &[0.2], &[0.0]).unwrap();
    for _ in 0..20_000 {
        st.step(1e-3, None);
    }
    assert!((st.position()[0] + 0.1).abs() < 1e-6);
    // 20 s at τ = 0.5, ω = 2π: 10 cycles.
    assert_eq!(st.cycles_completed(), 10);
    // Constant F: the fixed point of ẍ = τ²(αβ(g−x) + F) is x = g + F/(αβ).
    let f0 = 50.0;
    let skill = common::constant_forcing_skill(SkillKind::Rhythmic, -0.1, f0);
    let mut st = SkillStepper::new(&skill).unwrap();
    st.reset(0.0, &[0.0], &[0.0]).unwrap();
    for _ in 0..20_000 {
        st.step(1e-3, None);
    }
    let g = Gains::default();
    assert!((st.position()[0] - (-0.1 + f0 / (g.alpha_x * g.beta_x))).abs() < 1e-6);
}

fn signal(t: f64, period: f64) -> (f64, f64, f64) {
    // x = 0.3 + 0.05 sin(s) + 0.02 cos(2s), s = 2π t / T
    let w = TAU / period;
    let s = w * t;
    (
        0.3 + 0.05 * s.sin() + 0.02 * (2.0 * s).cos(),
        w * (0.05 * s.cos() - 0.04 * (2.0 * s).sin()),
        w * w * (-0.05 * s.sin() - 0.08 * (2.0 * s).cos()),
    )
}

#[test]
fn rhythmic_dmp_driven_by_the_exact_forcing_term_reproduces_the_signal() {
    let period = 4.0;
    let tau = 1.0 / period;
    let g = Gains::default();
    let goal = 0.3;
    let dt = 1e-4;
    let (mut x, mut v, _) = signal(0.0, period);
    let mut max_err: f64 = 0.0;
    for i in 0..(2.0 * period / dt) as usize {
        let t = i as f64 * dt;
        let (xs, vs, as_) = signal(t, period);
        let f = forcing_target(g, tau, goal, 1.0, xs, vs, as_);
        let a = acceleration(g, tau, goal, 1.0, x, v, f);
        v += a * dt;
        x += v * dt;
        max_err = max_err.max((x - signal(t + dt, period).0).abs());
    }
    assert!(max_err < 1e-4, "max error {max_err}");
}

#[test]
fn a_skill_learned_from_one_exact_cycle_rolls_out_that_cycle() {
    let period = 4.0;
    let n = 2001;
    let t: Vec<f64> = (0..n).map(|i| i as f64 * period / (n - 1) as f64).collect();
    let x: Vec<f64> = t.iter().map(|&t| signal(t, period).0).collect();
    let demo = Demonstration::new("exact", vec!["x".into()], t, vec![x]).unwrap();
    let mut opts = LearnOptions::new(SkillKind::Rhythmic);
    opts.em.components = ComponentChoice::Fixed(20);
    let l = learn(&[demo], &opts, &mut |_| {}).unwrap();
    let traj = l
        .skill
        .rollout(None, RolloutLength::Cycles(1.0), 100.0)
        .unwrap();
    let rms = (traj
        .t_s
        .iter()
        .zip(&traj.x)
        .map(|(&t, x)| (x[0] - signal(t, period).0).powi(2))
        .sum::<f64>()
        / traj.t_s.len() as f64)
        .sqrt();
    // Amplitude 0.05: a 20-component GMR of a smooth cycle is good to a fraction of a percent.
    assert!(rms < 5e-4, "rms {rms}");
    assert!(
        (traj.t_s.last().unwrap() - period).abs() < 0.011,
        "one cycle lasts one period"
    );
}

#[test]
fn a_discrete_skill_learned_from_minimum_jerk_reaches_its_goal_and_follows_the_path() {
    // Minimum-jerk 0.1 → 0.4 over 2 s, and a time-warped copy (slower, same path).
    let mj = |u: f64| 0.1 + 0.3 * (10.0 * u.powi(3) - 15.0 * u.powi(4) + 6.0 * u.powi(5));
    let make = |dur: f64, name: &str| {
        let n = 401;
        let t: Vec<f64> = (0..n).map(|i| i as f64 * dur / (n - 1) as f64).collect();
        let x: Vec<f64> = t.iter().map(|&t| mj(t / dur)).collect();
        Demonstration::new(name, vec!["x".into()], t, vec![x]).unwrap()
    };
    let demos = [make(2.0, "a"), make(2.6, "b")];
    let mut opts = LearnOptions::new(SkillKind::Discrete);
    opts.em.components = ComponentChoice::Fixed(10);
    let l = learn(&demos, &opts, &mut |_| {}).unwrap();
    assert!((l.skill.dmp.goal[0] - 0.4).abs() < 1e-3);
    assert_eq!(l.skill.dmp.scaling, Amplitude::Similarity);
    // The slower take's estimated progress runs from 0 to 1 too.
    let span = l.report.takes[1].spans[0];
    assert!(span.start < 0.05 && span.span > 0.9, "{span:?}");
    let traj = l
        .skill
        .rollout(None, RolloutLength::Cycles(2.0), 100.0)
        .unwrap();
    let last = traj.x.last().unwrap()[0];
    assert!((last - 0.4).abs() < 2e-3, "ends at {last}");
    let rms = (traj
        .t_s
        .iter()
        .zip(&traj.x)
        .filter(|(t, _)| **t <= 2.0)
        .map(|(&t, x)| (x[0] - mj(t / 2.0)).powi(2))
        .sum::<f64>()
        / 201.0)
        .sqrt();
    assert!(rms < 0.01, "path rms {rms}");
}

#[test]
fn a_step_that_would_leave_the_finite_numbers_is_refused_and_the_last_position_held() {
    let skill = common::constant_forcing_skill(SkillKind::Rhythmic, 0.1, 3.0);
    let mut st = SkillStepper::new(&skill).unwrap();
    st.reset(0.0, &[0.2], &[0.0]).unwrap();
    let before = st.step(1e-3, None).x[0];
    let out = st.step(1e300, None);
    assert!(!out.valid);
    assert_eq!(out.x, [before]);
    assert_eq!(out.xdot, [0.0]);
    assert!(st.is_faulted());
    // It holds until reset.
    let out = st.step(1e-3, None);
    assert!(!out.valid && out.x == [before]);
    st.reset(0.0, &[0.2], &[0.0]).unwrap();
    assert!(st.step(1e-3, None).valid);
}

fn line_demo(dt: f64, amplitude: f64) -> Demonstration {
    let n = 40;
    let t: Vec<f64> = (0..n).map(|i| i as f64 * dt).collect();
    let x: Vec<f64> = (0..n)
        .map(|i| amplitude * (i as f64 / n as f64 * TAU).sin())
        .collect();
    Demonstration::new("take.csv", vec!["x".into()], t, vec![x]).unwrap()
}

#[test]
fn a_motionless_take_is_refused_with_a_clear_error() {
    for kind in [SkillKind::Rhythmic, SkillKind::Discrete] {
        let e = learn(
            &[line_demo(0.01, 2e-5)],
            &LearnOptions::new(kind),
            &mut |_| {},
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("take.csv") && e.contains("does not move"), "{e}");
    }
}

#[test]
fn time_steps_in_the_wrong_unit_say_so_instead_of_blaming_the_filter() {
    // Nanosecond steps (a 40 ns take) and one-second steps (milliseconds written as seconds).
    for dt in [1e-9, 1.0] {
        let e = learn(
            &[line_demo(dt, 0.05)],
            &LearnOptions::new(SkillKind::Rhythmic),
            &mut |_| {},
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("is `t` in seconds?"), "dt {dt}: {e}");
        assert!(!e.contains("Savitzky"), "{e}");
    }
}

/// The error `learn` gives for `opts` on a plain take (it must refuse them).
fn refusal(opts: &LearnOptions) -> String {
    learn(&[line_demo(0.01, 0.05)], opts, &mut |_| {})
        .unwrap_err()
        .to_string()
}

#[test]
fn em_dmp_paper_refuses_settings_that_are_not_the_papers() {
    let mut opts = LearnOptions::paper();
    opts.gains = Gains::default();
    let e = refusal(&opts);
    assert!(e.contains("em-dmp-paper fixes the gains"), "{e}");
}

#[test]
fn rhythmic_skills_encode_the_mean_path_and_the_paper_refuses_it() {
    use reprise_learn::{ForcingTargets, SkillKind};
    assert_eq!(
        LearnOptions::new(SkillKind::Rhythmic).forcing,
        ForcingTargets::MEAN_PATH
    );
    assert_eq!(
        LearnOptions::new(SkillKind::Discrete).forcing,
        ForcingTargets::EachTake
    );
    let mut opts = LearnOptions::paper();
    opts.forcing = ForcingTargets::MEAN_PATH;
    let e = refusal(&opts);
    assert!(e.contains("forcing targets"), "{e}");
    // Out-of-range settings name what is wrong.
    let opts = LearnOptions {
        forcing: ForcingTargets::MeanPath {
            bandwidth_s: 0.0,
            component_spacing_s: 0.1,
            local_quadratic: true,
            even_phase_rows: true,
            least_squares_forcing: true,
            robust_scale: None,
        },
        ..LearnOptions::default()
    };
    let e = refusal(&opts);
    assert!(e.contains("mean-path bandwidth"), "{e}");
    for c in [0.0, -1.0, 11.0, f64::NAN] {
        let mut opts = LearnOptions::default();
        if let ForcingTargets::MeanPath { robust_scale, .. } = &mut opts.forcing {
            *robust_scale = Some(c);
        }
        let e = refusal(&opts);
        assert!(e.contains("robust scale"), "{c}: {e}");
    }
    // Settings recorded before the robust average, the least-squares regression and the rows
    // even in phase read back as what they were learned with.
    let old: ForcingTargets = serde_json::from_str(
        r#"{"MeanPath":{"bandwidth_s":0.03,"component_spacing_s":0.1,"local_quadratic":true}}"#,
    )
    .unwrap();
    assert_eq!(
        old,
        ForcingTargets::MeanPath {
            bandwidth_s: 0.03,
            component_spacing_s: 0.1,
            local_quadratic: true,
            even_phase_rows: false,
            least_squares_forcing: false,
            robust_scale: None,
        }
    );
}

#[test]
fn rhythmic_skills_align_on_direction_and_realign_and_the_paper_refuses_both() {
    use reprise_learn::{AlignOn, SkillKind};
    let rhythmic = LearnOptions::new(SkillKind::Rhythmic);
    assert_eq!(rhythmic.em.align_on, AlignOn::PositionsAndDirection);
    assert_eq!(rhythmic.realign_passes, 2);
    let discrete = LearnOptions::new(SkillKind::Discrete);
    assert_eq!(discrete.em.align_on, AlignOn::Everything);
    assert_eq!(discrete.realign_passes, 0);
    let paper = LearnOptions::paper();
    assert_eq!(paper.em.align_on, AlignOn::Everything);
    assert_eq!(paper.realign_passes, 0);
    let mut opts = LearnOptions::paper();
    opts.em.align_on = AlignOn::PositionsAndDirection;
    let e = refusal(&opts);
    assert!(e.contains("alignment features"), "{e}");
    let mut opts = LearnOptions::paper();
    opts.realign_passes = 1;
    let e = refusal(&opts);
    assert!(e.contains("realignment"), "{e}");
    // Settings recorded before these options existed read back as what they were learned with.
    let mut json: serde_json::Value = serde_json::to_value(&rhythmic).unwrap();
    json.as_object_mut().unwrap().remove("realign_passes");
    json["em"].as_object_mut().unwrap().remove("align_on");
    let old: LearnOptions = serde_json::from_value(json).unwrap();
    assert_eq!(old.em.align_on, AlignOn::Everything);
    assert_eq!(old.realign_passes, 0);
}
