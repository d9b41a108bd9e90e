//! The `extern "C"` functions and the opaque handle.
//!
//! Each function checks its pointers, runs inside `catch_unwind` (a panic becomes
//! `AERONAV_STACK_STATUS_PANICKED` and poisons the handle, never an unwind into C), and on failure
//! leaves a message for `aeronav_stack_last_error`.

use std::ffi::{c_char, CStr};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::PathBuf;

use fsw::icd::{ActuatorCommand, AnomalyScores, NavEstimate, TelemetryFrame, MAJOR_FRAME_US};
use stack::{FlightStack, Method, PilotRuntime, Precision, SensorPreset, StackError, StackInit};

use crate::frame::{read_frame, Payloads, StackFrame};
use crate::status::{fail, StackStatus};

/// The layout version of [`StackConfig`]. `init` also reads version 1, the same layout without
/// `flags` (its flags read as 0), and refuses any other.
pub const AERONAV_STACK_CONFIG_VERSION: u32 = 2;

/// `flags` bit: fly a ViT agent (ta-ppo and the ablations with a ViT) on the fixed-memory
/// runtime, whose decisions allocate nothing after init (docs/latency.md); the CNN agents and
/// SAC fly the candle runtime either way. Bits not defined here are refused.
pub const AERONAV_STACK_FLAG_FIXED_MEMORY: u32 = 1;
/// Flag: with `AERONAV_STACK_FLAG_FIXED_MEMORY`, the fixed-memory runtime's encoder in int8 (the
/// paper's INT8 row; its error against f32 is measured in docs/latency.md). Alone it is
/// `AERONAV_STACK_BAD_CONFIG`.
pub const AERONAV_STACK_FLAG_INT8: u32 = 2;

/// Every `flags` bit this library knows.
const KNOWN_FLAGS: u32 = AERONAV_STACK_FLAG_FIXED_MEMORY | AERONAV_STACK_FLAG_INT8;

/// What `aeronav_stack_init` needs.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct StackConfig {
    /// [`AERONAV_STACK_CONFIG_VERSION`].
    pub version: u32,
    /// Attitude `q_ib` (w, x, y, z) handed over at release: the navigation filter's prior.
    pub initial_att_q_ib: [f32; 4],
    /// NUL-terminated method name: `mpc`, `mpc-fdir`, `ppo-cnn`, `ta-ppo`, ... (`aeronav sil`'s).
    pub method: *const c_char,
    /// NUL-terminated directory of the weight files (and detector calibrations).
    pub weights_dir: *const c_char,
    /// NUL-terminated sensor preset, `train` or `paper`: fixes the camera size and the rates.
    pub preset: *const c_char,
    /// `AERONAV_STACK_FLAG_*` bits (version 2 on; 0 is the default flight software).
    pub flags: u32,
}

/// Version 1 of [`StackConfig`]: the same fields before `flags`, read from callers built
/// against the older header (reading the longer layout would read past their struct).
#[repr(C)]
#[derive(Debug, Clone, Copy)]
struct StackConfigV1 {
    version: u32,
    initial_att_q_ib: [f32; 4],
    method: *const c_char,
    weights_dir: *const c_char,
    preset: *const c_char,
}

/// One cycle's result.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default)]
pub struct StackOutput {
    /// The guarded, saturated command for the thrusters.
    pub command: ActuatorCommand,
    /// The fault module's scores this cycle (zero for methods without one).
    pub scores: AnomalyScores,
    /// The navigation estimate.
    pub nav: NavEstimate,
    /// τ in force in the fault latch.
    pub tau: f32,
    /// Obstacles the MPC avoided this cycle.
    pub obstacles: u32,
    /// Mode code after this cycle (`AeronavMode`).
    pub mode: u8,
    /// `AeronavCommandSource` code of `command`.
    pub source: u8,
    /// π_θ's `AeronavInferenceStatus` code as the core saw it.
    pub policy_status: u8,
    /// The MPC's `AeronavMpcStatus` code.
    pub mpc_status: u8,
    /// The mode changed this cycle.
    pub mode_changed: bool,
    /// The core switched into SafeHold or MpcFallback this cycle.
    pub fault_switch: bool,
    /// The fault latch is set.
    pub latched: bool,
    /// Major frames skipped since the previous accepted tick (0 on time; frames skipped before a
    /// refused tick count too): the navigation filter propagated one frame per call over the
    /// gap, so its estimate is that much late.
    pub missed_frames: u32,
}

/// The flight software of one vehicle (opaque to C).
pub struct Stack {
    stack: FlightStack,
    payloads: Payloads,
    last_time_us: Option<u64>,
    /// Frames skipped before ticks that were refused (`_BAD_FRAME`), reported with the next
    /// accepted one.
    missed_pending: u64,
    poisoned: bool,
}

/// # Safety
/// `p` must be null or a NUL-terminated string.
unsafe fn string_arg(p: *const c_char, name: &str) -> Result<String, i32> {
    if p.is_null() {
        return Err(fail(StackStatus::NullPointer, format!("{name} is null")));
    }
    // SAFETY: non-null and NUL-terminated by the caller's contract.
    let s = unsafe { CStr::from_ptr(p) };
    s.to_str()
        .map(str::to_owned)
        .map_err(|_| fail(StackStatus::BadConfig, format!("{name} is not UTF-8")))
}

fn setup_error(e: StackError) -> i32 {
    let status = match e {
        StackError::Method(_) => StackStatus::Unavailable,
        _ => StackStatus::BadConfig,
    };
    fail(status, e.to_string())
}

/// # Safety
/// See [`aeronav_stack_init`].
unsafe fn init(cfg: *const StackConfig) -> Result<Box<Stack>, i32> {
    if cfg.is_null() {
        return Err(fail(StackStatus::NullPointer, "config is null"));
    }
    // SAFETY: non-null; every version starts with its `version` field, which the caller
    // guarantees readable; read_unaligned needs no alignment.
    let version = unsafe { cfg.cast::<u32>().read_unaligned() };
    let cfg = match version {
        1 => {
            // SAFETY: a version-1 caller's struct is a StackConfigV1, readable by its contract.
            let v1 = unsafe { cfg.cast::<StackConfigV1>().read_unaligned() };
            StackConfig {
                version: v1.version,
                initial_att_q_ib: v1.initial_att_q_ib,
                method: v1.method,
                weights_dir: v1.weights_dir,
                preset: v1.preset,
                flags: 0,
            }
        }
        AERONAV_STACK_CONFIG_VERSION => {
            // SAFETY: a version-2 caller's struct is this layout, readable by its contract.
            unsafe { cfg.read_unaligned() }
        }
        other => {
            return Err(fail(
                StackStatus::BadConfig,
                format!(
                "config version {other} (this library reads 1 and {AERONAV_STACK_CONFIG_VERSION})"
            ),
            ))
        }
    };
    if cfg.flags & !KNOWN_FLAGS != 0 {
        return Err(fail(
            StackStatus::BadConfig,
            format!(
                "config flags {:#x}: bits {:#x} are not defined in this library",
                cfg.flags,
                cfg.flags & !KNOWN_FLAGS
            ),
        ));
    }
    // SAFETY: forwarded from the caller's contract on the three strings.
    let (method, weights, preset) = unsafe {
        (
            string_arg(cfg.method, "method")?,
            string_arg(cfg.weights_dir, "weights_dir")?,
            string_arg(cfg.preset, "preset")?,
        )
    };
    let method =
        Method::parse(&method).map_err(|e| fail(StackStatus::UnknownMethod, e.to_string()))?;
    let preset =
        SensorPreset::parse(&preset).map_err(|e| fail(StackStatus::BadConfig, e.to_string()))?;
    let (w, h) = preset.camera_size();
    let mut stack_cfg = stack::StackConfig::evaluation(preset, PathBuf::from(weights));
    stack_cfg.pilot_runtime = match (
        cfg.flags & AERONAV_STACK_FLAG_FIXED_MEMORY != 0,
        cfg.flags & AERONAV_STACK_FLAG_INT8 != 0,
    ) {
        (false, false) => PilotRuntime::Candle,
        (true, false) => PilotRuntime::FixedMemory(Precision::F32),
        (true, true) => PilotRuntime::FixedMemory(Precision::Int8),
        (false, true) => {
            return Err(fail(
                StackStatus::BadConfig,
                "AERONAV_STACK_FLAG_INT8 needs AERONAV_STACK_FLAG_FIXED_MEMORY (int8 is the fixed-memory runtime's)",
            ))
        }
    };
    if !cfg.initial_att_q_ib.iter().all(|q| q.is_finite()) {
        return Err(fail(
            StackStatus::BadConfig,
            "initial_att_q_ib is not finite",
        ));
    }
    let init = StackInit {
        initial_att_q_ib: cfg.initial_att_q_ib,
    };
    let stack = FlightStack::new(method, &stack_cfg, &init).map_err(setup_error)?;
    Ok(Box::new(Stack {
        stack,
        payloads: Payloads::new(w, h),
        last_time_us: None,
        missed_pending: 0,
        poisoned: false,
    }))
}

/// Builds the flight software of `cfg`'s method (loading its weights and detector calibration
/// from `cfg.weights_dir`) and stores the handle in `*out`.
///
/// Returns `AERONAV_STACK_STATUS_OK`, `_NULL_POINTER`, `_BAD_CONFIG`, `_UNKNOWN_METHOD`,
/// `_UNAVAILABLE` (weights or calibration missing: the message names the command that makes
/// them) or `_PANICKED`.
///
/// # Safety
/// `cfg` must be null or point to a readable `AeronavStackConfig` whose strings are null or
/// NUL-terminated; `out` must be null or writable.
#[no_mangle]
pub unsafe extern "C" fn aeronav_stack_init(cfg: *const StackConfig, out: *mut *mut Stack) -> i32 {
    if out.is_null() {
        return fail(StackStatus::NullPointer, "out is null");
    }
    // SAFETY: forwarded from this function's contract.
    match catch_unwind(|| unsafe { init(cfg) }) {
        Ok(Ok(stack)) => {
            // SAFETY: `out` is non-null and writable by the caller's contract.
            unsafe { out.write_unaligned(Box::into_raw(stack)) };
            StackStatus::Ok as i32
        }
        Ok(Err(code)) => code,
        Err(_) => fail(
            StackStatus::Panicked,
            "panic while building the flight stack",
        ),
    }
}

/// Runs one 50 ms cycle at flight-clock `time_us` on `frame` and writes the result to `*out`.
/// `time_us` must be a multiple of 50,000 and later than the previous step's (the first step may
/// start at any multiple): normally exactly one major frame later; a later frame flies too, and
/// `out.missed_frames` counts the frames skipped, so a dropped tick never locks the executive
/// out. A repeated or earlier tick is `_BAD_TIME` and changes nothing.
///
/// Returns `AERONAV_STACK_STATUS_OK`, `_NULL_POINTER`, `_BAD_FRAME`, `_BAD_TIME` or `_PANICKED`.
/// A `_BAD_FRAME` tick (a payload refused) still advances the flight clock: the next call is
/// `time_us` + 50 ms, and the stack flies on from its last good payloads.
///
/// # Safety
/// `h` must be null or a live handle from `aeronav_stack_init`, not used by another thread at the
/// same time; `frame` null or a readable `AeronavStackFrame` whose payload pointers satisfy its
/// field documentation; `out` null or writable.
#[no_mangle]
pub unsafe extern "C" fn aeronav_stack_step(
    h: *mut Stack,
    frame: *const StackFrame,
    time_us: u64,
    out: *mut StackOutput,
) -> i32 {
    if h.is_null() || frame.is_null() || out.is_null() {
        return fail(StackStatus::NullPointer, "handle, frame or out is null");
    }
    // SAFETY: non-null, live and exclusively ours for this call (caller's contract).
    let s = unsafe { &mut *h };
    if s.poisoned {
        return fail(StackStatus::Panicked, "handle poisoned by an earlier panic");
    }
    let major = u64::from(MAJOR_FRAME_US);
    // Frames skipped since the last accepted tick; None: not a later major frame.
    let missed = match s.last_time_us {
        _ if time_us % major != 0 => None,
        None => Some(0),
        Some(last) => time_us
            .checked_sub(last)
            .filter(|&d| d >= major)
            .map(|d| d / major - 1),
    };
    let Some(missed) = missed else {
        return fail(
            StackStatus::BadTime,
            format!(
                "time_us {time_us} is not a 50 ms major frame after the previous one ({:?})",
                s.last_time_us
            ),
        );
    };
    // SAFETY: `frame` is non-null and readable (caller's contract).
    let f = unsafe { read_frame(frame) };
    let result = catch_unwind(AssertUnwindSafe(|| {
        // SAFETY: the payload pointers satisfy the frame's documentation (caller's contract).
        let obs = unsafe { s.payloads.observe(&f) }?;
        Ok::<_, String>(s.stack.step(&obs, time_us))
    }));
    let o = match result {
        Ok(Ok(o)) => o,
        Ok(Err(msg)) => {
            // A well-formed tick: the flight clock advances even though the frame was
            // refused, so one bad packet does not lock the executive out of every later cycle
            // (the next tick is this one + 50 ms, as for an accepted frame). The stack keeps
            // its last good payloads and state; this cycle produces no command.
            s.last_time_us = Some(time_us);
            s.missed_pending = s.missed_pending.saturating_add(missed);
            return fail(StackStatus::BadFrame, msg);
        }
        Err(_) => {
            s.poisoned = true;
            return fail(
                StackStatus::Panicked,
                "panic inside the flight stack's cycle",
            );
        }
    };
    s.last_time_us = Some(time_us);
    let missed = missed.saturating_add(std::mem::take(&mut s.missed_pending));
    let r = StackOutput {
        command: o.command,
        scores: o.scores,
        nav: o.nav,
        tau: o.tau,
        obstacles: u32::try_from(o.obstacles).unwrap_or(u32::MAX),
        mode: o.mode as u8,
        source: o.source,
        policy_status: o.policy_status,
        mpc_status: o.mpc_status,
        mode_changed: o.mode_changed,
        fault_switch: o.fault_switch(),
        latched: o.latched,
        missed_frames: u32::try_from(missed).unwrap_or(u32::MAX),
    };
    // SAFETY: `out` is non-null and writable (caller's contract).
    unsafe { out.write_unaligned(r) };
    StackStatus::Ok as i32
}

/// Copies the flight core's latest telemetry frame to `*out`.
///
/// Returns `AERONAV_STACK_STATUS_OK`, `_NULL_POINTER` or `_NO_TELEMETRY` (before the first step).
///
/// # Safety
/// `h` must be null or a live handle not used by another thread at the same time; `out` null or
/// writable.
#[no_mangle]
pub unsafe extern "C" fn aeronav_stack_telemetry(h: *const Stack, out: *mut TelemetryFrame) -> i32 {
    if h.is_null() || out.is_null() {
        return fail(StackStatus::NullPointer, "handle or out is null");
    }
    // SAFETY: non-null and live (caller's contract).
    let s = unsafe { &*h };
    match s.stack.core().latest_telemetry() {
        Some(t) => {
            // SAFETY: `out` is non-null and writable (caller's contract).
            unsafe { out.write_unaligned(*t) };
            StackStatus::Ok as i32
        }
        None => fail(StackStatus::NoTelemetry, "no cycle has run yet"),
    }
}

/// Frees a handle (null is ignored).
///
/// # Safety
/// `h` must be null or a live handle from `aeronav_stack_init`, never used again afterwards.
#[no_mangle]
pub unsafe extern "C" fn aeronav_stack_free(h: *mut Stack) {
    if !h.is_null() {
        // SAFETY: a live handle from `Box::into_raw` in `aeronav_stack_init`, freed once.
        drop(unsafe { Box::from_raw(h) });
    }
}
