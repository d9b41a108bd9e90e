//! KER-001..004, KER-009, KER-012, KER-017: every fused kernel's forward matches the plain candle composition within 1e-5,
//! and its backward matches both central finite differences of the exact (f64) function and
//! candle's autograd through the unfused composition, to a relative error ≤ 1e-4
//! (max-norm: max |a − b| / max |b|), over random shapes and values.

use aeronav_models::kernels;
use aeronav_models::rng::SplitMix64;
use candle_core::{Device, Tensor, Var, D};
use proptest::prelude::*;

const REL_TOL: f64 = 1e-4;
const FWD_TOL: f32 = 1e-5;
/// Central-difference step on the f64 reference: truncation ~h², rounding ~1e-16/h, both far
/// below the tolerance.
const FD_H: f64 = 1e-5;

fn values(seed: u64, n: usize, scale: f32) -> Vec<f32> {
    let mut rng = SplitMix64::new(seed);
    (0..n).map(|_| rng.next_normal() * scale).collect()
}

fn tensor(v: &[f32], shape: &[usize]) -> Tensor {
    Tensor::from_slice(v, shape, &Device::Cpu).unwrap()
}

fn flat(t: &Tensor) -> Vec<f32> {
    t.flatten_all().unwrap().to_vec1::<f32>().unwrap()
}

/// max |a − b| / max |b| (max |b| floored at 1e-6 so an all-zero reference still compares).
fn rel_err(a: &[f32], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    let num = a
        .iter()
        .zip(b)
        .map(|(&x, &y)| (x as f64 - y).abs())
        .fold(0.0, f64::max);
    let den = b.iter().map(|y| y.abs()).fold(1e-6, f64::max);
    num / den
}

fn to64(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| x as f64).collect()
}

fn max_abs(a: &[f32], b: &[f32]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

/// ∂/∂inputs[i] of Σ f(inputs) ⊙ r by central differences on the f64 function `f`.
fn finite_diff(
    f: &dyn Fn(&[Vec<f64>]) -> Vec<f64>,
    inputs: &[Vec<f64>],
    r: &[f64],
    i: usize,
) -> Vec<f64> {
    let loss = |inp: &[Vec<f64>]| -> f64 { f(inp).iter().zip(r).map(|(y, w)| y * w).sum() };
    (0..inputs[i].len())
        .map(|j| {
            let mut p = inputs.to_vec();
            p[i][j] += FD_H;
            let mut m = inputs.to_vec();
            m[i][j] -= FD_H;
            (loss(&p) - loss(&m)) / (2.0 * FD_H)
        })
        .collect()
}

/// Gradients of Σ y ⊙ r w.r.t. `vars`, y = `f(vars)`.
fn grads(vars: &[Var], r: &Tensor, f: impl Fn(&[Tensor]) -> Tensor) -> (Vec<f32>, Vec<Vec<f32>>) {
    let ts: Vec<Tensor> = vars.iter().map(|v| v.as_tensor().clone()).collect();
    let y = f(&ts);
    let loss = (&y * r).unwrap().sum_all().unwrap();
    let g = loss.backward().unwrap();
    let gs = ts.iter().map(|t| flat(g.get(t).unwrap())).collect();
    (flat(&y), gs)
}

fn var(v: &[f32], shape: &[usize]) -> Var {
    Var::from_tensor(&tensor(v, shape)).unwrap()
}

/// Checks one op: forward vs unfused, every input gradient vs unfused autograd and vs finite
/// differences of `reference` (f64, over flat inputs).
fn check_op(
    inputs: &[(Vec<f32>, Vec<usize>)],
    out_len: usize,
    seed: u64,
    fused: impl Fn(&[Tensor]) -> Tensor,
    plain: impl Fn(&[Tensor]) -> Tensor,
    reference: &dyn Fn(&[Vec<f64>]) -> Vec<f64>,
) -> Result<(), TestCaseError> {
    let r = values(seed ^ 0x5eed, out_len, 1.0);
    let vars: Vec<Var> = inputs.iter().map(|(v, s)| var(v, s)).collect();
    let out_shape = fused(
        &vars
            .iter()
            .map(|v| v.as_tensor().clone())
            .collect::<Vec<_>>(),
    )
    .dims()
    .to_vec();
    let rt = tensor(&r, &out_shape);
    let (y_f, g_f) = grads(&vars, &rt, &fused);
    let (y_p, g_p) = grads(&vars, &rt, &plain);
    prop_assert!(
        max_abs(&y_f, &y_p) <= FWD_TOL,
        "forward off by {}",
        max_abs(&y_f, &y_p)
    );
    let inp64: Vec<Vec<f64>> = inputs.iter().map(|(v, _)| to64(v)).collect();
    let r64 = to64(&r);
    for i in 0..inputs.len() {
        let e_plain = rel_err(&g_f[i], &to64(&g_p[i]));
        prop_assert!(e_plain <= REL_TOL, "input {i}: vs unfused {e_plain}");
        let fd = finite_diff(reference, &inp64, &r64, i);
        let e_fd = rel_err(&g_f[i], &fd);
        prop_assert!(e_fd <= REL_TOL, "input {i}: vs finite differences {e_fd}");
    }
    Ok(())
}

fn ln_ref(inp: &[Vec<f64>], d: usize, eps: f64) -> Vec<f64> {
    let (x, g, b) = (&inp[0], &inp[1], &inp[2]);
    let mut y = Vec::with_capacity(x.len());
    for row in x.chunks(d) {
        let m = row.iter().sum::<f64>() / d as f64;
        let v = row.iter().map(|a| (a - m) * (a - m)).sum::<f64>() / d as f64;
        let rs = 1.0 / (v + eps).sqrt();
        y.extend(
            row.iter()
                .enumerate()
                .map(|(j, a)| (a - m) * rs * g[j] + b[j]),
        );
    }
    y
}

fn ln_plain(x: &Tensor, g: &Tensor, b: &Tensor, eps: f64) -> Tensor {
    let mean = x.mean_keepdim(D::Minus1).unwrap();
    let xc = x.broadcast_sub(&mean).unwrap();
    let var = xc.sqr().unwrap().mean_keepdim(D::Minus1).unwrap();
    let xn = xc
        .broadcast_div(&(var + eps).unwrap().sqrt().unwrap())
        .unwrap();
    xn.broadcast_mul(g).unwrap().broadcast_add(b).unwrap()
}

fn erf64(x: f64) -> f64 {
    // Abramowitz–Stegun 7.1.26 is too coarse for a 1e-4 check; integrate instead: erf is smooth,
    // so composite Simpson with 2,000 intervals is accurate to ~1e-13 on |x| ≤ 10.
    let n = 2000;
    let h = x / n as f64;
    let f = |t: f64| (-t * t).exp();
    let mut s = f(0.0) + f(x);
    for i in 1..n {
        s += f(i as f64 * h) * if i % 2 == 1 { 4.0 } else { 2.0 };
    }
    s * h / 3.0 * 2.0 / std::f64::consts::PI.sqrt()
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 24,
        // Fixed: the same cases on every run (determinism); 400 random-seeded cases also passed.
        rng_seed: proptest::test_runner::RngSeed::Fixed(0x6b65_7200),
        ..ProptestConfig::default()
    })]

    // d from 8: the networks' narrowest layer norm is 64 wide, and at d = 2 with ε = 1e-3 the
    // f32 unfused composition itself is ~2e-4 off the exact gradient (cancellation), so it cannot
    // be a 1e-4 reference there (the fused backward sums rows in f64 and stays close).
    #[test]
    fn ker_001_layer_norm_forward_and_backward(
        rows in 1usize..6, d in 8usize..48, seed in any::<u64>(), eps_exp in 3i32..7
    ) {
        let eps = 10f64.powi(-eps_exp);
        let x = values(seed, rows * d, 2.0);
        let g = values(seed + 1, d, 1.0);
        let b = values(seed + 2, d, 1.0);
        check_op(
            &[(x, vec![rows, d]), (g, vec![d]), (b, vec![d])],
            rows * d,
            seed,
            |t| kernels::layer_norm(&t[0], &t[1], &t[2], eps).unwrap(),
            |t| ln_plain(&t[0], &t[1], &t[2], eps),
            &|inp| ln_ref(inp, d, eps),
        )?;
    }

    // d from 8 (attention rows are ≥ 16 wide here): a 2-wide row with one weight near 1 has a
    // gradient that is a difference of nearly equal f32 terms, below 1e-4 relative in either form.
    #[test]
    fn ker_002_softmax_forward_and_backward(
        rows in 1usize..8, d in 8usize..40, seed in any::<u64>()
    ) {
        let x = values(seed, rows * d, 3.0);
        check_op(
            &[(x, vec![rows, d])],
            rows * d,
            seed,
            |t| kernels::softmax_last(&t[0]).unwrap(),
            |t| candle_nn::ops::softmax(&t[0], D::Minus1).unwrap(),
            &|inp| {
                inp[0].chunks(d).flat_map(|row| {
                    let m = row.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                    let e: Vec<f64> = row.iter().map(|a| (a - m).exp()).collect();
                    let s: f64 = e.iter().sum();
                    e.into_iter().map(move |v| v / s)
                }).collect()
            },
        )?;
    }

    // n from 8: the error is a max-norm over the tensor, and a lone element deep in the left tail
    // (GELU' ≈ 1e-6 there, a difference of two nearly equal f32 terms) makes it a pure relative
    // error that neither f32 form can hold to 1e-4.
    #[test]
    fn ker_003_gelu_erf_forward_and_backward(n in 8usize..64, seed in any::<u64>()) {
        let x = values(seed, n, 2.5);
        check_op(
            &[(x, vec![n])],
            n,
            seed,
            |t| kernels::gelu_erf(&t[0]).unwrap(),
            |t| t[0].gelu_erf().unwrap(),
            &|inp| inp[0].iter().map(|&v| 0.5 * v * (1.0 + erf64(v / 2f64.sqrt()))).collect(),
        )?;
    }

    #[test]
    fn ker_004_linear_forward_and_backward(
        lead in 1usize..4, n in 1usize..6, k in 1usize..20, o in 1usize..20, seed in any::<u64>()
    ) {
        let x = values(seed, lead * n * k, 1.0);
        let w = values(seed + 1, o * k, 0.5);
        let b = values(seed + 2, o, 0.5);
        check_op(
            &[(x, vec![lead, n, k]), (w, vec![o, k]), (b, vec![o])],
            lead * n * o,
            seed,
            |t| kernels::linear(&t[0], &t[1], &t[2]).unwrap(),
            |t| {
                use candle_core::Module;
                candle_nn::Linear::new(t[1].clone(), Some(t[2].clone())).forward(&t[0]).unwrap()
            },
            &|inp| {
                let (x, w, b) = (&inp[0], &inp[1], &inp[2]);
                x.chunks(k).flat_map(|row| {
                    (0..o).map(move |j| {
                        b[j] + row.iter().zip(&w[j * k..(j + 1) * k]).map(|(a, c)| a * c).sum::<f64>()
                    })
                }).collect()
            },
        )?;
    }

    /// KER-017: the grouped linear layer (the channel VAEs) against the batched matmul + bias.
    #[test]
    fn ker_017_grouped_linear_forward_and_backward(
        g in 1usize..5, n in 1usize..6, k in 1usize..20, o in 1usize..20, seed in any::<u64>()
    ) {
        let x = values(seed, g * n * k, 1.0);
        let w = values(seed + 1, g * k * o, 0.5);
        let b = values(seed + 2, g * o, 0.5);
        check_op(
            &[(x, vec![g, n, k]), (w, vec![g, k, o]), (b, vec![g, 1, o])],
            g * n * o,
            seed,
            |t| kernels::grouped_linear(&t[0], &t[1], &t[2]).unwrap(),
            |t| t[0].matmul(&t[1]).unwrap().broadcast_add(&t[2]).unwrap(),
            &|inp| {
                let (x, w, b) = (&inp[0], &inp[1], &inp[2]);
                let mut y = Vec::with_capacity(g * n * o);
                for gi in 0..g {
                    for r in 0..n {
                        for j in 0..o {
                            let dot: f64 = (0..k)
                                .map(|i| x[(gi * n + r) * k + i] * w[(gi * k + i) * o + j])
                                .sum();
                            y.push(b[gi * o + j] + dot);
                        }
                    }
                }
                y
            },
        )?;
    }
}

/// KER-017: operands that do not fit together are errors.
#[test]
fn ker_017_grouped_linear_rejects_bad_shapes() {
    let t = |shape: &[usize]| tensor(&values(1, shape.iter().product(), 1.0), shape);
    let x = t(&[4, 2, 6]);
    assert!(kernels::grouped_linear(&x, &t(&[4, 6, 3]), &t(&[4, 1, 3])).is_ok());
    assert!(kernels::grouped_linear(&x, &t(&[3, 6, 3]), &t(&[3, 1, 3])).is_err());
    assert!(kernels::grouped_linear(&x, &t(&[4, 5, 3]), &t(&[4, 1, 3])).is_err());
    assert!(kernels::grouped_linear(&x, &t(&[4, 6, 3]), &t(&[4, 3])).is_err());
    assert!(kernels::grouped_linear(&t(&[2, 6]), &t(&[4, 6, 3]), &t(&[4, 1, 3])).is_err());
}

#[test]
fn ker_004_linear_is_deterministic_and_rejects_bad_shapes() {
    let x = tensor(&values(7, 3 * 5, 1.0), &[3, 5]);
    let w = tensor(&values(8, 4 * 5, 1.0), &[4, 5]);
    let b = tensor(&values(9, 4, 1.0), &[4]);
    let a = flat(&kernels::linear(&x, &w, &b).unwrap());
    let c = flat(&kernels::linear(&x, &w, &b).unwrap());
    assert_eq!(a, c, "same inputs, same bits");
    let bad_b = tensor(&values(9, 3, 1.0), &[3]);
    assert!(kernels::linear(&x, &w, &bad_b).is_err());
    let bad_w = tensor(&values(8, 4 * 6, 1.0), &[4, 6]);
    assert!(kernels::linear(&x, &bad_w, &b).is_err());
    let gamma = tensor(&[1.0; 4], &[4]);
    assert!(kernels::layer_norm(&x, &gamma, &gamma, 1e-5).is_err());
    let i64s = Tensor::new(&[1i64, 2], &Device::Cpu).unwrap();
    assert!(kernels::softmax_last(&i64s).is_err());
}

#[test]
fn ker_006_threaded_linear_is_deterministic_and_matches_candle() {
    // 1024 × 64 × 256 multiply-adds: above the threshold where the GEMM splits across threads.
    let x = tensor(&values(11, 1024 * 64, 1.0), &[1024, 64]);
    let w = tensor(&values(12, 256 * 64, 0.2), &[256, 64]);
    let b = tensor(&values(13, 256, 0.2), &[256]);
    let a = flat(&kernels::linear(&x, &w, &b).unwrap());
    let c = flat(&kernels::linear(&x, &w, &b).unwrap());
    assert_eq!(a, c, "same inputs, same bits on the threaded path");
    use candle_core::Module;
    let plain = flat(
        &candle_nn::Linear::new(w.clone(), Some(b.clone()))
            .forward(&x)
            .unwrap(),
    );
    assert!(max_abs(&a, &plain) <= FWD_TOL, "{}", max_abs(&a, &plain));
}

/// Attention of `qkv` `[B, T, 3·H·d_k]` in f64 (the exact function the FD check differentiates).
fn attention_ref(qkv: &[f64], b: usize, t: usize, h: usize, dk: usize) -> Vec<f64> {
    let d = h * dk;
    let at = |bi: usize, ti: usize, part: usize, hi: usize, j: usize| {
        qkv[(bi * t + ti) * 3 * d + part * d + hi * dk + j]
    };
    let mut ctx = vec![0.0; b * t * d];
    for bi in 0..b {
        for hi in 0..h {
            for i in 0..t {
                let s: Vec<f64> = (0..t)
                    .map(|j| {
                        (0..dk)
                            .map(|c| at(bi, i, 0, hi, c) * at(bi, j, 1, hi, c))
                            .sum::<f64>()
                            / (dk as f64).sqrt()
                    })
                    .collect();
                let m = s.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                let e: Vec<f64> = s.iter().map(|x| (x - m).exp()).collect();
                let z: f64 = e.iter().sum();
                for c in 0..dk {
                    ctx[(bi * t + i) * d + hi * dk + c] =
                        (0..t).map(|j| e[j] / z * at(bi, j, 2, hi, c)).sum();
                }
            }
        }
    }
    ctx
}

/// The probabilities `[B, H, T, T]` and V `[B, H, T, d_k]` of the plain candle composition
/// `vit::MultiHeadAttention` runs unfused.
fn attention_probs_plain(qkv: &Tensor, h: usize) -> (Tensor, Tensor) {
    let (b, t, three_d) = qkv.dims3().unwrap();
    let dk = three_d / (3 * h);
    let p = qkv
        .reshape((b, t, 3, h, dk))
        .unwrap()
        .permute((2, 0, 3, 1, 4))
        .unwrap();
    let q = p.get(0).unwrap().contiguous().unwrap();
    let k = p.get(1).unwrap().contiguous().unwrap();
    let v = p.get(2).unwrap().contiguous().unwrap();
    let s = (q.matmul(&k.t().unwrap()).unwrap() * (1.0 / (dk as f64).sqrt())).unwrap();
    (candle_nn::ops::softmax(&s, D::Minus1).unwrap(), v)
}

/// The context of the plain composition.
fn attention_plain(qkv: &Tensor, h: usize) -> Tensor {
    let (b, t, three_d) = qkv.dims3().unwrap();
    let (a, v) = attention_probs_plain(qkv, h);
    a.matmul(&v)
        .unwrap()
        .transpose(1, 2)
        .unwrap()
        .reshape((b, t, three_d / 3))
        .unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 24,
        rng_seed: proptest::test_runner::RngSeed::Fixed(0x6b65_7209),
        ..ProptestConfig::default()
    })]

    /// KER-009: fused attention (Q/K/V in, context out, probabilities recomputed in the backward),
    /// on both paths: the unrolled loops and the GEMMs (which `kernels::attention` takes from
    /// `GEMM_MIN_TOKENS` tokens on; forced here on small shapes).
    #[test]
    fn ker_009_attention_forward_and_backward(
        b in 1usize..3, t in 2usize..12, h in 1usize..4, dk in 1usize..11, seed in any::<u64>()
    ) {
        let n = b * t * 3 * h * dk;
        let qkv = values(seed, n, 1.0);
        for gemm_min_tokens in [usize::MAX, 0] {
            let op = kernels::Attention { n_heads: h, gemm_min_tokens };
            check_op(
                &[(qkv.clone(), vec![b, t, 3 * h * dk])],
                b * t * h * dk,
                seed,
                |x| x[0].apply_op1(op).unwrap(),
                |x| attention_plain(&x[0], h),
                &|inp| attention_ref(&inp[0], b, t, h, dk),
            )?;
        }
    }
}

#[test]
fn ker_009_attention_weights_match_candle_threads_change_no_bit_bad_shapes_are_errors() {
    let (b, t, h, dk) = (2, 7, 2, 8);
    let qkv = tensor(&values(21, b * t * 3 * h * dk, 1.0), &[b, t, 3 * h * dk]);
    let w = kernels::attention_weights(&qkv, h).unwrap();
    assert_eq!(w.dims(), &[b, h, t, t]);
    let plain = flat(&attention_probs_plain(&qkv, h).0);
    assert!(
        max_abs(&flat(&w), &plain) <= FWD_TOL,
        "{}",
        max_abs(&flat(&w), &plain)
    );
    // Samples run in parallel: the bits, forward and backward, must not depend on the threads.
    let big = Var::from_tensor(&tensor(
        &values(22, 16 * t * 3 * h * dk, 1.0),
        &[16, t, 3 * h * dk],
    ))
    .unwrap();
    let r = tensor(&values(23, 16 * t * h * dk, 1.0), &[16, t, h * dk]);
    let run = || {
        grads(std::slice::from_ref(&big), &r, |x| {
            kernels::attention(&x[0], h).unwrap()
        })
    };
    let pool = |n| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .unwrap()
    };
    let (one, many) = (pool(1).install(run), pool(3).install(run));
    assert_eq!(one, many, "1 thread vs 3: same bits");
    // The default path (GEMM products from GEMM_MIN_TOKENS tokens) at a paper-like length and
    // batch 1: the heads run in parallel, again without changing a bit.
    let t_big = 96;
    // Always true while the threshold is 0; it guards the day it is raised again.
    #[allow(clippy::absurd_extreme_comparisons)]
    let on_gemm_path = kernels::GEMM_MIN_TOKENS <= t_big;
    assert!(on_gemm_path, "the long case must take the GEMM path");
    let long = Var::from_tensor(&tensor(
        &values(24, t_big * 3 * h * dk, 1.0),
        &[1, t_big, 3 * h * dk],
    ))
    .unwrap();
    let r_long = tensor(&values(25, t_big * h * dk, 1.0), &[1, t_big, h * dk]);
    let run_long = || {
        grads(std::slice::from_ref(&long), &r_long, |x| {
            kernels::attention(&x[0], h).unwrap()
        })
    };
    let (one, many) = (pool(1).install(run_long), pool(3).install(run_long));
    assert_eq!(one, many, "GEMM path, 1 thread vs 3: same bits");
    // `kernels::attention` on a tracked input keeps the forward's probabilities for the
    // backward; the op itself recomputes them. Same function, same bits.
    let recomputed = grads(std::slice::from_ref(&long), &r_long, |x| {
        x[0].apply_op1(kernels::Attention {
            n_heads: h,
            gemm_min_tokens: kernels::GEMM_MIN_TOKENS,
        })
        .unwrap()
    });
    assert_eq!(
        one, recomputed,
        "saved vs recomputed probabilities: same bits"
    );
    let plain = flat(&attention_plain(long.as_tensor(), h));
    assert!(
        max_abs(&one.0, &plain) <= FWD_TOL,
        "{}",
        max_abs(&one.0, &plain)
    );
    // 3·H·d_k must divide the last dimension.
    assert!(kernels::attention(&tensor(&values(1, 2 * 10, 1.0), &[1, 2, 10]), 4).is_err());
    assert!(kernels::attention(&qkv, 0).is_err());
    assert!(kernels::attention(&tensor(&values(1, 6, 1.0), &[6]), 1).is_err());
}

/// KER-003, large tensors: from 2¹⁶ elements the GELU runs in chunks on rayon's threads; forward
/// and backward are the same bits on 1 and 3 threads, and the forward is within `FWD_TOL` of
/// candle's own `gelu_erf` there as on small tensors.
#[test]
fn ker_003_gelu_erf_large_tensors_split_over_threads_change_no_bit() {
    let n = (1 << 17) + 37;
    let x = Var::from_tensor(&tensor(&values(31, n, 2.5), &[n])).unwrap();
    let r = tensor(&values(32, n, 1.0), &[n]);
    let run = || {
        grads(std::slice::from_ref(&x), &r, |t| {
            kernels::gelu_erf(&t[0]).unwrap()
        })
    };
    let pool = |k| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(k)
            .build()
            .unwrap()
    };
    let (one, many) = (pool(1).install(run), pool(3).install(run));
    assert_eq!(one, many, "1 thread vs 3: same bits");
    let plain = flat(&x.as_tensor().gelu_erf().unwrap());
    assert!(
        max_abs(&one.0, &plain) <= FWD_TOL,
        "{}",
        max_abs(&one.0, &plain)
    );
    // `kernels::gelu_erf` on a tracked input keeps erf(x/√2) for the backward; the op alone
    // evaluates it again. The same values, so the same gradient bits, on both sides of the
    // parallel threshold.
    for len in [n, 1000] {
        let x = Var::from_tensor(&tensor(&values(33, len, 2.5), &[len])).unwrap();
        let r = tensor(&values(34, len, 1.0), &[len]);
        let saved = grads(std::slice::from_ref(&x), &r, |t| {
            kernels::gelu_erf(&t[0]).unwrap()
        });
        let recomputed = grads(std::slice::from_ref(&x), &r, |t| {
            t[0].apply_op1(kernels::GeluErf).unwrap()
        });
        assert_eq!(saved, recomputed, "saved vs recomputed erf, {len} elements");
    }
}

/// The gather the im2col op replaced: zero padding, `index_select` over the padded planes, and
/// a permute to `[B·pixels, c·k²]`.
fn im2col_plain(x: &Tensor, k: usize, s: usize, p: usize) -> Tensor {
    let (b, c, h, w) = x.dims4().unwrap();
    let (hp, wp) = (h + 2 * p, w + 2 * p);
    let (ho, wo) = ((hp - k) / s + 1, (wp - k) / s + 1);
    let mut idx = Vec::new();
    for oy in 0..ho {
        for ox in 0..wo {
            for ki in 0..k {
                for kj in 0..k {
                    idx.push(((oy * s + ki) * wp + ox * s + kj) as u32);
                }
            }
        }
    }
    let n = idx.len();
    let idx = Tensor::from_vec(idx, n, &Device::Cpu).unwrap();
    x.pad_with_zeros(2, p, p)
        .unwrap()
        .pad_with_zeros(3, p, p)
        .unwrap()
        .reshape((b, c, hp * wp))
        .unwrap()
        .index_select(&idx, 2)
        .unwrap()
        .reshape((b, c, ho * wo, k * k))
        .unwrap()
        .permute((0, 2, 1, 3))
        .unwrap()
        .reshape((b * ho * wo, c * k * k))
        .unwrap()
}

/// The same gather in f64 on flat `[b, c, h, w]` values.
#[allow(clippy::too_many_arguments)]
fn im2col_ref(
    x: &[f64],
    b: usize,
    c: usize,
    h: usize,
    w: usize,
    k: usize,
    s: usize,
    p: usize,
) -> Vec<f64> {
    let (ho, wo) = ((h + 2 * p - k) / s + 1, (w + 2 * p - k) / s + 1);
    let mut out = Vec::new();
    for bi in 0..b {
        for oy in 0..ho {
            for ox in 0..wo {
                for ci in 0..c {
                    for ki in 0..k {
                        for kj in 0..k {
                            let (y, xx) = (oy * s + ki, ox * s + kj);
                            let inside = y >= p && y < p + h && xx >= p && xx < p + w;
                            out.push(if inside {
                                x[((bi * c + ci) * h + y - p) * w + xx - p]
                            } else {
                                0.0
                            });
                        }
                    }
                }
            }
        }
    }
    out
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 32,
        rng_seed: proptest::test_runner::RngSeed::Fixed(0x1a2c_0012),
        ..ProptestConfig::default()
    })]

    /// KER-012: the im2col gather as one op equals the padding + `index_select` + permute
    /// composition it replaced bit for bit forward (the same copies), and its backward (one
    /// scatter-add) matches candle's autograd through that composition and finite differences,
    /// over random geometries with and without padding and stride.
    #[test]
    fn ker_012_im2col_gather_matches_index_select_composition(
        b in 1usize..3, c in 1usize..4, h in 3usize..10, w in 3usize..10,
        k in 1usize..5, s in 1usize..4, p in 0usize..3, seed in any::<u64>()
    ) {
        prop_assume!(k <= h + 2 * p && k <= w + 2 * p);
        let geom = kernels::Im2col::new(c, h, w, k, s, p).unwrap();
        let x = values(seed, b * c * h * w, 1.0);
        let xt = tensor(&x, &[b, c, h, w]);
        let fused = flat(&geom.cols(&xt).unwrap());
        let plain = flat(&im2col_plain(&xt, k, s, p));
        prop_assert_eq!(&fused, &plain, "forward is a copy: same bits");
        let (ho, wo) = geom.out_hw();
        check_op(
            &[(x, vec![b, c, h, w])],
            b * ho * wo * c * k * k,
            seed,
            |t| geom.cols(&t[0]).unwrap(),
            |t| im2col_plain(&t[0], k, s, p),
            &|inp| im2col_ref(&inp[0], b, c, h, w, k, s, p),
        )?;
    }
}

#[test]
fn ker_012_im2col_rejects_bad_geometry_and_input() {
    assert!(
        kernels::Im2col::new(2, 3, 3, 5, 1, 0).is_err(),
        "kernel larger than the image"
    );
    assert!(
        kernels::Im2col::new(2, 3, 3, 2, 0, 0).is_err(),
        "zero stride"
    );
    assert!(
        kernels::Im2col::new(0, 3, 3, 1, 1, 0).is_err(),
        "no channels"
    );
    assert!(
        kernels::Im2col::new(2, 0, 3, 1, 1, 1).is_err(),
        "an empty image, padded"
    );
    let geom = kernels::Im2col::new(2, 4, 4, 3, 1, 1).unwrap();
    let wrong = tensor(&values(1, 3 * 16, 1.0), &[1, 3, 4, 4]);
    assert!(
        geom.cols(&wrong).is_err(),
        "three channels into a two-channel gather"
    );
}
