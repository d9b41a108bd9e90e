#!/usr/bin/env python3
"""PyTorch side of models/examples/kernels_bench.rs : the same three figures on the
same shapes, so the Rust column can be read against it.

    python3 python/kernels_bench.py [--threads 2] [--json]

`--json`: one JSON object on stdout instead of the table rows, which is how
`cargo run --release -p aeronav-models --example kernels_bench -- --torch PYTHON` runs this
script before and after its own figures, so that both columns come from the same minutes.

Opt-in: needs `torch` (about 5 GB with its CUDA libraries, SPEC section 7), which CI and the
README's commands do not install. The ViT is the same pre-norm encoder as models/src/vit.rs
(LN -> MHSA -> residual, LN -> MLP(GELU erf) -> residual, final LN, mean over tokens).
"""
import argparse
import json
import statistics
import sys
import time

try:
    import torch
    from torch import nn
except ImportError:  # torch is optional: say so instead of failing with a traceback
    sys.exit("torch is not installed; this benchmark is opt-in (pip install torch)")


class Layer(nn.Module):
    def __init__(self, d, heads, d_ff):
        super().__init__()
        self.ln1, self.ln2 = nn.LayerNorm(d), nn.LayerNorm(d)
        self.attn = nn.MultiheadAttention(d, heads, batch_first=True)
        self.fc1, self.fc2 = nn.Linear(d, d_ff), nn.Linear(d_ff, d)

    def forward(self, x):
        h = self.ln1(x)
        x = x + self.attn(h, h, h, need_weights=False)[0]
        return x + self.fc2(nn.functional.gelu(self.fc1(self.ln2(x))))


class Vit(nn.Module):
    def __init__(self, d, layers, heads, d_ff):
        super().__init__()
        self.layers = nn.ModuleList(Layer(d, heads, d_ff) for _ in range(layers))
        self.ln_f = nn.LayerNorm(d)

    def forward(self, x):
        for layer in self.layers:
            x = layer(x)
        return self.ln_f(x).mean(1)


def median_ms(reps, f):
    f()
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        f()
        times.append((time.perf_counter() - t) * 1e3)
    return statistics.median(times)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--reps", type=int, default=11)
    ap.add_argument("--json", action="store_true", help="one JSON object on stdout")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)

    small = Vit(64, 2, 4, 128)
    opt = torch.optim.AdamW(small.parameters())
    x = torch.randn(256, 50, 64)

    def step():
        opt.zero_grad()
        small(x).pow(2).mean().backward()
        opt.step()

    train = median_ms(5, step) / 256
    with torch.no_grad():
        one = torch.randn(1, 50, 64)
        fwd_small = median_ms(args.reps * 20, lambda: small(one))
        paper = Vit(256, 6, 8, 1024)
        pone = torch.randn(1, 186, 256)
        fwd_paper = median_ms(args.reps, lambda: paper(pone))
    if args.json:
        figures = {
            "torch": torch.__version__,
            "threads": args.threads,
            "cpu_capability": torch.backends.cpu.get_cpu_capability(),
            "train_step_ms_per_sample": train,
            "small_forward_ms": fwd_small,
            "paper_forward_ms": fwd_paper,
        }
        print(json.dumps(figures))
        return
    print(f"torch {torch.__version__}, {args.threads} threads, ms")
    print(f"| small ViT train step per sample (batch 256, 50 tokens) | {train:.3f} |")
    print(f"| small ViT forward, batch 1 (50 tokens) | {fwd_small:.3f} |")
    print(f"| paper ViT forward, batch 1 (186 tokens) | {fwd_paper:.3f} |")


if __name__ == "__main__":
    main()
