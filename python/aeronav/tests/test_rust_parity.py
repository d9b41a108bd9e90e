"""The same seed gives the same trajectory through the Python binding and in Rust alone."""

import numpy as np
import pytest

import aeronav
from conftest import bits


def python_rollout(seed, actions, **kw):
    env = aeronav.make(**kw)
    obs, _ = env.reset(seed=seed)
    rows = {k: [v.copy()] for k, v in obs.items()}
    rew, term, trunc, pos = [], [], [], []
    for a in actions:
        obs, r, te, tr, info = env.step(a)
        for k, v in obs.items():
            rows[k].append(v.copy())
        rew.append(r)
        term.append(te)
        trunc.append(tr)
        pos.append(info["truth"]["position_m"])
        if te or tr:
            break
    return {k: np.stack(v) for k, v in rows.items()}, rew, term, trunc, pos


@pytest.mark.parametrize(
    "seed,kw",
    [
        (0, {"preset": "train"}),
        (2**40 + 17, {"preset": "train", "faults": "evaluation", "max_steps": 30}),
        (5, {"preset": "paper", "faults": ["multi"], "randomize": False}),
    ],
)
def test_py_003_same_seed_same_trajectory_in_python_and_rust(seed, kw, actions):
    acts = actions[:40]
    obs, rew, term, trunc, pos = python_rollout(seed, acts, **kw)
    raw = aeronav.rust_rollout(seed, acts.tobytes(), **kw)
    n = raw["steps"]
    assert n == len(rew) == min(len(acts), kw.get("max_steps", 10**9))
    for key, arr in obs.items():
        rust = np.frombuffer(raw[key], dtype="<f4").reshape(arr.shape)
        assert np.array_equal(bits(arr), bits(rust)), key
    assert np.array_equal(bits(np.array(rew)), bits(np.frombuffer(raw["reward"], "<f4")))
    assert term == raw["terminated"] and trunc == raw["truncated"]
    rust_pos = np.frombuffer(raw["position"], "<f4").reshape(-1, 3)
    assert np.array_equal(bits(np.array(pos)), bits(rust_pos))
    # The vehicle moved, so the comparison covered real dynamics.
    assert np.linalg.norm(rust_pos[-1] - rust_pos[0]) > 0.0


def test_py_003_different_seed_different_trajectory(actions):
    a = aeronav.rust_rollout(1, actions[:10].tobytes(), camera=False)
    b = aeronav.rust_rollout(2, actions[:10].tobytes(), camera=False)
    assert a["frame"] != b["frame"] and a["lidar"] != b["lidar"]


def test_py_003_rust_bench_runs_the_requested_steps():
    r = aeronav.rust_bench(50, seed=0, max_steps=20)
    assert r["steps"] == 50 and r["episodes"] == 3 and r["seconds"] > 0.0
