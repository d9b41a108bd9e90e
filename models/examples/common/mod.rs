//! What the benchmark examples share: seeded inputs and a median timer.

use std::time::Instant;

use aeronav_models::rng::SplitMix64;
use candle_core::{Device, Tensor};

pub type Res<T> = Result<T, Box<dyn std::error::Error>>;

/// A tensor of `shape` with N(0, scale²) entries from `seed`.
pub fn randn(seed: u64, shape: &[usize], scale: f32) -> Res<Tensor> {
    let mut rng = SplitMix64::new(seed);
    let n: usize = shape.iter().product();
    let v: Vec<f32> = (0..n).map(|_| rng.next_normal() * scale).collect();
    Ok(Tensor::from_vec(v, shape, &Device::Cpu)?)
}

/// Median wall time of `f` in ms over `reps` runs after one warm-up (the machine is shared:
/// medians, not means).
pub fn median_ms(reps: usize, mut f: impl FnMut() -> Res<()>) -> Res<f64> {
    f()?;
    let mut t = Vec::with_capacity(reps);
    for _ in 0..reps {
        let s = Instant::now();
        f()?;
        t.push(s.elapsed().as_secs_f64() * 1e3);
    }
    t.sort_by(f64::total_cmp);
    Ok(t[t.len() / 2])
}
