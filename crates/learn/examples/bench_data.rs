//! Writes the data sets of the comparison harness (`bench/run.sh`) to a directory, so that the
//! Python references and `bench_ours` run on the same bytes.
//!
//! `cargo run --release -p reprise-learn --example bench_data -- bench/data`
//!
//! Files (raw little-endian `f64`, row-major; shapes in `manifest.json`):
//! - `em_n{N}_d{D}.f64`: N × D, a noisy closed curve with the phase as the last (circular)
//!   dimension — the shape of phase-EM's data, the same curve as `benches/em.rs` — and
//!   `em_n{N}_d{D}_init.json`: a K = 20 model after 5 EM iterations from k-means++ (the warm
//!   start every implementation times its iterations from).
//! - `gmr_model.json`: a 7-D, K = 20 model (6 outputs, phase input last) as in `benches/gmr.rs`,
//!   and `gmr_phases.f64`: 1 000 query phases.
//! - `dtw_a_{n}.f64`, `dtw_b_{n}.f64`: two 3-D series of n samples as in `benches/dtw.rs`.
//! - `take{i}.csv`: four 15 s rhythmic takes at 1 kHz (the `speed` example's set).
//! - `dmp_demo.f64`: one 1 s cycle of the nominal 3-D peg-in-hole path at 1 kHz (1 001 × 3),
//!   what the discrete DMP of movement_primitives imitates.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use anyhow::{Context, Result};
use reprise_learn::synth::{draw_takes, nominal, sample_takes, SynthOptions};
use reprise_learn::{fit, FitOptions};
use serde_json::json;
use std::path::Path;

pub const EM_NS: [usize; 3] = [4000, 16000, 64000];
pub const EM_DS: [usize; 2] = [3, 7];
pub const DTW_NS: [usize; 3] = [1000, 4000, 8000];

fn curve_data(n: usize, d: usize, noise: f64) -> Vec<f64> {
    let mut out = Vec::with_capacity(n * d);
    for i in 0..n {
        let s = std::f64::consts::TAU * i as f64 / n as f64;
        for j in 0..d - 1 {
            out.push(
                ((j + 1) as f64 * s).sin()
                    + noise * ((i * 7919 + j * 104_729) % 1000) as f64 / 1000.0,
            );
        }
        out.push(s);
    }
    out
}

fn dtw_take(n: usize, warp: f64, offset: f64) -> Vec<f64> {
    use std::f64::consts::PI;
    (0..n)
        .flat_map(|i| {
            let u = i as f64 / n as f64;
            let phi = u + warp * (2.0 * PI * u).sin() / (2.0 * PI);
            let a = 2.0 * PI * phi;
            [
                0.05 * a.cos() + offset,
                0.03 * (2.0 * a).sin(),
                0.02 * (3.0 * a).cos().max(0.0),
            ]
        })
        .collect()
}

fn write_f64(path: &Path, v: &[f64]) -> Result<()> {
    let bytes: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
    std::fs::write(path, bytes).with_context(|| format!("writing {}", path.display()))
}

fn main() -> Result<()> {
    let dir = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "bench/data".into());
    let dir = Path::new(&dir);
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut em = Vec::new();
    for &d in &EM_DS {
        for &n in &EM_NS {
            let data = curve_data(n, d, 0.05);
            let mut circ = vec![false; d];
            circ[d - 1] = true;
            let (init, _) = fit(
                &data,
                d,
                &circ,
                20,
                &FitOptions {
                    max_iterations: 5,
                    ..FitOptions::default()
                },
            )?;
            let stem = format!("em_n{n}_d{d}");
            write_f64(&dir.join(format!("{stem}.f64")), &data)?;
            std::fs::write(
                dir.join(format!("{stem}_init.json")),
                serde_json::to_string(&init)?,
            )?;
            em.push(
                json!({"n": n, "d": d, "k": 20, "data": format!("{stem}.f64"),
                           "init": format!("{stem}_init.json")}),
            );
        }
    }
    // GMR: the 7-D model of benches/gmr.rs.
    let data = curve_data(4000, 7, 0.01);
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
    )?;
    std::fs::write(dir.join("gmr_model.json"), serde_json::to_string(&gmm)?)?;
    let phases: Vec<f64> = (0..1000)
        .map(|i| std::f64::consts::TAU * (i as f64 + 0.5) / 1000.0)
        .collect();
    write_f64(&dir.join("gmr_phases.f64"), &phases)?;
    // DTW pairs.
    let mut dtw = Vec::new();
    for &n in &DTW_NS {
        write_f64(&dir.join(format!("dtw_a_{n}.f64")), &dtw_take(n, 0.0, 0.0))?;
        write_f64(
            &dir.join(format!("dtw_b_{n}.f64")),
            &dtw_take(n, 0.6, 0.002),
        )?;
        dtw.push(
            json!({"n": n, "dim": 3, "a": format!("dtw_a_{n}.f64"), "b": format!("dtw_b_{n}.f64")}),
        );
    }
    // Four 15 s takes at 1 kHz.
    let takes = draw_takes(&SynthOptions::full_takes_15s(4), 1);
    let demos = sample_takes(&takes, 1000.0, 1)?;
    let mut take_files = Vec::new();
    for (i, d) in demos.iter().enumerate() {
        let f = format!("take{}.csv", i + 1);
        std::fs::write(dir.join(&f), d.to_csv())?;
        take_files.push(json!({"file": f, "rows": d.len()}));
    }
    // DMP demonstration: one nominal cycle, 1 s at 1 kHz.
    let demo: Vec<f64> = (0..=1000)
        .flat_map(|i| nominal(std::f64::consts::TAU * i as f64 / 1000.0))
        .collect();
    write_f64(&dir.join("dmp_demo.f64"), &demo)?;
    let manifest = json!({
        "em": em,
        "gmr": {"model": "gmr_model.json", "phases": "gmr_phases.f64", "n_phases": 1000,
                "input": 6, "outputs": [0, 1, 2, 3, 4, 5]},
        "dtw": dtw,
        "takes": take_files,
        "dmp": {"demo": "dmp_demo.f64", "rows": 1001, "dim": 3, "dt_s": 0.001},
    });
    std::fs::write(
        dir.join("manifest.json"),
        serde_json::to_string_pretty(&manifest)?,
    )?;
    eprintln!("wrote {}", dir.display());
    Ok(())
}
