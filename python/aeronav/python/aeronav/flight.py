"""The flight software's decision step from Python: the same flight stack ``aeronav sil`` flies.

``FlightSoftware("ta-ppo")`` loads the shipped weights (and the detector's calibration) from
``weights_dir`` (``resolve_weights_dir`` says which folder that is); each ``step(env)`` runs one 50 ms GNC cycle on the env's latest sensor frame
(navigation filter, fault module, pi_theta / pi_safe / MPC, the flight core's latch, mode manager
and actuator guard) and returns the guarded command with the mode and the anomaly scores. The
stack reads the plant's own frames in Rust, so a Python campaign flies exactly what the Rust SIL
flies (``tests/test_flight.py`` checks it command for command).
"""

from __future__ import annotations

import os
from pathlib import Path

from aeronav._aeronav import FlightSoftware as _RawFlightSoftware
from aeronav._aeronav import RawEnv
from aeronav._aeronav import rust_fly as _raw_rust_fly
from aeronav._aeronav import write_replay as _raw_write_replay
from aeronav._aeronav import write_telemetry as _raw_write_telemetry

#: The shipped weights, packaged in the wheel beside this file (in the source tree a link to the
#: repository's ``models/weights``).
PACKAGED_WEIGHTS = Path(__file__).resolve().parent / "weights"


def resolve_weights_dir(weights_dir: str | os.PathLike | None = None) -> str:
    """The folder the flight stack reads its weights from: ``weights_dir`` when given, else
    ``$AERONAV_WEIGHTS_DIR`` when set, else the weights packaged with ``aeronav``. The current
    directory plays no part, so a script flies the same weights from any folder."""
    if weights_dir is not None:
        return os.fspath(weights_dir)
    env = os.environ.get("AERONAV_WEIGHTS_DIR")
    if env:
        return env
    return os.fspath(PACKAGED_WEIGHTS)


def rust_fly(method: str, seed: int, weights_dir: str | os.PathLike | None = None, **kwargs) -> dict:
    """The Rust SIL executive flies one episode (``aeronav._aeronav.rust_fly``), with
    ``weights_dir`` resolved as ``FlightSoftware`` resolves it."""
    return _raw_rust_fly(method, seed, weights_dir=resolve_weights_dir(weights_dir), **kwargs)


def _raw_env(env) -> RawEnv:
    raw = getattr(getattr(env, "unwrapped", env), "_raw", env)
    if not isinstance(raw, RawEnv):
        raise TypeError(
            "expected an aeronav.make(...) environment (or its RawEnv), got "
            f"{type(env).__name__}"
        )
    return raw


def write_replay(
    method: str,
    seed: int,
    path: str | os.PathLike,
    weights_dir: str | os.PathLike | None = None,
    faults="evaluation",
    **kwargs,
) -> dict:
    """Flies ``method`` on ``seed`` with the Rust SIL executive and writes the episode to
    ``path`` as an MCAP file for Foxglove (docs/replay.md). The plant is the one ``make``
    describes with the same keywords (``preset``, ``faults``, ``randomize``, ``max_steps``), its
    faults by default the evaluation protocol's. Returns ``cycles``, ``outcome``, ``messages``
    and ``bytes``."""
    return _raw_write_replay(
        method,
        seed,
        os.fspath(path),
        weights_dir=resolve_weights_dir(weights_dir),
        faults=faults,
        **kwargs,
    )


def write_telemetry(
    method: str,
    seed: int,
    path: str | os.PathLike,
    weights_dir: str | os.PathLike | None = None,
    faults="evaluation",
    **kwargs,
) -> int:
    """Flies ``method`` on ``seed`` with the Rust SIL executive and writes its per-cycle
    telemetry to ``path`` as Parquet, the columns ``aeronav sil`` writes
    (``TELEMETRY_COLUMNS``); returns the number of cycles. The plant as for ``write_replay``."""
    return _raw_write_telemetry(
        method,
        seed,
        os.fspath(path),
        weights_dir=resolve_weights_dir(weights_dir),
        faults=faults,
        **kwargs,
    )


class FlightSoftware:
    """The flight stack of one method (``mpc``, ``mpc-fdir``, ``ppo-cnn``, ``ta-ppo``, ...).

    ``reset(env)`` after ``env.reset(...)`` boots the stack for that episode; ``step(env)`` once per
    env step returns a dict: ``command`` (6 floats to pass to ``env.step``), ``fault_switch``
    (set ``env.fault_switch`` to it before stepping, for the reward's 1_fault term), ``mode``,
    ``mode_changed``, ``score``, ``channel_scores``, ``tau``, ``latched``, ``policy_status``,
    ``mpc_status``, ``nav_valid``, ``obstacles``. Missing weights or calibration raise
    ``AeroNavError`` naming the command that makes them; an unknown method raises
    ``InvalidConfigError``.
    """

    def __init__(self, method: str, weights_dir: str | os.PathLike | None = None):
        # A missing file's error names the folder searched and how to name another.
        self._fs = _RawFlightSoftware(method, resolve_weights_dir(weights_dir))

    @property
    def method(self) -> str:
        return self._fs.method

    def reset(self, env) -> None:
        self._fs.reset(_raw_env(env))

    def step(self, env) -> dict:
        return self._fs.step(_raw_env(env))


def fly_episode(env, software: FlightSoftware, seed: int) -> dict:
    """Flies one episode of ``seed`` with ``software`` in the loop; returns the per-cycle
    decisions, the episode reward and how it ended (``success``, ``collision``,
    ``out_of_workspace`` or ``truncated``, named as the Rust SIL names them)."""
    env.reset(seed=seed)
    software.reset(env)
    decisions, total = [], 0.0
    while True:
        d = software.step(env)
        decisions.append(d)
        env.unwrapped.fault_switch = d["fault_switch"]
        _, r, term, trunc, info = env.step(d["command"])
        total += r
        if term or trunc:
            break
    if info["success"]:
        outcome = "success"
    elif info["collided"]:
        outcome = "collision"
    elif info["out_of_workspace"]:
        outcome = "out_of_workspace"
    else:
        outcome = "truncated"
    return {"decisions": decisions, "total_reward": total, "outcome": outcome}
