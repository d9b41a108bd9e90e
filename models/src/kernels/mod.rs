//! Fused CPU kernels with their own backward pass (SPEC §6–7).
//!
//! Plain candle spends most of a small network's time in the elementwise, reduction and copy
//! kernels around GEMM and in the sheer number of recorded ops (a layer norm is eight ops forward
//! and more backward). Each op here is one candle custom op over a contiguous f32 CPU buffer,
//! with a `bwd` that computes its input gradients in one pass, so the autograd graph holds one
//! node per layer instead of a dozen.
//!
//! Every op is deterministic: rows are independent and every reduction runs in a fixed order, so
//! the same inputs give the same bits whatever the thread count.
//!
//! [`unfused`] runs a closure with the plain candle compositions instead (thread-local), which the
//! parity tests and the benchmark compare against.

mod attention;
mod conv;
pub(crate) mod gelu;
mod grouped;
pub(crate) mod layer_norm;
mod linear;
pub mod simd;
pub(crate) mod softmax;
pub mod vmath;

use std::cell::Cell;
use std::sync::OnceLock;

use candle_core::{bail, CpuStorage, Layout, Shape, Storage, Tensor};

pub use attention::{attention, attention_weights, Attention, AttentionWeights, GEMM_MIN_TOKENS};
pub use conv::Im2col;
pub use gelu::{gelu_erf, GeluErf};
pub use grouped::{grouped_linear, GroupedLinearOp};
pub use layer_norm::{layer_norm, LayerNormOp};
pub use linear::{
    linear, linear_inference, linear_transposed, transposed_keeps_bits, LinearOp,
    LinearTransposedOp,
};
pub use softmax::{softmax_last, SoftmaxLast};

thread_local! {
    static UNFUSED: Cell<bool> = const { Cell::new(false) };
}

/// Threads the kernels' GEMMs may use: candle's count, read once per process.
///
/// `candle_core::utils::get_num_threads()` counts the physical cores by parsing `/proc/cpuinfo`
/// on every call unless `RAYON_NUM_THREADS` is set (candle 0.11), and the kernels asked it on
/// every matmul: the kernel's `show_cpuinfo` was 16 % of a SIL run's profile. See also
/// [`crate::threads::pin_thread_count`], which does the same for candle's own matmuls.
pub fn gemm_threads() -> usize {
    static THREADS: OnceLock<usize> = OnceLock::new();
    *THREADS.get_or_init(candle_core::utils::get_num_threads)
}

/// Whether the networks' layers use the fused kernels on this thread (the default).
pub fn fused_enabled() -> bool {
    !UNFUSED.with(Cell::get)
}

/// Runs `f` with the networks' layers on the plain candle compositions (this thread only); the
/// previous setting is restored afterwards, also when `f` unwinds.
pub fn unfused<T>(f: impl FnOnce() -> T) -> T {
    with_flag_set(&UNFUSED, f)
}

/// Runs `f` with a thread-local flag set, restoring its previous value afterwards, also when
/// `f` unwinds.
fn with_flag_set<T>(flag: &'static std::thread::LocalKey<Cell<bool>>, f: impl FnOnce() -> T) -> T {
    struct Restore(&'static std::thread::LocalKey<Cell<bool>>, bool);
    impl Drop for Restore {
        fn drop(&mut self) {
            self.0.with(|c| c.set(self.1));
        }
    }
    let _restore = Restore(flag, flag.with(|c| c.replace(true)));
    f()
}

/// The contiguous f32 elements a custom op's argument covers.
fn f32_slice<'a>(name: &str, s: &'a CpuStorage, l: &Layout) -> candle_core::Result<&'a [f32]> {
    let data = s.as_slice::<f32>()?;
    match l.contiguous_offsets() {
        Some((start, end)) => Ok(&data[start..end]),
        None => bail!("{name}: input must be contiguous"),
    }
}

/// Runs `f` over the contiguous f32 elements of a CPU tensor without copying them.
pub fn with_f32<T>(
    name: &str,
    t: &Tensor,
    f: impl FnOnce(&[f32]) -> candle_core::Result<T>,
) -> candle_core::Result<T> {
    let t = t.contiguous()?;
    let (storage, layout) = t.storage_and_layout();
    match &*storage {
        Storage::Cpu(cpu) => f(f32_slice(name, cpu, layout)?),
        _ => bail!("{name}: CPU tensors only"),
    }
}

/// A tensor of `shape` on the CPU from `data` (the gradients the `bwd`s return).
fn cpu_tensor(data: Vec<f32>, shape: &Shape) -> candle_core::Result<Tensor> {
    Tensor::from_vec(data, shape, &candle_core::Device::Cpu)
}

/// The width of the last dimension and the number of rows, rejecting an empty last dimension.
fn rows_of(name: &str, shape: &Shape) -> candle_core::Result<(usize, usize)> {
    let d = match shape.dims().last() {
        Some(&d) if d > 0 => d,
        _ => bail!("{name}: needs a non-empty last dimension, got {shape:?}"),
    };
    Ok((shape.elem_count() / d, d))
}
