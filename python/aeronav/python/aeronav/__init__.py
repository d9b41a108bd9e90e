"""AeroNav-Sim, the rapier3d debris-field plant of the AeroNav flight core, for Python.

``aeronav.make("AeroNav-v0", preset="train", faults="training")`` returns a ``gymnasium.Env``;
``aeronav.make_vec(n, ...)`` a batched ``gymnasium.vector.VectorEnv`` stepping the copies in
parallel in Rust. ``aeronav.FlightSoftware(method)`` is the flight software's decision step
(the SIL's flight stack, shipped weights included). The env is also registered with Gymnasium as ``"AeroNav-v0"``, so
``gymnasium.make`` and ``gymnasium.make_vec`` work too. See ``docs/python.md``.
"""

import gymnasium

from aeronav._aeronav import (
    ACTION_DIM,
    FRAME_FIELDS,
    TELEMETRY_COLUMNS,
    AeroNavError,
    EpisodeOverError,
    InvalidConfigError,
    NonFiniteActionError,
    NotResetError,
    rust_bench,
    rust_rollout,
)
from aeronav.env import AeroNavEnv
from aeronav.flight import (
    FlightSoftware,
    fly_episode,
    resolve_weights_dir,
    rust_fly,
    write_replay,
    write_telemetry,
)
from aeronav.vector import AeroNavVectorEnv

ENV_ID = "AeroNav-v0"

__all__ = [
    "ACTION_DIM",
    "ENV_ID",
    "FRAME_FIELDS",
    "TELEMETRY_COLUMNS",
    "AeroNavEnv",
    "AeroNavError",
    "AeroNavVectorEnv",
    "EpisodeOverError",
    "FlightSoftware",
    "InvalidConfigError",
    "NonFiniteActionError",
    "NotResetError",
    "make",
    "make_vec",
    "resolve_weights_dir",
    "fly_episode",
    "rust_bench",
    "rust_fly",
    "rust_rollout",
    "write_replay",
    "write_telemetry",
]


def make(env_id: str = ENV_ID, **kwargs) -> AeroNavEnv:
    """The environment ``env_id`` (only ``"AeroNav-v0"``) with ``AeroNavEnv``'s keyword options."""
    if env_id != ENV_ID:
        raise InvalidConfigError(f"unknown environment {env_id!r}; expected {ENV_ID!r}")
    return AeroNavEnv(**kwargs)


def make_vec(num_envs: int, env_id: str = ENV_ID, **kwargs) -> AeroNavVectorEnv:
    """``num_envs`` copies stepped in parallel in Rust (``AeroNavVectorEnv``)."""
    if env_id != ENV_ID:
        raise InvalidConfigError(f"unknown environment {env_id!r}; expected {ENV_ID!r}")
    return AeroNavVectorEnv(num_envs, **kwargs)


if ENV_ID not in gymnasium.registry:
    gymnasium.register(
        id=ENV_ID,
        entry_point="aeronav.env:AeroNavEnv",
        vector_entry_point="aeronav.vector:AeroNavVectorEnv",
    )
