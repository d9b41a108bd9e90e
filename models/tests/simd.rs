//! KER-014: the kernels' AVX2 versions (`kernels::simd`) and their row-interleaved reductions
//! change no bit: every dispatched op gives the baseline version's bits, and the row softmax
//! and layer norm that advance four rows at once give the one-row forms' bits.

use aeronav_models::config::PerceptionConfig;
use aeronav_models::kernels::{self, simd, vmath};
use aeronav_models::params::{ParamMode, ParamStore};
use aeronav_models::rng::SplitMix64;
use aeronav_models::vit::PerceptionModule;
use candle_core::{Device, Tensor, Var};

fn randn(seed: u64, shape: &[usize], scale: f32) -> Tensor {
    let mut rng = SplitMix64::new(seed);
    let n: usize = shape.iter().product();
    let v: Vec<f32> = (0..n).map(|_| rng.next_normal() * scale).collect();
    Tensor::from_vec(v, shape, &Device::Cpu).expect("shape matches the data")
}

fn bits(t: &Tensor) -> Vec<u32> {
    t.flatten_all()
        .and_then(|t| t.to_vec1::<f32>())
        .expect("f32 CPU tensor")
        .iter()
        .map(|v| v.to_bits())
        .collect()
}

/// Every op's forward output and input gradients, as bits.
fn run_all() -> Vec<Vec<u32>> {
    let mut out = Vec::new();
    let mut fwd_bwd = |x: &Tensor, op: &dyn Fn(&Tensor) -> Tensor| {
        let v = Var::from_tensor(x).expect("a variable");
        let y = op(v.as_tensor());
        let r = randn(99, y.dims(), 1.0);
        let grads = (&y * &r)
            .and_then(|l| l.sum_all())
            .and_then(|l| l.backward())
            .expect("backward");
        out.push(bits(&y));
        out.push(bits(grads.get(v.as_tensor()).expect("x has a gradient")));
    };
    // GELU below and above its threading threshold, saving erf (a tracked input) and not.
    for n in [1000usize, 190_464] {
        let x = randn(1, &[n], 2.0);
        fwd_bwd(&x, &|x| kernels::gelu_erf(x).expect("gelu"));
        fwd_bwd(&x, &|x| x.apply_op1(kernels::GeluErf).expect("gelu op"));
    }
    // Row softmax and layer norm, a row count that is not a multiple of four.
    let x = randn(2, &[7, 186], 3.0);
    fwd_bwd(&x, &|x| kernels::softmax_last(x).expect("softmax"));
    let (g, b) = (randn(3, &[256], 1.0), randn(4, &[256], 1.0));
    let x = randn(5, &[1, 187, 256], 1.0);
    fwd_bwd(&x, &|x| {
        kernels::layer_norm(x, &g, &b, 1e-5).expect("layer norm")
    });
    // Attention on both paths: 50 tokens (loops), 186 (GEMM).
    for (bs, t, h, dk) in [(3usize, 50usize, 4usize, 16usize), (1, 186, 8, 32)] {
        let qkv = randn(6, &[bs, t, 3 * h * dk], 0.5);
        fwd_bwd(&qkv, &|x| kernels::attention(x, h).expect("attention"));
    }
    // Both presets' encoders at batch 1, inference parameters (what a flight decision runs).
    for cfg in [PerceptionConfig::small(), PerceptionConfig::paper()] {
        let mut store = ParamStore::with_mode(11, ParamMode::Inference);
        let vit = PerceptionModule::new(&mut store, &cfg).expect("encoder");
        let toks = randn(7, &[1, cfg.num_tokens(), cfg.d_model], 0.5);
        out.push(bits(&vit.encode_z(&toks).expect("encode")));
    }
    out
}

#[test]
fn ker_014_avx2_and_baseline_versions_give_the_same_bits() {
    // One worker thread, and the baseline forced on it: the flag is per thread, and rayon's
    // jobs of a one-thread pool all run on the thread that `install` runs on.
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("a rayon pool");
    let wide = pool.install(|| {
        let has_avx2 = simd::avx2_in_use();
        assert!(!simd::without_avx2(simd::avx2_in_use));
        (has_avx2, run_all())
    });
    let base = pool.install(|| simd::without_avx2(run_all));
    #[cfg(target_arch = "x86_64")]
    assert_eq!(wide.0, std::is_x86_feature_detected!("avx2"));
    if !wide.0 {
        println!("this CPU has no AVX2: both runs took the baseline version");
    }
    assert_eq!(wide.1.len(), base.len());
    for (i, (w, b)) in wide.1.iter().zip(&base).enumerate() {
        assert!(w == b, "output {i}: AVX2 and baseline bits differ");
    }
}

/// The layer-norm forward one row at a time, as it was before the four-row version.
fn layer_norm_one_row(x: &[f32], d: usize, gamma: &[f32], beta: &[f32], eps: f32) -> Vec<f32> {
    let mut y = vec![0f32; x.len()];
    for (xr, yr) in x.chunks_exact(d).zip(y.chunks_exact_mut(d)) {
        let n = d as f32;
        let mean = xr.iter().sum::<f32>() / n;
        let var = xr.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / n;
        let rstd = 1.0 / (var + eps).sqrt();
        for (((yi, &xi), &g), &b) in yr.iter_mut().zip(xr).zip(gamma).zip(beta) {
            *yi = (xi - mean) * rstd * g + b;
        }
    }
    y
}

#[test]
fn ker_014_four_row_softmax_and_layer_norm_equal_the_one_row_forms() {
    let mut rng = SplitMix64::new(21);
    for rows in 1..=9usize {
        for d in [1usize, 3, 50, 64, 186, 256] {
            let mut v: Vec<f32> = (0..rows * d).map(|_| rng.next_normal() * 4.0).collect();
            // Edge values in some rows: signed zeros, a masked (-inf) entry, a whole -0 row.
            if d >= 3 {
                v[0] = -0.0;
                v[d - 1] = f32::NEG_INFINITY;
            }
            if rows >= 6 {
                v[5 * d..6 * d].iter_mut().for_each(|x| *x = -0.0);
            }
            let x = Tensor::from_vec(v.clone(), (rows, d), &Device::Cpu).expect("shape");

            let mut want = v.clone();
            want.chunks_exact_mut(d).for_each(vmath::softmax_row);
            let got = kernels::softmax_last(&x).expect("softmax");
            let want_bits: Vec<u32> = want.iter().map(|f| f.to_bits()).collect();
            assert_eq!(bits(&got), want_bits, "softmax {rows}x{d}");

            let gamma: Vec<f32> = (0..d).map(|_| rng.next_normal()).collect();
            let beta: Vec<f32> = (0..d).map(|_| rng.next_normal()).collect();
            let want = layer_norm_one_row(&v, d, &gamma, &beta, 1e-5);
            let (g, b) = (
                Tensor::from_vec(gamma, d, &Device::Cpu).expect("γ"),
                Tensor::from_vec(beta, d, &Device::Cpu).expect("β"),
            );
            let got = kernels::layer_norm(&x, &g, &b, 1e-5).expect("layer norm");
            let want_bits: Vec<u32> = want.iter().map(|f| f.to_bits()).collect();
            assert_eq!(bits(&got), want_bits, "layer norm {rows}x{d}");
        }
    }
}
