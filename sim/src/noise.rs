//! Seeded, smooth random signals for the simulated operator: spatial wander, speed variation and
//! physiological tremor.
//!
//! A [`SmoothNoise`] is a sum of `N` sinusoids with random frequencies drawn uniformly from a band
//! `[f_lo, f_hi]` and random phases, normalised to unit RMS per axis:
//!
//! ```text
//! n(t) = √(2/N) Σ_i sin(2π f_i t + φ_i)
//! ```
//!
//! It is smooth (band-limited), cheap (`N` sines per axis per sample) and reproducible for a
//! seed. Wander uses a band of a few tenths of a hertz, tremor the 8–12 Hz band.

use rand::Rng;
use reprise_hal::Vec3;

const N: usize = 4;

/// Band-limited unit-RMS noise on three axes (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SmoothNoise {
    omega_radps: [[f64; N]; 3],
    phase_rad: [[f64; N]; 3],
}

impl SmoothNoise {
    /// Noise in the band `[f_lo_hz, f_hi_hz]`, drawn from `rng`.
    pub fn new<R: Rng + ?Sized>(rng: &mut R, f_lo_hz: f64, f_hi_hz: f64) -> Self {
        let (lo, hi) = (f_lo_hz.min(f_hi_hz).max(0.0), f_hi_hz.max(f_lo_hz).max(0.0));
        let mut omega_radps = [[0.0; N]; 3];
        let mut phase_rad = [[0.0; N]; 3];
        for axis in 0..3 {
            for i in 0..N {
                let f = if hi > lo {
                    rng.random_range(lo..hi)
                } else {
                    lo
                };
                omega_radps[axis][i] = std::f64::consts::TAU * f;
                phase_rad[axis][i] = rng.random_range(0.0..std::f64::consts::TAU);
            }
        }
        Self {
            omega_radps,
            phase_rad,
        }
    }

    /// The value on every axis at time `t_s`; each axis has unit RMS over long times.
    pub fn at(&self, t_s: f64) -> Vec3 {
        let norm = (2.0 / N as f64).sqrt();
        let mut out = [0.0; 3];
        for (axis, o) in out.iter_mut().enumerate() {
            let (w, p) = (&self.omega_radps[axis], &self.phase_rad[axis]);
            *o = norm
                * w.iter()
                    .zip(p.iter())
                    .map(|(w, p)| (w * t_s + p).sin())
                    .sum::<f64>();
        }
        Vec3::new(out[0], out[1], out[2])
    }

    /// The first axis only (for scalar signals such as speed variation).
    pub fn scalar_at(&self, t_s: f64) -> f64 {
        let norm = (2.0 / N as f64).sqrt();
        let (w, p) = (&self.omega_radps[0], &self.phase_rad[0]);
        norm * w
            .iter()
            .zip(p.iter())
            .map(|(w, p)| (w * t_s + p).sin())
            .sum::<f64>()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn noise_has_unit_rms_and_is_reproducible_for_a_seed() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let n = SmoothNoise::new(&mut rng, 0.2, 0.6);
        let mut rng2 = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        assert_eq!(n, SmoothNoise::new(&mut rng2, 0.2, 0.6));
        let (mut ss, count) = (Vec3::zeros(), 200_000);
        for k in 0..count {
            let v = n.at(k as f64 * 0.01);
            ss += v.component_mul(&v);
        }
        let rms = (ss / count as f64).map(f64::sqrt);
        // Cross terms between sinusoids of different frequencies average out over 2000 s.
        assert!(rms.iter().all(|r| (r - 1.0).abs() < 0.1), "{rms:?}");
    }
}
