//! Fused kernels vs plain candle (SPEC §6): per-op and per-network timings on the
//! shapes of the PyTorch reference figures; rewrites the table in docs/kernels.md.
//!
//! cargo run --release -p aeronav-models --example kernels_bench [-- --quick | --train]
//!     [--torch PYTHON]
//!
//! Each figure is the median of several repetitions after one warm-up (the machine is shared:
//! medians, not means). Threads: candle's rayon pool (RAYON_NUM_THREADS, default all cores).
//!
//! `--torch PYTHON`: the PyTorch column is measured in this run instead of quoted from SPEC:
//! this host's speed moves by up to 2× from one minute to the next, so only figures taken side
//! by side make a ratio. The three network figures are then taken in `ROUNDS` rounds, each one
//! run of `PYTHON python/kernels_bench.py --json` followed by the fused Rust figures; a row's
//! ratio is the median of its per-round ratios (their range beside it). `--quick` prints the
//! table and writes nothing.

use aeronav_models::config::PerceptionConfig;
use aeronav_models::kernels;
use aeronav_models::params::{ParamMode, ParamStore};
use aeronav_models::shards::sharded_gradients;
use aeronav_models::vit::PerceptionModule;
use candle_core::{Module, Tensor, Var, D};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};

/// PyTorch's three figures, ms (train step per sample, small forward, paper forward).
#[derive(Debug, Clone, Copy, serde::Deserialize)]
struct TorchFigures {
    train_step_ms_per_sample: f64,
    small_forward_ms: f64,
    paper_forward_ms: f64,
}

/// SPEC §6/§7's PyTorch 2.15 CPU figures (2 threads), quoted when `--torch` is not given.
const TORCH_SPEC: TorchFigures = TorchFigures {
    train_step_ms_per_sample: 0.49,
    small_forward_ms: 0.52,
    paper_forward_ms: 15.5,
};

/// Which of PyTorch's figures a row compares against.
#[derive(Debug, Clone, Copy)]
enum TorchFigure {
    TrainStep,
    SmallForward,
    PaperForward,
}

impl TorchFigures {
    fn get(&self, which: TorchFigure) -> f64 {
        match which {
            TorchFigure::TrainStep => self.train_step_ms_per_sample,
            TorchFigure::SmallForward => self.small_forward_ms,
            TorchFigure::PaperForward => self.paper_forward_ms,
        }
    }
}

/// One run of python/kernels_bench.py with `python` on `threads` threads.
fn measure_torch(python: &str, threads: usize) -> Res<(TorchFigures, String)> {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/../python/kernels_bench.py");
    let out = std::process::Command::new(python)
        .arg(script)
        .args(["--json", "--threads", &threads.to_string()])
        .output()
        .map_err(|e| format!("cannot run {python}: {e}"))?;
    if !out.status.success() {
        return Err(format!(
            "{python} {script} failed: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        )
        .into());
    }
    /// The script's JSON line: the figures and what ran them.
    #[derive(serde::Deserialize)]
    struct TorchRun {
        torch: String,
        cpu_capability: String,
        #[serde(flatten)]
        figures: TorchFigures,
    }
    let run: TorchRun = serde_json::from_str(String::from_utf8(out.stdout)?.trim())?;
    let about = format!("torch {} ({} kernels)", run.torch, run.cpu_capability);
    Ok((run.figures, about))
}

mod common;
use common::{median_ms, randn, Res};

/// (unfused, fused) median ms of `f`.
fn both(reps: usize, f: impl Fn() -> Res<()>) -> Res<(f64, f64)> {
    let plain = kernels::unfused(|| median_ms(reps, &f))?;
    let fused = median_ms(reps, &f)?;
    Ok((plain, fused))
}

/// Forward + backward of Σ y ⊙ r through `op` at `x` (a variable), the op-level figure.
fn fwd_bwd(x: &candle_core::Var, r: &Tensor, op: &dyn Fn(&Tensor) -> Res<Tensor>) -> Res<()> {
    let y = op(x.as_tensor())?;
    let _g = (y * r)?.sum_all()?.backward()?;
    Ok(())
}

/// The heap `aeronav` trains with (models::heap), so the fused column is what training gets.
#[global_allocator]
static HEAP: aeronav_models::heap::Heap = aeronav_models::heap::Heap;

/// The small ViT's training-step figure: the encoder, AdamW over its layers, a token batch.
fn small_vit_training(batch: usize) -> Res<(PerceptionModule, AdamW, Tensor, Vec<Var>)> {
    let cfg = PerceptionConfig::small();
    let mut store = ParamStore::new(11);
    let vit = PerceptionModule::new(&mut store, &cfg)?;
    let vars: Vec<_> = store
        .vars()
        .iter()
        .filter(|(k, _)| k.contains(".layer") || k.contains("ln_f"))
        .map(|(_, v)| v.clone())
        .collect();
    let opt = AdamW::new(vars.clone(), ParamsAdamW::default())?;
    let toks = randn(12, &[batch, 50, cfg.d_model], 1.0)?;
    Ok((vit, opt, toks, vars))
}

/// One step: forward, a mean-square loss on z, backward, AdamW.
fn train_step(vit: &PerceptionModule, opt: &mut AdamW, toks: &Tensor) -> Res<()> {
    let z = vit.encode_z(toks)?;
    let loss = z.sqr()?.mean_all()?;
    opt.backward_step(&loss)?;
    Ok(())
}

/// The same step with the batch in `shards` gradient shards side by side (`models::shards`,
/// as the PPO update runs): each shard's loss is its share of the batch mean.
fn train_step_sharded(
    vit: &PerceptionModule,
    opt: &mut AdamW,
    toks: &Tensor,
    vars: &[Var],
    shards: usize,
) -> Res<()> {
    let b = toks.dim(0)?;
    let refs: Vec<&Var> = vars.iter().collect();
    let (grads, _) = sharded_gradients(b, shards, &refs, |r| {
        let z = vit.encode_z(&toks.narrow(0, r.start, r.len())?)?;
        let loss = (z.sqr()?.sum_all()? / (b * z.dim(1)?) as f64)?;
        Ok::<_, aeronav_models::ModelError>((loss, ()))
    })?;
    opt.step(&grads)?;
    Ok(())
}

/// Gradient shards of the sharded train-step row: one per core of this machine's two.
const SHARDS: usize = 2;

/// Rounds of the network figures with `--torch` (each a PyTorch run, then the fused figures).
const ROUNDS: usize = 5;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() -> Res<()> {
    // Before any thread exists: candle otherwise re-reads /proc/cpuinfo per matmul.
    aeronav_models::threads::pin_thread_count();
    aeronav_models::threads::elementwise_on_caller();
    aeronav_models::heap::keep_freed_pages();
    // `--train`: only the fused small-ViT training step at batch 256, 40 times (for `perf record`).
    if std::env::args().any(|a| a == "--train") {
        let (vit, mut opt, toks, vars) = small_vit_training(256)?;
        let ms = median_ms(40, || train_step(&vit, &mut opt, &toks))?;
        println!("fused small ViT train step {:.3} ms per sample", ms / 256.0);
        let ms = median_ms(40, || {
            train_step_sharded(&vit, &mut opt, &toks, &vars, SHARDS)
        })?;
        println!(
            "fused small ViT train step in {SHARDS} gradient shards {:.3} ms per sample",
            ms / 256.0
        );
        return Ok(());
    }
    let args: Vec<String> = std::env::args().collect();
    let quick = args.iter().any(|a| a == "--quick");
    let python = match args.iter().position(|a| a == "--torch") {
        Some(i) => Some(
            args.get(i + 1)
                .ok_or("--torch needs a Python interpreter")?,
        ),
        None => None,
    };
    let reps = if quick { 3 } else { 11 };
    let threads = candle_core::utils::get_num_threads();
    let mut rows: Vec<(String, f64, f64)> = Vec::new();
    let mut row = |name: &str, (plain, fused): (f64, f64)| {
        println!(
            "| {name} | {plain:.3} | {fused:.3} | {:.2}× |",
            plain / fused
        );
        rows.push((name.to_string(), plain, fused));
    };

    // Per-op, on the small ViT's training activations: 256 samples × 50 tokens.
    let n = 256 * 50;
    let ln_g = randn(1, &[64], 1.0)?;
    let ln_b = randn(2, &[64], 1.0)?;
    let x64 = candle_core::Var::from_tensor(&randn(3, &[n, 64], 1.0)?)?;
    let r64 = randn(4, &[n, 64], 1.0)?;
    // The same composition as `layers::LayerNorm` when unfused.
    let ln = |x: &Tensor| -> Res<Tensor> {
        if kernels::fused_enabled() {
            return Ok(kernels::layer_norm(x, &ln_g, &ln_b, 1e-5)?);
        }
        let xc = x.broadcast_sub(&x.mean_keepdim(D::Minus1)?)?;
        let var = xc.sqr()?.mean_keepdim(D::Minus1)?;
        let xn = xc.broadcast_div(&(var + 1e-5)?.sqrt()?)?;
        Ok(xn.broadcast_mul(&ln_g)?.broadcast_add(&ln_b)?)
    };
    row(
        "layer norm [12800, 64], fwd + bwd",
        both(reps, || fwd_bwd(&x64, &r64, &ln))?,
    );
    let s = candle_core::Var::from_tensor(&randn(5, &[256, 4, 50, 50], 2.0)?)?;
    let rs = randn(6, &[256, 4, 50, 50], 1.0)?;
    row(
        "softmax [256, 4, 50, 50], fwd + bwd",
        both(reps, || {
            fwd_bwd(&s, &rs, &|x| Ok(aeronav_models::layers::softmax_last(x)?))
        })?,
    );
    let h = candle_core::Var::from_tensor(&randn(7, &[n, 128], 1.0)?)?;
    let rh = randn(8, &[n, 128], 1.0)?;
    row(
        "GELU (erf) [12800, 128], fwd + bwd",
        both(reps, || {
            fwd_bwd(&h, &rh, &|x| Ok(aeronav_models::layers::gelu(x)?))
        })?,
    );
    let w = randn(9, &[128, 64], 0.1)?;
    let b = randn(10, &[128], 0.1)?;
    let lin = candle_nn::Linear::new(w.clone(), Some(b.clone()));
    row(
        "linear 64→128 on [12800, 64], fwd + bwd",
        both(reps, || {
            fwd_bwd(&x64, &rh, &|x| {
                if kernels::fused_enabled() {
                    Ok(kernels::linear(x, &w, &b)?)
                } else {
                    Ok(lin.forward(x)?)
                }
            })
        })?,
    );

    // Attention on the small ViT's QKV projection: 256 samples, 50 tokens, 4 heads of 16.
    let qkv = candle_core::Var::from_tensor(&randn(15, &[256, 50, 192], 1.0)?)?;
    let rc = randn(16, &[256, 50, 64], 1.0)?;
    // The same composition as `vit::MultiHeadAttention` when unfused.
    let mha = |x: &Tensor| -> Res<Tensor> {
        if kernels::fused_enabled() {
            return Ok(kernels::attention(x, 4)?);
        }
        let p = x.reshape((256, 50, 3, 4, 16))?.permute((2, 0, 3, 1, 4))?;
        let (q, k, v) = (
            p.get(0)?.contiguous()?,
            p.get(1)?.contiguous()?,
            p.get(2)?.contiguous()?,
        );
        let a = aeronav_models::layers::softmax_last(&(q.matmul(&k.t()?)? * 0.25)?)?;
        Ok(a.matmul(&v)?.transpose(1, 2)?.reshape((256, 50, 64))?)
    };
    row(
        "attention 4×16 heads on [256, 50, 192], fwd + bwd",
        both(reps, || fwd_bwd(&qkv, &rc, &mha))?,
    );

    // The network figures. Plain candle once (the speed-up column); the fused path in rounds,
    // each after one run of PyTorch's script when `--torch` is given.
    // Small ViT training step per sample: batch 256, 50 tokens, forward + backward + AdamW.
    let batch = if quick { 32 } else { 256 };
    let (vit, mut opt, toks, vars) = small_vit_training(batch)?;
    let train_reps = if quick { 2 } else { 5 };
    let per = |ms: f64| ms / batch as f64;
    let plain_train = per(kernels::unfused(|| {
        median_ms(train_reps, || train_step(&vit, &mut opt, &toks))
    })?);
    // Inference: parameters without autograd, batch 1.
    let cfg = PerceptionConfig::small();
    let mut istore = ParamStore::with_mode(11, ParamMode::Inference);
    let ivit = PerceptionModule::new(&mut istore, &cfg)?;
    let one = randn(13, &[1, 50, cfg.d_model], 1.0)?;
    let small_fwd = || -> Res<()> {
        ivit.encode_z(&one)?;
        Ok(())
    };
    let pcfg = PerceptionConfig::paper();
    let mut pstore = ParamStore::with_mode(11, ParamMode::Inference);
    let pvit = PerceptionModule::new(&mut pstore, &pcfg)?;
    let pone = randn(14, &[1, pcfg.num_tokens(), pcfg.d_model], 1.0)?;
    let paper_fwd = || -> Res<()> {
        pvit.encode_z(&pone)?;
        Ok(())
    };
    let plain_small = kernels::unfused(|| median_ms(reps * 20, small_fwd))?;
    let plain_paper = kernels::unfused(|| median_ms(reps, paper_fwd))?;
    let networks = [
        (
            format!("small ViT train step per sample (batch {batch}, 50 tokens)"),
            plain_train,
            TorchFigure::TrainStep,
        ),
        (
            format!(
                "the same in {SHARDS} gradient shards side by side (`models::shards`, as PPO trains)"
            ),
            // `kernels::unfused` is per thread, so the sharded step has no plain figure of its
            // own: the one-pass plain figure above.
            plain_train,
            TorchFigure::TrainStep,
        ),
        (
            "small ViT forward, batch 1 (50 tokens)".to_string(),
            plain_small,
            TorchFigure::SmallForward,
        ),
        (
            "paper ViT forward, batch 1 (186 tokens)".to_string(),
            plain_paper,
            TorchFigure::PaperForward,
        ),
    ];
    let rounds = if python.is_some() { ROUNDS } else { 1 };
    let mut fused_rounds: Vec<[f64; 4]> = Vec::with_capacity(rounds);
    let mut torch_rounds: Vec<TorchFigures> = Vec::with_capacity(rounds);
    let mut torch_about = String::new();
    for round in 0..rounds {
        if let Some(py) = python {
            let (figures, about) = measure_torch(py, threads)?;
            println!("round {}: {about}: {figures:?}", round + 1);
            torch_rounds.push(figures);
            torch_about = about;
        }
        let fused = [
            per(median_ms(train_reps, || train_step(&vit, &mut opt, &toks))?),
            per(median_ms(train_reps, || {
                train_step_sharded(&vit, &mut opt, &toks, &vars, SHARDS)
            })?),
            median_ms(reps * 20, small_fwd)?,
            median_ms(reps, paper_fwd)?,
        ];
        println!("round {}: fused {fused:.3?}", round + 1);
        fused_rounds.push(fused);
    }
    let mut network_lines = Vec::new();
    for (i, (name, plain, which)) in networks.iter().enumerate() {
        let fused = median(fused_rounds.iter().map(|r| r[i]).collect());
        let torch_cols = if torch_rounds.is_empty() {
            let t = TORCH_SPEC.get(*which);
            format!("{t:.2} (SPEC ref.) | {:.2}", fused / t)
        } else {
            let torch = median(torch_rounds.iter().map(|t| t.get(*which)).collect());
            let ratios: Vec<f64> = fused_rounds
                .iter()
                .zip(&torch_rounds)
                .map(|(f, t)| f[i] / t.get(*which))
                .collect();
            let (lo, hi) = ratios
                .iter()
                .fold((f64::INFINITY, 0f64), |(lo, hi), &r| (lo.min(r), hi.max(r)));
            format!("{torch:.3} | {:.2} ({lo:.2}–{hi:.2})", median(ratios))
        };
        network_lines.push(format!(
            "| {name} | {plain:.3} | {fused:.3} | {:.2}× | {torch_cols} |",
            plain / fused
        ));
    }
    let lines: Vec<String> = rows
        .iter()
        .map(|(name, plain, fused)| {
            format!(
                "| {name} | {plain:.3} | {fused:.3} | {:.2}× | – | – |",
                plain / fused
            )
        })
        .chain(network_lines)
        .collect();
    let torch_note = match python {
        Some(_) => format!(
            " Network rows: {rounds} rounds, each one run of `python/kernels_bench.py --json` \
             ({torch_about}, {threads} threads) and then the fused figures; fused and PyTorch ms \
             are medians over the rounds, the ratio the median of the per-round ratios (range)."
        ),
        None => " PyTorch: SPEC §6/§7's figures, not measured in this run.".into(),
    };
    let table = format!(
        "Run: `cargo run --release -p aeronav-models --example kernels_bench{}`, {threads} candle \
         thread(s) (its elementwise ops on the calling thread: CANDLE_NUM_THREADS={}), mimalloc heap \
         (models::heap), each figure the median of {reps} (small forward: {}, train step: \
         {train_reps}) runs, ms.{torch_note}\n\n\
         | figure | plain candle ms | fused ms | speed-up | PyTorch ms | fused / PyTorch |\n\
         |---|---:|---:|---:|---:|---:|\n{}\n",
        match (quick, python) {
            (false, None) => String::new(),
            (true, None) => " -- --quick".into(),
            (false, Some(py)) => format!(" -- --torch {py}"),
            (true, Some(py)) => format!(" -- --quick --torch {py}"),
        },
        std::env::var(aeronav_models::threads::CANDLE_NUM_THREADS).unwrap_or_default(),
        reps * 20,
        lines.join("\n")
    );
    println!("\n{table}");
    if quick {
        println!("--quick: docs/kernels.md not written");
        return Ok(());
    }
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/kernels.md");
    let doc = std::fs::read_to_string(path)?;
    match aeronav_models::doc_table::splice_marked(&doc, "kernels-table", &table) {
        Some(out) => {
            std::fs::write(path, out)?;
            println!("wrote {path}");
        }
        None => println!("{path} has no kernels-table markers; not written"),
    }
    Ok(())
}
