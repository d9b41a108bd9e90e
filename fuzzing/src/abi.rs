//! The two C ABIs' step functions on arbitrary bytes, called as a C executive calls them.
//!
//! A C caller fills the ICD structs from a bus or a file, so every byte of them, the `bool`
//! bytes and the padding included, is the fuzzer's. The structs are therefore built as byte
//! buffers and handed over by pointer, exactly as C would; only the pointers and counts that
//! must describe real memory (the payloads) are set here, from the fuzzer's choices.

use std::ffi::CString;
use std::mem::{offset_of, size_of};
use std::ptr;

use aeronav_fsw::abi::{aeronav_fsw_default_config, aeronav_fsw_init, aeronav_fsw_step};
use aeronav_fsw::{FswConfig, Status};
use aeronav_stack::abi::{aeronav_stack_free, aeronav_stack_init, aeronav_stack_step};
use aeronav_stack::{
    StackConfig, StackFrame, StackOutput, StackStatus, AERONAV_STACK_CONFIG_VERSION,
};
use fsw::icd::{CycleInputs, CycleOutputs, SensorFrame, MAJOR_FRAME_US};
use stack::SensorPreset;

/// Most cycles one input drives (bounds one execution's time).
const MAX_CYCLES: usize = 64;

/// A command is what both ABIs promise for every input: finite and within ±1.
fn assert_safe(command: [f32; 6], what: &str) {
    assert!(
        command.iter().all(|c| c.is_finite() && c.abs() <= 1.0),
        "{what}: command {command:?} is not finite within ±1"
    );
}

/// The flight core's ABI: the first `size_of::<FswConfig>()` bytes are the configuration
/// handed to init (the default configuration when init refuses them), then each
/// `size_of::<CycleInputs>()` bytes one cycle's inputs.
pub fn fsw_step(data: &[u8]) {
    let cfg_len = size_of::<FswConfig>();
    let mut cfg = vec![0u8; cfg_len];
    let n = cfg_len.min(data.len());
    cfg[..n].copy_from_slice(&data[..n]);
    // SAFETY: `cfg` holds `size_of::<FswConfig>()` initialized bytes; FswConfig is integers and
    // floats only, for which every bit pattern is valid; init reads it without alignment.
    let status = unsafe { aeronav_fsw_init(cfg.as_ptr().cast(), None, ptr::null_mut()) };
    if status != Status::Ok {
        let mut default = FswConfig::default();
        // SAFETY: `default` is a writable FswConfig, then a readable one; no clock.
        unsafe {
            assert_eq!(aeronav_fsw_default_config(&mut default), Status::Ok);
            assert_eq!(
                aeronav_fsw_init(&default, None, ptr::null_mut()),
                Status::Ok,
                "the default configuration is accepted"
            );
        }
    }
    let inputs_len = size_of::<CycleInputs>();
    for chunk in data[n..].chunks(inputs_len).take(MAX_CYCLES) {
        let mut bytes = vec![0u8; inputs_len];
        bytes[..chunk.len()].copy_from_slice(chunk);
        let mut out = CycleOutputs::default();
        // SAFETY: `bytes` holds `size_of::<CycleInputs>()` initialized bytes (the ABI normalizes
        // the bool bytes and needs no alignment); `out` is writable.
        let status = unsafe { aeronav_fsw_step(bytes.as_ptr().cast(), &mut out) };
        assert_eq!(status, Status::Ok, "an initialized core steps on any input");
        assert_safe(out.command.to_array(), "aeronav_fsw_step");
    }
}

/// Takes bytes off the front of the fuzzer's input, zeros once it runs out.
struct Bytes<'a>(&'a [u8]);

impl Bytes<'_> {
    fn take(&mut self, n: usize) -> Vec<u8> {
        let k = n.min(self.0.len());
        let mut v = self.0[..k].to_vec();
        self.0 = &self.0[k..];
        v.resize(n, 0);
        v
    }

    fn u8(&mut self) -> u8 {
        self.take(1)[0]
    }

    fn f32s(&mut self, n: usize) -> Vec<f32> {
        self.take(4 * n)
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect()
    }

    fn is_empty(&self) -> bool {
        self.0.is_empty()
    }
}

/// Writes `v` at byte `offset` of `buf` (unaligned, as C's `memcpy` into a packed frame would).
fn put<T: Copy>(buf: &mut [u8], offset: usize, v: T) {
    assert!(
        offset + size_of::<T>() <= buf.len(),
        "field inside the frame"
    );
    // SAFETY: in bounds (just checked); `write_unaligned` has no alignment requirement, and T is
    // a plain integer or pointer.
    unsafe { ptr::write_unaligned(buf.as_mut_ptr().add(offset).cast::<T>(), v) };
}

/// The assembled flight stack's ABI (method `mpc-fdir`: the whole FDIR path, no weights to
/// load per execution). The first byte picks the method's sensor preset; then each cycle takes
/// a control byte (which payloads are fresh and valid, whether the camera size is right, and
/// the tick: the next 50 ms frame, a repeat, a skip or an arbitrary time), the ICD header's
/// bytes, a LiDAR point count and its points, and one camera pixel that fills the image.
pub fn stack_step(data: &[u8]) {
    let mut input = Bytes(data);
    let preset = if input.u8() & 1 == 0 {
        SensorPreset::Train
    } else {
        SensorPreset::Paper
    };
    let (w, h) = preset.camera_size();
    let method = CString::new("mpc-fdir").expect("no NUL");
    let weights =
        CString::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../models/weights")).expect("no NUL");
    let preset_name = CString::new(preset.name()).expect("no NUL");
    let cfg = StackConfig {
        version: AERONAV_STACK_CONFIG_VERSION,
        initial_att_q_ib: [1.0, 0.0, 0.0, 0.0],
        method: method.as_ptr(),
        weights_dir: weights.as_ptr(),
        preset: preset_name.as_ptr(),
        flags: 0,
    };
    let mut h_stack = ptr::null_mut();
    // SAFETY: the config and its strings outlive the call; `h_stack` is writable.
    let status = unsafe { aeronav_stack_init(&cfg, &mut h_stack) };
    assert_eq!(status, StackStatus::Ok as i32, "mpc-fdir builds");
    let major = u64::from(MAJOR_FRAME_US);
    let mut time_us = 0u64;
    let mut cycles = 0;
    while !input.is_empty() && cycles < MAX_CYCLES {
        cycles += 1;
        let control = input.u8();
        time_us = match control >> 6 {
            0 | 1 => time_us.saturating_add(major),
            2 => time_us,
            _ => u64::from_le_bytes(input.take(8).try_into().expect("8 bytes")),
        };
        let mut frame = vec![0u8; size_of::<StackFrame>()];
        let header = input.take(size_of::<SensorFrame>());
        frame[offset_of!(StackFrame, sensors)..][..header.len()].copy_from_slice(&header);
        let count = usize::from(input.u8());
        let points = input.f32s(3 * count);
        let pixel = input.f32s(4);
        let pixels: Vec<f32> = pixel.iter().copied().cycle().take(4 * w * h).collect();
        let size = if control & 0x10 == 0 { (w, h) } else { (h, w) };
        put(
            &mut frame,
            offset_of!(StackFrame, lidar_points),
            points.as_ptr(),
        );
        put(
            &mut frame,
            offset_of!(StackFrame, lidar_point_count),
            count as u32,
        );
        put(&mut frame, offset_of!(StackFrame, lidar_fresh), control & 1);
        put(&mut frame, offset_of!(StackFrame, lidar_valid), control & 2);
        put(
            &mut frame,
            offset_of!(StackFrame, camera_fresh),
            control & 4,
        );
        put(
            &mut frame,
            offset_of!(StackFrame, camera_valid),
            control & 8,
        );
        put(
            &mut frame,
            offset_of!(StackFrame, camera_pixels),
            pixels.as_ptr(),
        );
        put(
            &mut frame,
            offset_of!(StackFrame, camera_width),
            size.0 as u32,
        );
        put(
            &mut frame,
            offset_of!(StackFrame, camera_height),
            size.1 as u32,
        );
        put(&mut frame, offset_of!(StackFrame, lidar_stamp_us), time_us);
        put(&mut frame, offset_of!(StackFrame, camera_stamp_us), time_us);
        let mut out = StackOutput::default();
        // SAFETY: `h_stack` is live; `frame` holds a whole StackFrame's initialized bytes (the
        // ABI normalizes the bool bytes, needs no alignment) whose payload pointers point to
        // `3 × count` and `4 × w × h` readable f32 (the camera's only where its size is right,
        // the only case the ABI reads it); `out` is writable.
        let status =
            unsafe { aeronav_stack_step(h_stack, frame.as_ptr().cast(), time_us, &mut out) };
        assert_ne!(
            status,
            StackStatus::Panicked as i32,
            "no panic inside the stack's cycle"
        );
        if status == StackStatus::Ok as i32 {
            assert_safe(out.command.to_array(), "aeronav_stack_step");
        }
    }
    // SAFETY: from init above, not used again.
    unsafe { aeronav_stack_free(h_stack) };
}
