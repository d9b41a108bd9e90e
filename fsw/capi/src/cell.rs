//! The one statically allocated core, and the exclusive access to it (FSW-084).
//!
//! A flight executive links one core, so the C ABI keeps it in a `static` rather than on a heap
//! the core does not have. Every call claims the cell with an atomic flag first; a call that finds
//! it claimed (re-entry from the clock callback, or a second thread) gets [`Status::Busy`] and
//! touches nothing, so two `&mut` to the core can never exist at once.

use core::cell::UnsafeCell;
use core::sync::atomic::{AtomicBool, Ordering};

use crate::status::Status;

/// A value behind an in-use flag: at most one [`CoreCell::with`] runs at a time.
pub struct CoreCell<T> {
    busy: AtomicBool,
    slot: UnsafeCell<Option<T>>,
}

// SAFETY: the slot is only reached through `with`, which holds the `busy` flag for the whole
// access (acquire on claim, release on return), so accesses from different threads never overlap
// and each sees the previous one's writes. `T: Send` because the value may be used from whichever
// thread calls next.
unsafe impl<T: Send> Sync for CoreCell<T> {}

/// Releases the flag when the access ends, also if a (test-build) panic unwinds through it.
struct Claim<'a>(&'a AtomicBool);

impl Drop for Claim<'_> {
    fn drop(&mut self) {
        self.0.store(false, Ordering::Release);
    }
}

impl<T> CoreCell<T> {
    /// An empty cell (no core yet).
    pub const fn new() -> Self {
        CoreCell {
            busy: AtomicBool::new(false),
            slot: UnsafeCell::new(None),
        }
    }

    /// Runs `f` with exclusive access to the slot, or returns [`Status::Busy`] without running it.
    pub fn with<R>(&self, f: impl FnOnce(&mut Option<T>) -> R) -> Result<R, Status> {
        if self
            .busy
            .compare_exchange(false, true, Ordering::Acquire, Ordering::Relaxed)
            .is_err()
        {
            return Err(Status::Busy);
        }
        let _claim = Claim(&self.busy);
        // SAFETY: this call won the flag above and holds it until `_claim` drops after `f`
        // returns; every other path to the slot goes through `with` and fails the exchange while
        // it is held, so this is the only reference to the slot for its whole lifetime.
        let slot = unsafe { &mut *self.slot.get() };
        Ok(f(slot))
    }
}

impl<T> Default for CoreCell<T> {
    fn default() -> Self {
        Self::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// FSW-084: a nested claim is refused and the outer one still completes.
    #[test]
    fn fsw_084_nested_claim_is_busy() {
        let cell: CoreCell<u32> = CoreCell::new();
        let inner = cell.with(|outer| {
            *outer = Some(1);
            cell.with(|s| *s = Some(2))
        });
        assert_eq!(inner, Ok(Err(Status::Busy)));
        assert_eq!(cell.with(|s| *s), Ok(Some(1)));
    }

    /// FSW-084: the flag is released even when the access panics (test builds unwind).
    #[test]
    fn fsw_084_claim_released_after_panic() {
        let cell: CoreCell<u32> = CoreCell::new();
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            let _ = cell.with(|_| panic!("boom"));
        }));
        assert!(r.is_err());
        assert_eq!(cell.with(|s| s.is_none()), Ok(true));
    }

    /// FSW-084: threads contending for the cell never run at the same time.
    #[test]
    fn fsw_084_threads_never_overlap() {
        use std::sync::atomic::AtomicU32;
        static CELL: CoreCell<u32> = CoreCell::new();
        static INSIDE: AtomicU32 = AtomicU32::new(0);
        let overlaps = AtomicU32::new(0);
        std::thread::scope(|s| {
            for _ in 0..4 {
                s.spawn(|| {
                    for _ in 0..2000 {
                        let _ = CELL.with(|v| {
                            if INSIDE.fetch_add(1, Ordering::SeqCst) != 0 {
                                overlaps.fetch_add(1, Ordering::SeqCst);
                            }
                            *v = Some(v.unwrap_or(0) + 1);
                            INSIDE.fetch_sub(1, Ordering::SeqCst);
                        });
                    }
                });
            }
        });
        assert_eq!(overlaps.load(Ordering::SeqCst), 0);
        assert!(CELL.with(|v| v.unwrap_or(0)).unwrap_or(0) > 0);
    }
}
