//! The 1 kHz hot path does not allocate: counted with a global allocator.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use reprise_learn::synth::{draw_takes, sample_takes, SynthOptions};
use reprise_learn::{
    learn, ComponentChoice, LearnOptions, SkillKind, SkillStepper, StartPhaseMethod,
};
use reprise_test_support::{count_allocations, CountingAlloc};

#[global_allocator]
static GLOBAL: CountingAlloc = CountingAlloc;

#[test]
fn stepping_reset_and_start_phase_inference_do_not_allocate() {
    let takes = draw_takes(
        &SynthOptions {
            takes: 2,
            ..SynthOptions::default()
        },
        4,
    );
    let demos = sample_takes(&takes, 50.0, 4).unwrap();
    let mut opts = LearnOptions::default();
    opts.em.components = ComponentChoice::Fixed(20);
    let skill = learn(&demos, &opts, &mut |_| {}).unwrap().skill;
    let mut st = SkillStepper::new(&skill).unwrap();
    let x = skill.reference_start.clone();
    let v = vec![0.0; 3];
    let (sum, n) = count_allocations(|| {
        let s0 = st.infer_start_phase(&x, None, StartPhaseMethod::Posterior);
        let s1 = st.infer_start_phase(&x, Some(&v), StartPhaseMethod::LeastAcceleration);
        st.reset(s0, &x, &v).unwrap();
        let mut sum = s1;
        for i in 0..5000 {
            let measured = if i % 2 == 0 {
                Some((x.as_slice(), v.as_slice()))
            } else {
                None
            };
            let out = st.step(1e-3, measured);
            sum += out.x[0] + out.phase;
        }
        sum
    });
    assert!(sum.is_finite());
    assert_eq!(n, 0, "allocations on the hot path");

    // A discrete skill moved to a new start and goal: the rotation and its inverse are
    // computed in place, and stepping with the full scaling matrix allocates nothing either.
    let mut dopts = LearnOptions::new(SkillKind::Discrete);
    dopts.em.components = ComponentChoice::Fixed(10);
    let dskill = learn(&demos[..1], &dopts, &mut |_| {}).unwrap().skill;
    let mut ds = SkillStepper::new(&dskill).unwrap();
    let start: Vec<f64> = dskill.reference_start.iter().map(|x| x + 0.01).collect();
    let goal: Vec<f64> = dskill.dmp.goal.iter().rev().copied().collect();
    let (sum, n) = count_allocations(|| {
        ds.set_goal(&goal, Some(&start)).unwrap();
        let s0 = ds.infer_start_phase(&start, None, StartPhaseMethod::Posterior);
        ds.reset(s0.max(0.5), &start, &v).unwrap();
        let mut sum = 0.0;
        for _ in 0..2000 {
            sum += ds.step(1e-3, None).x[0];
        }
        sum
    });
    assert!(sum.is_finite());
    assert_eq!(n, 0, "allocations moving the goal or stepping");
}
