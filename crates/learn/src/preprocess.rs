//! From a raw demonstration to smooth positions, velocities and accelerations on an even grid.
//!
//! Steps (docs/method.md, "Preprocessing"):
//! 1. linear interpolation onto an even grid at the take's own median sample rate (rows may be
//!    uneven; nothing is lost at this step);
//! 2. **Savitzky–Golay** smoothing and differentiation: a least-squares polynomial of degree `p`
//!    fitted over a sliding window of `2m+1` samples; its value, first and second derivative at
//!    the sample are the smoothed `x`, `ẋ`, `ẍ`. It has no phase lag (symmetric window), keeps
//!    peaks of the dips better than a low-pass of the same noise rejection, gives all three
//!    signals from one fit, and handles the ends by evaluating the first/last full-window fit
//!    off-centre instead of padding;
//! 3. linear interpolation of the smoothed signals onto the learning grid (default 50 Hz), or the
//!    paper's fixed number of samples `n` per take.

use crate::cholesky::{cholesky, solve};
use crate::demo::Demonstration;
use crate::error::{LearnError, Result};
use serde::{Deserialize, Serialize};

/// How takes are put on a common time base.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum TimeBase {
    /// Keep each take's real time, sampled at `rate_hz` (default; docs/method.md).
    CommonRate {
        /// Learning-grid rate, Hz.
        rate_hz: f64,
    },
    /// The paper's form: every take linearly resampled to `n` samples and its time axis scaled to
    /// the reference's duration (equivalently, each take gets its own `τ`).
    FixedSamples {
        /// Samples per take.
        n: usize,
    },
}

/// Smoothing filter settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SmoothOptions {
    /// Savitzky–Golay window length, s (the whole window, `2m+1` samples).
    pub window_s: f64,
    /// Polynomial degree (≥ 2 so that an acceleration exists).
    pub order: usize,
}

impl Default for SmoothOptions {
    /// 0.15 s cubic: about 8 Hz bandwidth, well above the ~1 Hz content of a peg insertion and
    /// below the 10–50 Hz tremor and quantisation noise of a teleoperated take.
    fn default() -> Self {
        Self {
            window_s: 0.15,
            order: 3,
        }
    }
}

/// A take after preprocessing: even grid, smoothed position and its derivatives.
#[derive(Debug, Clone, PartialEq)]
pub struct Processed {
    /// Time of each grid sample from the take's start, s (after the fixed-n rescaling if used).
    pub t_s: Vec<f64>,
    /// `x[d][i]`.
    pub x: Vec<Vec<f64>>,
    /// `ẋ[d][i]`, units/s.
    pub xd: Vec<Vec<f64>>,
    /// `ẍ[d][i]`, units/s².
    pub xdd: Vec<Vec<f64>>,
    /// Factor by which the time axis was stretched (`t_s` = real time × this; 1 unless the
    /// paper's fixed-n resampling is used).
    pub time_scale: f64,
}

impl Processed {
    /// Number of grid samples.
    pub fn len(&self) -> usize {
        self.t_s.len()
    }
    /// Whether empty.
    pub fn is_empty(&self) -> bool {
        self.t_s.is_empty()
    }
}

/// Linear interpolation of `(t, y)` at `tq` (clamped at the ends). `t` strictly increasing.
/// `hint` speeds up monotone queries.
pub(crate) fn interp(t: &[f64], y: &[f64], tq: f64, hint: &mut usize) -> f64 {
    let n = t.len();
    if n == 0 {
        return 0.0;
    }
    if tq <= t[0] {
        return y[0];
    }
    if tq >= t[n - 1] {
        return y[n - 1];
    }
    let mut i = (*hint).min(n - 2);
    while i > 0 && t[i] > tq {
        i -= 1;
    }
    while i + 1 < n - 1 && t[i + 1] <= tq {
        i += 1;
    }
    *hint = i;
    let w = (tq - t[i]) / (t[i + 1] - t[i]);
    y[i] + w * (y[i + 1] - y[i])
}

/// Samples `(t, y)` by linear interpolation at `n` even times `t0 + k·dt`.
pub fn resample_linear(t: &[f64], y: &[f64], t0: f64, dt: f64, n: usize) -> Vec<f64> {
    let mut hint = 0;
    (0..n)
        .map(|k| interp(t, y, t0 + k as f64 * dt, &mut hint))
        .collect()
}

/// Savitzky–Golay filter: for a window of `2m+1` samples, polynomial degree `p`, the weights that
/// give the `k`-th derivative of the least-squares polynomial evaluated at offset `e` from the
/// window centre: `c_j = Σ_q (dᵏ/duᵏ u^q)|_{u=e/m} [(AᵀA)⁻¹Aᵀ]_{q,j}` with `A_{j,q} = (j/m)^q`,
/// scaled by `(m·dt)^-k`. (Savitzky & Golay 1964; the off-centre rows handle the ends.)
#[derive(Debug, Clone)]
pub struct SavitzkyGolay {
    m: usize,
    p: usize,
    /// `pinv[q][j]`, `(AᵀA)⁻¹Aᵀ`.
    pinv: Vec<Vec<f64>>,
}

impl SavitzkyGolay {
    /// A filter of half-width `m ≥ 1` and degree `p` with `p < 2m+1`.
    pub fn new(m: usize, p: usize) -> Result<Self> {
        if m == 0 || p + 1 > 2 * m + 1 {
            return Err(LearnError::InvalidOption(format!(
                "Savitzky–Golay window of {} samples cannot fit degree {p}",
                2 * m + 1
            )));
        }
        let w = 2 * m + 1;
        let q = p + 1;
        let u = |j: usize| (j as f64 - m as f64) / m as f64;
        let mut ata = vec![0.0; q * q];
        for j in 0..w {
            for a in 0..q {
                for b in 0..q {
                    ata[a * q + b] += u(j).powi((a + b) as i32);
                }
            }
        }
        let mut l = vec![0.0; q * q];
        if !cholesky(&ata, q, &mut l) {
            return Err(LearnError::Numerical(
                "Savitzky–Golay normal matrix singular".into(),
            ));
        }
        let mut pinv = vec![vec![0.0; w]; q];
        let mut col = vec![0.0; q];
        for j in 0..w {
            for (a, c) in col.iter_mut().enumerate() {
                *c = u(j).powi(a as i32);
            }
            solve(&l, q, &mut col);
            for a in 0..q {
                pinv[a][j] = col[a];
            }
        }
        Ok(Self { m, p, pinv })
    }

    /// Weights for derivative `k` at offset `e` (samples, `-m..=m`) from the centre, in units of
    /// `1/dt^k` with `dt = 1`.
    fn weights(&self, k: usize, e: f64) -> Vec<f64> {
        let w = 2 * self.m + 1;
        let ue = e / self.m as f64;
        let mut out = vec![0.0; w];
        for q in k..=self.p {
            // dᵏ/duᵏ u^q = q!/(q-k)! u^(q-k)
            let mut coef = 1.0;
            for r in 0..k {
                coef *= (q - r) as f64;
            }
            let basis = coef * ue.powi((q - k) as i32);
            for (j, o) in out.iter_mut().enumerate() {
                *o += basis * self.pinv[q][j];
            }
        }
        let scale = (self.m as f64).powi(k as i32);
        for o in &mut out {
            *o /= scale;
        }
        out
    }

    /// Smoothed derivative `k` of evenly spaced `y` (spacing `dt`) at sample `i`. Needs
    /// `y.len() ≥ 2m+1`; returns 0 otherwise.
    pub fn apply_at(&self, y: &[f64], k: usize, dt: f64, i: usize, centre: &[f64]) -> f64 {
        let n = y.len();
        let w = 2 * self.m + 1;
        let m = self.m;
        if n < w || i >= n {
            return 0.0;
        }
        let scale = dt.powi(k as i32);
        let s: f64 = if i >= m && i + m < n {
            centre
                .iter()
                .zip(&y[i - m..i + m + 1])
                .map(|(c, v)| c * v)
                .sum()
        } else if i < m {
            let c = self.weights(k, i as f64 - m as f64);
            c.iter().zip(&y[..w]).map(|(c, v)| c * v).sum()
        } else {
            let c = self.weights(k, (i + w - n) as f64 - m as f64);
            c.iter().zip(&y[n - w..]).map(|(c, v)| c * v).sum()
        };
        s / scale
    }

    /// Centre-row weights for derivative `k`, for [`SavitzkyGolay::apply_at`].
    pub fn centre_weights(&self, k: usize) -> Vec<f64> {
        self.weights(k, 0.0)
    }

    /// Smoothed derivative `k` (0, 1, 2) of evenly spaced `y` with spacing `dt`, at every sample.
    pub fn apply(&self, y: &[f64], k: usize, dt: f64) -> Vec<f64> {
        let c = self.centre_weights(k);
        (0..y.len())
            .map(|i| self.apply_at(y, k, dt, i, &c))
            .collect()
    }
}

/// Median spacing of `t`, s.
fn median_dt(t: &[f64]) -> f64 {
    let mut d: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
    d.sort_by(f64::total_cmp);
    d.get(d.len() / 2).copied().unwrap_or(1.0)
}

/// Smooths and differentiates evenly spaced samples (spacing `dt`) and returns `(x, ẋ, ẍ)` per
/// column at every `stride`-th sample.
#[allow(clippy::type_complexity)]
fn smooth_columns(
    cols: &[Vec<f64>],
    dt: f64,
    smooth: SmoothOptions,
    stride: usize,
) -> Result<(Vec<Vec<f64>>, Vec<Vec<f64>>, Vec<Vec<f64>>)> {
    let n = cols.first().map(Vec::len).unwrap_or(0);
    let p = smooth.order.max(2);
    let mut m = ((smooth.window_s / dt - 1.0) / 2.0).round().max(1.0) as usize;
    m = m.max(p.div_ceil(2));
    if 2 * m + 1 > n {
        m = (n.saturating_sub(1)) / 2;
    }
    let sg = SavitzkyGolay::new(m, p.min(2 * m))?;
    let stride = stride.max(1);
    let mut out: [Vec<Vec<f64>>; 3] = Default::default();
    for (k, o) in out.iter_mut().enumerate() {
        let c = sg.centre_weights(k);
        *o = cols
            .iter()
            .map(|col| {
                (0..n)
                    .step_by(stride)
                    .map(|i| sg.apply_at(col, k, dt, i, &c))
                    .collect()
            })
            .collect();
    }
    let [x, xd, xdd] = out;
    Ok((x, xd, xdd))
}

/// Preprocesses one take. `fixed_n_duration_s`: with [`TimeBase::FixedSamples`], the duration
/// the take's time axis is scaled to (the reference's).
pub fn preprocess(
    demo: &Demonstration,
    time_base: TimeBase,
    smooth: SmoothOptions,
    fixed_n_duration_s: f64,
) -> Result<Processed> {
    let t = &demo.t_s;
    let t0 = t.first().copied().unwrap_or(0.0);
    let dur = demo.duration_s();
    if !(dur > 0.0) {
        return Err(LearnError::Inconsistent(format!(
            "{}: zero duration",
            demo.name
        )));
    }
    // Time steps the smoothing window cannot serve are almost always a wrong time unit: say so
    // rather than let the Savitzky–Golay filter fail on a window of one or two samples.
    let (step, window) = (median_dt(t), smooth.window_s);
    if dur < window || step > window {
        return Err(LearnError::Inconsistent(format!(
            "{}: {} s long with samples {step:.3e} s apart, but smoothing needs a take longer \
             than its {window} s window and samples closer than that: is `t` in seconds?",
            demo.name, dur
        )));
    }
    match time_base {
        TimeBase::CommonRate { rate_hz } => {
            if !(rate_hz > 0.0 && rate_hz.is_finite()) {
                return Err(LearnError::InvalidOption(format!(
                    "learning rate {rate_hz} Hz"
                )));
            }
            // Even fine grid at (about) the take's own median rate, an integer divisor of the
            // learning period so that learning samples are fine samples.
            let dt = 1.0 / rate_hz;
            let stride = (dt / median_dt(t)).round().clamp(1.0, 1e6) as usize;
            let fine_dt = dt / stride as f64;
            let n_fine = (dur / fine_dt + 1e-9).floor() as usize + 1;
            let fine: Vec<Vec<f64>> = demo
                .columns
                .iter()
                .map(|c| resample_linear(t, c, t0, fine_dt, n_fine))
                .collect();
            let (x, xd, xdd) = smooth_columns(&fine, fine_dt, smooth, stride)?;
            let n = x.first().map(Vec::len).unwrap_or(0);
            Ok(Processed {
                t_s: (0..n).map(|k| k as f64 * dt).collect(),
                x,
                xd,
                xdd,
                time_scale: 1.0,
            })
        }
        TimeBase::FixedSamples { n } => {
            if n < 10 {
                return Err(LearnError::InvalidOption(format!(
                    "fixed resampling to {n} samples"
                )));
            }
            let dt = dur / (n - 1) as f64;
            let cols: Vec<Vec<f64>> = demo
                .columns
                .iter()
                .map(|c| resample_linear(t, c, t0, dt, n))
                .collect();
            let (x, mut xd, mut xdd) = smooth_columns(&cols, dt, smooth, 1)?;
            // Stretch the time axis to the reference duration: t' = c t.
            let c = if fixed_n_duration_s > 0.0 {
                fixed_n_duration_s / dur
            } else {
                1.0
            };
            for col in &mut xd {
                col.iter_mut().for_each(|v| *v /= c);
            }
            for col in &mut xdd {
                col.iter_mut().for_each(|v| *v /= c * c);
            }
            Ok(Processed {
                t_s: (0..n).map(|k| k as f64 * dt * c).collect(),
                x,
                xd,
                xdd,
                time_scale: c,
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn savitzky_golay_is_exact_on_cubics_including_the_ends() {
        let dt = 0.01;
        let f = |t: f64| 1.0 + 2.0 * t - 3.0 * t * t + 0.5 * t * t * t;
        let fd = |t: f64| 2.0 - 6.0 * t + 1.5 * t * t;
        let fdd = |t: f64| -6.0 + 3.0 * t;
        let y: Vec<f64> = (0..50).map(|i| f(i as f64 * dt)).collect();
        let sg = SavitzkyGolay::new(6, 3).unwrap();
        let (a, b, c) = (
            sg.apply(&y, 0, dt),
            sg.apply(&y, 1, dt),
            sg.apply(&y, 2, dt),
        );
        for i in 0..50 {
            let t = i as f64 * dt;
            assert!((a[i] - f(t)).abs() < 1e-9, "x at {i}");
            assert!(
                (b[i] - fd(t)).abs() < 1e-7,
                "xd at {i}: {} vs {}",
                b[i],
                fd(t)
            );
            assert!((c[i] - fdd(t)).abs() < 1e-5, "xdd at {i}");
        }
    }

    #[test]
    fn uneven_rows_resample_onto_the_learning_grid() {
        // x = sin(t) sampled unevenly at ~1 kHz; derivatives must match cos and -sin.
        let mut t: Vec<f64> = vec![0.0];
        for i in 1..3000 {
            t.push(t[i - 1] + if i % 3 == 0 { 0.0015 } else { 0.00075 });
        }
        let x: Vec<f64> = t.iter().map(|v| v.sin()).collect();
        let d = Demonstration::new("s", vec!["x".into()], t, vec![x]).unwrap();
        let p = preprocess(
            &d,
            TimeBase::CommonRate { rate_hz: 50.0 },
            SmoothOptions::default(),
            0.0,
        )
        .unwrap();
        assert!((p.t_s[1] - 0.02).abs() < 1e-12);
        for i in 5..p.len() - 5 {
            let tt = p.t_s[i];
            assert!((p.x[0][i] - tt.sin()).abs() < 1e-5);
            assert!((p.xd[0][i] - tt.cos()).abs() < 1e-4);
            assert!((p.xdd[0][i] + tt.sin()).abs() < 1e-3);
        }
    }

    #[test]
    fn fixed_samples_stretches_time_to_the_reference_duration() {
        let t: Vec<f64> = (0..200).map(|i| i as f64 * 0.01).collect(); // 1.99 s
        let x: Vec<f64> = t.iter().map(|v| 3.0 * v).collect();
        let d = Demonstration::new("s", vec!["x".into()], t, vec![x]).unwrap();
        let p = preprocess(
            &d,
            TimeBase::FixedSamples { n: 100 },
            SmoothOptions::default(),
            3.98,
        )
        .unwrap();
        assert_eq!(p.len(), 100);
        assert!((p.t_s[99] - 3.98).abs() < 1e-9);
        assert!(
            (p.xd[0][50] - 1.5).abs() < 1e-9,
            "slope halves when time doubles"
        );
    }
}
