//! Shared test fixtures: seeded random inputs at any preset's shapes.
#![allow(dead_code)]

use aeronav_models::features::{IMU_FEATURES, RADIATION_FEATURES};
use aeronav_models::rng::SplitMix64;
use aeronav_models::tokenizers::PerceptionInput;
use candle_core::{Device, Tensor};

pub fn uniform(rng: &mut SplitMix64, n: usize) -> Vec<f32> {
    (0..n).map(|_| rng.next_f32()).collect()
}

pub fn normal(rng: &mut SplitMix64, shape: &[usize]) -> Tensor {
    let n: usize = shape.iter().product();
    let v: Vec<f32> = (0..n).map(|_| rng.next_normal()).collect();
    Tensor::from_vec(v, shape, &Device::Cpu).unwrap()
}

/// A random batch for a LiDAR grid `[x, y, z]` and a camera `[w, h]` with 4 channels.
pub fn input(grid: [usize; 3], cam: [usize; 2], batch: usize, seed: u64) -> PerceptionInput {
    let mut rng = SplitMix64::new(seed);
    let mk = |rng: &mut SplitMix64, shape: &[usize]| {
        let n: usize = shape.iter().product();
        Tensor::from_vec(uniform(rng, n), shape, &Device::Cpu).unwrap()
    };
    PerceptionInput {
        lidar: mk(&mut rng, &[batch, grid[0], grid[1], grid[2]]),
        camera: mk(&mut rng, &[batch, cam[1], cam[0], 4]),
        imu: mk(&mut rng, &[batch, IMU_FEATURES]),
        radiation: mk(&mut rng, &[batch, RADIATION_FEATURES]),
    }
}

pub fn vec_f32(t: &Tensor) -> Vec<f32> {
    t.flatten_all().unwrap().to_vec1::<f32>().unwrap()
}

pub fn max_abs_diff(a: &Tensor, b: &Tensor) -> f32 {
    vec_f32(a)
        .iter()
        .zip(vec_f32(b))
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

/// Relative error max |a − b| / max |b| (denominator floored at 1e-6).
pub fn rel_err(a: &[f32], b: &[f32]) -> f32 {
    let num = a
        .iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max);
    num / b.iter().map(|y| y.abs()).fold(1e-6, f32::max)
}
