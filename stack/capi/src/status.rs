//! Status codes of the ABI and the calling thread's last error message (libgit2's
//! `git_error_last` pattern: a code says what kind of failure, the message says which input).

use std::cell::RefCell;
use std::ffi::{c_char, CString};

/// What an `aeronav_stack_*` call returns.
#[repr(i32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StackStatus {
    /// Done.
    Ok = 0,
    /// A required pointer was null.
    NullPointer = 1,
    /// The configuration is invalid (version, strings, preset).
    BadConfig = 2,
    /// No method has that name.
    UnknownMethod = 3,
    /// The method cannot fly: weights or detector calibration missing or unloadable.
    Unavailable = 4,
    /// The sensor frame is malformed (null payload, sizes, non-finite points or pixels).
    BadFrame = 5,
    /// `time_us` is not a whole 50 ms major frame later than the previous step's.
    BadTime = 6,
    /// No telemetry yet (no cycle has run).
    NoTelemetry = 7,
    /// An internal panic was caught; the handle is unusable from now on (free it).
    Panicked = 8,
}

thread_local! {
    static LAST_ERROR: RefCell<CString> = RefCell::new(CString::default());
}

/// Records `msg` as this thread's last error and returns `status` for the caller to hand back.
pub fn fail(status: StackStatus, msg: impl Into<String>) -> i32 {
    // Interior NULs would truncate the C string: replace them rather than lose the message.
    let text = msg.into().replace('\0', " ");
    // Invariant: the NULs were just replaced, so `CString::new` cannot fail.
    let c = CString::new(text).unwrap_or_default();
    LAST_ERROR.with(|e| *e.borrow_mut() = c);
    status as i32
}

/// The message of the last failed call on this thread ("" if none has failed). The pointer stays
/// valid until the next failing call on the same thread; copy it to keep it.
#[no_mangle]
pub extern "C" fn aeronav_stack_last_error() -> *const c_char {
    LAST_ERROR.with(|e| e.borrow().as_ptr())
}
