//! The stack's input: one 50 ms cycle's sensor frame at the ICD level, whoever produced it (the
//! rapier plant, a recorded episode, a flight executive through the C ABI).
//!
//! [`SensorInput`] is the ICD header ([`SensorFrame`]: IMU, beacon, dosimeter, payload arrival)
//! plus the two bulk payloads, which arrive at their own rates and are kept between updates:
//! - [`LidarScan`]: returns in the sensor frame (= body frame `B`), metres, and their 32×32×8
//!   hit-count [`VoxelGrid`] over ±50 × ±50 × ±12.5 m (SPEC §4);
//! - [`RgbdImage`]: row-major `[r, g, b, depth_m]` pixels, RGB in [0, 1], depth along the
//!   boresight (body +x) in metres, 0 for no return.
//!
//! Payloads are shared (`Arc`) because a sweep stays the latest for several cycles.

use std::sync::Arc;

use fsw::icd::{SensorFrame, LIDAR_GRID_DIMS, LIDAR_GRID_HALF_EXTENT_M};

/// Cells of the LiDAR grid.
const CELLS: usize = LIDAR_GRID_DIMS[0] * LIDAR_GRID_DIMS[1] * LIDAR_GRID_DIMS[2];

/// The 32×32×8 hit-count grid over ±50 × ±50 × ±12.5 m in the sensor frame (= `B`).
///
/// Layout: `cells[(ix * 32 + iy) * 8 + iz]`, x-major, cell (0, 0, 0) at (−50, −50, −12.5) m.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct VoxelGrid {
    cells: Vec<u16>,
}

impl Default for VoxelGrid {
    fn default() -> Self {
        VoxelGrid {
            cells: vec![0; CELLS],
        }
    }
}

impl VoxelGrid {
    /// Flat index of cell (ix, iy, iz).
    pub const fn index(ix: usize, iy: usize, iz: usize) -> usize {
        (ix * LIDAR_GRID_DIMS[1] + iy) * LIDAR_GRID_DIMS[2] + iz
    }

    /// The cell containing `p` (sensor frame, metres), if inside the grid.
    pub fn cell_of(p: [f32; 3]) -> Option<(usize, usize, usize)> {
        let mut idx = [0usize; 3];
        for k in 0..3 {
            let h = LIDAR_GRID_HALF_EXTENT_M[k];
            let size = 2.0 * h / LIDAR_GRID_DIMS[k] as f32;
            let f = ((p[k] + h) / size).floor();
            if !(f >= 0.0 && f < LIDAR_GRID_DIMS[k] as f32) {
                return None;
            }
            idx[k] = f as usize;
        }
        Some((idx[0], idx[1], idx[2]))
    }

    /// Bins `points`; returns the grid and how many points fell inside it.
    pub fn from_points(points: &[[f32; 3]]) -> (VoxelGrid, u32) {
        let mut g = VoxelGrid::default();
        let mut inside = 0u32;
        for p in points {
            if let Some((ix, iy, iz)) = Self::cell_of(*p) {
                let c = &mut g.cells[Self::index(ix, iy, iz)];
                *c = c.saturating_add(1);
                inside += 1;
            }
        }
        (g, inside)
    }

    /// Hit count of cell (ix, iy, iz); 0 outside the grid.
    pub fn get(&self, ix: usize, iy: usize, iz: usize) -> u16 {
        if ix < LIDAR_GRID_DIMS[0] && iy < LIDAR_GRID_DIMS[1] && iz < LIDAR_GRID_DIMS[2] {
            self.cells[Self::index(ix, iy, iz)]
        } else {
            0
        }
    }

    /// All cells in layout order.
    pub fn as_slice(&self) -> &[u16] {
        &self.cells
    }

    /// Sum of all counts.
    pub fn total(&self) -> u32 {
        self.cells.iter().map(|&c| c as u32).sum()
    }
}

/// One LiDAR sweep: what a LiDAR driver delivers, binned once into the grid the ViT tokenizes.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LidarScan {
    /// Flight-clock time of the sweep, µs.
    pub stamp_us: u64,
    /// False for a blacked-out (zero) frame.
    pub valid: bool,
    /// Returns in the sensor frame, metres: real hits in (channel, column) order, then ghosts.
    pub points: Vec<[f32; 3]>,
    /// Hit-count grid of `points`.
    pub grid: VoxelGrid,
    /// Points that fell inside the grid (the ICD's `lidar_returns`).
    pub returns_in_grid: u32,
}

impl LidarScan {
    /// A zero-valued frame (blackout).
    pub fn blank(stamp_us: u64) -> Self {
        LidarScan {
            stamp_us,
            ..Default::default()
        }
    }
}

/// One RGB-D frame: `pixels[v * width + u] = [r, g, b, depth_m]`, RGB in [0, 1], depth the
/// distance along the boresight (body +x) in metres, 0 for no return.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RgbdImage {
    /// Flight-clock time of the frame, µs.
    pub stamp_us: u64,
    /// False for a blacked-out (zero) frame.
    pub valid: bool,
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// Row-major RGB-D pixels.
    pub pixels: Vec<[f32; 4]>,
}

impl RgbdImage {
    /// A zero-valued frame (blackout).
    pub fn blank(stamp_us: u64, width: usize, height: usize) -> Self {
        RgbdImage {
            stamp_us,
            valid: false,
            width,
            height,
            pixels: vec![[0.0; 4]; width * height],
        }
    }
}

/// One cycle's sensor input to [`crate::FlightStack::step`].
#[derive(Debug, Clone, PartialEq)]
pub struct SensorInput {
    /// The ICD frame header (IMU, beacon, dosimeter, payload arrival).
    pub frame: SensorFrame,
    /// Latest LiDAR sweep (a blank, invalid one while the LiDAR is blacked out).
    pub lidar: Arc<LidarScan>,
    /// `lidar` was swept this cycle.
    pub lidar_fresh: bool,
    /// Latest RGB-D frame (a blank, invalid one while the camera is blacked out).
    pub camera: Arc<RgbdImage>,
    /// `camera` was rendered this cycle.
    pub camera_fresh: bool,
}
