//! Phase recovery on synthetic four-hole takes with known phase: warped, starting above other
//! holes, two of three clipped to 40–70 %, smooth spatial wander. The default must recover the
//! phases within 0.1 rad RMS and reproduce a cycle within a few mm; the paper's form, run on the
//! same data, is printed beside it (full table: `cargo run --release -p reprise-learn --example
//! recovery`, docs/method.md).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use reprise_learn::synth::{draw_takes, evaluate, sample_takes, SynthOptions};
use reprise_learn::{learn, LearnOptions};

#[test]
fn default_phase_em_recovers_phases_of_shifted_and_clipped_takes() {
    let seed = 2;
    let takes = draw_takes(&SynthOptions::default(), seed);
    assert!(takes[1].span < 0.71 && takes[3].span < 0.71 && takes[2].start_phase > 3.0);
    let demos = sample_takes(&takes, 100.0, seed).unwrap();
    let ours = learn(&demos, &LearnOptions::default(), &mut |_| {}).unwrap();
    let r = evaluate(&takes, &ours.skill, &ours.report).unwrap();
    println!(
        "default: phase RMS {:.3} rad (per take {:?}), max {:.3}; reproduction RMS {:.2} mm; K {:?}",
        r.phase_rms_rad,
        r.phase_rms_per_take_rad,
        r.phase_max_rad,
        r.reproduction_rms_m * 1e3,
        ours.report.components
    );
    assert!(r.phase_rms_rad <= 0.1, "phase RMS {}", r.phase_rms_rad);
    for e in &r.phase_rms_per_take_rad {
        assert!(*e <= 0.1, "a take's phase RMS {e}");
    }
    assert!(
        r.reproduction_rms_m <= 0.003,
        "reproduction RMS {} m",
        r.reproduction_rms_m
    );
    // The estimated spans say which takes were partial.
    let spans: Vec<f64> = ours.report.takes.iter().map(|t| t.spans[0].span).collect();
    for (s, t) in spans.iter().zip(&takes) {
        assert!((s - t.span).abs() < 0.06, "span {s} vs true {}", t.span);
    }
}

#[test]
fn the_papers_form_fails_where_the_default_succeeds() {
    let seed = 2;
    let takes = draw_takes(&SynthOptions::default(), seed);
    let demos = sample_takes(&takes, 100.0, seed).unwrap();
    let paper = learn(&demos, &LearnOptions::paper(), &mut |_| {}).unwrap();
    let r = evaluate(&takes, &paper.skill, &paper.report).unwrap();
    println!(
        "paper: phase RMS {:.3} rad, reproduction RMS {:.2} mm",
        r.phase_rms_rad,
        r.reproduction_rms_m * 1e3
    );
    // Stuck near the linear initial phase: errors of a sizeable fraction of a cycle.
    assert!(
        r.phase_rms_rad > 0.5,
        "paper's form unexpectedly recovered the phase: {}",
        r.phase_rms_rad
    );
}
