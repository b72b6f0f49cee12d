//! The EM kernels: the E-step and the two M-step passes over component-major,
//! structure-of-arrays data, vectorised across points.
//!
//! Data are `d` columns of `np` values (the points, then zero padding up to a whole number of
//! blocks); responsibilities are stored by blocks ([`Resps`]). Work goes by blocks of [`B`] = 64
//! consecutive points; inside a block every loop runs over the points, elementwise (`out[i] =
//! f(x₀[i], x₁[i], …)`, with `if` only as a select), over fixed-size arrays, with inputs copied
//! into local blocks first (so the vectoriser needs no aliasing checks), so LLVM's loop
//! vectoriser widens it to the instruction set [`crate::simd::dispatch_at`] compiled it for.
//! (Loops over `a..=b` ranges defeat it, hence `a..b + 1` below.) Sums over points are
//! accumulated elementwise into `B`-long arrays (point `i` into slot `i mod B`) and reduced at the
//! end in a fixed order ([`reduce`]); arithmetic is plain `+ − × ÷` (never `mul_add`; Rust
//! never contracts `a * b + c`). So every point sees the same operations in the same order at
//! every [`crate::simd::Level`], and the results are bit-identical across levels (tested in
//! `gmm.rs`).
//!
//! The kernels are monomorphised for `d ≤ 8` (`D`, with the point's `d` coordinates in
//! registers) and for the layout of circular dimensions (`MODE`: none, only the last, any),
//! with a `d`-at-run-time path (`D = 0`) that keeps per-dimension rows in scratch instead.
//!
//! [`ln`] and [`sin_cos`] are here, not in `simd.rs`: branch-free, vectorisable companions of
//! [`crate::simd::exp`], for the per-point log-likelihood `m + ln s` and the circular
//! coordinates' `sin`/`cos` (once per fit).

use crate::circular::wrap_pi;
use crate::simd::exp;
use std::f64::consts::{PI, TAU};

/// Points per block.
pub(crate) const B: usize = 64;

/// No circular dimension.
pub(crate) const MODE_NONE: u8 = 0;
/// Only the last dimension is circular.
pub(crate) const MODE_LAST: u8 = 1;
/// Any dimensions circular (wrap thresholds per dimension).
pub(crate) const MODE_ANY: u8 = 2;

/// A component whose bound puts it this far below every point of a block gets responsibility
/// 0 there without its Mahalanobis terms being computed (see [`e_step`]).
pub(crate) const PRUNE_NATS: f64 = 37.0;
/// Responsibilities `e^{ln p − m}` below `e^{−ZERO_NATS}` are set to 0.
pub(crate) const ZERO_NATS: f64 = 36.0;
/// Responsibilities below this do not enter the M-step sums.
pub(crate) const R_MIN: f64 = 1e-12;

/// `ln x`, branch-free so that loops of it vectorise; within 2 ulp of [`f64::ln`] for positive
/// normal `x` (checked in the tests). `x = 2ᵉ m` with `m ∈ [√½, √2)`, `ln m = 2 atanh f`,
/// `f = (m − 1)/(m + 1)`, `|f| ≤ 0.172`, by its series to `f²³` (truncation below 1e-18
/// relative); `e ln 2` with `ln 2` split in two. Not for zero, subnormals, infinities or NaN
/// (the E-step's sums are in `[1, K]`).
#[inline(always)]
pub(crate) fn ln(x: f64) -> f64 {
    const LN2_HI: f64 = 6.931_471_803_691_238e-1;
    const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
    const SQRT2: f64 = std::f64::consts::SQRT_2;
    const MANT: u64 = (1u64 << 52) - 1;
    const ONE: u64 = 0x3ff0_0000_0000_0000;
    // 2⁵² as bits: OR-ing a biased exponent into its mantissa gives 2⁵² + e exactly.
    const TWO52: u64 = 0x4330_0000_0000_0000;
    let bits = x.to_bits();
    let m = f64::from_bits((bits & MANT) | ONE);
    let biased = f64::from_bits((bits >> 52) | TWO52) - 4_503_599_627_370_496.0;
    let big = m > SQRT2;
    let m = if big { m * 0.5 } else { m };
    let e = if big {
        biased - 1022.0
    } else {
        biased - 1023.0
    };
    let f = (m - 1.0) / (m + 1.0);
    let f2 = f * f;
    let mut p: f64 = 1.0 / 23.0;
    p = p * f2 + 1.0 / 21.0;
    p = p * f2 + 1.0 / 19.0;
    p = p * f2 + 1.0 / 17.0;
    p = p * f2 + 1.0 / 15.0;
    p = p * f2 + 1.0 / 13.0;
    p = p * f2 + 1.0 / 11.0;
    p = p * f2 + 1.0 / 9.0;
    p = p * f2 + 1.0 / 7.0;
    p = p * f2 + 1.0 / 5.0;
    p = p * f2 + 1.0 / 3.0;
    // ln m = 2f + 2f·f²·p; e·LN2_HI is exact (LN2_HI has 32 trailing zero bits).
    let t = f + f;
    let lm = t + t * f2 * p;
    e * LN2_HI + (lm + e * LN2_LO)
}

/// `(sin x, cos x)`, branch-free so that loops of it vectorise; for `|x| ≤ 1e5` (the data's
/// circular coordinates are in `[0, 2π)`), within `f64::EPSILON` (one ulp of 1) absolute of
/// [`f64::sin_cos`] on `[0, 2π)` (checked in the tests). `x = n π/2 + r`, `|r| ≤ π/4`, with
/// `π/2` split in two (Cody–Waite); fdlibm's minimax polynomials of `sin r` and `cos r`; the
/// quadrant `n mod 4` picks and signs them.
#[inline(always)]
pub(crate) fn sin_cos(x: f64) -> (f64, f64) {
    const TWO_OVER_PI: f64 = std::f64::consts::FRAC_2_PI;
    // π/2 = PIO2_1 + PIO2_1T; PIO2_1 has 33 significant bits, so n · PIO2_1 is exact.
    const PIO2_1: f64 = 1.5707963267341256;
    const PIO2_1T: f64 = 6.077100506506192e-11;
    // 1.5 · 2⁵²: adding it rounds to an integer held in the low mantissa bits.
    const MAGIC: f64 = 6755399441055744.0;
    const S1: f64 = -0.16666666666666632;
    const S2: f64 = 0.00833333333332249;
    const S3: f64 = -0.0001984126982985795;
    const S4: f64 = 2.7557313707070068e-6;
    const S5: f64 = -2.5050760253406863e-8;
    const S6: f64 = 1.58969099521155e-10;
    const C1: f64 = 0.0416666666666666;
    const C2: f64 = -0.001388888888887411;
    const C3: f64 = 2.480158728947673e-5;
    const C4: f64 = -2.7557314351390663e-7;
    const C5: f64 = 2.087572321298175e-9;
    const C6: f64 = -1.1359647557788195e-11;
    let t = x * TWO_OVER_PI + MAGIC;
    let n = t - MAGIC;
    let q = t.to_bits() & 3;
    let r = (x - n * PIO2_1) - n * PIO2_1T;
    let z = r * r;
    let ps = S2 + z * (S3 + z * (S4 + z * (S5 + z * S6)));
    let sn = r + r * z * (S1 + z * ps);
    let pc = C1 + z * (C2 + z * (C3 + z * (C4 + z * (C5 + z * C6))));
    let hz = 0.5 * z;
    let w = 1.0 - hz;
    let cs = w + (((1.0 - w) - hz) + z * z * pc);
    let (s0, c0) = if q & 1 == 0 { (sn, cs) } else { (cs, -sn) };
    if q & 2 == 0 {
        (s0, c0)
    } else {
        (-s0, -c0)
    }
}

/// Wraps a difference of two angles in `[0, 2π)` (so in `(−2π, 2π)`) into `[−π, π)`.
#[inline(always)]
fn wrap(v: f64) -> f64 {
    let v = if v >= PI { v - TAU } else { v };
    if v < -PI {
        v + TAU
    } else {
        v
    }
}

/// `x − μ` on dimension `j` of `d`, wrapped as `MODE` says (`hi`, `lo`: the thresholds of
/// dimension `j`, `±π` circular, `±∞` linear, read only for [`MODE_ANY`]).
#[inline(always)]
fn diff<const MODE: u8>(j: usize, d: usize, v: f64, hi: f64, lo: f64) -> f64 {
    match MODE {
        MODE_NONE => v,
        MODE_LAST => {
            if j + 1 == d {
                wrap(v)
            } else {
                v
            }
        }
        _ => {
            let v = if v >= hi { v - TAU } else { v };
            if v < lo {
                v + TAU
            } else {
                v
            }
        }
    }
}

/// Sum of a `B`-long accumulator in a fixed order: eight interleaved partial sums over the
/// groups of 8 in order, then `((0+1)+(2+3)) + ((4+5)+(6+7))`.
#[inline(always)]
pub(crate) fn reduce(acc: &[f64]) -> f64 {
    let mut s = [0.0f64; 8];
    for g in acc.chunks_exact(8) {
        for l in 0..8 {
            s[l] += g[l];
        }
    }
    ((s[0] + s[1]) + (s[2] + s[3])) + ((s[4] + s[5]) + (s[6] + s[7]))
}

/// Smallest value of a slice (`+∞` if empty; the minimum does not depend on the order).
#[inline(always)]
fn min_of(v: &[f64]) -> f64 {
    let mut acc = [f64::INFINITY; 8];
    let mut it = v.chunks_exact(8);
    for g in &mut it {
        for l in 0..8 {
            acc[l] = if g[l] < acc[l] { g[l] } else { acc[l] };
        }
    }
    for (l, &x) in it.remainder().iter().enumerate() {
        acc[l] = if x < acc[l] { x } else { acc[l] };
    }
    let mut m = acc[0];
    for &x in &acc[1..] {
        m = if x < m { x } else { m };
    }
    m
}

/// The data, held for the whole fit.
pub(crate) struct Data<'a> {
    /// Points.
    pub n: usize,
    /// Points plus padding, a multiple of [`B`].
    pub np: usize,
    /// `d × np`, circular columns wrapped to `[0, 2π)`.
    pub cols: &'a [f64],
    /// `blocks × d`: centre and half-width of each block's extent on each dimension (the
    /// shorter arc on a circular one), for the E-step's bound.
    pub centre: &'a [f64],
    pub half: &'a [f64],
}

/// The factored model the E-step reads.
pub(crate) struct Model<'a> {
    pub k: usize,
    /// `k × d`, circular coordinates wrapped to `[0, 2π)`.
    pub mu: &'a [f64],
    /// `k × d × d`: `P_k = L_k⁻¹`, lower triangular, row-major (`Σ_k = L_k L_kᵀ`).
    pub prec: &'a [f64],
    /// `k × d`: `1 / Σ_k,jj`.
    pub inv_diag: &'a [f64],
    /// `k`: `ln π_k − ½(d ln 2π + ln|Σ_k|)`.
    pub lognorm: &'a [f64],
    /// `d`: which dimensions are circular, and their wrap thresholds (`±π`, else `±∞`).
    pub circular: &'a [bool],
    pub hi: &'a [f64],
    pub lo: &'a [f64],
}

/// What the E-step writes, and its scratch.
pub(crate) struct EOut<'a> {
    /// The responsibilities: every block of a component with a nonzero one (refilled).
    pub resp: &'a mut Resps,
    /// `np`: per-point log-likelihood (padding: untouched).
    pub point_ll: &'a mut [f64],
    /// `blocks`: the component visited first in each block (set to the block's best;
    /// `u32::MAX`: none yet).
    pub best: &'a mut [u32],
    /// `k × B`: log-densities, then responsibilities, of one block.
    pub tile: &'a mut [f64],
    /// `k`: components pruned in the current block.
    pub pruned: &'a mut [bool],
    /// `k`: the components' upper bounds over the current block.
    pub upper: &'a mut [f64],
    /// `d × B` for `D = 0` (the differences); may be empty otherwise.
    pub dyn_rows: &'a mut [f64],
}

/// A block of one row.
pub(crate) type Blk = [f64; B];

/// The block of `B` values of `s` from `at` (`None` out of range, which the layout rules out).
#[inline(always)]
fn blk(s: &[f64], at: usize) -> Option<&Blk> {
    s.get(at..at + B).and_then(|x| x.try_into().ok())
}

/// The mutable block of `B` values of `s` from `at`.
#[inline(always)]
fn blk_mut(s: &mut [f64], at: usize) -> Option<&mut Blk> {
    s.get_mut(at..at + B).and_then(|x| x.try_into().ok())
}

/// Copies the block of `s` from `at` into `dst` (zeros out of range). Kernels read their inputs
/// from such local copies: the vectoriser then needs no run-time aliasing checks.
#[inline(always)]
fn load(dst: &mut Blk, s: &[f64], at: usize) {
    match blk(s, at) {
        Some(src) => *dst = *src,
        None => *dst = [0.0; B],
    }
}

/// E-step over all blocks; returns the total log-likelihood of the `n` points.
///
/// Per block of [`B`] points, first a bound for every component: with `c_j`, `h_j` the centre
/// and half-width of the block on dimension `j`, every point has `|δ_j| ≥ max(0, |μ_j − c_j| −
/// h_j)` and so `ln p ≤ lognorm − ½ max_j dist_j² / Σ_jj` (a marginal Mahalanobis term is at
/// most the full one). Components are then visited in the order: last E-step's best for the
/// block first (on the first E-step, the one of largest bound), then the others; one whose
/// bound is more than [`PRUNE_NATS`] below the smallest best-so-far of the block gets
/// responsibility 0 there. Otherwise, per point, `δ = wrap(x − μ)`,
/// `ln p = lognorm − ½ |P δ|²`. Then per point `m = max_c ln p_c`, `r_c = e^{ln p_c − m}` (0
/// below `e^{−ZERO_NATS}`), `s = Σ_c r_c` in component order, `r_c / s`, `ln p(x) = m + ln s`.
/// A pruned component is more than `ZERO_NATS` below `m` at every point, so pruning and the
/// visiting order change no result, only the work. Loops run over whole blocks; the padding
/// of the last block is computed and masked out. `STORE = false`: the total only (`resp` and
/// `point_ll` are not touched).
#[inline(always)]
pub(crate) fn e_step<const D: usize, const MODE: u8, const STORE: bool>(
    d: usize,
    data: &Data<'_>,
    model: &Model<'_>,
    out: &mut EOut<'_>,
) -> f64 {
    let (n, np, k) = (data.n, data.np, model.k);
    let blocks = np / B;
    if STORE {
        out.resp.clear();
    }
    let mut m = [0.0f64; B];
    let mut s = [0.0f64; B];
    let mut tot = [0.0f64; B];
    let mut valid = [0.0f64; B];
    let pruned = &mut out.pruned[..k];
    let upper = &mut out.upper[..k];
    let mut xb = [[0.0f64; B]; D];
    for blk_i in 0..blocks {
        let base = blk_i * B;
        let len = B.min(n.saturating_sub(base));
        if len == 0 {
            break;
        }
        for (j, x) in xb.iter_mut().enumerate() {
            load(x, data.cols, j * np + base);
        }
        for (i, v) in valid.iter_mut().enumerate() {
            *v = if i < len { 1.0 } else { 0.0 };
        }
        m.fill(f64::NEG_INFINITY);
        let mut m_min = f64::NEG_INFINITY;
        let centre = &data.centre[blk_i * d..(blk_i + 1) * d];
        let half = &data.half[blk_i * d..(blk_i + 1) * d];
        // Upper bounds of every component over the block; the first visited is last E-step's
        // best for the block, or (none yet) the one of largest bound.
        let (mut top, mut top_v) = (0, f64::NEG_INFINITY);
        for c in 0..k {
            let mu = &model.mu[c * d..(c + 1) * d];
            let idg = &model.inv_diag[c * d..(c + 1) * d];
            let mut bound = 0.0f64;
            for j in 0..d {
                let off = mu[j] - centre[j];
                let off = if model.circular[j] { wrap_pi(off) } else { off };
                let dist = (off.abs() - half[j]).max(0.0);
                bound = bound.max(dist * dist * idg[j]);
            }
            let u = model.lognorm[c] - 0.5 * bound;
            upper[c] = u;
            if u > top_v {
                (top, top_v) = (c, u);
            }
        }
        let first = match out.best[blk_i] {
            u32::MAX => top,
            b => (b as usize).min(k - 1),
        };
        let (mut best, mut best_v) = (first, f64::NEG_INFINITY);
        for step in 0..k {
            let c = if step == 0 {
                first
            } else if step <= first {
                step - 1
            } else {
                step
            };
            let mu = &model.mu[c * d..(c + 1) * d];
            let ln_c = model.lognorm[c];
            let Some(row) = blk_mut(out.tile, c * B) else {
                pruned[c] = true;
                continue;
            };
            if upper[c] < m_min - PRUNE_NATS {
                pruned[c] = true;
                continue;
            }
            pruned[c] = false;
            let p = &model.prec[c * d * d..(c + 1) * d * d];
            if D == 0 {
                log_density_dyn(d, data, base, mu, p, model, ln_c, row, out.dyn_rows);
            } else {
                log_density::<D, MODE>(&xb, mu, p, model, ln_c, row);
            }
            for (mi, &v) in m.iter_mut().zip(row.iter()) {
                *mi = if v > *mi { v } else { *mi };
            }
            m_min = min_of(&m[..len]);
            let mid = row[len / 2];
            if mid > best_v {
                best_v = mid;
                best = c;
            }
        }
        out.best[blk_i] = best as u32;
        // Responsibilities.
        s.fill(0.0);
        for c in 0..k {
            if pruned[c] {
                continue;
            }
            let Some(row) = blk_mut(out.tile, c * B) else {
                continue;
            };
            // All below the cut: every responsibility is 0 (what the loop below would give).
            let mut all_below = true;
            for i in 0..B {
                all_below &= row[i] < m[i] - ZERO_NATS;
            }
            if all_below {
                pruned[c] = true;
                continue;
            }
            for i in 0..B {
                let lp = row[i];
                // Arguments are cut at −64 (those are zeroed below anyway): far below, `exp`'s
                // intermediate `p · 2ⁿ` goes subnormal, which costs a microcode assist per
                // vector on Intel cores.
                let x = lp - m[i];
                let x = if x < -64.0 { -64.0 } else { x };
                let e = exp(x);
                let e = if lp < m[i] - ZERO_NATS { 0.0 } else { e };
                row[i] = e;
                s[i] += e;
            }
        }
        if !STORE {
            for i in 0..B {
                tot[i] += (m[i] + ln(s[i])) * valid[i];
            }
            continue;
        }
        if let Some(ll) = blk_mut(out.point_ll, base) {
            for i in 0..B {
                let v = m[i] + ln(s[i]);
                ll[i] = v;
                tot[i] += v * valid[i];
            }
        }
        // Masked 1/s in place of s: the padding gets responsibility 0.
        for i in 0..B {
            s[i] = valid[i] / s[i];
        }
        let mut r = [0.0f64; B];
        for c in 0..k {
            if pruned[c] {
                continue;
            }
            let Some(row) = blk(out.tile, c * B) else {
                continue;
            };
            let (mut nonzero, mut active) = (false, false);
            for i in 0..B {
                r[i] = row[i] * s[i];
                nonzero |= r[i] != 0.0;
                active |= r[i] >= R_MIN;
            }
            if nonzero {
                out.resp.push(c, blk_i, active, &r);
            }
        }
        out.resp.end_block();
    }
    reduce(&tot)
}

/// `row[i] = ln_c − ½ |P (x_i − μ)|²` for the block `xs` (one row per dimension), `d = D` in
/// registers.
#[inline(always)]
fn log_density<const D: usize, const MODE: u8>(
    xs: &[Blk; D],
    mu: &[f64],
    p: &[f64],
    model: &Model<'_>,
    ln_c: f64,
    row: &mut Blk,
) {
    let mu: [f64; D] = std::array::from_fn(|j| mu[j]);
    let (hi, lo): ([f64; D], [f64; D]) = (
        std::array::from_fn(|j| model.hi[j]),
        std::array::from_fn(|j| model.lo[j]),
    );
    let p: [f64; 64] = std::array::from_fn(|t| if t < D * D { p[t] } else { 0.0 });
    for i in 0..B {
        let mut dd = [0.0f64; D];
        for j in 0..D {
            dd[j] = diff::<MODE>(j, D, xs[j][i] - mu[j], hi[j], lo[j]);
        }
        let mut q = 0.0;
        for a in 0..D {
            let mut y = dd[0] * p[a * D];
            for t in 1..a + 1 {
                y += dd[t] * p[a * D + t];
            }
            q += y * y;
        }
        row[i] = ln_c - 0.5 * q;
    }
}

/// [`log_density`] for `d` known at run time: per-dimension rows in `scratch` (`(d + 2) × B`).
/// Same operations in the same order.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn log_density_dyn(
    d: usize,
    data: &Data<'_>,
    base: usize,
    mu: &[f64],
    p: &[f64],
    model: &Model<'_>,
    ln_c: f64,
    row: &mut Blk,
    scratch: &mut [f64],
) {
    let np = data.np;
    let mut x = [0.0f64; B];
    let mut y = [0.0f64; B];
    let mut q = [0.0f64; B];
    let mut dt = [0.0f64; B];
    for j in 0..d {
        load(&mut x, data.cols, j * np + base);
        let (hi, lo, mj) = (model.hi[j], model.lo[j], mu[j]);
        if let Some(o) = blk_mut(scratch, j * B) {
            for i in 0..B {
                o[i] = diff::<MODE_ANY>(j, d, x[i] - mj, hi, lo);
            }
        }
    }
    for a in 0..d {
        let pa = p[a * d];
        load(&mut dt, scratch, 0);
        for i in 0..B {
            y[i] = dt[i] * pa;
        }
        for t in 1..a + 1 {
            let pt = p[a * d + t];
            load(&mut dt, scratch, t * B);
            for i in 0..B {
                y[i] += dt[i] * pt;
            }
        }
        for i in 0..B {
            q[i] += y[i] * y[i];
        }
    }
    for i in 0..B {
        row[i] = ln_c - 0.5 * q[i];
    }
}

/// One stored block of responsibilities.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Entry {
    pub comp: u32,
    pub block: u32,
    /// Whether a value is at least [`R_MIN`] (the M-step reads only those).
    pub active: bool,
}

/// Responsibilities, sparse by blocks: for each block of [`B`] points, in block order, the
/// components with a nonzero responsibility there, each with its `B` values (0 on the
/// padding). Memory grows with the number of such blocks (about 2–3 per block of points on
/// ordered data, `k` at most), and is reused across E-steps.
#[derive(Debug, Clone, Default)]
pub(crate) struct Resps {
    /// `entries.len() × B` values.
    values: Vec<f64>,
    entries: Vec<Entry>,
    /// `blocks + 1`: block `b`'s entries are `block_start[b] .. block_start[b + 1]`.
    block_start: Vec<u32>,
    /// Entry indices by component, in block order: component `c`'s are
    /// `by_comp[comp_start[c] .. comp_start[c + 1]]` (built by [`Resps::index`]).
    by_comp: Vec<u32>,
    comp_start: Vec<u32>,
}

impl Resps {
    /// Room for `per_block` stored blocks per block of points, `blocks` blocks.
    pub(crate) fn with_capacity(blocks: usize, per_block: usize) -> Self {
        Self {
            values: Vec::with_capacity(blocks * per_block * B),
            entries: Vec::with_capacity(blocks * per_block),
            block_start: Vec::with_capacity(blocks + 1),
            by_comp: Vec::with_capacity(blocks * per_block),
            comp_start: Vec::new(),
        }
    }

    pub(crate) fn clear(&mut self) {
        self.values.clear();
        self.entries.clear();
        self.block_start.clear();
        self.block_start.push(0);
    }

    /// Appends component `comp`'s values in the current block `block`.
    #[inline(always)]
    pub(crate) fn push(&mut self, comp: usize, block: usize, active: bool, r: &Blk) {
        self.entries.push(Entry {
            comp: comp as u32,
            block: block as u32,
            active,
        });
        self.values.extend_from_slice(r);
    }

    /// Closes the current block.
    #[inline(always)]
    pub(crate) fn end_block(&mut self) {
        self.block_start.push(self.entries.len() as u32);
    }

    /// Builds the per-component lists (after the last block).
    pub(crate) fn index(&mut self, k: usize) {
        self.comp_start.clear();
        self.comp_start.resize(k + 1, 0);
        for e in &self.entries {
            if let Some(s) = self.comp_start.get_mut(e.comp as usize + 1) {
                *s += 1;
            }
        }
        for c in 0..k {
            self.comp_start[c + 1] += self.comp_start[c];
        }
        self.by_comp.clear();
        self.by_comp.resize(self.entries.len(), 0);
        let mut fill: Vec<u32> = self.comp_start[..k].to_vec();
        for (i, e) in self.entries.iter().enumerate() {
            if let Some(f) = fill.get_mut(e.comp as usize) {
                if let Some(slot) = self.by_comp.get_mut(*f as usize) {
                    *slot = i as u32;
                }
                *f += 1;
            }
        }
    }

    /// Multiplies every stored responsibility of point `i` by `w[i]` (0 past `w`): the
    /// per-point weights of a weighted M-step.
    pub(crate) fn scale_points(&mut self, w: &[f64]) {
        for (at, e) in self.entries.iter().enumerate() {
            let base = e.block as usize * B;
            if let Some(vals) = self.values.get_mut(at * B..(at + 1) * B) {
                for (i, v) in vals.iter_mut().enumerate() {
                    *v *= w.get(base + i).copied().unwrap_or(0.0);
                }
            }
        }
    }

    /// Responsibility of component `c` for point `i` (0 when not stored).
    pub(crate) fn get(&self, i: usize, c: usize) -> f64 {
        let b = i / B;
        let (Some(&s), Some(&e)) = (self.block_start.get(b), self.block_start.get(b + 1)) else {
            return 0.0;
        };
        for at in s as usize..e as usize {
            if self.entries.get(at).is_some_and(|x| x.comp as usize == c) {
                return self.values.get(at * B + i % B).copied().unwrap_or(0.0);
            }
        }
        0.0
    }

    /// Component `c`'s active blocks: `(block, values)`.
    pub(crate) fn of(&self, c: usize) -> impl Iterator<Item = (usize, &Blk)> + '_ {
        let (s, e) = (
            self.comp_start.get(c).copied().unwrap_or(0) as usize,
            self.comp_start.get(c + 1).copied().unwrap_or(0) as usize,
        );
        self.by_comp
            .get(s..e)
            .unwrap_or(&[])
            .iter()
            .filter_map(move |&at| {
                let en = self.entries.get(at as usize)?;
                if !en.active {
                    return None;
                }
                Some((en.block as usize, blk(&self.values, at as usize * B)?))
            })
    }

    /// Stored blocks.
    #[cfg(test)]
    pub(crate) fn len(&self) -> usize {
        self.entries.len()
    }
}

/// First moments of one component: returns `N = Σ r`; writes `sums[j] = Σ r x_j` on linear
/// dimensions, `sums[j] = Σ r sin x_j` and `coss[j] = Σ r cos x_j` on circular ones.
/// `r`: the component's blocks holding a responsibility of at least [`R_MIN`] (see
/// [`Resps::of`]); values below it count as 0, the padding has responsibility 0. `trig`:
/// `sin`, then `cos` row of each circular dimension in order, `np` each; `acc`: scratch of
/// `(2d + 1) × B`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub(crate) fn first_moments<'a>(
    d: usize,
    data: &Data<'_>,
    r: impl Iterator<Item = (usize, &'a Blk)>,
    circular: &[bool],
    trig: &[f64],
    sums: &mut [f64],
    coss: &mut [f64],
    acc: &mut [f64],
) -> f64 {
    let np = data.np;
    let acc = &mut acc[..(2 * d + 1) * B];
    acc.fill(0.0);
    let (mut rr, mut x) = ([0.0f64; B], [0.0f64; B]);
    for (blk_i, rb) in r {
        let base = blk_i * B;
        for i in 0..B {
            rr[i] = if rb[i] < R_MIN { 0.0 } else { rb[i] };
        }
        if let Some(an) = blk_mut(acc, 0) {
            for i in 0..B {
                an[i] += rr[i];
            }
        }
        let mut t = 0;
        for j in 0..d {
            if circular[j] {
                load(&mut x, trig, t * np + base);
                if let Some(sj) = blk_mut(acc, (1 + j) * B) {
                    for i in 0..B {
                        sj[i] += rr[i] * x[i];
                    }
                }
                load(&mut x, trig, (t + 1) * np + base);
                if let Some(cj) = blk_mut(acc, (1 + d + j) * B) {
                    for i in 0..B {
                        cj[i] += rr[i] * x[i];
                    }
                }
                t += 2;
            } else {
                load(&mut x, data.cols, j * np + base);
                if let Some(sj) = blk_mut(acc, (1 + j) * B) {
                    for i in 0..B {
                        sj[i] += rr[i] * x[i];
                    }
                }
            }
        }
    }
    for j in 0..d {
        sums[j] = reduce(&acc[(1 + j) * B..(2 + j) * B]);
        coss[j] = reduce(&acc[(1 + d + j) * B..(2 + d + j) * B]);
    }
    reduce(&acc[..B])
}

/// Second moments of one component about `mu` (circular coordinates in `[0, 2π)`): writes the
/// lower triangle of `Σ r δ δᵀ` into `cov` (row-major `d × d`), `δ = wrap(x − μ)`, over the
/// blocks `r` (as for [`first_moments`]), responsibilities below [`R_MIN`] as 0. `acc`: scratch
/// of `d(d+1)/2 × B` (plus `d × B` for `D = 0`).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub(crate) fn second_moments<'a, const D: usize, const MODE: u8>(
    d: usize,
    data: &Data<'_>,
    r: impl Iterator<Item = (usize, &'a Blk)>,
    mu: &[f64],
    hi: &[f64],
    lo: &[f64],
    cov: &mut [f64],
    acc: &mut [f64],
) {
    let np = data.np;
    let tri = d * (d + 1) / 2;
    let (acc, extra) = acc.split_at_mut(tri * B);
    acc.fill(0.0);
    let mut rr = [0.0f64; B];
    let mut xs = [[0.0f64; B]; D];
    let mu_d: [f64; D] = std::array::from_fn(|j| mu[j]);
    let (hi_d, lo_d): ([f64; D], [f64; D]) = (
        std::array::from_fn(|j| hi[j]),
        std::array::from_fn(|j| lo[j]),
    );
    for (blk_i, rb) in r {
        let base = blk_i * B;
        for i in 0..B {
            rr[i] = if rb[i] < R_MIN { 0.0 } else { rb[i] };
        }
        if D == 0 {
            second_block_dyn(d, data, base, &rr, mu, hi, lo, acc, extra);
            continue;
        }
        for (j, x) in xs.iter_mut().enumerate() {
            load(x, data.cols, j * np + base);
        }
        let Some(acc) = acc.get_mut(..D * (D + 1) / 2 * B) else {
            return;
        };
        for i in 0..B {
            let mut dd = [0.0f64; D];
            for j in 0..D {
                dd[j] = diff::<MODE>(j, D, xs[j][i] - mu_d[j], hi_d[j], lo_d[j]);
            }
            let mut t = 0;
            for a in 0..D {
                let ra = rr[i] * dd[a];
                for bb in 0..a + 1 {
                    acc[t * B + i] += ra * dd[bb];
                    t += 1;
                }
            }
        }
    }
    let mut t = 0;
    for a in 0..d {
        for bb in 0..a + 1 {
            cov[a * d + bb] = reduce(&acc[t * B..(t + 1) * B]);
            t += 1;
        }
    }
}

/// One block of [`second_moments`] for `d` known at run time (`rr`: the block's responsibilities,
/// already cut at [`R_MIN`]; `scratch`: `d × B`); the same operations in the same order.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn second_block_dyn(
    d: usize,
    data: &Data<'_>,
    base: usize,
    rr: &Blk,
    mu: &[f64],
    hi: &[f64],
    lo: &[f64],
    acc: &mut [f64],
    scratch: &mut [f64],
) {
    let np = data.np;
    let (mut ra, mut x, mut db) = ([0.0f64; B], [0.0f64; B], [0.0f64; B]);
    for j in 0..d {
        load(&mut x, data.cols, j * np + base);
        let (h, l, mj) = (hi[j], lo[j], mu[j]);
        if let Some(o) = blk_mut(scratch, j * B) {
            for i in 0..B {
                o[i] = diff::<MODE_ANY>(j, d, x[i] - mj, h, l);
            }
        }
    }
    let mut t = 0;
    for a in 0..d {
        load(&mut x, scratch, a * B);
        for i in 0..B {
            ra[i] = rr[i] * x[i];
        }
        for bb in 0..a + 1 {
            load(&mut db, scratch, bb * B);
            if let Some(o) = blk_mut(acc, t * B) {
                for i in 0..B {
                    o[i] += ra[i] * db[i];
                }
            }
            t += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn ln_is_within_two_ulp_of_std() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let mut worst = (0.0f64, 0.0f64);
        let mut xs: Vec<f64> = (0..200_000)
            .map(|_| 10f64.powf(rng.random_range(-300.0..300.0)))
            .collect();
        xs.extend((0..200_000).map(|_| rng.random_range(0.5..30.0)));
        xs.extend([
            1.0,
            2.0,
            0.5,
            std::f64::consts::SQRT_2,
            f64::MIN_POSITIVE,
            f64::MAX,
        ]);
        xs.extend([1.0 + f64::EPSILON, 1.0 - f64::EPSILON / 2.0, 20.0]);
        for x in xs {
            let (a, b) = (ln(x), x.ln());
            let e = if a == b {
                0.0
            } else {
                (a - b).abs() / (b.abs().max(f64::MIN_POSITIVE) * f64::EPSILON)
            };
            if e > worst.0 {
                worst = (e, x);
            }
        }
        assert_eq!(ln(1.0), 0.0);
        assert!(
            worst.0 <= 2.0,
            "worst error {} ulp at x = {}",
            worst.0,
            worst.1
        );
    }

    #[test]
    fn sin_cos_is_within_an_ulp_of_one_of_std_on_the_circle() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(12);
        let mut xs: Vec<f64> = (0..200_000)
            .map(|_| rng.random_range(0.0..std::f64::consts::TAU))
            .collect();
        xs.extend((0..8).map(|i| i as f64 * std::f64::consts::FRAC_PI_4));
        let below_tau = f64::from_bits(std::f64::consts::TAU.to_bits() - 1);
        xs.extend([0.0, 1e-300, 3.0, below_tau, -1.0, 100.0]);
        let mut worst = 0.0f64;
        for x in xs {
            let (s, c) = sin_cos(x);
            let (s0, c0) = x.sin_cos();
            worst = worst.max((s - s0).abs()).max((c - c0).abs());
        }
        assert!(worst <= f64::EPSILON, "worst absolute error {worst}");
        assert_eq!(sin_cos(0.0), (0.0, 1.0));
    }

    #[test]
    fn wrap_maps_angle_differences_into_minus_pi_pi() {
        for v in [-6.0, -3.5, -PI, -1.0, 0.0, 3.0, PI, 6.2] {
            let w = wrap(v);
            assert!((-PI..PI).contains(&w), "{w}");
            assert!((wrap_pi(v) - w).abs() < 1e-15);
            assert_eq!(diff::<MODE_ANY>(0, 1, v, PI, -PI), w);
            assert_eq!(
                diff::<MODE_ANY>(0, 1, v, f64::INFINITY, f64::NEG_INFINITY),
                v
            );
            assert_eq!(diff::<MODE_LAST>(0, 2, v, 0.0, 0.0), v);
            assert_eq!(diff::<MODE_LAST>(1, 2, v, 0.0, 0.0), w);
        }
    }

    #[test]
    fn reduce_sums_in_a_fixed_order() {
        let v: Vec<f64> = (0..B).map(|i| i as f64).collect();
        assert_eq!(reduce(&v), (B * (B - 1) / 2) as f64);
    }
}
