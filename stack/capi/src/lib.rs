//! # The assembled flight software behind a C ABI
//!
//! `fsw/capi` puts the flight core alone (`no_std`, one static core) behind C. This crate puts the
//! whole flight software there: the SIL's [`sim_harness::sil::FlightStack`] (navigation filter,
//! fault module, the method's π_θ with its learned detector, π_safe, the Clarabel MPC, and
//! `fsw::FlightCore` with latch, mode manager and actuator guard), so a flight executive written in
//! C links one staticlib and flies exactly what `aeronav sil` flies:
//!
//! ```c
//! AeronavStack *h; aeronav_stack_init(&cfg, &h);                 // method, weights dir, preset
//! aeronav_stack_step(h, &frame, time_us, &out);                   // every 50 ms
//! aeronav_stack_telemetry(h, &tm);  aeronav_stack_last_error();   // status codes + message
//! aeronav_stack_free(h);
//! ```
//!
//! | module | job |
//! |---|---|
//! | [`abi`] | the `extern "C"` functions and the handle |
//! | [`frame`] | the C sensor frame, validated and turned into the stack's observation |
//! | [`status`] | status codes and the thread's last error message |
//!
//! Unlike `fsw/capi` this library allocates (candle, clarabel) and contains std; every entry point
//! catches panics, so none unwinds into C. Header: `stack/capi/include/aeronav_stack.h`
//! (cbindgen, checked by the `header` test). Requirements SIL-080 onwards.
#![deny(missing_docs)]
#![deny(unsafe_op_in_unsafe_fn)]
#![deny(clippy::undocumented_unsafe_blocks)]

pub mod abi;
pub mod frame;
pub mod status;

/// The flight core's own C ABI (`aeronav_fsw_*`, `fsw/capi`), exported from this library as
/// well: a program that uses both links this one staticlib, because two Rust staticlibs in one
/// program each carry the Rust runtime and collide (`rust_eh_personality`, `rust_begin_unwind`).
/// `libaeronav_fsw.a` stays the `no_std` build for an executive that needs the core alone.
pub use aeronav_fsw as fsw_abi;

pub use abi::{
    Stack, StackConfig, StackOutput, AERONAV_STACK_CONFIG_VERSION, AERONAV_STACK_FLAG_FIXED_MEMORY,
    AERONAV_STACK_FLAG_INT8,
};
pub use frame::{StackFrame, AERONAV_STACK_MAX_LIDAR_POINTS};
pub use status::StackStatus;
