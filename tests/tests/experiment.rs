//! `reprise experiment` in small: one seed, two short takes, experiments 1 and 3, two
//! methods — the whole path (recording by teleoperation through the runtime, learning, running
//! through the supervisor, scoring, figures) in seconds, and deterministic for a seed.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use reprise_cell::analysis::autonomous_runs;
use reprise_cell::experiment::{self, ExperimentOptions};
use reprise_learn::Method;
use reprise_runtime::log::read_log;
use reprise_sim::{score_trajectory, ScoreConfig, WorldConfig};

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
        keep_logs: true,
    }
}

/// The holes the skill of `method` entered in experiment `e`, scored again from its run log
/// (the frames in which the skill commanded the slave), independently of the experiment's own
/// bookkeeping.
fn holes_from_log(dir: &std::path::Path, e: u8, seed: u64, method: &str) -> usize {
    let log = read_log(&dir.join(format!("logs/exp{e}-seed{seed}-{method}.rlog"))).unwrap();
    let runs = autonomous_runs(&log.frames);
    assert_eq!(runs.len(), 1, "one hand-over per method run");
    let frames = &runs[0].frames;
    let t0 = frames[0].time_ns;
    let t: Vec<f64> = frames
        .iter()
        .map(|f| (f.time_ns - t0) as f64 * 1e-9)
        .collect();
    let p: Vec<_> = frames.iter().map(|f| f.slave.position_m).collect();
    score_trajectory(&t, &p, &WorldConfig::default(), &ScoreConfig::default())
        .unwrap()
        .distinct_holes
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
            // The score reported is the one the run's log gives, and it agrees with the entry
            // order and the per-hole margins it comes with.
            let from_log = holes_from_log(&dir.path().join("a"), t.experiment, t.seed, &m.method);
            assert_eq!(m.holes, from_log, "{}: reported vs log", m.method);
            let mut distinct = m.order.clone();
            distinct.sort_unstable();
            distinct.dedup();
            assert_eq!(m.holes, distinct.len(), "{m:?}");
            assert_eq!(
                m.holes,
                m.hole_margin_m.iter().filter(|x| **x > 0.0).count()
            );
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

/// One `em-dmp` trial of `experiment` at `seed`, which must complete and enter all four holes at
/// least 3 mm beyond the insertion threshold with its dip bottoms within 0.02 rad of the
/// reference's; its result.
fn em_dmp_trial_holds(experiment: u8, seed: u64) -> reprise_cell::experiment::MethodResult {
    let dir = tempfile::tempdir().unwrap();
    let opts = ExperimentOptions {
        experiments: vec![experiment],
        methods: vec![Method::EmDmp],
        seeds: 1,
        first_seed: seed,
        out_dir: dir.path().to_path_buf(),
        figures: false,
        keep_logs: false,
        ..ExperimentOptions::default()
    };
    let r = experiment::run(&opts, &mut |_| {}).unwrap();
    let m = &r.trials[0].methods[0];
    println!(
        "holes {}, shallowest {:?} m, landmark {:?} rad, fidelity {:?} m, worst dip {:?} m",
        m.holes,
        m.shallowest_depth_margin_m,
        m.landmark_rms_rad,
        m.fidelity_rms_m,
        m.fidelity_worst_dip_m
    );
    assert!(m.error.is_none() && m.completed, "{m:?}");
    assert_eq!(m.holes, 4);
    assert!(m.shallowest_depth_margin_m.unwrap() >= 0.003, "{m:?}");
    assert!(m.landmark_rms_rad.unwrap() <= 0.02, "{m:?}");
    m.clone()
}

/// Experiment 4 (realistic mix), seed 1: three of the five takes start above a hole and go down
/// into it within their first second. Aligned on forcing terms and positions alone, the path
/// search used to hold those takes at one phase through their whole first dip, so the dip
/// hardly counted in the mean path and the skill entered one hole only 2.4 mm deep (and,
/// learned from the same takes as CSV, missed it). Aligned on position and direction and
/// realigned on the mean path, every dip lands on the reference's phase. The reproduction
/// follows the takes' phase-aligned median within 1.5 mm RMS and every dip within 1.5 mm of
/// their median depth: measured 1.0 mm and 0.4 mm (with the takes' mean encoded by likelihood
/// alone from rows at their samples, 2.1 mm RMS and one dip 3.1 mm shallow).
#[test]
fn realistic_takes_that_dip_right_at_their_start_keep_their_dips() {
    let m = em_dmp_trial_holds(4, 1);
    assert!(m.fidelity_rms_m.unwrap() <= 0.0015, "{m:?}");
    assert!(m.fidelity_worst_dip_m.unwrap() <= 0.0015, "{m:?}");
}

/// Experiment 2, seed 34: the four takes last 4.7, 6.7, 8.4 and 11.4 s (the reference), so the
/// fastest runs about 2.4× the reference's pace, faster still within its segments. With the
/// realignment's speed bound at phase-EM's 3×, its dips stayed 0.129 rad (RMS) off the
/// reference's; at 4× (the default) they land on it: measured 0.007 rad, 8.6 mm beyond the
/// insertion threshold. The reproduction follows the takes' phase-aligned median within
/// 0.65 mm RMS and its dips the takes' median depth within 0.3 mm (the goals: 1.5 mm).
#[test]
fn a_take_much_faster_than_the_reference_lands_its_dips_on_the_reference_phase() {
    let m = em_dmp_trial_holds(2, 34);
    assert!(m.fidelity_rms_m.unwrap() <= 0.0015, "{m:?}");
    assert!(m.fidelity_worst_dip_m.unwrap() <= 0.0015, "{m:?}");
}
