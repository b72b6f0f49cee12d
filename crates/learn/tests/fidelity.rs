//! Alignment at landmarks and reproduction fidelity on synthetic takes (shifted starts, clipped
//! takes, smooth warps): every take's dip bottoms must land on the reference's phase within
//! 0.02 rad RMS, and the reproduced cycle (after its start transient) must follow the
//! phase-aligned median of the takes. Full table over seeds and the harder set:
//! `cargo run --release -p reprise-learn --example fidelity` (docs/method.md).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use reprise_learn::synth::{draw_takes, landmarks_and_fidelity, sample_takes, SynthOptions};
use reprise_learn::{learn, ForcingTargets, LearnOptions};

#[test]
fn dips_of_every_take_land_on_the_reference_phase_and_the_reproduction_follows_the_takes() {
    let seed = 2;
    let takes = draw_takes(&SynthOptions::default(), seed);
    let demos = sample_takes(&takes, 100.0, seed).unwrap();
    let l = learn(&demos, &LearnOptions::default(), &mut |_| {}).unwrap();
    let (e, f) = landmarks_and_fidelity(&demos, &l).unwrap();
    let e = e.unwrap();
    println!(
        "landmark {e:?}; reproduction vs median {:.2} mm, dips {:?} mm, K {:?}",
        f.rms * 1e3,
        f.dip_errors.iter().map(|v| v * 1e3).collect::<Vec<_>>(),
        l.report.components
    );
    assert!(e.dips >= 6, "too few dips compared: {e:?}");
    assert!(e.bottom_rms_rad <= 0.02, "dip bottoms off: {e:?}");
    assert!(f.dip_errors.len() >= 8, "two cycles of four dips");
    // The goals: 1.5 mm RMS from the takes' median (measured 0.46 mm on this seed) and every
    // dip within 1.5 mm of the takes' median depth (measured within 0.2 mm).
    assert!(f.rms <= 0.0015, "reproduction RMS {} m", f.rms);
    assert!(
        f.worst_dip() <= 0.0015,
        "dip depth error {} m",
        f.worst_dip()
    );
}

/// The harder set (segments timed independently, uneven hovers, clipped takes from other holes):
/// phase-EM alone leaves dips of some takes at another phase than the reference's; realigning on
/// the takes' mean path brings them back (docs/method.md, "Realigning on the mean path"). The
/// skill then follows the takes' robust average with its regression fitted to it, so every dip
/// goes as deep as the takes' median.
#[test]
fn on_the_harder_set_realigning_on_the_mean_path_brings_every_dip_onto_the_reference_phase() {
    let seed = 2;
    let takes = draw_takes(&SynthOptions::realistic(), seed);
    let demos = sample_takes(&takes, 100.0, seed).unwrap();
    let learned = |opts: &LearnOptions| {
        let l = learn(&demos, opts, &mut |_| {}).unwrap();
        let (e, f) = landmarks_and_fidelity(&demos, &l).unwrap();
        (e.unwrap(), f)
    };
    let ours = LearnOptions::default();
    let mut em_only = ours.clone();
    em_only.realign_passes = 0;
    // The takes' mean, encoded by likelihood alone from rows at the takes' samples.
    let mut mean_likelihood = ours.clone();
    if let ForcingTargets::MeanPath {
        even_phase_rows,
        least_squares_forcing,
        robust_scale,
        ..
    } = &mut mean_likelihood.forcing
    {
        *even_phase_rows = false;
        *least_squares_forcing = false;
        *robust_scale = None;
    }
    let (e, f) = learned(&ours);
    let (e0, f0) = learned(&em_only);
    let (_, f1) = learned(&mean_likelihood);
    println!(
        "realigned: {e:?}, {:.2} mm; phase-EM only: {e0:?}, {:.2} mm",
        f.rms * 1e3,
        f0.rms * 1e3
    );
    assert!(e.dips >= 12, "too few dips compared: {e:?}");
    // Measured 0.010 rad against 0.094 rad without the realignment.
    assert!(e.bottom_rms_rad <= 0.02, "dip bottoms off: {e:?}");
    assert!(
        e0.bottom_rms_rad > 2.0 * e.bottom_rms_rad,
        "{e0:?} vs {e:?}"
    );
    // The 1.5 mm goals. Measured 0.71 mm RMS (1.38 with the mean encoded by likelihood alone,
    // 2.4 without the realignment) and every dip within 1.4 mm of the takes' median depth
    // (3.5 mm with the mean by likelihood alone).
    println!(
        "the mean by likelihood alone: {:.2} mm, worst dip {:.2} mm",
        f1.rms * 1e3,
        f1.worst_dip() * 1e3
    );
    assert!(f.rms <= 0.0015, "reproduction RMS {} m", f.rms);
    assert!(f.rms < f0.rms && f.rms < f1.rms);
    assert!(
        f.worst_dip() <= 0.0015,
        "dip depth error {} m",
        f.worst_dip()
    );
    assert!(f1.worst_dip() > 2.0 * f.worst_dip(), "{f1:?} vs {f:?}");
}
