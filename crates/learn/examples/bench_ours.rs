//! Reprise's side of the comparison harness: loads the files `bench_data` wrote, times the same
//! operations as `bench/peers.py` (median of repetitions, one thread), measures peak heap bytes
//! with a counting allocator, and prints one JSON object on stdout.
//!
//! `cargo run --release -p reprise-learn --example bench_ours -- bench/data > ours.json`
#![allow(clippy::unwrap_used, clippy::expect_used)]

use anyhow::{Context, Result};
use reprise_learn::dtw::{DtwOptions, DtwWorkspace, Series};
use reprise_learn::SkillStepper;
use reprise_learn::{fit, fit_from, learn, Demonstration, FitOptions, Gmm, GmrQuery, LearnOptions};
use serde_json::{json, Value};
use std::alloc::{GlobalAlloc, Layout, System};
use std::hint::black_box;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering::Relaxed};
use std::time::Instant;

/// Counts live heap bytes and their high-water mark.
struct Counting;
static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        let p = unsafe { System.alloc(l) };
        if !p.is_null() {
            let now = LIVE.fetch_add(l.size(), Relaxed) + l.size();
            PEAK.fetch_max(now, Relaxed);
        }
        p
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) };
        LIVE.fetch_sub(l.size(), Relaxed);
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, new: usize) -> *mut u8 {
        let q = unsafe { System.realloc(p, l, new) };
        if !q.is_null() {
            if new >= l.size() {
                let now = LIVE.fetch_add(new - l.size(), Relaxed) + (new - l.size());
                PEAK.fetch_max(now, Relaxed);
            } else {
                LIVE.fetch_sub(l.size() - new, Relaxed);
            }
        }
        q
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Peak heap bytes allocated by `f` above what was live before it.
fn peak_bytes<T>(f: impl FnOnce() -> T) -> (T, usize) {
    let base = LIVE.load(Relaxed);
    PEAK.store(base, Relaxed);
    let r = f();
    (r, PEAK.load(Relaxed) - base)
}

/// Median wall time of `reps` calls of `f`, seconds.
fn median_s(reps: usize, mut f: impl FnMut()) -> f64 {
    let mut t: Vec<f64> = (0..reps.max(1))
        .map(|_| {
            let t0 = Instant::now();
            f();
            t0.elapsed().as_secs_f64()
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[t.len() / 2]
}

fn read_f64(path: &Path) -> Result<Vec<f64>> {
    let b = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    Ok(b.chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
        .collect())
}

fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T> {
    let s = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    Ok(serde_json::from_str(&s)?)
}

fn main() -> Result<()> {
    let dir = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "bench/data".into());
    let dir = Path::new(&dir);
    let quick = std::env::var("BENCH_QUICK").is_ok();
    let man: Value = read_json(&dir.join("manifest.json"))?;
    // `BENCH_ONLY=dtw` (as for peers.py): time DTW alone, print `{"dtw": [...]}`.
    if std::env::var("BENCH_ONLY").is_ok_and(|v| v == "dtw") {
        let dtw = bench_dtw(dir, &man, quick)?;
        println!("{}", serde_json::to_string_pretty(&json!({ "dtw": dtw }))?);
        return Ok(());
    }

    // `BENCH_ONLY=gmr`, `dmp` or `gmr,dmp`: the GMR query and the DMP step alone (after one
    // learn of the takes, for the skill), `{"gmr": {...}, "dmp": {...}}`.
    if std::env::var("BENCH_ONLY").is_ok_and(|v| v.split(',').all(|t| t == "gmr" || t == "dmp")) {
        let demos = man["takes"]
            .as_array()
            .context("manifest takes")?
            .iter()
            .map(|t| {
                let f = t["file"].as_str().unwrap();
                Demonstration::from_csv_bytes(f, &std::fs::read(dir.join(f))?)
                    .map_err(anyhow::Error::from)
            })
            .collect::<Result<Vec<_>>>()?;
        let learned = learn(&demos, &LearnOptions::default(), &mut |_| {})?;
        let (gmr, dmp) = bench_gmr_dmp(dir, &man, &learned.skill)?;
        println!(
            "{}",
            serde_json::to_string_pretty(&json!({ "gmr": gmr, "dmp": dmp }))?
        );
        return Ok(());
    }

    // EM: per iteration = (t(11 iterations) − t(1 iteration)) / 10, both warm-started from the
    // same model with tolerance 0; `fit1` is one fit_from call with max_iterations = 1 (E, M
    // and the final E-step, what sklearn's fit(max_iter=1) also does).
    let mut em = Vec::new();
    for e in man["em"].as_array().context("manifest em")? {
        let (n, d) = (
            e["n"].as_u64().unwrap() as usize,
            e["d"].as_u64().unwrap() as usize,
        );
        let data = read_f64(&dir.join(e["data"].as_str().unwrap()))?;
        let init: Gmm = read_json(&dir.join(e["init"].as_str().unwrap()))?;
        let opts = |it| FitOptions {
            max_iterations: it,
            tolerance: 0.0,
            ..FitOptions::default()
        };
        let reps = if quick {
            3
        } else if n >= 64000 {
            5
        } else {
            9
        };
        let t1 = median_s(reps, || {
            black_box(fit_from(&init, &data, &opts(1)).unwrap());
        });
        let t11 = median_s(reps, || {
            black_box(fit_from(&init, &data, &opts(11)).unwrap());
        });
        let (_, peak_from) = peak_bytes(|| fit_from(&init, &data, &opts(3)).unwrap());
        let mut circ = vec![false; d];
        circ[d - 1] = true;
        let (_, peak_fit) = peak_bytes(|| fit(&data, d, &circ, 20, &opts(3)).unwrap());
        let ll1 = fit_from(&init, &data, &opts(1)).unwrap().1.log_likelihood;
        em.push(json!({"n": n, "d": d, "k": 20,
            "iter_s": (t11 - t1) / 10.0, "fit1_s": t1,
            "peak_bytes_fit_from": peak_from, "peak_bytes_fit": peak_fit,
            "data_bytes": data.len() * 8, "loglik_after_1": ll1}));
        eprintln!("em n={n} d={d}: {:.3} ms/iter", (t11 - t1) / 10.0 * 1e3);
    }
    // `BENCH_ONLY=em`: EM alone, `{"em": [...]}`.
    if std::env::var("BENCH_ONLY").is_ok_and(|v| v == "em") {
        println!("{}", serde_json::to_string_pretty(&json!({ "em": em }))?);
        return Ok(());
    }

    // Whole default learn on the four takes (parse + learn, and learn alone).
    let csv: Vec<(String, Vec<u8>)> = man["takes"]
        .as_array()
        .context("manifest takes")?
        .iter()
        .map(|t| {
            let f = t["file"].as_str().unwrap().to_string();
            let b = std::fs::read(dir.join(&f)).unwrap();
            (f, b)
        })
        .collect();
    let parse = || -> Vec<Demonstration> {
        csv.iter()
            .map(|(f, b)| Demonstration::from_csv_bytes(f, b).unwrap())
            .collect()
    };
    let demos = parse();
    let reps = if quick { 1 } else { 3 };
    let t_parse_learn = median_s(reps, || {
        let d = parse();
        black_box(learn(&d, &LearnOptions::default(), &mut |_| {}).unwrap());
    });
    let t_learn = median_s(reps, || {
        black_box(learn(&demos, &LearnOptions::default(), &mut |_| {}).unwrap());
    });
    let (learned, learn_peak) =
        peak_bytes(|| learn(&demos, &LearnOptions::default(), &mut |_| {}).unwrap());
    eprintln!("learn: {:.0} ms", t_learn * 1e3);

    let (gmr, dmp) = bench_gmr_dmp(dir, &man, &learned.skill)?;

    let dtw = bench_dtw(dir, &man, quick)?;

    let r = json!({
        "em": em,
        "learn": {"parse_learn_s": t_parse_learn, "learn_s": t_learn, "peak_bytes": learn_peak,
                  "rows": demos.iter().map(|d| d.len()).sum::<usize>(),
                  "components": learned.report.components},
        "gmr": gmr,
        "dmp": dmp,
        "dtw": dtw,
    });
    println!("{}", serde_json::to_string_pretty(&r)?);
    Ok(())
}

/// GMR query (one at a time over 1 000 phases: we have no separate batch path, a batch is the
/// same loop) and DMP step of `skill`: `({"query_s", "first"}, {"step_s"})`.
fn bench_gmr_dmp(dir: &Path, man: &Value, skill: &reprise_learn::Skill) -> Result<(Value, Value)> {
    let g = &man["gmr"];
    let gmm: Gmm = read_json(&dir.join(g["model"].as_str().unwrap()))?;
    let phases = read_f64(&dir.join(g["phases"].as_str().unwrap()))?;
    let q = GmrQuery::new(&gmm, 6, &[0, 1, 2, 3, 4, 5])?;
    let mut out = [0.0; 6];
    let rounds = 200;
    let t = median_s(9, || {
        for _ in 0..rounds {
            for &s in &phases {
                q.query(black_box(s), &mut out);
                black_box(out[0]);
            }
        }
    });
    let gmr_query_s = t / (rounds * phases.len()) as f64;
    q.query(phases[0], &mut out);
    let gmr_first = out.to_vec();

    // DMP step: the learned skill's 1 kHz step (canonical system + GMR forcing + transformation).
    let mut st = SkillStepper::new(skill)?;
    let x0 = skill.rollout(None, reprise_learn::RolloutLength::Cycles(0.1), 100.0)?;
    let x0 = x0.x[0].clone();
    let s0 = st.infer_start_phase(&x0, None, skill.start_phase_method);
    st.reset(s0, &x0, &[0.0, 0.0, 0.0])?;
    let steps = 100_000;
    let t = median_s(5, || {
        for _ in 0..steps {
            black_box(st.step(black_box(0.001), None).phase);
        }
    });
    let dmp_step_s = t / steps as f64;
    Ok((
        json!({"query_s": gmr_query_s, "first": gmr_first}),
        json!({"step_s": dmp_step_s}),
    ))
}

/// DTW, distance only and with the path; a reused workspace, and a fresh one for the path.
fn bench_dtw(dir: &Path, man: &Value, quick: bool) -> Result<Vec<Value>> {
    let mut dtw = Vec::new();
    let mut ws = DtwWorkspace::new();
    for p in man["dtw"].as_array().context("manifest dtw")? {
        let n = p["n"].as_u64().unwrap() as usize;
        let a = read_f64(&dir.join(p["a"].as_str().unwrap()))?;
        let b = read_f64(&dir.join(p["b"].as_str().unwrap()))?;
        let (sa, sb) = (Series::new(&a, 3)?, Series::new(&b, 3)?);
        let o = DtwOptions::default();
        let reps = if quick {
            2
        } else if n >= 8000 {
            5
        } else {
            9
        };
        let dist = ws.distance(sa, sb, &o)?;
        let t_dist = median_s(reps, || {
            black_box(ws.distance(sa, sb, &o).unwrap());
        });
        let t_path = median_s(reps, || {
            black_box(ws.align(sa, sb, &o).unwrap().path.len());
        });
        let t_path_fresh = median_s(reps, || {
            black_box(DtwWorkspace::new().align(sa, sb, &o).unwrap().path.len());
        });
        let path_len = ws.align(sa, sb, &o)?.path.len();
        dtw.push(json!({"n": n, "distance_s": t_dist, "path_s": t_path,
            "path_fresh_s": t_path_fresh, "distance_sq": dist, "path_len": path_len}));
        eprintln!(
            "dtw n={n}: {:.2} ms distance, {:.2} ms path, {:.2} ms path (fresh)",
            t_dist * 1e3,
            t_path * 1e3,
            t_path_fresh * 1e3
        );
    }
    Ok(dtw)
}
