"""Trains Stable-Baselines3 PPO on AeroNav-v0 for a short budget and evaluates it with our metrics.

Opt-in (Stable-Baselines3 pulls PyTorch, several GB; `tests/test_examples.py` runs it only where it
is installed, PY-018):

    python/aeronav/run_tests.sh                      # builds and installs aeronav into target/pyenv
    target/pyenv/bin/pip install "stable-baselines3==2.9.2"
    target/pyenv/bin/python python/aeronav/examples/train_ppo.py --timesteps 20000

The observation is the ICD frame plus the LiDAR voxel grid (the camera is left out to keep an MLP
policy small: SB3's MultiInputPolicy flattens non-uint8 Box entries). Episodes are shortened
to --max-steps so a short budget sees whole episodes; the reward is equation (4) unchanged.
A budget this short does not learn to reach the goal; it shows the loop, not the paper's result.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

import aeronav
from aeronav.metrics import evaluate


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--timesteps", type=int, default=20_000)
    p.add_argument("--num-envs", type=int, default=4)
    p.add_argument("--max-steps", type=int, default=400, help="steps per episode (20 Hz)")
    p.add_argument("--eval-episodes", type=int, default=20)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--save", default="target/ppo_aeronav.zip")
    args = p.parse_args()

    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    kw = dict(preset="train", max_steps=args.max_steps, camera=False)
    train_env = make_vec_env(
        lambda: aeronav.make("AeroNav-v0", **kw), n_envs=args.num_envs, seed=args.seed
    )
    model = PPO("MultiInputPolicy", train_env, n_steps=256, batch_size=256, seed=args.seed, verbose=1)
    model.learn(total_timesteps=args.timesteps)
    model.save(args.save)

    # Held-out seeds, the evaluation fault protocol (one scheduled event, no per-step blackouts).
    eval_env = aeronav.make("AeroNav-v0", **{**kw, "faults": "evaluation"})

    def policy(obs):
        action, _ = model.predict(obs, deterministic=True)
        return action

    def zero(_obs):
        return np.zeros(6, dtype=np.float32)

    seed0 = 1_000_000 + args.seed
    results = {
        "ppo": evaluate(eval_env, policy, args.eval_episodes, seed=seed0),
        "zero_thrust": evaluate(eval_env, zero, args.eval_episodes, seed=seed0),
    }
    print(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
