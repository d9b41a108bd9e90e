//! Data-parallel gradients on the CPU: a batch's loss in shards, evaluated side by side on
//! rayon's threads, their gradients summed in shard order.
//!
//! Why: a training step of these networks runs at ~1.2× of one thread on two
//! (`aeronav train bench`: the PPO update 2.05–2.25 s on one thread, 1.65–1.85 s on both).
//! Only the large GEMMs and a few of our ops are threaded; the row ops, candle's own ops and
//! its backprop bookkeeping are serial. Splitting the batch gives each thread a whole forward
//! and backward of its own (docs/training.md, "Throughput").
//!
//! The caller makes each shard's loss its share of the batch's (a mean over the batch becomes
//! the shard's sum over the batch size; a term that is not a sum over samples is added by one
//! shard only), so the summed gradient is the batch's. The rounding depends on the split, so
//! the shard count is a setting of the run, never the thread count, and the sum runs in shard
//! order: the same bits on any machine.

use std::ops::Range;

use candle_core::backprop::GradStore;
use candle_core::{Tensor, Var};
use rayon::prelude::*;

/// `n` items in at most `shards` contiguous ranges of `⌈n / shards⌉` (the last may be
/// shorter; none is empty). `shards` 0 counts as 1.
pub fn shard_ranges(n: usize, shards: usize) -> Vec<Range<usize>> {
    let per = n.div_ceil(shards.max(1)).max(1);
    (0..n).step_by(per).map(|a| a..(a + per).min(n)).collect()
}

/// Evaluates `shard` on every range of [`shard_ranges`]`(n, shards)` on rayon's threads; each
/// returns its loss and figures of its own. Returns the sum of the losses' gradients over
/// `vars`, in shard order, and the figures in shard order. A variable no shard reaches has no
/// gradient, as with one backward pass.
pub fn sharded_gradients<X, E, F>(
    n: usize,
    shards: usize,
    vars: &[&Var],
    shard: F,
) -> Result<(GradStore, Vec<X>), E>
where
    X: Send,
    E: From<candle_core::Error> + Send,
    F: Fn(Range<usize>) -> Result<(Tensor, X), E> + Sync,
{
    let parts = shard_ranges(n, shards)
        .into_par_iter()
        .map(|r| {
            let (loss, x) = shard(r)?;
            Ok((loss.backward()?, x))
        })
        .collect::<Vec<Result<(GradStore, X), E>>>();
    let mut figures = Vec::with_capacity(parts.len());
    let mut total: Option<GradStore> = None;
    for part in parts {
        let (grads, x) = part?;
        figures.push(x);
        let Some(sum) = total.as_mut() else {
            total = Some(grads);
            continue;
        };
        for var in vars {
            let Some(g) = grads.get(var.as_tensor()) else {
                continue;
            };
            let g = match sum.get(var.as_tensor()) {
                Some(g0) => (g0 + g)?,
                None => g.clone(),
            };
            sum.insert(var.as_tensor(), g);
        }
    }
    match total {
        Some(t) => Ok((t, figures)),
        // n = 0: no shard, so the backward of an empty loss (no gradient at all).
        None => Ok((
            Tensor::new(0f32, &candle_core::Device::Cpu)?.backward()?,
            figures,
        )),
    }
}
