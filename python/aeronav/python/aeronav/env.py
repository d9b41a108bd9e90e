"""``AeroNavEnv``: one AeroNav-Sim plant as a ``gymnasium.Env``."""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np

from aeronav import spaces as sp
from aeronav._aeronav import RawEnv

# Options ``reset(options=...)`` understands.
_RESET_OPTIONS = {"training_timesteps"}


class _Curriculum:
    """What both envs share: the curriculum hook, and pickling as configuration + curriculum.

    The subclass holds its plant(s) in ``self._raw`` and its constructor's options in
    ``self._kwargs``.
    """

    _kwargs: dict
    _training_timesteps: int | None = None

    def set_training_timesteps(self, timesteps: int) -> None:
        """Sets the curriculum's noise scale, from this many training timesteps, for the next reset."""
        if timesteps < 0:
            raise ValueError("timesteps must be >= 0")
        self._raw.set_training_timesteps(int(timesteps))
        self._training_timesteps = int(timesteps)

    def __reduce__(self):
        return (_rebuild, (type(self), self._kwargs, self._training_timesteps))


class AeroNavEnv(_Curriculum, gymnasium.Env):
    """The rapier3d debris-field plant (``aeronav_sim::Env``) with Gymnasium's API.

    Keyword options (all validated in Rust; a bad one raises ``InvalidConfigError``, a
    ``ValueError``):

    - ``preset``: ``"train"`` (2 deg LiDAR, 96x80 camera at 10 Hz, training faults) or ``"paper"``
      (0.2 deg LiDAR, 192x160 camera at 20 Hz, evaluation faults).
    - ``faults``: ``None`` (the preset's), ``"training"``, ``"evaluation"``, ``"none"``, or a list
      of kinds from ``["blackout", "bias", "noise", "multi"]`` (one scheduled event of those).
    - ``randomize`` (domain randomization), ``max_steps`` (truncation; default 2,400 = 120 s),
      ``step_blackout_p``, ``noise_scale`` (curriculum factor in [0, 1]).
    - ``lidar``, ``camera``: include those payloads in the observation (default both).
    - ``render_mode``: ``None`` or ``"rgb_array"`` (the camera frame, uint8 HxWx3).

    The episode seed is the ``seed`` given to ``reset``; without one, the next seed is drawn from
    ``self.np_random``. Set ``fault_switch = True`` before a ``step`` to charge the reward's
    1_fault term for it (your fault module switched policy this cycle); it clears after the step.

    An env pickles as its configuration and curriculum (``AsyncVectorEnv`` with ``spawn`` or
    ``forkserver``, Ray): the copy is built afresh from them and starts with ``reset``; a running
    episode and ``np_random`` are not carried.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(
        self,
        preset: str = "train",
        faults: str | list[str] | None = None,
        randomize: bool = True,
        max_steps: int | None = None,
        step_blackout_p: float | None = None,
        noise_scale: float | None = None,
        lidar: bool = True,
        camera: bool = True,
        render_mode: str | None = None,
    ):
        self._kwargs = dict(
            preset=preset,
            faults=faults,
            randomize=randomize,
            max_steps=max_steps,
            step_blackout_p=step_blackout_p,
            noise_scale=noise_scale,
            lidar=lidar,
            camera=camera,
            render_mode=render_mode,
        )
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode={render_mode!r}: expected None or 'rgb_array'"
            )
        self._raw = RawEnv(
            preset,
            faults,
            randomize,
            max_steps,
            step_blackout_p,
            noise_scale,
            lidar,
            camera,
        )
        self.render_mode = render_mode
        self.observation_space = sp.observation_space(
            lidar, camera, self._raw.camera_shape, self._raw.max_depth_m
        )
        self.action_space = sp.action_space()
        self.fault_switch = False
        self._fault_schedule: list[dict] = []
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self._raw.dt_s)}

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict, dict]:
        super().reset(seed=seed)
        options = options or {}
        unknown = set(options) - _RESET_OPTIONS
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}")
        if "training_timesteps" in options:
            self.set_training_timesteps(int(options["training_timesteps"]))
        # The episode seed is the user's seed itself, so a Rust rollout of that seed matches.
        episode_seed = (
            seed if seed is not None else int(self.np_random.integers(0, 2**63))
        )
        raw_obs, info = self._raw.reset(episode_seed)
        self._fault_schedule = info["faults"]
        info["fault_schedule"] = self._fault_schedule
        self.fault_switch = False
        return sp.view_obs(raw_obs, self.observation_space), info

    def step(self, action) -> tuple[dict, float, bool, bool, dict]:
        raw_obs, reward, terminated, truncated, info = self._raw.step(
            sp.as_action(action), self.fault_switch
        )
        self.fault_switch = False
        info["fault_schedule"] = self._fault_schedule
        return (
            sp.view_obs(raw_obs, self.observation_space),
            float(reward),
            terminated,
            truncated,
            info,
        )

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        h, w = self._raw.camera_shape
        raw = self._raw.render_rgb()
        if raw is None:
            return np.zeros((h, w, 3), dtype=np.uint8)
        return np.frombuffer(raw, dtype=np.uint8).reshape(h, w, 3)

    @property
    def max_steps(self) -> int:
        return self._raw.max_steps


def _rebuild(cls, kwargs: dict, training_timesteps: int | None):
    """An env (single or vector) built afresh from its pickled configuration and curriculum."""
    env = cls(**kwargs)
    if training_timesteps is not None:
        env.set_training_timesteps(training_timesteps)
    return env
