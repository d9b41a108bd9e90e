"""Our evaluation metrics over seeded episodes, for any policy (an SB3 model, a scripted one)."""

from __future__ import annotations

from typing import Callable

import numpy as np

Policy = Callable[[dict], np.ndarray]


def evaluate(env, policy: Policy, episodes: int, seed: int = 0) -> dict[str, float]:
    """Runs ``episodes`` episodes with seeds ``seed, seed + 1, ...`` and returns success rate
    (goal reached within 0.5 m, no collision), collision and out-of-workspace rates, mean and
    standard deviation of the episode reward (equation (4) summed), mean episode length and mean
    final distance to the goal."""
    if episodes < 1:
        raise ValueError("episodes must be >= 1")
    returns, lengths, final_d = [], [], []
    success = collided = out = 0
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        total, n, info = 0.0, 0, {}
        done = False
        while not done:
            obs, r, term, trunc, info = env.step(policy(obs))
            total += r
            n += 1
            done = term or trunc
        returns.append(total)
        lengths.append(n)
        final_d.append(info["distance_to_goal_m"])
        success += bool(info["success"])
        collided += bool(info["collided"])
        out += bool(info["out_of_workspace"])
    return {
        "episodes": episodes,
        "success_rate": success / episodes,
        "collision_rate": collided / episodes,
        "out_of_workspace_rate": out / episodes,
        "mean_reward": float(np.mean(returns)),
        "std_reward": float(np.std(returns)),
        "mean_length": float(np.mean(lengths)),
        "mean_final_distance_m": float(np.mean(final_d)),
    }
