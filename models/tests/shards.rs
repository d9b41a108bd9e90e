//! MOD-015: data-parallel gradients (`models::shards`): the shards partition the batch, and the
//! summed shard gradients are the one-pass gradient.

use aeronav_models::kernels;
use aeronav_models::shards::{shard_ranges, sharded_gradients};
use candle_core::{DType, Device, Tensor, Var};
use proptest::prelude::*;

fn randn(seed: u64, shape: &[usize]) -> Tensor {
    // A deterministic stand-in for random data: a fixed quasi-random sequence.
    let n: usize = shape.iter().product();
    let v: Vec<f32> = (0..n)
        .map(|i| {
            ((i as f64 * 0.754_877_666 + seed as f64 * 0.569_840_29).fract() * 2.0 - 1.0) as f32
        })
        .collect();
    Tensor::from_vec(v, shape, &Device::Cpu).unwrap()
}

/// `v`'s gradient in `grads`, flattened.
fn grad_of(grads: &candle_core::backprop::GradStore, v: &Var) -> Vec<f32> {
    grads
        .get(v.as_tensor())
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap()
}

proptest! {
    /// MOD-015: the ranges cover 0..n in order without gaps or overlaps, none is empty, there
    /// are at most max(shards, 1), and all but the last have ⌈n / shards⌉ items.
    #[test]
    fn mod_015_shard_ranges_partition_the_batch(n in 0usize..300, shards in 0usize..12) {
        let r = shard_ranges(n, shards);
        prop_assert!(r.len() <= shards.max(1));
        let mut next = 0;
        for (i, x) in r.iter().enumerate() {
            prop_assert_eq!(x.start, next);
            prop_assert!(x.end > x.start);
            if i + 1 < r.len() {
                prop_assert_eq!(x.len(), n.div_ceil(shards.max(1)));
            }
            next = x.end;
        }
        prop_assert_eq!(next, n);
    }
}

/// MOD-015: a two-layer network's mean-square loss over 37 samples, in 1, 2, 3 and 37 shards
/// (each shard's loss its share of the batch mean), has the one-pass gradient: bit for bit in
/// one shard, within 1e-5 of each parameter's largest component otherwise; a parameter no
/// shard uses has no gradient either way.
#[test]
fn mod_015_sharded_gradient_is_the_one_pass_gradient() {
    let dev = Device::Cpu;
    let w1 = Var::from_tensor(&(randn(1, &[16, 8]) * 0.3).unwrap()).unwrap();
    let b1 = Var::from_tensor(&randn(2, &[16])).unwrap();
    let w2 = Var::from_tensor(&(randn(3, &[4, 16]) * 0.3).unwrap()).unwrap();
    let b2 = Var::from_tensor(&randn(4, &[4])).unwrap();
    let unused = Var::zeros(3, DType::F32, &dev).unwrap();
    let vars = [&w1, &b1, &w2, &b2, &unused];
    let (n, x, y) = (37, randn(5, &[37, 8]), randn(6, &[37, 4]));
    let loss_over = |r: std::ops::Range<usize>| -> candle_core::Result<Tensor> {
        let xs = x.narrow(0, r.start, r.len())?;
        let ys = y.narrow(0, r.start, r.len())?;
        let h = kernels::gelu_erf(&kernels::linear(&xs, w1.as_tensor(), b1.as_tensor())?)?;
        let out = kernels::linear(&h, w2.as_tensor(), b2.as_tensor())?;
        // The shard's share of the batch mean: its sum over the batch size.
        (out - ys)?.sqr()?.sum_all()? / (n * 4) as f64
    };
    let one = loss_over(0..n).unwrap().backward().unwrap();
    for shards in [1, 2, 3, 37] {
        let (g, losses) = sharded_gradients(n, shards, &vars, |r| {
            let l = loss_over(r)?;
            let v = l.to_scalar::<f32>()?;
            Ok::<_, candle_core::Error>((l, v))
        })
        .unwrap();
        assert_eq!(losses.len(), shards.min(n));
        let total: f32 = losses.iter().sum();
        let whole = loss_over(0..n).unwrap().to_scalar::<f32>().unwrap();
        assert!(
            (total - whole).abs() <= 1e-6 * whole.abs().max(1.0),
            "{shards}: loss"
        );
        assert!(g.get(unused.as_tensor()).is_none());
        for v in &vars[..4] {
            let (a, b) = (grad_of(&one, v), grad_of(&g, v));
            if shards == 1 {
                assert!(a.iter().zip(&b).all(|(p, q)| p.to_bits() == q.to_bits()));
                continue;
            }
            let scale = a.iter().fold(0f32, |m, p| m.max(p.abs()));
            let err = a
                .iter()
                .zip(&b)
                .fold(0f32, |m, (p, q)| m.max((p - q).abs()));
            assert!(
                err <= 1e-5 * scale,
                "{shards} shards: off by {err} of {scale}"
            );
        }
    }
}
