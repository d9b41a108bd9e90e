"""Steps per second through the Python binding against the Rust environment, in one run.

    python -m aeronav.bench [--steps 3000] [--paper-steps 300] [--write-docs docs/python.md]

Every row steps the same plant with the same action sequence (a smooth sweep of the whole box,
the formula of ``rust_bench``), resetting with the next seed when an episode ends. Each figure is
the best of ``--repeats`` runs, taken round-robin over the paths (the machine is shared; the best
run is the least disturbed one).
``--write-docs`` replaces the table between the ``bench:start`` / ``bench:end`` markers.
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import time

import gymnasium
import numpy as np

import aeronav


def bench_action(k: int) -> np.ndarray:
    return (np.sin(0.05 * k + np.arange(6)).astype(np.float32) * np.float32(0.5))


def run_rust(steps: int, preset: str) -> float:
    r = aeronav.rust_bench(steps, seed=0, preset=preset)
    return r["steps"] / r["seconds"]


def run_env(steps: int, preset: str, **kw) -> float:
    env = aeronav.make(preset=preset, **kw)
    acts = [bench_action(k) for k in range(steps)]
    t0 = time.perf_counter()
    env.reset(seed=0)
    episodes = 1
    for a in acts:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset(seed=episodes)
            episodes += 1
    return steps / (time.perf_counter() - t0)


def run_vec(steps: int, preset: str, n: int, native: bool) -> float:
    """Aggregate env steps per second of an n-copy vector env (autoreset on)."""
    if native:
        envs = aeronav.make_vec(n, preset=preset)
    else:
        envs = gymnasium.vector.SyncVectorEnv(
            [lambda: aeronav.make(preset=preset) for _ in range(n)]
        )
    batches = max(1, steps // n)
    acts = [np.stack([bench_action(k)] * n) for k in range(batches)]
    t0 = time.perf_counter()
    envs.reset(seed=0)
    for a in acts:
        envs.step(a)
    return batches * n / (time.perf_counter() - t0)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=3000, help="steps per run, train preset")
    p.add_argument("--paper-steps", type=int, default=300, help="steps per run, paper preset")
    p.add_argument("--num-envs", type=int, default=4)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--write-docs", metavar="PATH")
    args = p.parse_args()
    if min(args.steps, args.paper_steps, args.num_envs, args.repeats) < 1:
        p.error("--steps, --paper-steps, --num-envs and --repeats must be >= 1")

    n, r = args.num_envs, args.repeats
    rows = []
    for preset, steps in [("train", args.steps), ("paper", args.paper_steps)]:
        cases = [
            ("Rust `Env::step` (no Python)", lambda: run_rust(steps, preset)),
            ("`AeroNavEnv.step`, full observation", lambda: run_env(steps, preset)),
            (
                "`AeroNavEnv.step`, no camera in the observation",
                lambda: run_env(steps, preset, camera=False),
            ),
            (
                f"`SyncVectorEnv` of {n} `AeroNavEnv`",
                lambda: run_vec(steps, preset, n, native=False),
            ),
            (
                f"`AeroNavVectorEnv({n})` (rayon, GIL released)",
                lambda: run_vec(steps, preset, n, native=True),
            ),
        ]
        # Round-robin repeats, so a burst of load from elsewhere hits every path alike.
        best = [0.0] * len(cases)
        for _ in range(r):
            for i, (_, fn) in enumerate(cases):
                best[i] = max(best[i], fn())
        for (name, _), sps in zip(cases, best):
            rows.append(f"| {preset} | {name} | {sps:,.0f} | {sps / best[0]:.2f} |")
            print(rows[-1], flush=True)

    cpu = f"{os.cpu_count()} CPUs, {platform.processor() or platform.machine()}"
    load = ", load average {:.1f} at the end".format(os.getloadavg()[0])
    table = "\n".join(
        [
            f"Measured by `python -m aeronav.bench --steps {args.steps} --paper-steps "
            f"{args.paper_steps} --num-envs {n} --repeats {r}` ({cpu}, release build, "
            f"Python {platform.python_version()}{load}); best of {r} round-robin runs.",
            "",
            "| preset | path | env steps/s | vs Rust |",
            "|---|---|---:|---:|",
            *rows,
        ]
    )
    print(table)
    if args.write_docs:
        with open(args.write_docs, encoding="utf-8") as f:
            doc = f.read()
        new, count = re.subn(
            r"(<!-- bench:start -->\n).*?(\n<!-- bench:end -->)",
            lambda m: m.group(1) + table + m.group(2),
            doc,
            flags=re.S,
        )
        if count != 1:
            raise SystemExit(f"{args.write_docs}: no bench:start/bench:end markers")
        with open(args.write_docs, "w", encoding="utf-8") as f:
            f.write(new)


if __name__ == "__main__":
    main()
