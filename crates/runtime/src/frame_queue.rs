//! A bounded single-producer single-consumer queue of [`Frame`]s, preallocated, that never
//! allocates after construction.
//!
//! Slots are allocated once. The producer (the loop) writes slot `tail % capacity` only when the
//! queue is not full, and the consumer (the writer thread) reads slot `head % capacity` only when
//! it is not empty; `head` and `tail` are atomics published with release/acquire ordering. Each
//! slot sits behind its own `Mutex` only to keep the code free of `unsafe`: the index protocol
//! guarantees producer and consumer never touch the same slot at once, so those locks are never
//! contended (an uncontended futex lock is two atomic operations, no system call).

use crate::log::Frame;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Mutex;

/// The shared queue.
#[derive(Debug)]
pub struct FrameQueue {
    slots: Box<[Mutex<Frame>]>,
    head: AtomicU64,
    tail: AtomicU64,
    dropped: AtomicU64,
    consumer_alive: AtomicBool,
}

impl FrameQueue {
    /// A queue of `capacity` frames (at least 1), all allocated now.
    pub fn new(capacity: usize) -> Self {
        let slots: Vec<Mutex<Frame>> = (0..capacity.max(1))
            .map(|_| Mutex::new(Frame::default()))
            .collect();
        Self {
            slots: slots.into_boxed_slice(),
            head: AtomicU64::new(0),
            tail: AtomicU64::new(0),
            dropped: AtomicU64::new(0),
            consumer_alive: AtomicBool::new(true),
        }
    }

    /// Number of slots.
    pub fn capacity(&self) -> usize {
        self.slots.len()
    }

    /// Frames waiting.
    pub fn len(&self) -> usize {
        let t = self.tail.load(Ordering::Acquire);
        let h = self.head.load(Ordering::Acquire);
        t.saturating_sub(h) as usize
    }

    /// Whether no frame waits.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn slot(&self, i: u64) -> Option<&Mutex<Frame>> {
        self.slots.get((i % self.slots.len() as u64) as usize)
    }

    /// Producer: copy `f` in; `false` (and a counted drop) when full or the consumer is gone.
    pub fn try_push(&self, f: &Frame) -> bool {
        let t = self.tail.load(Ordering::Relaxed);
        let h = self.head.load(Ordering::Acquire);
        if !self.consumer_alive.load(Ordering::Acquire) || t - h >= self.slots.len() as u64 {
            self.dropped.fetch_add(1, Ordering::Relaxed);
            return false;
        }
        if let Some(slot) = self.slot(t) {
            let mut g = slot.lock().unwrap_or_else(|e| e.into_inner());
            g.clone_from(f);
        }
        self.tail.store(t + 1, Ordering::Release);
        true
    }

    /// Producer: whether a push would find room now.
    pub fn has_room(&self) -> bool {
        let t = self.tail.load(Ordering::Relaxed);
        let h = self.head.load(Ordering::Acquire);
        t - h < self.slots.len() as u64
    }

    /// Consumer: move the oldest frame into `out`; `false` when empty.
    pub fn pop_into(&self, out: &mut Frame) -> bool {
        let h = self.head.load(Ordering::Relaxed);
        let t = self.tail.load(Ordering::Acquire);
        if h == t {
            return false;
        }
        if let Some(slot) = self.slot(h) {
            let g = slot.lock().unwrap_or_else(|e| e.into_inner());
            out.clone_from(&g);
        }
        self.head.store(h + 1, Ordering::Release);
        true
    }

    /// Frames refused so far.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Consumer: declare that nothing will be consumed any more (pushes then fail fast).
    pub fn close_consumer(&self) {
        self.consumer_alive.store(false, Ordering::Release);
    }

    /// Whether the consumer still runs.
    pub fn consumer_alive(&self) -> bool {
        self.consumer_alive.load(Ordering::Acquire)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_come_out_in_order_and_a_full_queue_counts_drops() {
        let q = FrameQueue::new(3);
        for tick in 0..5 {
            let f = Frame {
                tick,
                ..Frame::default()
            };
            assert_eq!(q.try_push(&f), tick < 3);
        }
        assert_eq!(q.dropped(), 2);
        let mut out = Frame::default();
        for tick in 0..3 {
            assert!(q.pop_into(&mut out));
            assert_eq!(out.tick, tick);
        }
        assert!(!q.pop_into(&mut out));
        assert!(q.try_push(&Frame {
            tick: 9,
            ..Frame::default()
        }));
        assert!(q.pop_into(&mut out));
        assert_eq!(out.tick, 9);
    }

    #[test]
    fn a_gone_consumer_makes_pushes_fail_instead_of_filling_up() {
        let q = FrameQueue::new(8);
        q.close_consumer();
        assert!(!q.try_push(&Frame::default()));
        assert_eq!(q.dropped(), 1);
    }

    #[test]
    fn producer_and_consumer_threads_lose_nothing_when_the_producer_waits_for_room() {
        let q = std::sync::Arc::new(FrameQueue::new(16));
        let qc = q.clone();
        let consumer = std::thread::spawn(move || {
            let mut out = Frame::default();
            let mut next = 0u64;
            while next < 10_000 {
                if qc.pop_into(&mut out) {
                    assert_eq!(out.tick, next);
                    next += 1;
                } else {
                    std::thread::yield_now();
                }
            }
        });
        for tick in 0..10_000 {
            while !q.has_room() {
                std::thread::yield_now();
            }
            assert!(q.try_push(&Frame {
                tick,
                ..Frame::default()
            }));
        }
        assert!(consumer.join().is_ok());
        assert_eq!(q.dropped(), 0);
    }
}
