//! The heap for the processes that train and evaluate: mimalloc, keeping the pages it frees.
//!
//! Why: candle allocates a fresh buffer for every tensor op, and a PPO update makes tens of
//! thousands of them, many above glibc's mmap threshold. With the system allocator each such
//! buffer was an `mmap`, a zeroing page fault per page (transparent huge pages: 2 MiB cleared at
//! a time) and an `munmap`; the kernel took a quarter of the CPU time of `aeronav train bench`
//! (2.6 s of 11.0 s). mimalloc reuses the blocks, and with purging off it never hands the pages back, so a buffer of the same size
//! next iteration costs no fault. The resident set stays at the run's peak, which a training or
//! evaluation process reaches in its first iteration anyway. Which allocator serves a block
//! changes no arithmetic, so the results are bit for bit those of the system allocator
//! (checked: docs/kernels.md, "Heap").
//!
//! The library never installs it: a binary does (`aeronav` and the `kernels_bench` example; not
//! the Python module, whose host process owns the heap, nor the latency bench, which counts
//! allocations on the system heap),
//!
//! ```ignore
//! #[global_allocator]
//! static HEAP: models::heap::Heap = models::heap::Heap;
//! // first in main:
//! models::heap::keep_freed_pages();
//! ```
//!
//! and a flight executive linking the C ABI keeps its own allocator.

/// The allocator to install with `#[global_allocator]`.
pub use mimalloc::MiMalloc as Heap;

/// `mi_option_purge_delay` in mimalloc's `mi_option_e` (v3 `include/mimalloc.h`: the 16th
/// option, index 15); the Rust bindings do not name it.
pub const MI_OPTION_PURGE_DELAY: libmimalloc_sys::mi_option_t = 15;

/// Turns purging off (a delay of -1: freed pages are never returned to the OS). Call first in
/// `main` of a process that installed [`Heap`], before worker threads exist: mimalloc documents
/// `mi_option_set` as not thread safe.
pub fn keep_freed_pages() {
    // SAFETY: a plain store into mimalloc's option table, made before any other thread runs.
    unsafe { libmimalloc_sys::mi_option_set(MI_OPTION_PURGE_DELAY, -1) };
    debug_assert_eq!(
        // SAFETY: reads the option just set, on the same thread.
        unsafe { libmimalloc_sys::mi_option_get(MI_OPTION_PURGE_DELAY) },
        -1
    );
}
