//! The four modality tokenizers of the TPM: each maps its input to tokens of width d_model.

use candle_core::Tensor;

use crate::config::PerceptionConfig;
use crate::error::{ModelError, Result};
use crate::layers::{gelu, Dense};
use crate::params::ParamStore;

/// The perception inputs of a batch, as tensors.
#[derive(Debug, Clone)]
pub struct PerceptionInput {
    /// `[B, X, Y, Z]` LiDAR hit counts.
    pub lidar: Tensor,
    /// `[B, H, W, C]` RGB-D frame.
    pub camera: Tensor,
    /// `[B, IMU_FEATURES]`.
    pub imu: Tensor,
    /// `[B, RADIATION_FEATURES]`.
    pub radiation: Tensor,
}

impl PerceptionInput {
    /// Batch size, after checking every tensor's shape against the grid, camera and vector
    /// widths given.
    pub fn check(
        &self,
        lidar_grid: [usize; 3],
        camera_res: [usize; 2],
        camera_channels: usize,
        imu_features: usize,
        radiation_features: usize,
    ) -> Result<usize> {
        let b = self.lidar.dims().first().copied().unwrap_or(0);
        let expect: [(&'static str, &Tensor, Vec<usize>); 4] = [
            (
                "lidar",
                &self.lidar,
                vec![b, lidar_grid[0], lidar_grid[1], lidar_grid[2]],
            ),
            (
                "camera",
                &self.camera,
                vec![b, camera_res[1], camera_res[0], camera_channels],
            ),
            ("imu", &self.imu, vec![b, imu_features]),
            ("radiation", &self.radiation, vec![b, radiation_features]),
        ];
        for (name, t, shape) in expect {
            if t.dims() != shape.as_slice() {
                return Err(ModelError::Input {
                    name,
                    reason: format!("shape {:?}, expected {shape:?}", t.dims()),
                });
            }
        }
        if b == 0 {
            return Err(ModelError::Input {
                name: "lidar",
                reason: "empty batch".into(),
            });
        }
        Ok(b)
    }
}

/// LiDAR: a kernel = stride 3D convolution, written as patch extraction + linear (SPEC §7).
#[derive(Debug, Clone)]
pub struct LidarTokenizer {
    grid: [usize; 3],
    patch: [usize; 3],
    proj: Dense,
}

impl LidarTokenizer {
    /// Registers `{name}.proj`.
    pub fn new(store: &mut ParamStore, name: &str, cfg: &PerceptionConfig) -> Result<Self> {
        let proj = Dense::new(
            store,
            &format!("{name}.proj"),
            cfg.lidar_patch_len(),
            cfg.d_model,
        )?;
        Ok(LidarTokenizer {
            grid: cfg.lidar_grid,
            patch: cfg.lidar_patch,
            proj,
        })
    }

    /// `[B, X, Y, Z]` → `[B, (X/px)(Y/py)(Z/pz), d]`, tokens in x-major patch order.
    pub fn forward(&self, lidar: &Tensor) -> Result<Tensor> {
        let b = lidar.dim(0)?;
        let [gx, gy, gz] = self.grid;
        let [px, py, pz] = self.patch;
        let (nx, ny, nz) = (gx / px, gy / py, gz / pz);
        let patches = lidar
            .reshape(vec![b, nx, px, ny, py, nz, pz])?
            .permute(vec![0, 1, 3, 5, 2, 4, 6])?
            .reshape((b, nx * ny * nz, px * py * pz))?;
        self.proj.forward(&patches)
    }
}

/// RGB-D: ViT patch embedding of p × p × C patches.
#[derive(Debug, Clone)]
pub struct CameraTokenizer {
    res: [usize; 2],
    patch: usize,
    channels: usize,
    proj: Dense,
}

impl CameraTokenizer {
    /// Registers `{name}.proj`.
    pub fn new(store: &mut ParamStore, name: &str, cfg: &PerceptionConfig) -> Result<Self> {
        let proj = Dense::new(
            store,
            &format!("{name}.proj"),
            cfg.camera_patch_len(),
            cfg.d_model,
        )?;
        Ok(CameraTokenizer {
            res: cfg.camera_res,
            patch: cfg.camera_patch,
            channels: cfg.camera_channels,
            proj,
        })
    }

    /// `[B, H, W, C]` → `[B, (H/p)(W/p), d]`, tokens in row-major patch order.
    pub fn forward(&self, camera: &Tensor) -> Result<Tensor> {
        let b = camera.dim(0)?;
        let [w, h] = self.res;
        let p = self.patch;
        let (nh, nw) = (h / p, w / p);
        let patches = camera
            .reshape(vec![b, nh, p, nw, p, self.channels])?
            .permute(vec![0, 1, 3, 2, 4, 5])?
            .reshape((b, nh * nw, p * p * self.channels))?;
        self.proj.forward(&patches)
    }
}

/// IMU (+ navigation) or radiation: a vector → one token through two fully connected layers.
#[derive(Debug, Clone)]
pub struct VectorTokenizer {
    fc1: Dense,
    fc2: Dense,
}

impl VectorTokenizer {
    /// Registers `{name}.fc1` and `{name}.fc2`.
    pub fn new(store: &mut ParamStore, name: &str, in_dim: usize, d_model: usize) -> Result<Self> {
        Ok(VectorTokenizer {
            fc1: Dense::new(store, &format!("{name}.fc1"), in_dim, d_model)?,
            fc2: Dense::new(store, &format!("{name}.fc2"), d_model, d_model)?,
        })
    }

    /// `[B, in]` → `[B, 1, d]`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let h = gelu(&self.fc1.forward(x)?)?;
        Ok(self.fc2.forward(&h)?.unsqueeze(1)?)
    }
}
