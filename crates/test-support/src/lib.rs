//! Helpers shared by the tests of the Reprise crates; a dev-dependency only, never linked into
//! a library or a binary.
//!
//! [`CountingAlloc`] proves a hot path allocation-free: install it as the test binary's global
//! allocator, then count the allocations one thread makes while armed.
//!
//! ```
//! use reprise_test_support::{count_allocations, CountingAlloc};
//!
//! #[global_allocator]
//! static ALLOC: CountingAlloc = CountingAlloc;
//!
//! let mut v = Vec::with_capacity(8);
//! let ((), n) = count_allocations(|| v.push(1u8));
//! assert_eq!(n, 0);
//! let (_, n) = count_allocations(|| vec![0u8; 16]);
//! assert!(n >= 1);
//! ```

//!
//! [`fake_hd`] builds the C stand-in for the OpenHaptics HD library and drives it, for the
//! tests of the OpenHaptics backend, the cell and the `reprise` binary.

pub mod fake_hd;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

/// A global allocator that forwards to [`System`] and, on a thread that armed it ([`arm`]),
/// counts every allocation, reallocation and free. Other threads (the test harness's, a writer
/// thread) are not counted.
#[derive(Debug, Clone, Copy, Default)]
pub struct CountingAlloc;

thread_local! {
    /// Whether this thread's allocations are being counted.
    static ARMED: Cell<bool> = const { Cell::new(false) };
    /// Allocations, reallocations and frees counted on this thread.
    static COUNT: Cell<u64> = const { Cell::new(0) };
}

fn count() {
    // `try_with`: the thread-locals may be gone while a thread shuts down. They are
    // const-initialised without destructors, so touching them never allocates.
    if ARMED.try_with(Cell::get).unwrap_or(false) {
        let _ = COUNT.try_with(|c| c.set(c.get() + 1));
    }
}

// SAFETY: every call is forwarded unchanged to the system allocator; counting only touches
// const-initialised thread-locals without destructors, which never allocate.
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        count();
        // SAFETY: same contract as our caller's.
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        count();
        // SAFETY: same contract as our caller's.
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        count();
        // SAFETY: same contract as our caller's.
        unsafe { System.realloc(p, l, n) }
    }
}

/// Start counting this thread's allocations.
pub fn arm() {
    ARMED.with(|a| a.set(true));
}

/// Stop counting this thread's allocations.
pub fn disarm() {
    ARMED.with(|a| a.set(false));
}

/// Allocations, reallocations and frees this thread made while armed, since it started.
pub fn allocations() -> u64 {
    COUNT.with(Cell::get)
}

/// Runs `f` armed on this thread; gives its result and the allocations, reallocations and frees
/// it made.
pub fn count_allocations<R>(f: impl FnOnce() -> R) -> (R, u64) {
    let before = allocations();
    arm();
    let r = f();
    disarm();
    (r, allocations() - before)
}
