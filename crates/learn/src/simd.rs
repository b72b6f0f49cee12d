//! Run-time selection of the CPU's vector instructions, and a vectorisable exponential.
//!
//! The release build targets baseline x86-64 (SSE2), so that one binary runs on every x86-64
//! machine. The hot numerical kernels (GMM E- and M-steps, GMR queries) are instead compiled
//! several times — baseline, AVX2 + FMA, AVX-512 — and [`dispatch`] runs the best one the CPU has,
//! decided once per process (`is_x86_feature_detected!` caches its answer). This is what numpy's
//! BLAS does too.
//!
//! How to write a kernel: put the loop in a closure (or an `#[inline(always)]` function) and call
//! it through [`dispatch`]. The closure is inlined into a function compiled with the wider
//! instruction set, so LLVM vectorises it for that set. Everything the closure calls must be
//! `#[inline(always)]` too, or it runs at baseline width. Write the loops over plain slices or
//! fixed-size arrays, with no early exits and with `if` only as a select (`a.max(b)`, `if c
//! { x } else { y }` with both sides cheap), so that they vectorise.
//!
//! [`exp`] is such a function: branch-free, within 2 ulp of `f64::exp` on the whole range
//! (checked against it in the tests), so a loop over a slice of it vectorises.

/// The instruction set [`dispatch`] chose.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Level {
    /// Baseline (SSE2 on x86-64; whatever the target has elsewhere).
    Baseline,
    /// AVX2 with FMA (4 lanes of f64).
    Avx2,
    /// AVX-512 F/DQ/VL with FMA (8 lanes of f64).
    Avx512,
}

/// The best level this CPU supports (the one [`dispatch`] uses). `REPRISE_SIMD=baseline|avx2`
/// caps it, for comparing levels.
pub fn level() -> Level {
    use std::sync::OnceLock;
    static LEVEL: OnceLock<Level> = OnceLock::new();
    *LEVEL.get_or_init(|| {
        let cap = std::env::var("REPRISE_SIMD").unwrap_or_default();
        let best = detect();
        match (cap.as_str(), best) {
            ("baseline", _) => Level::Baseline,
            ("avx2", Level::Avx512) => Level::Avx2,
            _ => best,
        }
    })
}

#[cfg(target_arch = "x86_64")]
fn detect() -> Level {
    use std::sync::OnceLock;
    static DETECTED: OnceLock<Level> = OnceLock::new();
    *DETECTED.get_or_init(detect_now)
}

#[cfg(target_arch = "x86_64")]
fn detect_now() -> Level {
    if std::is_x86_feature_detected!("avx512f")
        && std::is_x86_feature_detected!("avx512dq")
        && std::is_x86_feature_detected!("avx512vl")
        && std::is_x86_feature_detected!("avx2")
        && std::is_x86_feature_detected!("fma")
    {
        Level::Avx512
    } else if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
        Level::Avx2
    } else {
        Level::Baseline
    }
}

#[cfg(not(target_arch = "x86_64"))]
fn detect() -> Level {
    Level::Baseline
}

/// Runs `f` compiled for the best instruction set of this CPU (see the module documentation).
#[inline(always)]
pub fn dispatch<R>(f: impl FnOnce() -> R) -> R {
    dispatch_at(level(), f)
}

/// Runs `f` compiled for `at`, or for the best level below it that this CPU has (tests use it
/// to check that every level gives the same result).
#[inline(always)]
pub fn dispatch_at<R>(at: Level, f: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    {
        let best = detect();
        let at = match (at, best) {
            (Level::Avx512, Level::Avx2) => Level::Avx2,
            (Level::Avx512 | Level::Avx2, Level::Baseline) => Level::Baseline,
            _ => at,
        };
        match at {
            // SAFETY: `at` was capped to `detect()`, which returns a level only after
            // `is_x86_feature_detected!` confirmed every feature the called function enables.
            Level::Avx512 => return unsafe { run_avx512(f) },
            Level::Avx2 => return unsafe { run_avx2(f) },
            Level::Baseline => {}
        }
    }
    f()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq,avx512vl,avx2,fma")]
unsafe fn run_avx512<R>(f: impl FnOnce() -> R) -> R {
    f()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn run_avx2<R>(f: impl FnOnce() -> R) -> R {
    f()
}

/// `eˣ`, branch-free so that loops of it vectorise; within 2 ulp of [`f64::exp`].
///
/// `x < −708` gives 0 (where `f64::exp` gives less than 3.4e-308), `x > 709.78`
/// gives +∞, NaN gives NaN. Range reduction `x = n ln 2 + r`, `|r| ≤ ½ ln 2`, with `ln 2` split
/// in two; `eʳ` by its Taylor series to degree 13 (truncation error below 2e-17 relative); `2ⁿ`
/// assembled in the exponent bits.
#[inline(always)]
pub fn exp(x: f64) -> f64 {
    const LOG2E: f64 = std::f64::consts::LOG2_E;
    const LN2_HI: f64 = 6.931_471_803_691_238e-1;
    const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
    // 1.5 · 2⁵²: adding it rounds to an integer held in the low mantissa bits.
    const MAGIC: f64 = 6_755_399_441_055_744.0;
    const LO: f64 = -708.0;
    const HI: f64 = 709.78;
    let xc = x.clamp(LO, HI);
    let t = xc * LOG2E + MAGIC;
    let n = t - MAGIC;
    // LN2_HI has 32 trailing zero bits, so n · LN2_HI is exact (Cody–Waite); plain multiply
    // and add, not `mul_add`, which is a slow library call where the CPU has no FMA.
    let r = (xc - n * LN2_HI) - n * LN2_LO;
    // Horner, 1/k! coefficients.
    let mut p: f64 = 1.0 / 6_227_020_800.0;
    p = p * r + 1.0 / 479_001_600.0;
    p = p * r + 1.0 / 39_916_800.0;
    p = p * r + 1.0 / 3_628_800.0;
    p = p * r + 1.0 / 362_880.0;
    p = p * r + 1.0 / 40_320.0;
    p = p * r + 1.0 / 5_040.0;
    p = p * r + 1.0 / 720.0;
    p = p * r + 1.0 / 120.0;
    p = p * r + 1.0 / 24.0;
    p = p * r + 1.0 / 6.0;
    p = p * r + 0.5;
    p = p * r + 1.0;
    p = p * r + 1.0;
    // n in [-1021, 1024]: split 2ⁿ as 2^(n-1) · 2 so that n = 1024 (x near HI) stays finite.
    let ni = t.to_bits().wrapping_sub(MAGIC.to_bits()) as i64;
    let scale = f64::from_bits(((ni + 1022) as u64) << 52);
    let y = p * scale * 2.0;
    let y = if x < LO { 0.0 } else { y };
    let y = if x > HI { f64::INFINITY } else { y };
    // NaN: the clamp passed it through, so y is already NaN.
    if x.is_nan() {
        f64::NAN
    } else {
        y
    }
}

/// `xs[i] = eˣⁱ` for every element ([`exp`], vectorised through [`dispatch`]).
pub fn exp_in_place(xs: &mut [f64]) {
    dispatch(
        #[inline(always)]
        || {
            for v in xs.iter_mut() {
                *v = exp(*v);
            }
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn ulps(a: f64, b: f64) -> f64 {
        if a == b {
            return 0.0;
        }
        (a - b).abs() / (b.abs() * f64::EPSILON)
    }

    #[test]
    fn exp_is_within_two_ulp_of_std_over_the_whole_range() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut worst = (0.0f64, 0.0f64);
        let mut xs: Vec<f64> = (0..200_000)
            .map(|_| rng.random_range(-708.0..709.78))
            .collect();
        xs.extend((0..200_000).map(|_| rng.random_range(-40.0..1.0)));
        xs.extend([
            0.0,
            -0.0,
            1.0,
            -1.0,
            1e-300,
            -1e-300,
            0.5f64.ln(),
            709.7,
            -707.99,
        ]);
        for x in xs {
            let e = ulps(exp(x), x.exp());
            if e > worst.0 {
                worst = (e, x);
            }
        }
        assert!(
            worst.0 <= 2.0,
            "worst error {} ulp at x = {}",
            worst.0,
            worst.1
        );
    }

    #[test]
    fn exp_handles_the_edges() {
        assert_eq!(exp(0.0), 1.0);
        assert_eq!(exp(f64::NEG_INFINITY), 0.0);
        assert_eq!(exp(-1000.0), 0.0);
        assert_eq!(exp(-708.3), 0.0);
        assert_eq!(exp(f64::INFINITY), f64::INFINITY);
        assert_eq!(exp(710.0), f64::INFINITY);
        assert!(exp(f64::NAN).is_nan());
        assert!(exp(709.78).is_finite());
    }

    #[test]
    fn the_slice_version_equals_the_scalar_one_at_every_level() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let xs: Vec<f64> = (0..1003).map(|_| rng.random_range(-50.0..50.0)).collect();
        let mut ys = xs.clone();
        exp_in_place(&mut ys);
        for (x, y) in xs.iter().zip(&ys) {
            assert_eq!(exp(*x), *y);
        }
        for at in [Level::Baseline, Level::Avx2, Level::Avx512] {
            let mut zs = xs.clone();
            dispatch_at(
                at,
                #[inline(always)]
                || {
                    for v in zs.iter_mut() {
                        *v = exp(*v);
                    }
                },
            );
            assert_eq!(zs, ys, "{at:?}");
        }
    }
}
