//! Fault injection on the send path: loss, delay with jitter, reordering, duplication,
//! corruption and a cut of the link for a given time, all drawn from a seeded generator so a run
//! is reproducible.
//!
//! Each end impairs what **it sends**; to impair both directions, configure both ends. Times are
//! on the end's own clock; the cut's start counts from the first datagram the end sends.
//!
//! ## Spec string (`--impair`)
//! Comma-separated `key=value` items, any order, each at most once; `none` (or an empty string)
//! means no impairment:
//!
//! | key | value | meaning |
//! |---|---|---|
//! | `loss` | probability | drop a datagram |
//! | `delay` | duration | fixed one-way delay added |
//! | `jitter` | duration | spread of the delay (see `dist`) |
//! | `dist` | `uniform` \| `normal` | jitter uniform in ±jitter (default), or normal with σ = jitter clipped to ±3σ; the delay never goes below 0 |
//! | `reorder` | probability | hold a datagram back by `reorder-gap` more, so later ones overtake it |
//! | `reorder-gap` | duration | default 2ms |
//! | `duplicate` | probability | send a datagram twice (the copy gets its own delay) |
//! | `corrupt` | probability | flip one random bit |
//! | `cut` | `DURATION@START` | drop everything from START to START+DURATION |
//! | `seed` | integer | generator seed (default 0) |
//!
//! A probability is a number in `[0, 1]` or a percentage (`5%`); a duration is a number with a
//! unit `ns`, `us`, `ms` or `s` (`2ms`, `0.5s`). Example:
//! `loss=0.05,delay=2ms,jitter=1ms,reorder=1%,duplicate=0.01,corrupt=0.001,cut=100ms@2s,seed=7`.

use super::codec::{Datagram, MAX_DATAGRAM};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::fmt;
use std::str::FromStr;

/// How the jitter is distributed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum JitterDist {
    /// Uniform in `[-jitter, +jitter]`.
    #[default]
    Uniform,
    /// Normal with standard deviation `jitter`, clipped to ±3σ.
    Normal,
}

/// A cut: everything sent in `[start, start + duration)` is dropped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Cut {
    /// Start, ns after the first datagram sent.
    pub start_ns: u64,
    /// Length, ns.
    pub duration_ns: u64,
}

/// What to do to outgoing datagrams.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Impairment {
    /// Probability of dropping a datagram.
    pub loss: f64,
    /// Fixed delay, ns.
    pub delay_ns: u64,
    /// Jitter, ns.
    pub jitter_ns: u64,
    /// Jitter distribution.
    pub dist: JitterDist,
    /// Probability of holding a datagram back by `reorder_gap_ns`.
    pub reorder: f64,
    /// Extra delay of a reordered datagram, ns.
    pub reorder_gap_ns: u64,
    /// Probability of sending a datagram twice.
    pub duplicate: f64,
    /// Probability of flipping one bit.
    pub corrupt: f64,
    /// A cut of the link.
    pub cut: Option<Cut>,
    /// Generator seed.
    pub seed: u64,
}

impl Default for Impairment {
    fn default() -> Self {
        Self::none()
    }
}

impl Impairment {
    /// No impairment at all.
    pub const fn none() -> Self {
        Self {
            loss: 0.0,
            delay_ns: 0,
            jitter_ns: 0,
            dist: JitterDist::Uniform,
            reorder: 0.0,
            reorder_gap_ns: 2_000_000,
            duplicate: 0.0,
            corrupt: 0.0,
            cut: None,
            seed: 0,
        }
    }

    /// Whether this changes nothing.
    pub fn is_none(&self) -> bool {
        self.loss == 0.0
            && self.delay_ns == 0
            && self.jitter_ns == 0
            && self.reorder == 0.0
            && self.duplicate == 0.0
            && self.corrupt == 0.0
            && self.cut.is_none()
    }
}

/// Why an impairment spec does not parse.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("impairment spec item `{item}`: {reason} (format: loss=0.05,delay=2ms,jitter=1ms,dist=uniform|normal,reorder=0.01,reorder-gap=2ms,duplicate=0.01,corrupt=0.001,cut=100ms@2s,seed=7)")]
pub struct ImpairParseError {
    /// The offending item.
    pub item: String,
    /// What is wrong with it.
    pub reason: &'static str,
}

fn parse_probability(v: &str) -> Option<f64> {
    let p = match v.strip_suffix('%') {
        Some(pct) => pct.trim().parse::<f64>().ok()? / 100.0,
        None => v.parse::<f64>().ok()?,
    };
    (0.0..=1.0).contains(&p).then_some(p)
}

/// Parse a duration with a unit (`ns`, `us`, `ms`, `s`) into ns.
pub fn parse_duration_ns(v: &str) -> Option<u64> {
    let (num, scale) = if let Some(n) = v.strip_suffix("ns") {
        (n, 1.0)
    } else if let Some(n) = v.strip_suffix("us") {
        (n, 1e3)
    } else if let Some(n) = v.strip_suffix("ms") {
        (n, 1e6)
    } else if let Some(n) = v.strip_suffix('s') {
        (n, 1e9)
    } else {
        return None;
    };
    let x = num.trim().parse::<f64>().ok()? * scale;
    (0.0..1.8e19).contains(&x).then_some(x.round() as u64)
}

fn fmt_duration(ns: u64) -> String {
    if ns.is_multiple_of(1_000_000) {
        format!("{}ms", ns / 1_000_000)
    } else if ns.is_multiple_of(1_000) {
        format!("{}us", ns / 1_000)
    } else {
        format!("{ns}ns")
    }
}

impl FromStr for Impairment {
    type Err = ImpairParseError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let mut imp = Impairment::none();
        let s = s.trim();
        if s.is_empty() || s == "none" {
            return Ok(imp);
        }
        let mut seen: Vec<&str> = Vec::new();
        for item in s.split(',').map(str::trim) {
            let err = |reason| ImpairParseError {
                item: item.to_owned(),
                reason,
            };
            let (k, v) = item
                .split_once('=')
                .ok_or_else(|| err("expected key=value"))?;
            let (k, v) = (k.trim(), v.trim());
            if seen.contains(&k) {
                return Err(err("given twice"));
            }
            seen.push(k);
            let prob = || {
                parse_probability(v)
                    .ok_or_else(|| err("expected a probability in [0, 1] or a percentage"))
            };
            let dur = || {
                parse_duration_ns(v)
                    .ok_or_else(|| err("expected a duration with a unit: ns, us, ms or s"))
            };
            match k {
                "loss" => imp.loss = prob()?,
                "delay" => imp.delay_ns = dur()?,
                "jitter" => imp.jitter_ns = dur()?,
                "dist" => {
                    imp.dist = match v {
                        "uniform" => JitterDist::Uniform,
                        "normal" => JitterDist::Normal,
                        _ => return Err(err("expected uniform or normal")),
                    }
                }
                "reorder" => imp.reorder = prob()?,
                "reorder-gap" => imp.reorder_gap_ns = dur()?,
                "duplicate" | "dup" => imp.duplicate = prob()?,
                "corrupt" => imp.corrupt = prob()?,
                "cut" => {
                    let (d, at) = v
                        .split_once('@')
                        .ok_or_else(|| err("expected DURATION@START, e.g. 100ms@2s"))?;
                    let bad = || err("expected DURATION@START with units, e.g. 100ms@2s");
                    imp.cut = Some(Cut {
                        duration_ns: parse_duration_ns(d.trim()).ok_or_else(bad)?,
                        start_ns: parse_duration_ns(at.trim()).ok_or_else(bad)?,
                    });
                }
                "seed" => imp.seed = v.parse().map_err(|_| err("expected an unsigned integer"))?,
                _ => return Err(err("unknown key")),
            }
        }
        Ok(imp)
    }
}

impl fmt::Display for Impairment {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.is_none() {
            return f.write_str("none");
        }
        write!(
            f,
            "loss={},delay={},jitter={},dist={},reorder={},reorder-gap={},duplicate={},corrupt={}",
            self.loss,
            fmt_duration(self.delay_ns),
            fmt_duration(self.jitter_ns),
            match self.dist {
                JitterDist::Uniform => "uniform",
                JitterDist::Normal => "normal",
            },
            self.reorder,
            fmt_duration(self.reorder_gap_ns),
            self.duplicate,
            self.corrupt
        )?;
        if let Some(c) = self.cut {
            write!(
                f,
                ",cut={}@{}",
                fmt_duration(c.duration_ns),
                fmt_duration(c.start_ns)
            )?;
        }
        write!(f, ",seed={}", self.seed)
    }
}

/// What the impairer did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ImpairStats {
    /// Datagrams offered.
    pub offered: u64,
    /// Dropped by `loss`.
    pub dropped_loss: u64,
    /// Dropped by the cut.
    pub dropped_cut: u64,
    /// Dropped because the delay queue was full.
    pub dropped_overflow: u64,
    /// Extra copies sent.
    pub duplicated: u64,
    /// Bits flipped.
    pub corrupted: u64,
    /// Held back to be overtaken.
    pub reordered: u64,
}

/// Datagrams the delay queue holds at most.
pub const QUEUE_SLOTS: usize = 256;

struct Slot {
    due_ns: u64,
    len: usize,
    used: bool,
    buf: Datagram,
}

/// Applies an [`Impairment`] to outgoing datagrams; its queue is allocated once, up front.
pub struct Impairer {
    cfg: Impairment,
    rng: ChaCha8Rng,
    epoch_ns: Option<u64>,
    slots: Vec<Slot>,
    in_queue: usize,
    stats: ImpairStats,
}

impl fmt::Debug for Impairer {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Impairer")
            .field("cfg", &self.cfg)
            .field("in_queue", &self.in_queue)
            .field("stats", &self.stats)
            .finish()
    }
}

impl Impairer {
    /// An impairer for `cfg`, seeded with `cfg.seed`.
    pub fn new(cfg: Impairment) -> Self {
        let slots = if cfg.delay_ns == 0 && cfg.jitter_ns == 0 && cfg.reorder == 0.0 {
            0
        } else {
            QUEUE_SLOTS
        };
        Self {
            cfg,
            rng: ChaCha8Rng::seed_from_u64(cfg.seed),
            epoch_ns: None,
            slots: (0..slots)
                .map(|_| Slot {
                    due_ns: 0,
                    len: 0,
                    used: false,
                    buf: [0; MAX_DATAGRAM],
                })
                .collect(),
            in_queue: 0,
            stats: ImpairStats::default(),
        }
    }

    /// The configuration.
    pub fn config(&self) -> &Impairment {
        &self.cfg
    }

    /// What was done so far.
    pub fn stats(&self) -> &ImpairStats {
        &self.stats
    }

    /// Datagrams waiting in the delay queue.
    pub fn queued(&self) -> usize {
        self.in_queue
    }

    fn delay_sample_ns(&mut self) -> u64 {
        let j = self.cfg.jitter_ns as f64;
        let jitter = match self.cfg.dist {
            _ if self.cfg.jitter_ns == 0 => 0.0,
            JitterDist::Uniform => self.rng.random_range(-j..=j),
            JitterDist::Normal => {
                // Box–Muller.
                let u1: f64 = self.rng.random::<f64>().max(f64::MIN_POSITIVE);
                let u2: f64 = self.rng.random();
                let z = (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
                (z * j).clamp(-3.0 * j, 3.0 * j)
            }
        };
        (self.cfg.delay_ns as f64 + jitter).max(0.0) as u64
    }

    /// Offer `datagram`, sent at `now_ns`: it is dropped, passed to `send` now, or queued to be
    /// passed by a later [`Impairer::flush`].
    pub fn submit(&mut self, now_ns: u64, datagram: &[u8], send: &mut impl FnMut(&[u8])) {
        self.stats.offered += 1;
        let epoch = *self.epoch_ns.get_or_insert(now_ns);
        if let Some(cut) = self.cfg.cut {
            let t = now_ns.saturating_sub(epoch);
            if t >= cut.start_ns && t - cut.start_ns < cut.duration_ns {
                self.stats.dropped_cut += 1;
                return;
            }
        }
        if self.cfg.loss > 0.0 && self.rng.random_bool(self.cfg.loss) {
            self.stats.dropped_loss += 1;
            return;
        }
        let copies = if self.cfg.duplicate > 0.0 && self.rng.random_bool(self.cfg.duplicate) {
            self.stats.duplicated += 1;
            2
        } else {
            1
        };
        let flip = if self.cfg.corrupt > 0.0
            && !datagram.is_empty()
            && self.rng.random_bool(self.cfg.corrupt)
        {
            self.stats.corrupted += 1;
            Some(self.rng.random_range(0..datagram.len() * 8))
        } else {
            None
        };
        for _ in 0..copies {
            let mut delay = self.delay_sample_ns();
            if self.cfg.reorder > 0.0 && self.rng.random_bool(self.cfg.reorder) {
                self.stats.reordered += 1;
                delay += self.cfg.reorder_gap_ns;
            }
            if delay == 0 && flip.is_none() {
                send(datagram);
                continue;
            }
            let Some(slot) = self.slots.iter_mut().find(|s| !s.used) else {
                if delay == 0 {
                    // No queue (no delay configured): corrupt in a stack copy.
                    let mut tmp = [0u8; MAX_DATAGRAM];
                    let n = datagram.len().min(MAX_DATAGRAM);
                    tmp[..n].copy_from_slice(&datagram[..n]);
                    if let Some(bit) = flip {
                        if let Some(b) = tmp.get_mut(bit / 8) {
                            *b ^= 1 << (bit % 8);
                        }
                    }
                    send(&tmp[..n]);
                } else {
                    self.stats.dropped_overflow += 1;
                }
                continue;
            };
            let n = datagram.len().min(MAX_DATAGRAM);
            slot.buf[..n].copy_from_slice(&datagram[..n]);
            if let Some(bit) = flip {
                if let Some(b) = slot.buf.get_mut(bit / 8) {
                    *b ^= 1 << (bit % 8);
                }
            }
            slot.len = n;
            slot.due_ns = now_ns.saturating_add(delay);
            slot.used = true;
            self.in_queue += 1;
        }
        // A zero-delay corrupted datagram put in the queue goes out now.
        self.flush(now_ns, send);
    }

    /// Pass every queued datagram due by `now_ns` to `send`, earliest first.
    pub fn flush(&mut self, now_ns: u64, send: &mut impl FnMut(&[u8])) {
        while self.in_queue > 0 {
            let next = self
                .slots
                .iter_mut()
                .filter(|s| s.used && s.due_ns <= now_ns)
                .min_by_key(|s| s.due_ns);
            let Some(slot) = next else { break };
            slot.used = false;
            self.in_queue -= 1;
            send(&slot.buf[..slot.len]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spec_string_parses_and_prints_back() {
        let s = "loss=0.05,delay=2ms,jitter=1ms,dist=normal,reorder=1%,duplicate=0.01,corrupt=0.001,cut=100ms@2s,seed=7";
        let i: Impairment = s.parse().unwrap();
        assert_eq!(i.loss, 0.05);
        assert_eq!(i.delay_ns, 2_000_000);
        assert_eq!(i.jitter_ns, 1_000_000);
        assert_eq!(i.dist, JitterDist::Normal);
        assert_eq!(i.reorder, 0.01);
        assert_eq!(
            i.cut,
            Some(Cut {
                start_ns: 2_000_000_000,
                duration_ns: 100_000_000
            })
        );
        assert_eq!(i.seed, 7);
        assert_eq!(i.to_string().parse::<Impairment>().unwrap(), i);
        assert!("none".parse::<Impairment>().unwrap().is_none());
        for bad in [
            "loss=2",
            "delay=5",
            "jitter=1ms,jitter=2ms",
            "wobble=1",
            "cut=1ms",
            "loss",
        ] {
            assert!(bad.parse::<Impairment>().is_err(), "{bad}");
        }
    }

    fn run(cfg: Impairment, n: u64, step_ns: u64) -> (Vec<(u64, u8)>, ImpairStats) {
        let mut imp = Impairer::new(cfg);
        let mut out = Vec::new();
        for i in 0..n {
            let now = i * step_ns;
            let d = [i as u8; 64];
            let mut send = |b: &[u8]| out.push((now, b[0]));
            imp.flush(now, &mut send);
            imp.submit(now, &d, &mut send);
        }
        let end = n * step_ns + 1_000_000_000;
        imp.flush(end, &mut |b: &[u8]| out.push((end, b[0])));
        (out, *imp.stats())
    }

    #[test]
    fn loss_rate_matches_the_configured_probability() {
        let cfg = Impairment {
            loss: 0.1,
            seed: 3,
            ..Impairment::none()
        };
        let (out, st) = run(cfg, 20_000, 1_000_000);
        // Binomial(20000, 0.1): sd ≈ 42; 5 sd margin.
        assert!((st.dropped_loss as i64 - 2000).abs() < 212, "{st:?}");
        assert_eq!(out.len() as u64, 20_000 - st.dropped_loss);
    }

    #[test]
    fn delay_is_within_delay_plus_minus_jitter_and_never_negative() {
        let cfg = Impairment {
            delay_ns: 2_000_000,
            jitter_ns: 1_000_000,
            seed: 1,
            ..Impairment::none()
        };
        let mut imp = Impairer::new(cfg);
        let mut sent_at = Vec::new();
        imp.submit(0, &[1; 60], &mut |_| sent_at.push(0));
        assert!(sent_at.is_empty(), "delayed, not sent at once");
        for t in (0..=3_000_000).step_by(100_000) {
            imp.flush(t, &mut |_| sent_at.push(t));
        }
        assert_eq!(sent_at.len(), 1);
        assert!((1_000_000..=3_000_000).contains(&sent_at[0]));
    }

    #[test]
    fn cut_drops_everything_in_its_window_only() {
        let cfg = Impairment {
            cut: Some(Cut {
                start_ns: 10_000_000,
                duration_ns: 5_000_000,
            }),
            ..Impairment::none()
        };
        let (out, st) = run(cfg, 30, 1_000_000);
        assert_eq!(st.dropped_cut, 5);
        assert!(out.iter().all(|(_, i)| !(10..15).contains(i)));
    }

    #[test]
    fn reordering_and_duplication_happen_and_are_reproducible_by_seed() {
        let cfg = Impairment {
            reorder: 0.2,
            duplicate: 0.1,
            corrupt: 0.05,
            seed: 11,
            ..Impairment::none()
        };
        // 250 datagrams so the u8 index does not wrap.
        let (a, sa) = run(cfg, 250, 1_000_000);
        let (b, _) = run(cfg, 250, 1_000_000);
        assert_eq!(a, b, "same seed, same run");
        // Expected about 50 reordered, 25 duplicated, 12 corrupted.
        assert!(
            sa.reordered > 25 && sa.duplicated > 8 && sa.corrupted > 2,
            "{sa:?}"
        );
        assert!(
            a.windows(2).any(|w| w[1].1 < w[0].1),
            "something was overtaken"
        );
        assert_eq!(a.len() as u64, 250 + sa.duplicated);
    }
}
