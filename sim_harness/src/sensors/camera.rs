//! Forward RGB-D camera rendered by ray casting: diffuse albedo under a sun from full sun to deep
//! shadow, random specular glints, z-depth, and radiation speckle.
//!
//! As for the LiDAR, a fragment is cast only for the pixels inside its bounding sphere's image
//! (an exact box from the two tangent planes per image axis), so black space costs nothing.

use rapier3d::geometry::Ray;
use rapier3d::math::{Pose, Vector};

use crate::config::CameraConfig;
use crate::plant::{DebrisBody, DebrisView};
use crate::rng::SimRng;

/// The frame is the flight stack's input type: the plant renders what a camera driver delivers.
pub use stack::frame::RgbdImage;

/// Earthshine/ambient level, so a fragment in deep shadow is dim rather than invisible (ours).
pub const AMBIENT: f32 = 0.03;
/// Blinn–Phong exponent of a glint (ours).
const GLINT_EXPONENT: i32 = 64;
/// Speckle (hot pixels) per pixel per unit of spike intensity (ours).
const SPECKLE_PROB_PER_PIXEL: f64 = 5e-3;

/// Lighting of one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lighting {
    /// Unit vector toward the sun in `I`.
    pub sun_dir_inertial: [f32; 3],
    /// 0 (deep shadow) to 1 (full sun).
    pub sun_intensity: f32,
    /// A specular glint event is under way.
    pub glint: bool,
}

/// Noise applied to one frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CameraNoise {
    /// Radiation spike intensity in [0, 1]: scales the speckle rate.
    pub spike_intensity: f32,
    /// Gaussian noise σ of a camera noise fault (RGB units and metres), 0 when none.
    pub fault_sigma: f32,
}

/// The camera and its scratch buffers.
#[derive(Clone)]
pub struct Camera {
    cfg: CameraConfig,
    focal_px: f32,
    dirs: Vec<Vector>,
    hits: Vec<(f32, u32, Vector)>,
    touched: Vec<u32>,
    rng: SimRng,
}

impl Camera {
    /// A camera with `cfg` (already validated) drawing its noise from `rng`.
    pub fn new(cfg: &CameraConfig, rng: SimRng) -> Self {
        let (w, h) = (cfg.width, cfg.height);
        let focal_px = 0.5 * w as f32 / (0.5 * cfg.hfov_deg.to_radians()).tan();
        let mut dirs = Vec::with_capacity(w * h);
        for v in 0..h {
            for u in 0..w {
                let (y, z) = Self::plane_coords(w, h, focal_px, u, v);
                dirs.push(Vector::new(1.0, y, z).normalize());
            }
        }
        Camera {
            cfg: cfg.clone(),
            focal_px,
            dirs,
            hits: vec![(f32::INFINITY, 0, Vector::ZERO); w * h],
            touched: Vec::new(),
            rng,
        }
    }

    /// Image-plane point (x = 1) of pixel (u, v): image right is body −y, image down body −z.
    fn plane_coords(w: usize, h: usize, f: f32, u: usize, v: usize) -> (f32, f32) {
        let y = -((u as f32 + 0.5) - 0.5 * w as f32) / f;
        let z = -((v as f32 + 0.5) - 0.5 * h as f32) / f;
        (y, z)
    }

    /// Focal length, pixels.
    pub fn focal_px(&self) -> f32 {
        self.focal_px
    }

    /// Unit direction of pixel (u, v) in `B`.
    pub fn pixel_dir_body(&self, u: usize, v: usize) -> [f32; 3] {
        let d = self.dirs[(v * self.cfg.width + u) % self.dirs.len()];
        [d.x, d.y, d.z]
    }

    /// Pixel range [lo, hi] (inclusive, clamped) covered by a disk of radius `r` at (`x`, `y`)
    /// in the plane of the boresight and one image axis, where pixel `i` looks at
    /// `-(i + 0.5 - n/2) / f`; `x > r` is required.
    fn pixel_span(n: usize, f: f32, x: f32, y: f32, r: f32) -> Option<(usize, usize)> {
        let rho = (x * x + y * y).sqrt();
        let beta = (r / rho).clamp(-1.0, 1.0).asin();
        let theta = y.atan2(x);
        let t_hi = (theta + beta).tan();
        let t_lo = (theta - beta).tan();
        // Pixel coordinate of slope t: i = n/2 − f t − 0.5 (decreasing in t).
        let i_min = 0.5 * n as f32 - f * t_hi - 0.5;
        let i_max = 0.5 * n as f32 - f * t_lo - 0.5;
        let lo = i_min.floor().max(0.0);
        let hi = i_max.ceil().min(n as f32 - 1.0);
        if lo > hi {
            None
        } else {
            Some((lo as usize, hi as usize))
        }
    }

    fn cast_one(&mut self, sensor: &Pose, pix: usize, view: &DebrisView, d: &DebrisBody) {
        let dir = sensor.rotation * self.dirs[pix];
        let ray = Ray::new(sensor.translation, dir);
        let max_toi = self.cfg.max_depth_m / self.dirs[pix].x;
        if let Some((toi, normal)) = d.cast_ray(&view.pose, &ray, max_toi) {
            let e = &mut self.hits[pix];
            if e.0.is_infinite() {
                self.touched.push(pix as u32);
            }
            if toi < e.0 {
                *e = (toi, view.index as u32, normal);
            }
        }
    }

    /// Renders one frame from `sensor` (the vehicle's pose).
    pub fn render(
        &mut self,
        stamp_us: u64,
        sensor: &Pose,
        views: &[DebrisView],
        debris: &[DebrisBody],
        light: &Lighting,
        noise: &CameraNoise,
    ) -> RgbdImage {
        let (w, h) = (self.cfg.width, self.cfg.height);
        let q_ib = sensor.rotation.conjugate();
        for v in views {
            let Some(d) = debris.get(v.index) else {
                continue;
            };
            let p = q_ib * (v.pose.translation - sensor.translation);
            let r = v.radius;
            if p.x + r <= 0.0 || p.x - r > self.cfg.max_depth_m {
                continue;
            }
            let spans = if p.x - r <= 1e-3 {
                Some(((0, w - 1), (0, h - 1)))
            } else {
                match (
                    Self::pixel_span(w, self.focal_px, p.x, p.y, r),
                    Self::pixel_span(h, self.focal_px, p.x, p.z, r),
                ) {
                    (Some(a), Some(b)) => Some((a, b)),
                    _ => None,
                }
            };
            let Some(((u0, u1), (v0, v1))) = spans else {
                continue;
            };
            for row in v0..=v1 {
                for col in u0..=u1 {
                    self.cast_one(sensor, row * w + col, v, d);
                }
            }
        }
        let mut img = RgbdImage {
            stamp_us,
            valid: true,
            width: w,
            height: h,
            pixels: vec![[0.0; 4]; w * h],
        };
        let sun = Vector::new(
            light.sun_dir_inertial[0],
            light.sun_dir_inertial[1],
            light.sun_dir_inertial[2],
        );
        self.touched.sort_unstable();
        for &pix in &self.touched {
            let pix = pix as usize;
            let (toi, idx, n) = self.hits[pix];
            self.hits[pix] = (f32::INFINITY, 0, Vector::ZERO);
            let Some(d) = debris.get(idx as usize) else {
                continue;
            };
            let view_dir = -(sensor.rotation * self.dirs[pix]);
            let diffuse = AMBIENT + light.sun_intensity * n.dot(sun).max(0.0);
            let mut spec = 0.0;
            if light.glint && light.sun_intensity > 0.0 {
                let half = (sun + view_dir).normalize_or_zero();
                spec = d.specular * light.sun_intensity * n.dot(half).max(0.0).powi(GLINT_EXPONENT);
            }
            let px = &mut img.pixels[pix];
            for (c, a) in px.iter_mut().zip(d.albedo) {
                *c = (a * diffuse + spec).clamp(0.0, 1.0);
            }
            px[3] = toi * self.dirs[pix].x;
        }
        self.touched.clear();
        if noise.fault_sigma > 0.0 {
            let s = noise.fault_sigma as f64;
            for px in img.pixels.iter_mut() {
                for c in px.iter_mut().take(3) {
                    *c = (*c + self.rng.gauss(s) as f32).clamp(0.0, 1.0);
                }
                if px[3] > 0.0 {
                    px[3] = (px[3] + self.rng.gauss(s) as f32).max(0.0);
                }
            }
        }
        if noise.spike_intensity > 0.0 {
            let n = w * h;
            let lambda = SPECKLE_PROB_PER_PIXEL * noise.spike_intensity as f64 * n as f64;
            for _ in 0..self.rng.poisson(lambda) {
                let i = self.rng.int_inclusive(0, n as u64 - 1) as usize;
                let px = &mut img.pixels[i];
                px[0] = 1.0;
                px[1] = 1.0;
                px[2] = 1.0;
            }
        }
        img
    }
}
