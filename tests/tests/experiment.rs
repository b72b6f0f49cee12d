//! `reprise experiment` in small (issue 7): one seed, two short takes, experiments 1 and 3, two
//! methods — the whole path (recording by teleoperation through the runtime, learning, running
//! through the supervisor, scoring, figures) in seconds, and deterministic for a seed.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use reprise_cell::experiment::{self, ExperimentOptions};
use reprise_learn::Method;

fn small(out: &std::path::Path) -> ExperimentOptions {
    ExperimentOptions {
        experiments: vec![1, 3],
        methods: vec![Method::EmDmp, Method::DtwGmr],
        seeds: 1,
        first_seed: 3,
        takes: 2,
        cycle_period_s: 4.0,
        run_cycles: 1,
        out_dir: out.to_path_buf(),
        figures: true,
        keep_logs: false,
    }
}

#[test]
fn a_small_experiment_runs_end_to_end_and_is_deterministic_for_a_seed() {
    let dir = tempfile::tempdir().unwrap();
    let a = experiment::run(&small(&dir.path().join("a")), &mut |_| {}).unwrap();
    assert_eq!(a.trials.len(), 2);
    for t in &a.trials {
        assert_eq!(t.takes.len(), 2);
        assert_eq!(t.methods.len(), 2);
        for m in &t.methods {
            assert!(m.error.is_none(), "{}: {:?}", m.method, m.error);
            assert!(m.holes <= 4);
            assert!(m.phase_rms_rad.is_some_and(|e| e.is_finite()), "{m:?}");
        }
    }
    // Experiment 3 clips every take but the reference (the last) to 40–70 %.
    let e3 = a.trials.iter().find(|t| t.experiment == 3).unwrap();
    assert!((0.4..=0.7).contains(&e3.takes[0].kept_fraction));
    assert_eq!(e3.takes[1].kept_fraction, 1.0);
    let (json, md) = experiment::write_outputs(&a, &dir.path().join("a")).unwrap();
    assert!(json.exists() && md.exists());
    assert!(dir.path().join("a/figures/exp1-takes.svg").exists());
    assert!(dir.path().join("a/figures/exp1-reproductions.svg").exists());
    let b = experiment::run(
        &ExperimentOptions {
            figures: false,
            ..small(&dir.path().join("b"))
        },
        &mut |_| {},
    )
    .unwrap();
    assert_eq!(a.trials, b.trials, "same seed, same results");
}
