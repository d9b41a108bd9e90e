//! What a `no_std` staticlib must bring along to link into a C program (feature `panic-handler`,
//! built with `panic = "abort"`, never in tests: see docs/capi.md).
//!
//! - a `#[panic_handler]`: `std` would supply one, `core` does not. No path of this crate or of
//!   `fsw` is meant to panic; this is the last line, not a strategy.
//! - `rust_eh_personality`: the prebuilt `core` for hosted targets is compiled with unwinding, so
//!   its unwind tables name a personality routine even though nothing here unwinds. Ours aborts:
//!   anything trying to unwind through the core (a C++ exception thrown from the clock callback)
//!   ends the program instead of running through Rust frames.
//!
//! Both abort through the C library's `abort`, which hosted libc, newlib and picolibc provide; an
//! executive without a C library supplies `void abort(void)` itself.

use core::ffi::{c_int, c_void};

extern "C" {
    fn abort() -> !;
}

#[panic_handler]
fn panic(_info: &core::panic::PanicInfo) -> ! {
    // SAFETY: `abort` takes no arguments and does not return.
    unsafe { abort() }
}

/// The Itanium personality routine's signature; never returns.
#[no_mangle]
extern "C" fn rust_eh_personality(
    _version: c_int,
    _actions: c_int,
    _exception_class: u64,
    _exception: *mut c_void,
    _context: *mut c_void,
) -> c_int {
    // SAFETY: `abort` takes no arguments and does not return.
    unsafe { abort() }
}
