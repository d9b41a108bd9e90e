"""RLlib PPO on AeroNav-v0: the env registered with its Dict observation flattened to one Box.

RLlib's default encoders take a Box, not this env's Dict (the ICD frame and the LiDAR voxel grid),
so the env creator wraps the env in Gymnasium's `FlattenObservation`. Opt-in (Ray pulls PyTorch):

    target/pyenv/bin/pip install "ray[rllib]==2.60.0" torch
    target/pyenv/bin/python python/aeronav/examples/rllib_ppo.py --iterations 2

On a cluster, `--address auto` joins it and `--runners` / `--envs-per-runner` size the sampling
(docs/python.md); each node needs the aeronav wheel in the job's runtime_env.
"""

from __future__ import annotations

import argparse
import json

from gymnasium.wrappers import FlattenObservation

import aeronav

ENV_CONFIG = {"preset": "train", "faults": "training", "camera": False}


def make_env(cfg: dict):
    """The env creator RLlib calls on each runner: AeroNav-v0 with its observation flattened."""
    return FlattenObservation(aeronav.make("AeroNav-v0", **cfg))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--iterations", type=int, default=2)
    p.add_argument("--runners", type=int, default=1, help="env runners (processes)")
    p.add_argument("--envs-per-runner", type=int, default=2)
    p.add_argument("--batch", type=int, default=400, help="train batch per learner, env steps")
    p.add_argument("--address", default=None, help="a Ray cluster to join (e.g. auto)")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()

    import ray
    from ray import tune
    from ray.rllib.algorithms.ppo import PPOConfig

    if args.address:
        ray.init(address=args.address)
    else:
        ray.init(num_cpus=max(2, args.runners + 1), include_dashboard=False, log_to_driver=False)
    tune.register_env("AeroNav-v0", make_env)
    config = (
        PPOConfig()
        .environment("AeroNav-v0", env_config=ENV_CONFIG)
        .env_runners(
            num_env_runners=args.runners,
            num_envs_per_env_runner=args.envs_per_runner,
            num_cpus_per_env_runner=1,
        )
        .training(
            train_batch_size_per_learner=args.batch,
            minibatch_size=max(1, args.batch // 4),
            num_epochs=1,
            gamma=0.99,
            lambda_=0.95,
        )
        .debugging(seed=args.seed)
    )
    algo = config.build_algo()
    for i in range(args.iterations):
        result = algo.train()
        runners = result["env_runners"]
        print(json.dumps({
            "iteration": i,
            "env_steps": runners["num_env_steps_sampled_lifetime"],
            "episode_return_mean": runners.get("episode_return_mean"),
        }), flush=True)
    algo.stop()
    ray.shutdown()


if __name__ == "__main__":
    main()
