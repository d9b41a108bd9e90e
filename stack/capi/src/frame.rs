//! The C sensor frame: the ICD header plus the LiDAR and RGB-D payloads, validated and turned
//! into the [`SensorInput`] the flight stack reads.
//!
//! Payloads are read only when marked fresh (a new sweep or image this cycle); otherwise the
//! stack keeps the last one, exactly as the plant's observation does between sensor updates.
//! The LiDAR grid is voxelized here from the points with the stack's own
//! [`VoxelGrid::from_points`], so C sends what a LiDAR driver has: a point list.

use std::mem::{offset_of, size_of, MaybeUninit};
use std::ptr;
use std::sync::Arc;

use fsw::icd::{SensorFrame, SENSOR_FRAME_BOOL_OFFSETS};
use stack::{LidarScan, RgbdImage, SensorInput, VoxelGrid};

/// Most LiDAR points one frame may carry (the paper-preset sweep has ~29,000).
pub const AERONAV_STACK_MAX_LIDAR_POINTS: u32 = 1 << 20;

/// One 50 ms cycle's sensor data from the flight executive.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct StackFrame {
    /// The ICD frame header (IMU, beacon, dosimeter, payload arrival), validated by the core's
    /// input ports.
    pub sensors: SensorFrame,
    /// `lidar_point_count` × (x, y, z) in the sensor frame, metres; read only if `lidar_fresh`.
    pub lidar_points: *const f32,
    /// Points in `lidar_points`.
    pub lidar_point_count: u32,
    /// Non-zero: a new LiDAR sweep this cycle.
    pub lidar_fresh: u8,
    /// Non-zero: that sweep is valid (zero: a blacked-out, empty sweep).
    pub lidar_valid: u8,
    /// Non-zero: a new RGB-D image this cycle.
    pub camera_fresh: u8,
    /// Non-zero: that image is valid (zero: a blacked-out frame).
    pub camera_valid: u8,
    /// `camera_width` × `camera_height` × 4 (R, G, B, depth), row-major; read only if
    /// `camera_fresh`. The size must be the configured preset's camera.
    pub camera_pixels: *const f32,
    /// Image width, pixels.
    pub camera_width: u32,
    /// Image height, pixels.
    pub camera_height: u32,
    /// Flight-clock time of the sweep, µs.
    pub lidar_stamp_us: u64,
    /// Flight-clock time of the image, µs.
    pub camera_stamp_us: u64,
}

/// Byte offsets of every `bool` in [`StackFrame`]: the ICD header's (`fsw::icd`, whose
/// compile-time guard names every field); the payload flags are `u8`.
const BOOL_OFFSETS: [usize; 4] = {
    let base = offset_of!(StackFrame, sensors);
    let f = SENSOR_FRAME_BOOL_OFFSETS;
    [base + f[0], base + f[1], base + f[2], base + f[3]]
};

/// Copies a C-filled frame, normalizing its `bool` bytes (non-zero reads as true).
///
/// # Safety
/// `src` must be non-null and point to `size_of::<StackFrame>()` readable bytes whose fields are
/// initialized; no alignment is required.
pub unsafe fn read_frame(src: *const StackFrame) -> StackFrame {
    let mut buf = MaybeUninit::<StackFrame>::uninit();
    let dst = buf.as_mut_ptr().cast::<u8>();
    // SAFETY: the caller guarantees `src` is readable for the struct's size; `dst` is a fresh
    // local of that size; a byte copy has no alignment requirement and reads no typed value.
    unsafe { ptr::copy_nonoverlapping(src.cast::<u8>(), dst, size_of::<StackFrame>()) };
    for off in BOOL_OFFSETS {
        // SAFETY: `off` is a field offset inside the struct (`offset_of!`), so in bounds, and the
        // caller initialized that field; u8 has no alignment needs.
        unsafe {
            let b = dst.add(off);
            b.write(u8::from(b.read() != 0));
        }
    }
    // SAFETY: every field is initialized with a valid value: bools are now 0 or 1, the others
    // are integers, floats or raw pointers, for which every bit pattern is valid.
    unsafe { buf.assume_init() }
}

/// The payloads the stack keeps between sensor updates.
#[derive(Debug, Clone)]
pub struct Payloads {
    lidar: Arc<LidarScan>,
    camera: Arc<RgbdImage>,
    camera_size: (usize, usize),
}

impl Payloads {
    /// Blank payloads for a camera of `width` × `height` (what the stack sees before the first
    /// sweep and image arrive).
    pub fn new(width: usize, height: usize) -> Self {
        Payloads {
            lidar: Arc::new(LidarScan::blank(0)),
            camera: Arc::new(RgbdImage::blank(0, width, height)),
            camera_size: (width, height),
        }
    }

    /// Validates `f` and builds this cycle's observation (updating the kept payloads).
    ///
    /// # Safety
    /// When `f.lidar_fresh` is non-zero and `f.lidar_point_count` > 0, `f.lidar_points` must be
    /// null or point to `3 × lidar_point_count` readable `f32`; likewise `f.camera_pixels` for
    /// `4 × width × height` when `f.camera_fresh` is non-zero. No alignment is required.
    pub unsafe fn observe(&mut self, f: &StackFrame) -> Result<SensorInput, String> {
        let lidar_fresh = f.lidar_fresh != 0;
        let camera_fresh = f.camera_fresh != 0;
        // Validate everything before keeping anything, so a rejected frame changes nothing.
        let lidar = if lidar_fresh {
            // SAFETY: forwarded from the caller's contract.
            Some(Arc::new(unsafe { read_lidar(f) }?))
        } else {
            None
        };
        let camera = if camera_fresh {
            // SAFETY: forwarded from the caller's contract.
            Some(Arc::new(unsafe { read_camera(f, self.camera_size) }?))
        } else {
            None
        };
        if let Some(l) = lidar {
            self.lidar = l;
        }
        if let Some(c) = camera {
            self.camera = c;
        }
        Ok(SensorInput {
            frame: f.sensors,
            lidar: Arc::clone(&self.lidar),
            lidar_fresh,
            camera: Arc::clone(&self.camera),
            camera_fresh,
        })
    }
}

/// Reads `n` unaligned `[f32; N]` records from `p` straight into their final layout, refusing
/// non-finite values.
///
/// # Safety
/// `p` must be non-null and point to `N · n` readable `f32`.
unsafe fn read_finite<const N: usize>(
    p: *const f32,
    n: usize,
    what: &str,
) -> Result<Vec<[f32; N]>, String> {
    let mut v = Vec::with_capacity(n);
    for i in 0..n {
        let mut rec = [0.0f32; N];
        for (k, x) in rec.iter_mut().enumerate() {
            // SAFETY: `N·i + k < N·n` and the caller guarantees `N·n` readable values.
            *x = unsafe { p.add(N * i + k).read_unaligned() };
            if !x.is_finite() {
                return Err(format!("{what}[{}] is {x}, not finite", N * i + k));
            }
        }
        v.push(rec);
    }
    Ok(v)
}

/// # Safety
/// See [`Payloads::observe`].
unsafe fn read_lidar(f: &StackFrame) -> Result<LidarScan, String> {
    if f.lidar_point_count > AERONAV_STACK_MAX_LIDAR_POINTS {
        return Err(format!(
            "lidar_point_count {} exceeds AERONAV_STACK_MAX_LIDAR_POINTS ({AERONAV_STACK_MAX_LIDAR_POINTS})",
            f.lidar_point_count
        ));
    }
    let n = f.lidar_point_count as usize;
    let valid = f.lidar_valid != 0;
    if !valid && n > 0 {
        return Err("an invalid (blacked-out) LiDAR sweep carries no points".into());
    }
    let points: Vec<[f32; 3]> = if n == 0 {
        Vec::new()
    } else if f.lidar_points.is_null() {
        return Err("lidar_points is null with lidar_point_count > 0".into());
    } else {
        // SAFETY: non-null, and the caller guarantees 3·n readable values.
        unsafe { read_finite::<3>(f.lidar_points, n, "lidar_points") }?
    };
    let (grid, returns_in_grid) = VoxelGrid::from_points(&points);
    Ok(LidarScan {
        stamp_us: f.lidar_stamp_us,
        valid,
        points,
        grid,
        returns_in_grid,
    })
}

/// # Safety
/// See [`Payloads::observe`].
unsafe fn read_camera(f: &StackFrame, (w, h): (usize, usize)) -> Result<RgbdImage, String> {
    if (f.camera_width as usize, f.camera_height as usize) != (w, h) {
        return Err(format!(
            "camera image is {}x{}, the preset's camera is {w}x{h}",
            f.camera_width, f.camera_height
        ));
    }
    if f.camera_valid == 0 {
        return Ok(RgbdImage::blank(f.camera_stamp_us, w, h));
    }
    if f.camera_pixels.is_null() {
        return Err("camera_pixels is null for a valid fresh image".into());
    }
    // SAFETY: non-null, and the caller guarantees 4·w·h readable values.
    let pixels = unsafe { read_finite::<4>(f.camera_pixels, w * h, "camera_pixels") }?;
    Ok(RgbdImage {
        stamp_us: f.camera_stamp_us,
        valid: true,
        width: w,
        height: h,
        pixels,
    })
}
