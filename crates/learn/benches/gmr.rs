//! The per-tick cost of a skill: one GMR query, and one DMP step.
//!
//! - `gmr_query_k20_6out`: phase in, six outputs out, K = 20. Data: a 7-D mixture fitted to a
//!   noisy closed curve `[f1..f6](s)` over `s ∈ [0, 2π)`.
//! - `gmr_query_learned_k40_3out`: the executor's query — the forcing-term GMR (circular phase
//!   → 3 outputs) of the skill learned (default options, K = 40 chosen by the learner) from four
//!   synthetic 15 s rhythmic takes at 1 kHz (`reprise_learn::synth`, the executor bench's set).
//! - `skill_step_learned`: one `SkillStepper::step` of that skill (canonical system, the GMR
//!   above, transformation system), open loop.
//!
//! `cargo bench -p reprise-learn --bench gmr`
#![allow(clippy::unwrap_used, clippy::expect_used)]

use criterion::{criterion_group, criterion_main, Criterion};
use reprise_learn::synth::{draw_takes, sample_takes, SynthOptions};
use reprise_learn::{fit, learn, FitOptions, GmrQuery, LearnOptions, Reproduction, SkillStepper};
use std::hint::black_box;

fn curve_data(n: usize) -> Vec<f64> {
    let mut out = Vec::with_capacity(n * 7);
    for i in 0..n {
        let s = std::f64::consts::TAU * i as f64 / n as f64;
        for j in 0..6 {
            out.push(
                ((j + 1) as f64 * s).sin()
                    + 0.01 * ((i * 7919 + j * 104_729) % 1000) as f64 / 1000.0,
            );
        }
        out.push(s);
    }
    out
}

fn bench(c: &mut Criterion) {
    let data = curve_data(4000);
    let mut circ = vec![false; 7];
    circ[6] = true;
    let (gmm, _) = fit(
        &data,
        7,
        &circ,
        20,
        &FitOptions {
            max_iterations: 50,
            ..FitOptions::default()
        },
    )
    .unwrap();
    let q = GmrQuery::new(&gmm, 6, &[0, 1, 2, 3, 4, 5]).unwrap();
    let mut out = [0.0; 6];
    let mut s = 0.0;
    c.bench_function("gmr_query_k20_6out", |b| {
        b.iter(|| {
            s = (s + 0.001) % std::f64::consts::TAU;
            q.query(black_box(s), &mut out);
            black_box(out[0])
        })
    });

    let demos = sample_takes(&draw_takes(&SynthOptions::full_takes_15s(4), 1), 1000.0, 1).unwrap();
    let skill = learn(&demos, &LearnOptions::default(), &mut |_| {})
        .unwrap()
        .skill;
    assert_eq!(skill.model.reproduction, Reproduction::Dmp);
    let g = &skill.model.groups[0];
    let q = GmrQuery::new(&g.gmm, g.phase_dim, g.forcing_dims.as_ref().unwrap()).unwrap();
    let name = format!("gmr_query_learned_k{}_{}out", q.components(), q.n_outputs());
    let mut out = vec![0.0; q.n_outputs()];
    let mut s = 0.0;
    c.bench_function(&name, |b| {
        b.iter(|| {
            s = (s + 0.004) % std::f64::consts::TAU;
            q.query(black_box(s), &mut out);
            black_box(out[0])
        })
    });

    let mut st = SkillStepper::new(&skill).unwrap();
    st.reset(
        skill.reference_start_phase,
        &skill.reference_start,
        &skill.reference_start_velocity,
    )
    .unwrap();
    c.bench_function("skill_step_learned", |b| {
        b.iter(|| black_box(st.step(black_box(1e-3), None).phase))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
