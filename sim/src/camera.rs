//! What the operator sees of the slave: a lock-free view the slave publishes into, and a camera
//! that looks at it late and noisily.
//!
//! [`SlaveView`] is a single-writer, many-reader ring of `(time, position)` samples. Each slot is a
//! seqlock made of atomics (a sequence counter that is odd while the slot is written), so readers
//! in other threads never block the slave and never see a torn sample; the slave writes once per
//! servo period. [`Camera`] samples the view at its frame rate, `delay` seconds in the past, and
//! adds isotropic Gaussian noise: `ŝ(t) = s(t − delay) + n`, `n ~ N(0, σ² I)`.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use reprise_hal::Vec3;
use serde::{Deserialize, Serialize};
use std::sync::atomic::{fence, AtomicU64, Ordering};
use std::sync::Arc;

#[derive(Debug, Default)]
struct Slot {
    seq: AtomicU64,
    t_ns: AtomicU64,
    p: [AtomicU64; 3],
}

#[derive(Debug)]
struct Ring {
    slots: Box<[Slot]>,
    head: AtomicU64,
}

/// Lock-free ring of the slave's recent true positions (module docs). Clones share the ring.
#[derive(Debug, Clone)]
pub struct SlaveView {
    ring: Arc<Ring>,
}

impl SlaveView {
    /// A view holding the last `capacity` samples (at least 2).
    pub fn new(capacity: usize) -> Self {
        let slots = (0..capacity.max(2))
            .map(|_| Slot::default())
            .collect::<Vec<_>>()
            .into_boxed_slice();
        Self {
            ring: Arc::new(Ring {
                slots,
                head: AtomicU64::new(0),
            }),
        }
    }

    /// Publish a sample. Only one writer (the slave) may call this.
    pub(crate) fn publish(&self, t_ns: u64, p: &Vec3) {
        let ring = &*self.ring;
        let h = ring.head.load(Ordering::Relaxed);
        let n = ring.slots.len() as u64;
        let Some(slot) = ring.slots.get((h % n) as usize) else {
            return;
        };
        slot.seq.fetch_add(1, Ordering::Relaxed);
        fence(Ordering::Release);
        slot.t_ns.store(t_ns, Ordering::Relaxed);
        for (a, v) in slot.p.iter().zip(p.iter()) {
            a.store(v.to_bits(), Ordering::Relaxed);
        }
        slot.seq.fetch_add(1, Ordering::Release);
        ring.head.store(h + 1, Ordering::Release);
    }

    fn read_slot(slot: &Slot) -> Option<(u64, Vec3)> {
        for _ in 0..4 {
            let s1 = slot.seq.load(Ordering::Acquire);
            if s1 % 2 == 1 {
                std::hint::spin_loop();
                continue;
            }
            let t = slot.t_ns.load(Ordering::Relaxed);
            let p = Vec3::new(
                f64::from_bits(slot.p[0].load(Ordering::Relaxed)),
                f64::from_bits(slot.p[1].load(Ordering::Relaxed)),
                f64::from_bits(slot.p[2].load(Ordering::Relaxed)),
            );
            fence(Ordering::Acquire);
            if slot.seq.load(Ordering::Relaxed) == s1 {
                return Some((t, p));
            }
        }
        None
    }

    /// Number of samples published so far.
    pub fn published(&self) -> u64 {
        self.ring.head.load(Ordering::Acquire)
    }

    /// The newest sample, if any.
    pub fn latest(&self) -> Option<(u64, Vec3)> {
        self.at_or_before(u64::MAX)
    }

    /// The newest sample taken at or before `t_ns`; the oldest held one if all are newer.
    pub fn at_or_before(&self, t_ns: u64) -> Option<(u64, Vec3)> {
        let ring = &*self.ring;
        let h = ring.head.load(Ordering::Acquire);
        let n = ring.slots.len() as u64;
        let mut oldest = None;
        for k in 0..h.min(n) {
            let Some(slot) = ring.slots.get(((h - 1 - k) % n) as usize) else {
                continue;
            };
            if let Some((t, p)) = Self::read_slot(slot) {
                if t <= t_ns {
                    return Some((t, p));
                }
                oldest = Some((t, p));
            }
        }
        oldest
    }
}

/// How the operator's view of the slave is degraded.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraConfig {
    /// Latency of the view, s (default 0.06).
    pub delay_s: f64,
    /// Standard deviation of the position noise per axis, m (default 0.2 mm).
    pub noise_m: f64,
    /// Frame rate, Hz (default 60).
    pub frame_rate_hz: f64,
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            delay_s: 0.06,
            noise_m: 0.0002,
            frame_rate_hz: 60.0,
        }
    }
}

/// A delayed, noisy, frame-rate-limited look at a [`SlaveView`] (module docs).
#[derive(Debug, Clone)]
pub struct Camera {
    view: SlaveView,
    cfg: CameraConfig,
    rng: ChaCha8Rng,
    noise_m: f64,
    next_frame_s: f64,
    last: Option<Vec3>,
}

impl Camera {
    /// A camera on `view`, its noise drawn from `seed`.
    pub fn new(view: SlaveView, cfg: CameraConfig, seed: u64) -> Self {
        let noise_m = if cfg.noise_m.is_finite() {
            cfg.noise_m.max(0.0)
        } else {
            0.0
        };
        Self {
            view,
            cfg,
            rng: ChaCha8Rng::seed_from_u64(seed),
            noise_m,
            next_frame_s: 0.0,
            last: None,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &CameraConfig {
        &self.cfg
    }

    /// What the camera shows at time `t_s`: the last frame, taken at most one frame period ago, of
    /// the slave `delay` seconds before that frame. `None` until the slave has published.
    pub fn observe(&mut self, t_s: f64) -> Option<Vec3> {
        if t_s >= self.next_frame_s || self.last.is_none() {
            let seen_s = (t_s - self.cfg.delay_s).max(0.0);
            if let Some((_, p)) = self.view.at_or_before((seen_s * 1e9).round() as u64) {
                let mut draw = || -> f64 { StandardNormal.sample(&mut self.rng) };
                let n = Vec3::new(draw(), draw(), draw()) * self.noise_m;
                self.last = Some(p + n);
            }
            let period = 1.0 / self.cfg.frame_rate_hz.max(1e-3);
            self.next_frame_s = if self.next_frame_s + period > t_s {
                self.next_frame_s + period
            } else {
                t_s + period
            };
        }
        self.last
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn view_returns_the_newest_sample_not_after_the_asked_time() {
        let v = SlaveView::new(8);
        assert!(v.latest().is_none());
        for k in 0..20u64 {
            v.publish(k * 1000, &Vec3::new(k as f64, 0.0, 0.0));
        }
        assert_eq!(v.latest().map(|s| s.0), Some(19_000));
        assert_eq!(v.at_or_before(15_500).map(|s| s.1.x), Some(15.0));
        // older than the ring holds: the oldest held sample
        assert_eq!(v.at_or_before(100).map(|s| s.0), Some(12_000));
    }

    #[test]
    fn view_is_readable_from_another_thread_while_written() {
        let v = SlaveView::new(64);
        let r = v.clone();
        let reader = std::thread::spawn(move || {
            let mut bad = 0;
            for _ in 0..20_000 {
                if let Some((t, p)) = r.latest() {
                    // the writer always writes p = (t, 2t, 3t)
                    if p != Vec3::new(t as f64, 2.0 * t as f64, 3.0 * t as f64) {
                        bad += 1;
                    }
                }
            }
            bad
        });
        for t in 0..200_000u64 {
            v.publish(t, &Vec3::new(t as f64, 2.0 * t as f64, 3.0 * t as f64));
        }
        assert_eq!(reader.join().unwrap_or(1), 0);
    }

    #[test]
    fn camera_sees_the_past() {
        let v = SlaveView::new(256);
        for k in 0..200u64 {
            v.publish(k * 1_000_000, &Vec3::new(k as f64 * 1e-3, 0.0, 0.0));
        }
        let cfg = CameraConfig {
            delay_s: 0.05,
            noise_m: 0.0,
            frame_rate_hz: 1000.0,
        };
        let mut c = Camera::new(v, cfg, 1);
        let seen = c.observe(0.150).unwrap_or_default();
        assert!((seen.x - 0.100).abs() < 1e-12);
    }
}
