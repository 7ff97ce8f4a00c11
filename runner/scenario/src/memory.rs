//! The memory ceiling of one compilation: a counting allocator that tracks the bytes
//! live on the compiling thread, which the sandbox's progress hook compares with
//! [`crate::ScriptLimits::max_memory_bytes`] after every script operation.
//!
//! A binary opts in by making [`Budgeted`] its global allocator (the `hssv` binary
//! does). One operation allocates at most what the sandbox's size limits allow (a
//! string, an array, a map, a checked range), so the ceiling holds to within one
//! operation's worth. Without [`Budgeted`] installed, only those size limits apply.

#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

/// The system allocator, counting the bytes live on threads that compile a scenario.
pub struct Budgeted;

thread_local! {
    /// Whether this thread is compiling (counts its allocations).
    static TRACKING: Cell<bool> = const { Cell::new(false) };
    /// Bytes allocated minus bytes freed on this thread while tracking.
    static LIVE: Cell<isize> = const { Cell::new(0) };
    /// The most `LIVE` reached since tracking began.
    static PEAK: Cell<isize> = const { Cell::new(0) };
    /// The peak of the last compilation this thread asked for (it runs on its own thread).
    static LAST_PEAK: Cell<Option<usize>> = const { Cell::new(None) };
}

fn count(delta: isize) {
    // `try_with`: during thread teardown the cells may be gone; then nothing is counted.
    let _ = TRACKING.try_with(|t| {
        if t.get() {
            let _ = LIVE.try_with(|l| {
                let now = l.get().saturating_add(delta);
                l.set(now);
                let _ = PEAK.try_with(|p| p.set(p.get().max(now)));
            });
        }
    });
}

fn size(layout: Layout) -> isize {
    isize::try_from(layout.size()).unwrap_or(isize::MAX)
}

// SAFETY: every call is forwarded unchanged to the system allocator, with the caller's
// pointer and layout; the bookkeeping touches only const-initialised thread-local Cells,
// which neither allocate nor have destructors, so it cannot re-enter the allocator.
unsafe impl GlobalAlloc for Budgeted {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // SAFETY: the caller's contract for `alloc` is passed on as is.
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            count(size(layout));
        }
        p
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        // SAFETY: the caller's contract for `alloc_zeroed` is passed on as is.
        let p = unsafe { System.alloc_zeroed(layout) };
        if !p.is_null() {
            count(size(layout));
        }
        p
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` was allocated by `System` with `layout` (every path above forwards to it).
        unsafe { System.dealloc(ptr, layout) };
        count(-size(layout));
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        // SAFETY: `ptr` and `layout` come from `System` as above; the caller guarantees `new_size`.
        let p = unsafe { System.realloc(ptr, layout, new_size) };
        if !p.is_null() {
            count(isize::try_from(new_size).unwrap_or(isize::MAX).saturating_sub(size(layout)));
        }
        p
    }
}

/// Starts counting this thread's allocations from zero; returns whether [`Budgeted`] is
/// the global allocator (whether the count means anything).
pub(crate) fn track() -> bool {
    LIVE.with(|l| l.set(0));
    PEAK.with(|p| p.set(0));
    TRACKING.with(|t| t.set(true));
    let probe = std::hint::black_box(Box::new([0u8; 64]));
    let counted = LIVE.with(Cell::get) >= 64;
    drop(probe);
    counted
}

/// Bytes live on this thread since [`track`] (0 when not tracking).
pub(crate) fn live() -> usize {
    usize::try_from(LIVE.with(Cell::get)).unwrap_or(0)
}

/// The most bytes live on this thread since [`track`].
pub(crate) fn peak() -> usize {
    usize::try_from(PEAK.with(Cell::get)).unwrap_or(0)
}

/// Keeps a compilation's peak for the thread that asked for it.
pub(crate) fn set_last_peak(peak: Option<usize>) {
    LAST_PEAK.with(|p| p.set(peak));
}

/// The most bytes the last compilation this thread ran held at once (`None` when
/// [`Budgeted`] is not the global allocator, so nothing was counted).
pub fn last_peak() -> Option<usize> {
    LAST_PEAK.with(Cell::get)
}
