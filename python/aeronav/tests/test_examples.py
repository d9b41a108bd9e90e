"""The opt-in examples: run where their framework is installed, skipped with the reason elsewhere."""

import json
import math
import pathlib
import subprocess
import sys

import pytest

EXAMPLES = pathlib.Path(__file__).resolve().parent.parent / "examples"


def test_py_017_cleanrl_example_trains_on_the_native_vector_env():
    """PY-017: the CleanRL-style PPO example runs its iterations on the native vector env with
    the curriculum pushed each iteration, finite losses, one JSON line per iteration."""
    pytest.importorskip("torch", reason="the CleanRL-style example needs torch (opt-in: pip install torch)")
    out = subprocess.run(
        [sys.executable, str(EXAMPLES / "cleanrl_ppo.py"), "--iterations", "2", "--num-steps", "32",
         "--num-envs", "2", "--max-steps", "40"],
        capture_output=True, text=True, timeout=300, check=True,
    )
    rows = [json.loads(line) for line in out.stdout.splitlines() if line.startswith("{")]
    assert [r["iteration"] for r in rows] == [0, 1]
    assert [r["timesteps"] for r in rows] == [64, 128]
    assert all(math.isfinite(r["policy_loss"]) and math.isfinite(r["value_loss"]) for r in rows)
    # Episodes of 40 steps end within the 64 steps per copy: returns were seen.
    assert rows[1]["mean_return_last_10"] is not None
