//! A counting global allocator for tests that claim "no heap allocation": install it in the
//! test binary and read the calling thread's count around the code under test (per thread,
//! so the test harness's own allocations do not interfere).
//!
//! ```ignore
//! #[global_allocator]
//! static GLOBAL: rig_testkit::alloc::Counting = rig_testkit::alloc::Counting;
//! let before = rig_testkit::alloc::allocations();
//! // … the code under test …
//! assert_eq!(rig_testkit::alloc::allocations() - before, 0);
//! ```

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

/// The system allocator, counting the calling thread's allocations (alloc, alloc_zeroed,
/// realloc).
#[derive(Debug, Clone, Copy, Default)]
pub struct Counting;

thread_local! {
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
}

fn bump() {
    let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
}

// SAFETY: forwards every call unchanged to the system allocator.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        bump();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        bump();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        bump();
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
}

/// Allocations the calling thread made so far (with [`Counting`] installed; 0 otherwise).
pub fn allocations() -> usize {
    ALLOCS.with(|c| c.get())
}
