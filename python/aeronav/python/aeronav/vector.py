"""``AeroNavVectorEnv``: N plants stepped in parallel in Rust, as a ``gymnasium.vector.VectorEnv``.

It behaves like ``gymnasium.vector.SyncVectorEnv`` over ``AeroNavEnv`` (same seeds, same
"next step" autoreset, same per-copy seed streams: the tests check the trajectories are equal),
but one call crosses into Rust per batch step and the copies run on rayon threads without the GIL.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from aeronav import spaces as sp
from aeronav._aeronav import NonFiniteActionError, RawEnv, RawVecEnv
from aeronav.env import _Curriculum


class AeroNavVectorEnv(_Curriculum, VectorEnv):
    """``num_envs`` copies of ``AeroNavEnv`` (same keyword options, ``render_mode`` excepted).

    ``set_training_timesteps(t)`` (or ``reset(options={"training_timesteps": t})``) sets every
    copy's curriculum for its next reset, as ``SyncVectorEnv.call("set_training_timesteps", t)``
    does over ``AeroNavEnv``. It pickles as ``AeroNavEnv`` does: configuration and curriculum.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self,
        num_envs: int,
        preset: str = "train",
        faults: str | list[str] | None = None,
        randomize: bool = True,
        max_steps: int | None = None,
        step_blackout_p: float | None = None,
        noise_scale: float | None = None,
        lidar: bool = True,
        camera: bool = True,
        **_ignored: Any,
    ):
        self._kwargs = dict(
            num_envs=num_envs,
            preset=preset,
            faults=faults,
            randomize=randomize,
            max_steps=max_steps,
            step_blackout_p=step_blackout_p,
            noise_scale=noise_scale,
            lidar=lidar,
            camera=camera,
        )
        args = (preset, faults, randomize, max_steps, step_blackout_p, noise_scale)
        self._raw = RawVecEnv(int(num_envs), *args, lidar, camera)
        # A single plant only to read the camera geometry the configuration implies.
        probe = RawEnv(*args, lidar, camera)
        self.num_envs = self._raw.num_envs
        self.single_observation_space = sp.observation_space(
            lidar, camera, probe.camera_shape, probe.max_depth_m
        )
        self.single_action_space = sp.action_space()
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        # Per-copy generators, as each AeroNavEnv's np_random in a SyncVectorEnv.
        self._rngs: list[np.random.Generator | None] = [None] * self.num_envs
        self._autoreset = np.zeros(self.num_envs, dtype=np.bool_)
        self._fault_schedules: list[list] = [[] for _ in range(self.num_envs)]
        self.fault_switch = np.zeros(self.num_envs, dtype=np.bool_)

    def _episode_seed(self, i: int, seed: int | None) -> int:
        if seed is not None:
            self._rngs[i], _ = seeding.np_random(seed)
            return seed
        if self._rngs[i] is None:
            self._rngs[i], _ = seeding.np_random()
        return int(self._rngs[i].integers(0, 2**63))

    def _infos(self, raw_infos: list[dict]) -> dict:
        infos: dict = {}
        for i, info in enumerate(raw_infos):
            if "faults" in info:
                self._fault_schedules[i] = info["faults"]
            info["fault_schedule"] = self._fault_schedules[i]
            infos = self._add_info(infos, info, i)
        return infos

    def reset(
        self,
        *,
        seed: int | list[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[dict, dict]:
        super().reset(seed=seed if isinstance(seed, int) else None)
        options = options or {}
        unknown = set(options) - {"training_timesteps"}
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}")
        if "training_timesteps" in options:
            self.set_training_timesteps(int(options["training_timesteps"]))
        if seed is None:
            seeds = [None] * self.num_envs
        elif isinstance(seed, int):
            seeds = [seed + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"{len(seeds)} seeds for {self.num_envs} envs")
        episode_seeds = [self._episode_seed(i, s) for i, s in enumerate(seeds)]
        raw_obs, raw_infos = self._raw.reset(episode_seeds)
        self._autoreset[:] = False
        self.fault_switch[:] = False
        obs = sp.view_obs(raw_obs, self.single_observation_space, self.num_envs)
        return obs, self._infos(raw_infos)

    def step(self, actions) -> tuple[dict, np.ndarray, np.ndarray, np.ndarray, dict]:
        a = np.ascontiguousarray(actions, dtype="<f4")
        if a.shape != self.action_space.shape:
            raise ValueError(
                f"actions have shape {a.shape}, expected {self.action_space.shape}"
            )
        # Checked before any per-copy seed is drawn, so a rejected batch changes nothing.
        stepped = a[~self._autoreset]
        if not np.isfinite(stepped).all():
            bad = int(np.flatnonzero(~np.isfinite(a).all(axis=1) & ~self._autoreset)[0])
            raise NonFiniteActionError(f"env {bad}: action {a[bad].tolist()} is not finite")
        reset_seeds = [
            self._episode_seed(i, None) if self._autoreset[i] else None
            for i in range(self.num_envs)
        ]
        raw_obs, rew, term, trunc, raw_infos = self._raw.step(
            a.tobytes(), reset_seeds, self.fault_switch.tolist()
        )
        self.fault_switch[:] = False
        terminated = np.array(term, dtype=np.bool_)
        truncated = np.array(trunc, dtype=np.bool_)
        self._autoreset = terminated | truncated
        obs = sp.view_obs(raw_obs, self.single_observation_space, self.num_envs)
        return (
            obs,
            np.array(rew, dtype=np.float64),
            terminated,
            truncated,
            self._infos(raw_infos),
        )
