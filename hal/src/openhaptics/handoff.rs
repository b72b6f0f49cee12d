//! The lock-free hand-off between the application and the servo callback: a sequence lock over a
//! fixed array of 64-bit words, all atomics, one writer.
//!
//! Writer: bump the sequence to odd, store the words, bump it to even (release). Reader: load the
//! sequence (acquire), skip if odd, load the words, fence (acquire), re-load the sequence; the
//! copy is consistent when both loads agree (H.-J. Boehm, "Can seqlocks get along with programming
//! language memory models?", 2012). Neither side ever blocks: a reader that keeps losing the race
//! gives up after a bounded number of tries and the caller keeps its previous copy. Everything is
//! safe Rust.

use std::sync::atomic::{fence, AtomicU64, Ordering};

/// A single-writer sequence lock over `N` words.
#[derive(Debug)]
pub struct SeqLock<const N: usize> {
    seq: AtomicU64,
    words: [AtomicU64; N],
}

impl<const N: usize> Default for SeqLock<N> {
    fn default() -> Self {
        Self {
            seq: AtomicU64::new(0),
            words: std::array::from_fn(|_| AtomicU64::new(0)),
        }
    }
}

impl<const N: usize> SeqLock<N> {
    /// Publish `v`. Only one thread may write a given lock.
    pub fn write(&self, v: &[u64; N]) {
        let s = self.seq.load(Ordering::Relaxed);
        self.seq.store(s.wrapping_add(1), Ordering::Relaxed);
        fence(Ordering::Release);
        for (w, x) in self.words.iter().zip(v) {
            w.store(*x, Ordering::Relaxed);
        }
        self.seq.store(s.wrapping_add(2), Ordering::Release);
    }

    /// A consistent copy and its version (number of writes × 2), or `None` after `tries` races
    /// lost to the writer.
    pub fn read(&self, tries: u32) -> Option<([u64; N], u64)> {
        for _ in 0..tries.max(1) {
            let s1 = self.seq.load(Ordering::Acquire);
            if s1 & 1 == 1 {
                std::hint::spin_loop();
                continue;
            }
            let mut out = [0u64; N];
            for (o, w) in out.iter_mut().zip(&self.words) {
                *o = w.load(Ordering::Relaxed);
            }
            fence(Ordering::Acquire);
            if self.seq.load(Ordering::Relaxed) == s1 {
                return Some((out, s1));
            }
            std::hint::spin_loop();
        }
        None
    }

    /// The current version (even when no write is in progress).
    pub fn version(&self) -> u64 {
        self.seq.load(Ordering::Acquire)
    }
}

/// Packs `f64`s and integers into words and back.
#[derive(Debug)]
pub struct Words<'a, const N: usize> {
    words: &'a mut [u64; N],
    at: usize,
}

impl<'a, const N: usize> Words<'a, N> {
    /// A cursor at the start of `words`.
    pub fn new(words: &'a mut [u64; N]) -> Self {
        Self { words, at: 0 }
    }
    /// Append one word (ignored past the end).
    pub fn put(&mut self, v: u64) {
        if let Some(w) = self.words.get_mut(self.at) {
            *w = v;
        }
        self.at += 1;
    }
    /// Append floats.
    pub fn put_f64s(&mut self, vs: &[f64]) {
        for v in vs {
            self.put(v.to_bits());
        }
    }
}

/// Reads back what [`Words`] packed.
#[derive(Debug)]
pub struct Unpack<'a, const N: usize> {
    words: &'a [u64; N],
    at: usize,
}

impl<'a, const N: usize> Unpack<'a, N> {
    /// A cursor at the start of `words`.
    pub fn new(words: &'a [u64; N]) -> Self {
        Self { words, at: 0 }
    }
    /// The next word (0 past the end).
    pub fn get(&mut self) -> u64 {
        let v = self.words.get(self.at).copied().unwrap_or(0);
        self.at += 1;
        v
    }
    /// The next `M` floats.
    pub fn get_f64s<const M: usize>(&mut self) -> [f64; M] {
        std::array::from_fn(|_| f64::from_bits(self.get()))
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicBool;
    use std::sync::Arc;

    #[test]
    fn readers_never_see_a_torn_write() {
        // The writer stores words that all equal the write count; a torn copy would mix counts.
        let lock = Arc::new(SeqLock::<8>::default());
        let done = Arc::new(AtomicBool::new(false));
        let writer = {
            let (lock, done) = (lock.clone(), done.clone());
            std::thread::spawn(move || {
                for i in 1..=200_000u64 {
                    lock.write(&[i; 8]);
                }
                done.store(true, Ordering::Release);
            })
        };
        let mut seen = 0u64;
        while !done.load(Ordering::Acquire) {
            if let Some((w, _)) = lock.read(1000) {
                assert!(w.iter().all(|&x| x == w[0]), "torn read {w:?}");
                assert!(w[0] >= seen, "went back");
                seen = w[0];
            }
        }
        writer.join().unwrap();
        assert_eq!(
            lock.read(10).map(|(w, v)| (w[0], v)),
            Some((200_000, 400_000))
        );
    }

    #[test]
    fn words_round_trip() {
        let mut buf = [0u64; 4];
        let mut w = Words::new(&mut buf);
        w.put(7);
        w.put_f64s(&[1.5, -2.25]);
        w.put(9);
        w.put(10); // past the end: ignored
        let mut u = Unpack::new(&buf);
        assert_eq!(u.get(), 7);
        assert_eq!(u.get_f64s::<2>(), [1.5, -2.25]);
        assert_eq!(u.get(), 9);
        assert_eq!(u.get(), 0);
    }
}
