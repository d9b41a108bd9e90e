//! The paper preset's ops at batch 1 (what one flight decision runs), fused vs plain candle,
//! forward only, and the attention op's two paths (GEMM vs loops) at both presets' shapes: the
//! figures behind `kernels::GEMM_MIN_TOKENS` and the op-by-op account of the paper forward in
//! docs/kernels.md (the table there is `kernels_bench`'s).
//!
//! cargo run --release -p aeronav-models --example paper_ops_bench [-- --encode | --small]
//!
//! `--encode`: only the fused paper `encode_z`, 200 times (for `perf record`).

use aeronav_models::config::PerceptionConfig;
use aeronav_models::kernels;
use aeronav_models::params::{ParamMode, ParamStore};
use aeronav_models::vit::PerceptionModule;
use candle_core::D;

mod common;
use common::{median_ms as med, randn, Res};

/// The paper-preset encoder (inference parameters) and one batch-1 token sequence.
fn paper_vit() -> Res<(PerceptionModule, candle_core::Tensor)> {
    let pcfg = PerceptionConfig::paper();
    let mut store = ParamStore::with_mode(11, ParamMode::Inference);
    let vit = PerceptionModule::new(&mut store, &pcfg)?;
    let one = randn(14, &[1, pcfg.num_tokens(), pcfg.d_model], 0.1)?;
    Ok((vit, one))
}

fn main() -> Res<()> {
    // Before any thread exists: candle otherwise re-reads /proc/cpuinfo per matmul.
    aeronav_models::threads::pin_thread_count();
    let reps = 41;
    let (vit, one) = paper_vit()?;
    if std::env::args().any(|a| a == "--encode") {
        let f = med(200, || {
            vit.encode_z(&one)?;
            Ok(())
        })?;
        println!("fused encode_z {f:.2} ms");
        return Ok(());
    }
    // `--small`: the same ops at the small preset's shapes (50 tokens, d_model 64, 4 heads,
    // MLP 128), where per-call overhead rather than GEMM decides.
    if std::env::args().any(|a| a == "--small") {
        ops(50, 64, 4, 128, reps)?;
    } else {
        ops(186, 256, 8, 1024, reps)?;
    }
    for (b, t, h, dk) in [
        (1usize, 186usize, 8usize, 32usize),
        (1, 121, 8, 32),
        (1, 65, 8, 32),
        (1, 50, 4, 16),
        (256, 50, 4, 16),
    ] {
        let x = randn(9, &[b, t, 3 * h * dk], 0.1)?;
        let mut r = Vec::new();
        for gm in [0usize, usize::MAX] {
            let op = kernels::Attention {
                n_heads: h,
                gemm_min_tokens: gm,
            };
            r.push(med(if b > 1 { 7 } else { reps }, || {
                x.apply_op1(op)?;
                Ok(())
            })?);
        }
        println!(
            "attention fwd b{b} t{t} h{h} dk{dk}: gemm {:.3} loops {:.3} ms",
            r[0], r[1]
        );
    }
    // Forward + backward at the training shape (BC minibatch 64, PPO minibatch 128 and 256).
    for b in [64usize, 256] {
        let x = candle_core::Var::from_tensor(&randn(9, &[b, 50, 192], 0.1)?)?;
        let r = randn(10, &[b, 50, 64], 0.1)?;
        let mut t = Vec::new();
        for gm in [0usize, usize::MAX] {
            let op = kernels::Attention {
                n_heads: 4,
                gemm_min_tokens: gm,
            };
            t.push(med(7, || {
                let y = x.as_tensor().apply_op1(op)?;
                (y * &r)?.sum_all()?.backward()?;
                Ok(())
            })?);
        }
        println!(
            "attention fwd+bwd b{b} t50 h4 dk16: gemm {:.3} loops {:.3} ms",
            t[0], t[1]
        );
    }

    for round in 0..3 {
        let f = med(11, || {
            vit.encode_z(&one)?;
            Ok(())
        })?;
        let p = kernels::unfused(|| {
            med(11, || {
                vit.encode_z(&one)?;
                Ok(())
            })
        })?;
        println!("paper encode_z round {round}: fused {f:.2} plain {p:.2} ms");
    }
    Ok(())
}

/// Each op of one encoder layer at batch 1, fused vs plain candle.
fn ops(t: usize, d: usize, heads: usize, dff: usize, reps: usize) -> Res<()> {
    let dk = d / heads;
    for (din, dout) in [(d, 3 * d), (d, d), (d, dff), (dff, d)] {
        let x = randn(1, &[1, t, din], 0.1)?;
        let w = randn(2, &[dout, din], 0.1)?;
        let b = randn(3, &[dout], 0.1)?;
        let f = med(reps, || {
            kernels::linear(&x, &w, &b)?;
            Ok(())
        })?;
        let p = med(reps, || {
            x.broadcast_matmul(&w.t()?)?.broadcast_add(&b)?;
            Ok(())
        })?;
        println!("linear {din}->{dout}: fused {f:.3} plain {p:.3} ms");
    }
    let x = randn(4, &[1, t, d], 0.1)?;
    let g = randn(5, &[d], 0.1)?;
    let be = randn(6, &[d], 0.1)?;
    let f = med(reps, || {
        kernels::layer_norm(&x, &g, &be, 1e-5)?;
        Ok(())
    })?;
    let p = med(reps, || {
        candle_nn::ops::layer_norm(&x, &g, &be, 1e-5)?;
        Ok(())
    })?;
    println!("layer_norm: fused {f:.3} plain {p:.3} ms");
    let h = randn(7, &[1, t, dff], 0.1)?;
    let f = med(reps, || {
        kernels::gelu_erf(&h)?;
        Ok(())
    })?;
    let p = med(reps, || {
        h.gelu_erf()?;
        Ok(())
    })?;
    println!("gelu: fused {f:.3} plain {p:.3} ms");
    let qkv = randn(8, &[1, t, 3 * d], 0.1)?;
    let f = med(reps, || {
        kernels::attention(&qkv, heads)?;
        Ok(())
    })?;
    let p = med(reps, || {
        let q = qkv
            .reshape((1, t, 3, heads, dk))?
            .permute((2, 0, 3, 1, 4))?;
        let (q0, k0, v0) = (
            q.get(0)?.contiguous()?,
            q.get(1)?.contiguous()?,
            q.get(2)?.contiguous()?,
        );
        let s = (q0.matmul(&k0.t()?)? * (1.0 / (dk as f64).sqrt()))?;
        let a = candle_nn::ops::softmax(&s, D::Minus1)?;
        a.matmul(&v0)?.transpose(1, 2)?.contiguous()?;
        Ok(())
    })?;
    println!("attention: fused {f:.3} plain {p:.3} ms");
    Ok(())
}
