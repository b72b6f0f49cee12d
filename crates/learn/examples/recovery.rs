//! Phase recovery and reproduction error on synthetic four-hole takes with known phase, for our
//! defaults and the paper's variants (the table in docs/method.md).
//!
//! `cargo run --release -p reprise-learn --example recovery [-- SEEDS]`
#![allow(clippy::unwrap_used, clippy::expect_used)]

use reprise_learn::synth::{draw_takes, evaluate, sample_takes, SynthOptions};
use reprise_learn::{
    learn, ComponentChoice, GlobalAlignment, LearnOptions, ModelForm, PhaseUpdate,
};

fn variants() -> Vec<(&'static str, LearnOptions)> {
    let ours = LearnOptions::default();
    let paper = LearnOptions::paper();
    let mut per_dof = ours.clone();
    per_dof.em.model = ModelForm::PerDof;
    let mut per_sample = ours.clone();
    per_sample.em.update = PhaseUpdate::Expectation {
        monotone_projection: false,
    };
    let mut per_sample_proj = ours.clone();
    per_sample_proj.em.update = PhaseUpdate::Expectation {
        monotone_projection: true,
    };
    let mut no_align = ours.clone();
    no_align.em.alignment = GlobalAlignment::None;
    let mut k20 = ours.clone();
    k20.em.components = ComponentChoice::Fixed(20);
    vec![
        ("default (joint, align, path, BIC K)", ours),
        ("default, K = 20", k20),
        ("default, no global alignment", no_align),
        ("default, per-DOF models", per_dof),
        ("default, per-sample update", per_sample),
        ("default, per-sample + monotone proj.", per_sample_proj),
        ("paper (per-DOF, per-sample, K=20, fixed n)", paper),
    ]
}

fn main() {
    let seeds: u64 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(5);
    println!("| variant | phase RMS, rad (median over {seeds} seeds) | worst seed | reproduction RMS, mm (median) | K |");
    println!("|---|---|---|---|---|");
    for (name, opts) in variants() {
        let mut ph = Vec::new();
        let mut rep = Vec::new();
        let mut ks = Vec::new();
        for seed in 0..seeds {
            let takes = draw_takes(&SynthOptions::default(), seed);
            let demos = sample_takes(&takes, 100.0, seed).unwrap();
            let l = learn(&demos, &opts, &mut |_| {}).unwrap();
            let r = evaluate(&takes, &l.skill, &l.report).unwrap();
            ph.push(r.phase_rms_rad);
            rep.push(r.reproduction_rms_m * 1000.0);
            ks.push(l.report.components[0]);
        }
        let med = |v: &mut Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        };
        let worst = ph.iter().copied().fold(0.0, f64::max);
        println!(
            "| {name} | {:.3} | {:.3} | {:.1} | {:?} |",
            med(&mut ph),
            worst,
            med(&mut rep),
            ks
        );
    }
}
