//! One skill-executor tick: the learned skill's DMP step (canonical system, GMR of the forcing
//! term, transformation system) plus the impedance command and the haptic guidance force — the
//! per-tick cost of executing a skill. Target: under 1 µs.
//!
//! Data: the skill learned (default options) from four synthetic 15 s rhythmic takes at 1 kHz
//! (`reprise_learn::synth`, the `speed` example's set), executed open-ended (no cycle target);
//! and, for comparison, the analytic circle primitive.
//!
//! `cargo bench -p reprise-runtime --bench executor`
#![allow(clippy::unwrap_used, clippy::expect_used)]

use criterion::{criterion_group, criterion_main, Criterion};
use reprise_hal::{DeviceInfo, MasterState, SlaveState, Vec3};
use reprise_learn::synth::{draw_takes, sample_takes, SynthOptions};
use reprise_learn::{learn, LearnOptions};
use reprise_runtime::controller::Controller;
use reprise_runtime::executor::{Circle, ExecutorConfig, LearnedSkill, Primitive, SkillExecutor};
use reprise_runtime::{Events, TickInput};
use std::hint::black_box;

fn input(k: u64, slave: Vec3) -> TickInput {
    TickInput {
        tick: k,
        t_s: k as f64 * 1e-3,
        dt_s: 1e-3,
        master: MasterState::default(),
        slave: SlaveState {
            position_m: slave,
            ..SlaveState::default()
        },
        master_fresh: true,
        slave_fresh: true,
    }
}

fn bench_one(c: &mut Criterion, name: &str, primitive: Box<dyn Primitive + Send>, start: Vec3) {
    let (s, m) = (
        DeviceInfo::phantom_premium_15a("s", "t"),
        DeviceInfo::phantom_omni("m", "t"),
    );
    let mut ex = SkillExecutor::new(&ExecutorConfig::default(), primitive, &s, &m).unwrap();
    ex.set_cycles(None);
    let mut inp = input(0, start);
    ex.engage(&inp);
    let mut ev = Events::default();
    c.bench_function(name, |b| {
        b.iter(|| {
            inp.tick += 1;
            let out = ex.tick(black_box(&inp), &mut ev);
            black_box(out.master.force_n.x)
        })
    });
}

fn bench(c: &mut Criterion) {
    let so = SynthOptions {
        clipped: vec![false],
        speed_range: (10.0 / 15.0, 10.0 / 15.0),
        ..SynthOptions::default()
    };
    let demos = sample_takes(&draw_takes(&so, 1), 1000.0, 1).unwrap();
    let learned = learn(&demos, &LearnOptions::default(), &mut |_| {}).unwrap();
    let x0 = demos[0].position(0).unwrap();
    let start = Vec3::new(x0[0], x0[1], x0[2]);
    bench_one(
        c,
        "executor_tick: learned skill (K from learn, 3 DOF)",
        Box::new(LearnedSkill::new(&learned.skill).unwrap()),
        start,
    );
    let circle = Circle::horizontal(Vec3::new(0.0, -0.03, 0.0), 0.03, 1.0);
    let start = circle.reference(0.5).0;
    bench_one(c, "executor_tick: analytic circle", Box::new(circle), start);
}

criterion_group!(benches, bench);
criterion_main!(benches);
