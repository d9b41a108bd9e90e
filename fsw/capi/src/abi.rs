//! The `extern "C"` functions (FSW-080..FSW-086).
//!
//! Each one checks its pointers, claims the core (or returns `BUSY`), does its work and writes its
//! result through the out-pointer only on success. The bodies live in `*_in` functions over any
//! [`CoreCell`], so unit tests can run them on cells of their own, in parallel, without touching
//! the one the C executive uses.

use core::ffi::c_void;

use fsw::icd::{CycleInputs, CycleOutputs, TelemetryFrame};
use fsw::rate_groups::Clock;
use fsw::FlightCore;

use crate::cell::CoreCell;
use crate::config::FswConfig;
use crate::event::EventRecord;
use crate::raw::read_inputs;
use crate::status::Status;

/// The flight clock: returns monotonic time in µs. Called twice per rate group run (before and
/// after) with the `ctx` given to `aeronav_fsw_init`. It must not unwind and should not call back
/// into the core (such calls get `AERONAV_STATUS_BUSY`).
pub type ClockFn = Option<unsafe extern "C" fn(ctx: *mut c_void) -> u64>;

/// The executive's clock as the core's [`Clock`]. No callback: time reads 0, so execution times
/// are 0 and no cycle slip is ever detected.
pub(crate) struct CClock {
    f: ClockFn,
    ctx: *mut c_void,
}

// SAFETY: the core (and with it this clock) is only used under the cell's claim, one call at a
// time; `aeronav_fsw_init` documents that `f(ctx)` may then be called from whichever thread calls
// `aeronav_fsw_step`, which makes sending `ctx` between threads the caller's stated contract.
unsafe impl Send for CClock {}

impl Clock for CClock {
    fn now_us(&self) -> u64 {
        match self.f {
            // SAFETY: `aeronav_fsw_init`'s contract: `f` stays callable with `ctx` for as long as
            // this core is in place, does not unwind, and returns a plain integer.
            Some(f) => unsafe { f(self.ctx) },
            None => 0,
        }
    }
}

/// What the cell holds: the core and the clock it is stepped with.
pub(crate) struct Slot {
    /// The flight core.
    pub(crate) core: FlightCore,
    /// The executive's clock.
    pub(crate) clock: CClock,
}

/// The core a C executive links (one per program).
static CORE: CoreCell<Slot> = CoreCell::new();

/// A `Result<Status, Status>` from a claim, flattened.
fn flat(r: Result<Status, Status>) -> Status {
    r.unwrap_or_else(|busy| busy)
}

/// Body of [`aeronav_fsw_default_config`].
///
/// # Safety
/// `out` is null or valid for a write of `FswConfig` (any alignment).
pub(crate) unsafe fn default_config_in(out: *mut FswConfig) -> Status {
    if out.is_null() {
        return Status::NullPointer;
    }
    // SAFETY: non-null, and the caller guarantees it is writable; no alignment assumed.
    unsafe { out.write_unaligned(FswConfig::default()) };
    Status::Ok
}

/// Body of [`aeronav_fsw_init`].
///
/// # Safety
/// `cfg` is null or valid for a read of `FswConfig` (any alignment); `clock` (if any) is callable
/// with `ctx` for as long as the core it builds is in place.
pub(crate) unsafe fn init_in(
    cell: &CoreCell<Slot>,
    cfg: *const FswConfig,
    clock: ClockFn,
    ctx: *mut c_void,
) -> Status {
    if cfg.is_null() {
        return Status::NullPointer;
    }
    // SAFETY: non-null and readable per the caller; every field is a u32 or f32, so any
    // initialized bytes are a valid FswConfig; no alignment assumed.
    let cfg = unsafe { cfg.read_unaligned() };
    let core_cfg = match cfg.to_core() {
        Ok(c) => c,
        Err(e) => return e.into(),
    };
    flat(cell.with(|slot| {
        *slot = Some(Slot {
            core: FlightCore::new(core_cfg),
            clock: CClock { f: clock, ctx },
        });
        Status::Ok
    }))
}

/// Body of [`aeronav_fsw_step`].
///
/// # Safety
/// `inputs` is null or valid for a read of an initialized `CycleInputs`; `out` is null or valid
/// for a write of `CycleOutputs` (any alignment for both).
pub(crate) unsafe fn step_in(
    cell: &CoreCell<Slot>,
    inputs: *const CycleInputs,
    out: *mut CycleOutputs,
) -> Status {
    if inputs.is_null() || out.is_null() {
        return Status::NullPointer;
    }
    // SAFETY: non-null, and the caller guarantees a readable, initialized struct.
    let inputs = unsafe { read_inputs(inputs) };
    let r = cell.with(|slot| {
        slot.as_mut()
            .map(|s| s.core.step(&s.clock, &inputs, &mut ()))
    });
    match r {
        Err(busy) => busy,
        Ok(None) => Status::NotInitialized,
        Ok(Some(o)) => {
            // SAFETY: non-null and writable per the caller; no alignment assumed.
            unsafe { out.write_unaligned(o) };
            Status::Ok
        }
    }
}

/// Body of [`aeronav_fsw_mode`].
pub(crate) fn mode_in(cell: &CoreCell<Slot>) -> i32 {
    match cell.with(|slot| slot.as_ref().map(|s| s.core.mode())) {
        Err(busy) => busy as i32,
        Ok(None) => Status::NotInitialized as i32,
        Ok(Some(m)) => i32::from(m as u8),
    }
}

/// Body of [`aeronav_fsw_telemetry`].
///
/// # Safety
/// `out` is null or valid for a write of `TelemetryFrame` (any alignment).
pub(crate) unsafe fn telemetry_in(cell: &CoreCell<Slot>, out: *mut TelemetryFrame) -> Status {
    if out.is_null() {
        return Status::NullPointer;
    }
    let r = cell.with(|slot| slot.as_ref().map(|s| s.core.latest_telemetry().copied()));
    match r {
        Err(busy) => busy,
        Ok(None) => Status::NotInitialized,
        Ok(Some(None)) => Status::NoTelemetry,
        Ok(Some(Some(frame))) => {
            // SAFETY: non-null and writable per the caller; no alignment assumed.
            unsafe { out.write_unaligned(frame) };
            Status::Ok
        }
    }
}

/// Body of [`aeronav_fsw_pop_event`].
///
/// # Safety
/// `out` is null or valid for a write of `EventRecord` (any alignment).
pub(crate) unsafe fn pop_event_in(cell: &CoreCell<Slot>, out: *mut EventRecord) -> Status {
    if out.is_null() {
        return Status::NullPointer;
    }
    let r = cell.with(|slot| slot.as_mut().map(|s| s.core.pop_event()));
    match r {
        Err(busy) => busy,
        Ok(None) => Status::NotInitialized,
        Ok(Some(None)) => Status::NoEvent,
        Ok(Some(Some(ev))) => {
            // SAFETY: non-null and writable per the caller; no alignment assumed.
            unsafe { out.write_unaligned(EventRecord::from(&ev)) };
            Status::Ok
        }
    }
}

/// Writes the core's default configuration to `out` (μ = 0, σ = 1, k = 3.2; 3 of 5 to latch,
/// 20 clean to clear; 20 boot cycles, 20 dwell, 100 to escalate, 200 lockout). Needs no init.
///
/// Returns `AERONAV_STATUS_OK` or `_NULL_POINTER`.
///
/// # Safety
/// `out` is null or points to writable memory for one `AeronavFswConfig`.
#[no_mangle]
pub unsafe extern "C" fn aeronav_fsw_default_config(out: *mut FswConfig) -> Status {
    // SAFETY: same contract as this function's.
    unsafe { default_config_in(out) }
}

/// Validates `cfg` and puts a fresh core in place (mode Boot, cycle 0), replacing any previous
/// one: calling it again is a power-on reset. On `AERONAV_STATUS_BAD_CONFIG` (or any other error) the previous
/// core, if any, is left exactly as it was.
///
/// `clock` is the flight clock, called with `clock_ctx`; it may be NULL, in which case every
/// execution time reads 0 and cycle slips are never detected. While this core is in place,
/// `clock(clock_ctx)` is called from the thread that calls `aeronav_fsw_step`.
///
/// Returns `AERONAV_STATUS_OK`, `_NULL_POINTER` (cfg), `_BAD_CONFIG` or `_BUSY`.
///
/// # Safety
/// `cfg` is null or points to one readable, initialized `AeronavFswConfig`. A non-null `clock`
/// must stay callable with `clock_ctx` until the core is replaced, and must not unwind.
#[no_mangle]
pub unsafe extern "C" fn aeronav_fsw_init(
    cfg: *const FswConfig,
    clock: ClockFn,
    clock_ctx: *mut c_void,
) -> Status {
    // SAFETY: same contract as this function's.
    unsafe { init_in(&CORE, cfg, clock, clock_ctx) }
}

/// Runs one 50 ms major frame on `inputs` and writes the guarded decision to `out`. The command
/// in `out` is always finite and within ±1, whatever `inputs` held (NaN, infinities, unknown
/// codes are replaced by safe values and reported as events). `out` is untouched on error.
///
/// Returns `AERONAV_STATUS_OK`, `_NULL_POINTER`, `_NOT_INITIALIZED` or `_BUSY`.
///
/// # Safety
/// `inputs` is null or points to one readable `AeronavCycleInputs` with every field initialized (start
/// from `{0}`); `out` is null or points to writable memory for one `AeronavCycleOutputs`.
#[no_mangle]
pub unsafe extern "C" fn aeronav_fsw_step(
    inputs: *const CycleInputs,
    out: *mut CycleOutputs,
) -> Status {
    // SAFETY: same contract as this function's.
    unsafe { step_in(&CORE, inputs, out) }
}

/// The version of the C ABI this library implements (`AERONAV_FSW_ABI_VERSION` of the header it
/// was built with); callable at any time, before init included.
#[no_mangle]
pub extern "C" fn aeronav_fsw_abi_version() -> u32 {
    crate::AERONAV_FSW_ABI_VERSION
}

/// The current mode code (`AERONAV_MODE_BOOT` .. `AERONAV_MODE_PASSIVE`, 0..4), or a negative
/// status: `AERONAV_STATUS_NOT_INITIALIZED` or `AERONAV_STATUS_BUSY`.
#[no_mangle]
pub extern "C" fn aeronav_fsw_mode() -> i32 {
    mode_in(&CORE)
}

/// Copies the newest telemetry frame (the one of the last `aeronav_fsw_step`) to `out`.
///
/// Returns `AERONAV_STATUS_OK`, `_NO_TELEMETRY` (no step since init), `_NULL_POINTER`,
/// `_NOT_INITIALIZED` or `_BUSY`.
///
/// # Safety
/// `out` is null or points to writable memory for one `AeronavTelemetryFrame`.
#[no_mangle]
pub unsafe extern "C" fn aeronav_fsw_telemetry(out: *mut TelemetryFrame) -> Status {
    // SAFETY: same contract as this function's.
    unsafe { telemetry_in(&CORE, out) }
}

/// Takes the oldest unread event into `out`. Drain with
/// `while (aeronav_fsw_pop_event(&ev) == AERONAV_STATUS_OK) { ... }`.
///
/// Returns `AERONAV_STATUS_OK`, `_NO_EVENT`, `_NULL_POINTER`, `_NOT_INITIALIZED` or `_BUSY`.
///
/// # Safety
/// `out` is null or points to writable memory for one `AeronavEventRecord`.
#[no_mangle]
pub unsafe extern "C" fn aeronav_fsw_pop_event(out: *mut EventRecord) -> Status {
    // SAFETY: same contract as this function's.
    unsafe { pop_event_in(&CORE, out) }
}
