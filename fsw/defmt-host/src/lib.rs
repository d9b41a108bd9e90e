//! Host shim for the flight core's defmt logging (FSW-063).
//!
//! On a flight target the board support crate supplies defmt's global logger (RTT, a UART) and
//! timestamp. On a host nothing does, so this crate supplies both for test binaries: the logger
//! encodes every frame (rzcobs, as on target) into an in-memory buffer that a test takes with
//! [`take_encoded`] and decodes against its own ELF; the timestamp is the simulated flight time the
//! test sets with [`set_time_us`], so decoded timestamps are deterministic.
//!
//! A binary that links this crate must be linked with `build.rs`'s flags (test targets of this
//! package are), or the `.defmt` section the decoder needs is missing.

use std::cell::Cell;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::sync::{Mutex, MutexGuard};

/// Simulated flight time stamped on every frame, µs.
static TIME_US: AtomicU64 = AtomicU64::new(0);

defmt::timestamp!("{=u64:us}", TIME_US.load(Ordering::Relaxed));

/// Sets the time stamped on the frames logged from now on (the flight clock of the cycle).
pub fn set_time_us(t: u64) {
    TIME_US.store(t, Ordering::Relaxed);
}

/// Held from `acquire` to `release`: one frame at a time across threads, as interrupts being off
/// gives on a single-core target.
static TAKEN: AtomicBool = AtomicBool::new(false);
/// Frames discarded because a log statement ran while this thread was inside a frame (only a
/// signal handler could do that on a host; on a target, an interrupt).
static NESTED_DROPPED: AtomicU32 = AtomicU32::new(0);

thread_local! {
    /// Depth of `acquire` on this thread: 1 inside a frame, more for a nested (dropped) one.
    static DEPTH: Cell<u32> = const { Cell::new(0) };
}

struct Capture {
    encoder: defmt::Encoder,
    bytes: Vec<u8>,
}

static CAPTURE: Mutex<Capture> = Mutex::new(Capture {
    encoder: defmt::Encoder::new(),
    bytes: Vec::new(),
});

fn capture() -> MutexGuard<'static, Capture> {
    // A panic while holding the lock leaves whole bytes behind, so the data stays usable.
    CAPTURE
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// The outermost frame of this thread is open (not a nested one being dropped).
fn in_outer_frame() -> bool {
    DEPTH.with(|d| d.get() == 1)
}

#[defmt::global_logger]
struct CaptureLogger;

// SAFETY: `acquire` gives exclusive use of the encoder until the matching `release` (TAKEN, taken
// with Acquire and given back with Release, so the bytes of one frame are never interleaved with
// another thread's); a nested acquire on the same thread never writes, so it cannot corrupt the open
// frame. The buffer itself is behind a mutex, so no data race is possible whatever the caller does.
unsafe impl defmt::Logger for CaptureLogger {
    fn acquire() {
        let depth = DEPTH.with(|d| {
            let n = d.get().saturating_add(1);
            d.set(n);
            n
        });
        if depth > 1 {
            NESTED_DROPPED.fetch_add(1, Ordering::Relaxed);
            return;
        }
        while TAKEN
            .compare_exchange_weak(false, true, Ordering::Acquire, Ordering::Relaxed)
            .is_err()
        {
            std::thread::yield_now();
        }
        let mut c = capture();
        let Capture { encoder, bytes } = &mut *c;
        encoder.start_frame(|b| bytes.extend_from_slice(b));
    }

    unsafe fn flush() {}

    unsafe fn release() {
        if in_outer_frame() {
            let mut c = capture();
            let Capture { encoder, bytes } = &mut *c;
            encoder.end_frame(|b| bytes.extend_from_slice(b));
            drop(c);
            TAKEN.store(false, Ordering::Release);
        }
        DEPTH.with(|d| d.set(d.get().saturating_sub(1)));
    }

    unsafe fn write(data: &[u8]) {
        if in_outer_frame() {
            let mut c = capture();
            let Capture { encoder, bytes } = &mut *c;
            encoder.write(data, |b| bytes.extend_from_slice(b));
        }
    }
}

/// Takes every complete frame captured so far, encoded as on the wire (defmt's rzcobs framing).
///
/// Waits for a frame another thread has open, so the bytes returned always end on a frame boundary.
pub fn take_encoded() -> Vec<u8> {
    while TAKEN
        .compare_exchange_weak(false, true, Ordering::Acquire, Ordering::Relaxed)
        .is_err()
    {
        std::thread::yield_now();
    }
    let bytes = std::mem::take(&mut capture().bytes);
    TAKEN.store(false, Ordering::Release);
    bytes
}

/// Frames dropped because they were logged from inside another frame.
pub fn nested_dropped() -> u32 {
    NESTED_DROPPED.load(Ordering::Relaxed)
}
