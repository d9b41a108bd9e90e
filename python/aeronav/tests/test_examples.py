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


def test_py_018_sb3_example_trains_and_evaluates():
    """PY-018: the Stable-Baselines3 example trains its budget and evaluates PPO and the
    zero-thrust baseline with the package's metrics."""
    pytest.importorskip(
        "stable_baselines3",
        reason="the SB3 example needs stable-baselines3 and torch (opt-in: pip install stable-baselines3==2.9.2)",
    )
    out = subprocess.run(
        [sys.executable, str(EXAMPLES / "train_ppo.py"), "--timesteps", "512", "--num-envs", "2",
         "--max-steps", "40", "--eval-episodes", "2", "--save", "/tmp/aeronav-sb3-test.zip"],
        capture_output=True, text=True, timeout=300, check=True,
    )
    results = json.loads(out.stdout[out.stdout.index("{\n"):])
    assert set(results) == {"ppo", "zero_thrust"}
    assert all(r["episodes"] == 2 and r["mean_length"] == 40.0 for r in results.values())


def test_py_019_rllib_env_creator_flattens_and_ppo_runs_where_ray_is():
    """PY-019: the RLlib example's env creator gives one flat Box observation (what RLlib's
    default encoder takes) that steps like the Dict env; where Ray is installed, PPO runs two
    iterations on it."""
    sys.path.insert(0, str(EXAMPLES))
    try:
        import gymnasium as gym
        from rllib_ppo import ENV_CONFIG, make_env
    finally:
        sys.path.pop(0)
    env = make_env(ENV_CONFIG)
    assert isinstance(env.observation_space, gym.spaces.Box) and len(env.observation_space.shape) == 1
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    obs, *_ = env.step(env.action_space.sample())
    assert obs.shape == env.observation_space.shape

    pytest.importorskip("ray.rllib", reason="the RLlib run needs ray[rllib] and torch (opt-in: pip install 'ray[rllib]==2.60.0')")
    out = subprocess.run(
        [sys.executable, str(EXAMPLES / "rllib_ppo.py"), "--iterations", "2"],
        capture_output=True, text=True, timeout=600, check=True,
    )
    rows = [json.loads(line) for line in out.stdout.splitlines() if line.startswith("{")]
    assert [r["iteration"] for r in rows] == [0, 1]
    assert [r["env_steps"] for r in rows] == [400, 800]
