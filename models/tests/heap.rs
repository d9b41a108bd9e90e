//! KER-011: the training heap (mimalloc, purging off, models::heap) serves a buffer freed and
//! asked for again without a page fault: the cost it removes from every candle op.

use aeronav_models::heap::{keep_freed_pages, Heap, MI_OPTION_PURGE_DELAY};

#[global_allocator]
static HEAP: Heap = Heap;

/// Minor page faults of this process so far.
fn minor_faults() -> i64 {
    // SAFETY: an all-zero rusage is a valid value of the plain C struct getrusage fills.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: `u` is a valid, writable rusage; RUSAGE_SELF is supported on Linux.
    let rc = unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) };
    assert_eq!(rc, 0, "getrusage");
    u.ru_minflt
}

/// Allocates and writes a 16 MiB buffer (a large candle output), returns it.
fn touched() -> Vec<f32> {
    let mut v = vec![0f32; 4 << 20];
    for (i, x) in v.iter_mut().enumerate().step_by(1024) {
        *x = i as f32;
    }
    v
}

#[test]
fn ker_011_freed_buffers_come_back_without_page_faults() {
    keep_freed_pages();
    // SAFETY: reads mimalloc's option table.
    assert_eq!(
        unsafe { libmimalloc_sys::mi_option_get(MI_OPTION_PURGE_DELAY) },
        -1,
        "purging must be off"
    );
    drop(touched());
    // Past mimalloc's default purge delay (10 ms), then a forced collection, which purges what is due:
    // with purging on, the freed pages would be handed back here.
    std::thread::sleep(std::time::Duration::from_millis(50));
    // SAFETY: a plain call into the allocator; no block of ours is live.
    unsafe { libmimalloc_sys::mi_collect(true) };
    let before = minor_faults();
    let again = touched();
    let faults = minor_faults() - before;
    assert_eq!(again[1024], 1024.0);
    // The system allocator maps a block this size afresh: 4096 faults of 4 KiB pages, or 8 of
    // 2 MiB transparent huge pages. Reused pages cost none; allow a couple for the heap's own
    // bookkeeping.
    assert!(
        faults <= 2,
        "{faults} page faults for a reused 16 MiB buffer"
    );
}
