//! VLP-16-like scanning LiDAR: 16 channels at −15°..+15°, a configurable azimuth resolution,
//! range noise, the 32×32×8 hit-count voxel grid of SPEC §4 and the raw points.
//!
//! Rays are cast against each fragment's shape directly, and only for the rays that can reach it:
//! a fragment's bounding sphere, seen from the sensor, covers a small cone, and the channels and
//! columns inside that cone follow in closed form. In a sparse debris field almost every ray misses
//! everything, so this costs a fraction of casting every ray through the BVH (docs/sim_bench.md),
//! while returning the same first hit (SIM-011 checks it against rapier's query pipeline).

use rapier3d::geometry::Ray;
use rapier3d::math::{Pose, Vector};

use crate::config::{LidarConfig, VLP16_ELEVATIONS_DEG};
use crate::plant::{DebrisBody, DebrisView};
use crate::rng::SimRng;

/// The sweep and its grid are the flight stack's input types: the plant produces what a LiDAR
/// driver would.
pub use stack::frame::{LidarScan, VoxelGrid};

/// Number of LiDAR channels.
pub const CHANNELS: usize = VLP16_ELEVATIONS_DEG.len();
/// Ghost returns per ray per unit of radiation spike intensity (ours).
const GHOST_PROB_PER_RAY: f64 = 2e-3;

/// Noise applied to one sweep.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LidarNoise {
    /// Each range gets an error U(0, this), metres (randomization × curriculum).
    pub range_noise_max_m: f32,
    /// Additional Gaussian range noise σ from a noise fault, metres (0 when none).
    pub fault_sigma_m: f32,
    /// Radiation spike intensity in [0, 1]: scales the ghost-return rate.
    pub spike_intensity: f32,
}

/// The sensor and its scratch buffers.
#[derive(Clone)]
pub struct Lidar {
    cfg: LidarConfig,
    columns: usize,
    res_rad: f32,
    elev: [(f32, f32); CHANNELS],
    elev_rad: [f32; CHANNELS],
    azim: Vec<(f32, f32)>,
    ranges: Vec<f32>,
    touched: Vec<u32>,
    rays_cast: u64,
    ghosts: u32,
    rng: SimRng,
}

impl Lidar {
    /// A sensor with `cfg` (already validated) drawing its noise from `rng`.
    pub fn new(cfg: &LidarConfig, rng: SimRng) -> Self {
        let columns = cfg.columns();
        let res_rad = core::f32::consts::TAU / columns as f32;
        let mut elev = [(0.0, 0.0); CHANNELS];
        let mut elev_rad = [0.0; CHANNELS];
        for (k, e) in VLP16_ELEVATIONS_DEG.iter().enumerate() {
            let r = e.to_radians();
            elev_rad[k] = r;
            // Not `r.sin()`: over this constant table an optimized build folds `sinf` at compile
            // time (in double, then rounded) while an opt-level-1 build calls glibc's `sinf`,
            // and for −13° the two differ by one ulp — the whole dev/release divergence of the
            // SIL (SIM-018). libm's double functions rounded to f32 are the folded values, in
            // every build.
            let rd = f64::from(r);
            elev[k] = (libm::sin(rd) as f32, libm::cos(rd) as f32);
        }
        let azim = (0..columns)
            .map(|j| {
                let a = j as f32 * res_rad;
                (a.sin(), a.cos())
            })
            .collect();
        Lidar {
            cfg: cfg.clone(),
            columns,
            res_rad,
            elev,
            elev_rad,
            azim,
            ranges: vec![f32::INFINITY; columns * CHANNELS],
            touched: Vec::new(),
            rays_cast: 0,
            ghosts: 0,
            rng,
        }
    }

    /// Exact ray-shape casts made since construction (the rays the cone cull let through).
    pub fn rays_cast(&self) -> u64 {
        self.rays_cast
    }

    /// Columns of one sweep.
    pub fn columns(&self) -> usize {
        self.columns
    }

    /// Elevation of each channel, radians.
    pub fn elevations_rad(&self) -> [f32; CHANNELS] {
        self.elev_rad
    }

    /// Unit direction of ray (channel, column) in the sensor frame; azimuth `column × res` about
    /// +z from +x.
    pub fn ray_dir_body(&self, channel: usize, column: usize) -> [f32; 3] {
        let (se, ce) = self.elev[channel % CHANNELS];
        let (sa, ca) = self.azim[column % self.columns];
        [ce * ca, ce * sa, se]
    }

    /// Noise-free range of every ray (channel-major), `INFINITY` for no hit within range; the
    /// culled ray cast of [`Lidar::scan`] without its noise.
    pub fn true_ranges(
        &mut self,
        sensor: &Pose,
        views: &[DebrisView],
        debris: &[DebrisBody],
    ) -> Vec<f32> {
        self.cast(sensor, views, debris);
        let out = self.ranges.clone();
        self.clear();
        out
    }

    fn clear(&mut self) {
        for &i in &self.touched {
            self.ranges[i as usize] = f32::INFINITY;
        }
        self.touched.clear();
    }

    fn cast_one(
        &mut self,
        sensor: &Pose,
        channel: usize,
        column: usize,
        shape_pose: &Pose,
        d: &DebrisBody,
    ) {
        let db = self.ray_dir_body(channel, column);
        let dir = sensor.rotation * Vector::new(db[0], db[1], db[2]);
        let ray = Ray::new(sensor.translation, dir);
        let idx = channel * self.columns + column;
        self.rays_cast += 1;
        if let Some((toi, _)) = d.cast_ray(shape_pose, &ray, self.cfg.max_range_m) {
            let r = &mut self.ranges[idx];
            if r.is_infinite() {
                self.touched.push(idx as u32);
            }
            if toi < *r {
                *r = toi;
            }
        }
    }

    /// Fills `ranges` with the first hit of every ray that can reach a fragment.
    fn cast(&mut self, sensor: &Pose, views: &[DebrisView], debris: &[DebrisBody]) {
        let q_ib = sensor.rotation.conjugate();
        let max_r = self.cfg.max_range_m;
        let n = self.columns as i64;
        for v in views {
            let Some(d) = debris.get(v.index) else {
                continue;
            };
            let p = q_ib * (v.pose.translation - sensor.translation);
            let dist = p.length();
            let r = v.radius;
            if dist - r > max_r {
                continue;
            }
            if dist <= r * 1.001 + 1e-3 {
                // Inside the bounding sphere: any ray may hit.
                for ch in 0..CHANNELS {
                    for col in 0..self.columns {
                        self.cast_one(sensor, ch, col, &v.pose, d);
                    }
                }
                continue;
            }
            // Pad the cone slightly: extra candidates cost a cast, a missed one would lose a hit.
            let alpha = (r / dist).asin() + 1e-4;
            let el_c = (p.z / dist).clamp(-1.0, 1.0).asin();
            let az_c = p.y.atan2(p.x);
            let (s_c, c_c) = (el_c.sin(), el_c.cos());
            let cos_a = alpha.cos();
            for ch in 0..CHANNELS {
                if (self.elev_rad[ch] - el_c).abs() > alpha {
                    continue;
                }
                let (s_e, c_e) = self.elev[ch];
                let denom = c_e * c_c;
                let (lo, hi) = if denom < 1e-6 {
                    (0, n - 1)
                } else {
                    let x = (cos_a - s_e * s_c) / denom;
                    if x >= 1.0 {
                        continue;
                    }
                    if x <= -1.0 {
                        (0, n - 1)
                    } else {
                        let half = x.acos();
                        let lo = ((az_c - half) / self.res_rad).ceil() as i64;
                        let hi = ((az_c + half) / self.res_rad).floor() as i64;
                        if hi - lo + 1 >= n {
                            (0, n - 1)
                        } else {
                            (lo, hi)
                        }
                    }
                };
                for j in lo..=hi {
                    let col = j.rem_euclid(n) as usize;
                    self.cast_one(sensor, ch, col, &v.pose, d);
                }
            }
        }
    }

    /// Ghost returns that a radiation spike added to the last sweep, at its end (ground truth of
    /// the plant: a consumer of the sweep cannot tell them from real returns).
    pub fn ghosts_in_last_scan(&self) -> u32 {
        self.ghosts
    }

    /// One sweep from `sensor` (the vehicle's pose) at `stamp_us`.
    pub fn scan(
        &mut self,
        stamp_us: u64,
        sensor: &Pose,
        views: &[DebrisView],
        debris: &[DebrisBody],
        noise: &LidarNoise,
    ) -> LidarScan {
        self.cast(sensor, views, debris);
        // Canonical (channel, column) order, independent of fragment order.
        self.touched.sort_unstable();
        let max_r = self.cfg.max_range_m;
        let mut points = Vec::with_capacity(self.touched.len() + 8);
        let touched = core::mem::take(&mut self.touched);
        for &i in &touched {
            let i = i as usize;
            let mut range = self.ranges[i];
            if noise.range_noise_max_m > 0.0 {
                range += self.rng.uniform(0.0, noise.range_noise_max_m as f64) as f32;
            }
            if noise.fault_sigma_m > 0.0 {
                range += self.rng.gauss(noise.fault_sigma_m as f64) as f32;
            }
            if !(range > 0.0 && range <= max_r) {
                continue;
            }
            let d = self.ray_dir_body(i / self.columns, i % self.columns);
            points.push([d[0] * range, d[1] * range, d[2] * range]);
        }
        self.touched = touched;
        self.clear();
        let mut ghosts = 0u32;
        if noise.spike_intensity > 0.0 {
            let rays = self.columns * CHANNELS;
            let lambda = GHOST_PROB_PER_RAY * noise.spike_intensity as f64 * rays as f64;
            let k = self.rng.poisson(lambda);
            for _ in 0..k {
                let i = self.rng.int_inclusive(0, rays as u64 - 1) as usize;
                let range = self.rng.uniform(0.5, 0.5 * max_r as f64) as f32;
                let d = self.ray_dir_body(i / self.columns, i % self.columns);
                points.push([d[0] * range, d[1] * range, d[2] * range]);
                ghosts += 1;
            }
        }
        self.ghosts = ghosts;
        let (grid, returns_in_grid) = VoxelGrid::from_points(&points);
        LidarScan {
            stamp_us,
            valid: true,
            points,
            grid,
            returns_in_grid,
        }
    }
}
