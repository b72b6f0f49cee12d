//! Alignment at landmarks and reproduction fidelity on the harder synthetic takes
//! ([`SynthOptions::realistic`]: segments timed independently, uneven hovers, clipped takes from
//! other holes), for the alignment variants (the table in docs/method.md).
//!
//! `cargo run --release -p reprise-learn --example fidelity [-- SEEDS [RATE_HZ]]`; the set is
//! chosen by `SYNTH=default` (the recovery set), `plain`, `nohover`, `noseg` (parts of the
//! harder set), `lowwander` (the harder set with the recovery set's 0.7 mm wander) or `one` (the
//! reference alone); unset: the harder set. `ONLY=N` runs the first N variants, `PICK=a,b` the
//! variants whose names contain `a` or `b`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use reprise_learn::synth::{
    draw_takes, evaluate, landmarks_and_fidelity, sample_takes, SynthOptions,
};
use reprise_learn::{learn, AlignOn, ComponentChoice, ForcingTargets, LearnOptions, PhaseUpdate};

/// The mean path's kernel set to `bandwidth_s`.
fn kernel(f: &mut ForcingTargets, bandwidth: f64) {
    if let ForcingTargets::MeanPath { bandwidth_s, .. } = f {
        *bandwidth_s = bandwidth;
    }
}

/// The mean path's encoding settings changed where given: rows even in phase, the
/// least-squares regression, the robust scale.
fn encoding(
    f: &mut ForcingTargets,
    even: Option<bool>,
    least_squares: Option<bool>,
    robust: Option<Option<f64>>,
) {
    if let ForcingTargets::MeanPath {
        even_phase_rows,
        least_squares_forcing,
        robust_scale,
        ..
    } = f
    {
        *even_phase_rows = even.unwrap_or(*even_phase_rows);
        *least_squares_forcing = least_squares.unwrap_or(*least_squares_forcing);
        *robust_scale = robust.unwrap_or(*robust_scale);
    }
}

fn variants() -> Vec<(&'static str, LearnOptions)> {
    let ours = LearnOptions::default();
    let mut each = ours.clone();
    each.forcing = ForcingTargets::EachTake;
    // Our mean path with some of its settings changed.
    let mean_path = |change: &dyn Fn(&mut ForcingTargets)| {
        let mut o = ours.clone();
        change(&mut o.forcing);
        o
    };
    let mut positions = ours.clone();
    positions.em.align_on = AlignOn::Positions;
    let mut em_only = ours.clone();
    em_only.realign_passes = 0;
    let mut everything = ours.clone();
    everything.em.align_on = AlignOn::Everything;
    let mut before = everything.clone();
    before.realign_passes = 0;
    let mut one_pass = ours.clone();
    one_pass.realign_passes = 1;
    let mut three_passes = ours.clone();
    three_passes.realign_passes = 3;
    let mut smooth_08 = ours.clone();
    smooth_08.smooth.window_s = 0.08;
    let mut rate_100 = ours.clone();
    rate_100.time_base = reprise_learn::TimeBase::CommonRate { rate_hz: 100.0 };
    let mut retime = each.clone();
    retime.retime_forcing = true;
    let mut retime_k = retime.clone();
    retime_k.em.components = ComponentChoice::Bic {
        min: 40,
        max: 80,
        step: 20,
    };
    let with_update = |o: &LearnOptions, g: usize, v: f64| {
        let mut o = o.clone();
        if let PhaseUpdate::MonotonePath {
            grid, max_speed, ..
        } = &mut o.em.update
        {
            *grid = g;
            *max_speed = v;
        }
        o
    };
    let mut smooth_2 = ours.clone();
    smooth_2.em.path_smooth = 2;
    let mut realign_3x = ours.clone();
    realign_3x.realign_max_speed = None;
    let mut k100 = retime_k.clone();
    k100.em.components = ComponentChoice::Fixed(100);
    vec![
        ("default", ours.clone()),
        ("each take's own forcing terms", each),
        ("path smoothing ±2 samples (before)", smooth_2),
        ("realignment speed bound 3x (before)", realign_3x),
        ("no realignment on the mean path", em_only),
        ("one realignment pass", one_pass),
        ("three realignment passes", three_passes),
        ("smoothing window 0.08 s", smooth_08),
        ("learning grid 100 Hz", rate_100),
        ("phase-EM on forcing terms and positions", everything),
        ("both (the default before)", before),
        (
            "mean path, one component per 0.05 s",
            mean_path(&|f| {
                if let ForcingTargets::MeanPath {
                    component_spacing_s,
                    ..
                } = f
                {
                    *component_spacing_s = 0.05;
                }
            }),
        ),
        ("mean path, 15 ms kernel", mean_path(&|f| kernel(f, 0.015))),
        ("mean path, 45 ms kernel", mean_path(&|f| kernel(f, 0.045))),
        ("mean path, 60 ms kernel", mean_path(&|f| kernel(f, 0.06))),
        (
            "mean path, local line",
            mean_path(&|f| {
                if let ForcingTargets::MeanPath {
                    local_quadratic, ..
                } = f
                {
                    *local_quadratic = false;
                }
            }),
        ),
        (
            "the takes' mean, not a robust average",
            mean_path(&|f| encoding(f, None, None, Some(None))),
        ),
        (
            "robust scale 1",
            mean_path(&|f| encoding(f, None, None, Some(Some(1.0)))),
        ),
        (
            "regression by likelihood alone",
            mean_path(&|f| encoding(f, None, Some(false), None)),
        ),
        (
            "encoding rows at the samples",
            mean_path(&|f| encoding(f, Some(false), None, None)),
        ),
        (
            "mean, rows at the samples, likelihood alone (before)",
            mean_path(&|f| encoding(f, Some(false), Some(false), Some(None))),
        ),
        ("phase-EM on positions only", positions),
        ("re-timed forcing terms", retime),
        ("re-timed, BIC over 40..80", retime_k.clone()),
        ("+ K = 100", k100),
        ("+ speed bound 10x", with_update(&retime_k, 256, 10.0)),
        ("+ grid 1024", with_update(&retime_k, 1024, 3.0)),
        ("paper", LearnOptions::paper()),
    ]
}

fn main() {
    let mut args = std::env::args().skip(1);
    let seeds: u64 = args.next().and_then(|s| s.parse().ok()).unwrap_or(5);
    let rate: f64 = args.next().and_then(|s| s.parse().ok()).unwrap_or(100.0);
    println!("| variant | dip-bottom phase RMS, rad (median, worst) | phase RMS, rad (median) | reproduction vs median of takes, mm (median, worst) | worst dip error, mm (median, worst) |");
    println!("|---|---|---|---|---|");
    let only: usize = std::env::var("ONLY")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(usize::MAX);
    let pick = std::env::var("PICK").ok();
    for (name, opts) in variants().into_iter().take(only).filter(|(n, _)| {
        pick.as_deref()
            .is_none_or(|p| p.split(',').any(|p| n.contains(p)))
    }) {
        let (mut lm, mut ph, mut rms, mut dip) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for seed in 0..seeds {
            let mut so = SynthOptions::realistic();
            match std::env::var("SYNTH").as_deref() {
                Ok("nohover") => so.hover_factor_max = 1.0,
                Ok("noseg") => so.segment_spread = 0.0,
                Ok("plain") => {
                    so.hover_factor_max = 1.0;
                    so.segment_spread = 0.0;
                }
                Ok("one") => so.takes = 1,
                Ok("lowwander") => so.wander_m = 0.0007,
                Ok("default") => so = SynthOptions::default(),
                _ => {}
            }
            let takes = draw_takes(&so, seed);
            let demos = sample_takes(&takes, rate, seed).unwrap();
            let started = std::time::Instant::now();
            let l = learn(&demos, &opts, &mut |_| {}).unwrap();
            let secs = started.elapsed().as_secs_f64();
            let r = evaluate(&takes, &l.skill, &l.report).unwrap();
            let (e, f) = landmarks_and_fidelity(&demos, &l).unwrap();
            eprintln!(
                "{name} seed {seed}: landmark {:?} phase {:.3} fidelity {:.2} mm dips {:?} mm K {:?} ({secs:.2} s)",
                e.map(|e| (e.bottom_rms_rad, e.dips)),
                r.phase_rms_rad,
                f.rms * 1e3,
                f.dip_errors.iter().map(|d| (d * 1e4).round() / 10.0).collect::<Vec<_>>(),
                l.report.components
            );
            lm.push(e.map_or(f64::NAN, |e| e.bottom_rms_rad));
            ph.push(r.phase_rms_rad);
            rms.push(f.rms * 1e3);
            dip.push(f.worst_dip() * 1e3);
        }
        let stat = |v: &mut Vec<f64>| {
            v.sort_by(f64::total_cmp);
            (v[v.len() / 2], v[v.len() - 1])
        };
        let (a, b) = stat(&mut lm);
        let (c, _) = stat(&mut ph);
        let (d, e) = stat(&mut rms);
        let (f, g) = stat(&mut dip);
        println!("| {name} | {a:.3}, {b:.3} | {c:.3} | {d:.2}, {e:.2} | {f:.2}, {g:.2} |");
    }
}
