"""A CleanRL-style single-file PPO (continuous actions) on the native ``AeroNavVectorEnv``.

Opt-in (PyTorch is several GB; the test suite runs it only where torch is installed):

    python/aeronav/run_tests.sh                      # builds and installs aeronav into target/pyenv
    target/pyenv/bin/pip install torch
    target/pyenv/bin/python python/aeronav/examples/cleanrl_ppo.py --iterations 50

One file, CleanRL's ``ppo_continuous_action.py`` shape: a Gaussian MLP actor and an MLP critic
over the ICD frame and the LiDAR grid (the camera is left out to keep the MLP small), GAE,
clipped surrogate, value loss, entropy bonus, one Adam over both. The curriculum is pushed to
every copy each iteration (``envs.set_training_timesteps``). It prints one JSON line per
iteration. A short budget shows the loop, not the paper's result.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch
from torch import nn

import aeronav


def flat(obs: dict) -> torch.Tensor:
    """The observation dict, every entry but the camera, as one float vector per copy."""
    parts = [np.asarray(obs[k], dtype=np.float32).reshape(len(obs[k]), -1) for k in sorted(obs)]
    return torch.from_numpy(np.concatenate(parts, axis=1))


class Agent(nn.Module):
    def __init__(self, obs_dim: int, act_dim: int = 6, hidden: int = 64):
        super().__init__()
        self.critic = nn.Sequential(
            nn.Linear(obs_dim, hidden), nn.Tanh(), nn.Linear(hidden, hidden), nn.Tanh(), nn.Linear(hidden, 1)
        )
        self.actor_mean = nn.Sequential(
            nn.Linear(obs_dim, hidden), nn.Tanh(), nn.Linear(hidden, hidden), nn.Tanh(), nn.Linear(hidden, act_dim)
        )
        self.actor_logstd = nn.Parameter(torch.full((1, act_dim), -0.5))

    def value(self, x):
        return self.critic(x).squeeze(-1)

    def act(self, x, action=None):
        mean = self.actor_mean(x)
        dist = torch.distributions.Normal(mean, self.actor_logstd.expand_as(mean).exp())
        if action is None:
            action = dist.sample()
        return action, dist.log_prob(action).sum(-1), dist.entropy().sum(-1), self.value(x)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--num-envs", type=int, default=4)
    p.add_argument("--num-steps", type=int, default=128, help="rollout length per copy")
    p.add_argument("--iterations", type=int, default=50)
    p.add_argument("--max-steps", type=int, default=400, help="steps per episode (20 Hz)")
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--gamma", type=float, default=0.99)
    p.add_argument("--gae-lambda", type=float, default=0.95)
    p.add_argument("--epochs", type=int, default=4)
    p.add_argument("--minibatches", type=int, default=4)
    p.add_argument("--clip", type=float, default=0.2)
    p.add_argument("--ent-coef", type=float, default=0.01)
    p.add_argument("--vf-coef", type=float, default=0.5)
    p.add_argument("--max-grad-norm", type=float, default=0.5)
    p.add_argument("--seed", type=int, default=1)
    args = p.parse_args()
    torch.manual_seed(args.seed)
    torch.set_num_threads(1)

    envs = aeronav.make_vec(args.num_envs, preset="train", max_steps=args.max_steps, camera=False)
    obs, _ = envs.reset(seed=args.seed)
    x = flat(obs)
    agent = Agent(x.shape[1])
    opt = torch.optim.Adam(agent.parameters(), lr=args.lr, eps=1e-5)
    n, t_len = args.num_envs, args.num_steps
    xs = torch.zeros((t_len, n, x.shape[1]))
    acts, logps = torch.zeros((t_len, n, 6)), torch.zeros((t_len, n))
    rews, dones, vals = torch.zeros((t_len, n)), torch.zeros((t_len, n)), torch.zeros((t_len, n))
    done = torch.zeros(n)
    step, returns_seen, running = 0, [], np.zeros(n)
    for it in range(args.iterations):
        envs.set_training_timesteps(step)
        for t in range(t_len):
            xs[t], dones[t] = x, done
            with torch.no_grad():
                a, logp, _, v = agent.act(x)
            acts[t], logps[t], vals[t] = a, logp, v
            obs, r, term, trunc, info = envs.step(a.clamp(-1.0, 1.0).numpy())
            rews[t] = torch.as_tensor(r, dtype=torch.float32)
            done = torch.as_tensor(term | trunc, dtype=torch.float32)
            x = flat(obs)
            step += n
            # The vector env autoresets on the step after an episode ends ("next step" mode).
            running += np.asarray(r)
            for i in np.flatnonzero(term | trunc):
                returns_seen.append(float(running[i]))
                running[i] = 0.0
        with torch.no_grad():
            next_v = agent.value(x)
            adv, last = torch.zeros_like(rews), torch.zeros(n)
            for t in reversed(range(t_len)):
                nv = next_v if t == t_len - 1 else vals[t + 1]
                nd = done if t == t_len - 1 else dones[t + 1]
                delta = rews[t] + args.gamma * nv * (1 - nd) - vals[t]
                last = delta + args.gamma * args.gae_lambda * (1 - nd) * last
                adv[t] = last
            ret = adv + vals
        b = lambda z: z.reshape((t_len * n,) + z.shape[2:])  # noqa: E731
        bx, ba, blp, badv, bret = b(xs), b(acts), b(logps), b(adv), b(ret)
        size = t_len * n
        mb = size // args.minibatches
        for _ in range(args.epochs):
            for idx in torch.randperm(size).split(mb):
                _, newlogp, ent, newv = agent.act(bx[idx], ba[idx])
                ratio = (newlogp - blp[idx]).exp()
                a_n = (badv[idx] - badv[idx].mean()) / (badv[idx].std() + 1e-8)
                pg = torch.max(-a_n * ratio, -a_n * ratio.clamp(1 - args.clip, 1 + args.clip)).mean()
                v_loss = 0.5 * ((newv - bret[idx]) ** 2).mean()
                loss = pg - args.ent_coef * ent.mean() + args.vf_coef * v_loss
                opt.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(agent.parameters(), args.max_grad_norm)
                opt.step()
        print(json.dumps({
            "iteration": it,
            "timesteps": step,
            "policy_loss": pg.item(),
            "value_loss": v_loss.item(),
            "mean_return_last_10": float(np.mean(returns_seen[-10:])) if returns_seen else None,
        }), flush=True)


if __name__ == "__main__":
    main()
