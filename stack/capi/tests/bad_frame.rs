//! SIL-082: neither a refused frame nor a dropped tick locks the C ABI out. After a frame whose
//! LiDAR payload holds a NaN (BAD_FRAME), the next 50 ms tick is accepted and flies; after a
//! skipped tick the later frame flies and reports what it missed; a repeated, earlier or
//! misaligned tick is still BAD_TIME.

use std::ffi::CString;
use std::ptr;

use aeronav_stack::abi::{aeronav_stack_free, aeronav_stack_init, aeronav_stack_step};
use aeronav_stack::{
    StackConfig, StackFrame, StackOutput, StackStatus, AERONAV_STACK_CONFIG_VERSION,
    AERONAV_STACK_FLAG_FIXED_MEMORY, AERONAV_STACK_FLAG_INT8,
};
use fsw::icd::{SensorFrame, MAJOR_FRAME_US};

fn frame(points: &[f32]) -> StackFrame {
    StackFrame {
        sensors: SensorFrame::default(),
        lidar_points: if points.is_empty() {
            ptr::null()
        } else {
            points.as_ptr()
        },
        lidar_point_count: (points.len() / 3) as u32,
        lidar_fresh: u8::from(!points.is_empty()),
        lidar_valid: u8::from(!points.is_empty()),
        camera_fresh: 0,
        camera_valid: 0,
        camera_pixels: ptr::null(),
        camera_width: 96,
        camera_height: 80,
        lidar_stamp_us: 0,
        camera_stamp_us: 0,
    }
}

#[test]
fn sil_082_a_refused_frame_does_not_lock_out_the_next_tick() {
    let (method, weights, preset) = (
        CString::new("mpc").unwrap(),
        CString::new("models/weights").unwrap(),
        CString::new("train").unwrap(),
    );
    let cfg = StackConfig {
        version: AERONAV_STACK_CONFIG_VERSION,
        initial_att_q_ib: [1.0, 0.0, 0.0, 0.0],
        method: method.as_ptr(),
        weights_dir: weights.as_ptr(),
        preset: preset.as_ptr(),
        flags: 0,
    };
    let mut h = ptr::null_mut();
    // SAFETY: the config and its strings outlive the call; `h` is writable.
    assert_eq!(
        unsafe { aeronav_stack_init(&cfg, &mut h) },
        StackStatus::Ok as i32
    );
    let mut out = StackOutput::default();
    let major = u64::from(MAJOR_FRAME_US);
    let good = [10.0f32, 0.0, 0.0];
    let bad = [f32::NAN, 0.0, 0.0];
    // SAFETY (every step below): `h` is live, the frames' payload pointers point to arrays of
    // the stated lengths, and `out` is writable.
    let step = |h, f: &StackFrame, t: u64, out: &mut StackOutput| unsafe {
        aeronav_stack_step(h, f, t, out)
    };
    assert_eq!(step(h, &frame(&good), 0, &mut out), StackStatus::Ok as i32);
    assert_eq!(
        step(h, &frame(&bad), major, &mut out),
        StackStatus::BadFrame as i32
    );
    assert_eq!(
        step(h, &frame(&good), 2 * major, &mut out),
        StackStatus::Ok as i32,
        "the tick after a refused frame flies"
    );
    assert!(out.command.to_array().iter().all(|v| v.is_finite()));
    assert_eq!(
        step(h, &frame(&good), 2 * major, &mut out),
        StackStatus::BadTime as i32,
        "a repeated tick is still refused"
    );
    assert_eq!(
        step(h, &frame(&[]), 3 * major, &mut out),
        StackStatus::Ok as i32
    );
    assert_eq!(out.missed_frames, 0, "on time");
    // A dropped tick: 4 × 50 ms is never called; 5 × 50 ms flies and reports the one it missed,
    // and the frame after it is on time again.
    assert_eq!(
        step(h, &frame(&good), 5 * major, &mut out),
        StackStatus::Ok as i32,
        "a later major frame flies after a dropped tick"
    );
    assert_eq!(out.missed_frames, 1);
    assert!(out.command.to_array().iter().all(|v| v.is_finite()));
    assert_eq!(
        step(h, &frame(&good), 4 * major, &mut out),
        StackStatus::BadTime as i32,
        "an earlier tick is refused"
    );
    assert_eq!(
        step(h, &frame(&good), 5 * major + 1, &mut out),
        StackStatus::BadTime as i32,
        "a time that is not a major frame is refused"
    );
    assert_eq!(
        step(h, &frame(&good), 6 * major, &mut out),
        StackStatus::Ok as i32
    );
    assert_eq!(out.missed_frames, 0);
    // A skipped frame whose next tick is refused is still reported, by the next accepted one.
    assert_eq!(
        step(h, &frame(&bad), 8 * major, &mut out),
        StackStatus::BadFrame as i32
    );
    assert_eq!(
        step(h, &frame(&good), 9 * major, &mut out),
        StackStatus::Ok as i32
    );
    assert_eq!(
        out.missed_frames, 1,
        "the frame skipped before the refused tick"
    );
    // SAFETY: `h` came from init and is not used after this.
    unsafe { aeronav_stack_free(h) };
}

/// The version-1 layout: the fields before `flags`, as a caller built against the older header
/// lays them out.
#[repr(C)]
struct ConfigV1 {
    version: u32,
    initial_att_q_ib: [f32; 4],
    method: *const std::ffi::c_char,
    weights_dir: *const std::ffi::c_char,
    preset: *const std::ffi::c_char,
}

/// SIL-092: the C ABI's config: a version-1 struct (no `flags`) still initializes; an unknown
/// flag bit, or `AERONAV_STACK_FLAG_INT8` without the fixed-memory flag, is BAD_CONFIG with a
/// message (both flags together initialize); `AERONAV_STACK_FLAG_FIXED_MEMORY` flies ta-ppo on the
/// fixed-memory runtime, whose commands are the default runtime's within 1e-5 on the same ticks.
#[test]
fn sil_092_config_versions_and_the_fixed_memory_flag() {
    let (method, weights, preset) = (
        CString::new("ta-ppo").unwrap(),
        CString::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../models/weights")).unwrap(),
        CString::new("train").unwrap(),
    );
    let cfg = |flags| StackConfig {
        version: AERONAV_STACK_CONFIG_VERSION,
        initial_att_q_ib: [1.0, 0.0, 0.0, 0.0],
        method: method.as_ptr(),
        weights_dir: weights.as_ptr(),
        preset: preset.as_ptr(),
        flags,
    };
    let v1 = ConfigV1 {
        version: 1,
        initial_att_q_ib: [1.0, 0.0, 0.0, 0.0],
        method: method.as_ptr(),
        weights_dir: weights.as_ptr(),
        preset: preset.as_ptr(),
    };
    let init = |c: *const StackConfig| {
        let mut h = ptr::null_mut();
        // SAFETY: `c` points to a live config of the layout its version names, whose strings
        // outlive the call; `h` is writable.
        let status = unsafe { aeronav_stack_init(c, &mut h) };
        (status, h)
    };
    let (status, old) = init((&v1 as *const ConfigV1).cast());
    assert_eq!(
        status,
        StackStatus::Ok as i32,
        "a version-1 config still reads"
    );
    // SAFETY: `old` came from a successful init.
    unsafe { aeronav_stack_free(old) };
    let (status, _) = init(&cfg(1 << 7));
    assert_eq!(status, StackStatus::BadConfig as i32, "an unknown flag bit");
    let (status, _) = init(&cfg(AERONAV_STACK_FLAG_INT8));
    assert_eq!(
        status,
        StackStatus::BadConfig as i32,
        "int8 without the fixed-memory runtime"
    );
    let (status, int8) = init(&cfg(
        AERONAV_STACK_FLAG_FIXED_MEMORY | AERONAV_STACK_FLAG_INT8
    ));
    assert_eq!(
        status,
        StackStatus::Ok as i32,
        "int8 on the fixed-memory runtime"
    );
    // SAFETY: `int8` came from a successful init.
    unsafe { aeronav_stack_free(int8) };
    let (s1, candle) = init(&cfg(0));
    let (s2, fixed) = init(&cfg(AERONAV_STACK_FLAG_FIXED_MEMORY));
    assert_eq!((s1, s2), (StackStatus::Ok as i32, StackStatus::Ok as i32));
    let (mut a, mut b) = (StackOutput::default(), StackOutput::default());
    let mut worst = 0.0f32;
    for k in 0..40u64 {
        let t = k * u64::from(MAJOR_FRAME_US);
        let f = frame(&[10.0, 0.0, 0.0]);
        // SAFETY: both handles are live, the frame's payload holds the stated point, and the
        // outputs are writable.
        let (ra, rb) = unsafe {
            (
                aeronav_stack_step(candle, &f, t, &mut a),
                aeronav_stack_step(fixed, &f, t, &mut b),
            )
        };
        assert_eq!((ra, rb), (StackStatus::Ok as i32, StackStatus::Ok as i32));
        for (x, y) in a.command.to_array().iter().zip(b.command.to_array()) {
            worst = worst.max((x - y).abs());
        }
    }
    assert!(worst <= 1e-5, "largest command difference {worst:e}");
    // SAFETY: both came from a successful init and are freed once.
    unsafe {
        aeronav_stack_free(candle);
        aeronav_stack_free(fixed);
    }
}
