//! Writes the example demonstrations under `examples/demos/` (workspace root): four rhythmic
//! takes of the four-hole peg-in-hole cycle at 100 Hz — take1 the reference (full cycle), the
//! others slower or faster with uneven speed, starting above another hole, takes 2 and 4 clipped
//! part-way.
//!
//! `cargo run -p reprise-learn --example make_demos [-- OUT_DIR]`
#![allow(clippy::unwrap_used, clippy::expect_used)]

use reprise_learn::synth::{draw_takes, sample_takes, SynthOptions};

fn main() {
    let dir = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "examples/demos".into());
    std::fs::create_dir_all(&dir).unwrap();
    let takes = draw_takes(&SynthOptions::default(), 7);
    let demos = sample_takes(&takes, 100.0, 7).unwrap();
    for (d, t) in demos.iter().zip(&takes) {
        // Round to 0.01 mm / 0.1 ms: a realistic resolution and small files.
        let mut s = String::from("t,x,y,z\n");
        for i in 0..d.len() {
            s.push_str(&format!("{:.4}", d.t_s[i]));
            for c in &d.columns {
                s.push_str(&format!(",{:.6}", c[i]));
            }
            s.push('\n');
        }
        let path = format!("{dir}/{}.csv", d.name);
        std::fs::write(&path, s).unwrap();
        println!(
            "{path}: {} rows, starts at phase {:.2} rad, spans {:.0} % of a cycle",
            d.len(),
            t.start_phase,
            t.span * 100.0
        );
    }
}
