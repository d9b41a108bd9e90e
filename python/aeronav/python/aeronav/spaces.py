"""Observation and action spaces, and the bytes-to-array views, shared by both env classes."""

import numpy as np
from gymnasium import spaces

from aeronav._aeronav import ACTION_DIM, FRAME_FIELDS, LIDAR_GRID_DIMS

FRAME_LOW = np.array([lo for _, lo, _ in FRAME_FIELDS], dtype=np.float32)
FRAME_HIGH = np.array([hi for _, _, hi in FRAME_FIELDS], dtype=np.float32)
LIDAR_SHAPE = tuple(LIDAR_GRID_DIMS)
# Hit counts are u16 in the plant.
LIDAR_MAX = 65535.0


def action_space() -> spaces.Box:
    """Normalized ``[f_x, f_y, f_z, tau_x, tau_y, tau_z]`` in [-1, 1] (body frame)."""
    return spaces.Box(-1.0, 1.0, shape=(ACTION_DIM,), dtype=np.float32)


def observation_space(
    lidar: bool, camera: bool, camera_shape: tuple[int, int], max_depth_m: float
) -> spaces.Dict:
    """``frame`` (the ICD SensorFrame, 20 floats, see FRAME_FIELDS), ``lidar`` (32x32x8 hit
    counts) and ``camera`` (HxWx4: r, g, b in [0, 1], depth in metres, 0 for no return)."""
    d = {"frame": spaces.Box(FRAME_LOW, FRAME_HIGH, dtype=np.float32)}
    if lidar:
        d["lidar"] = spaces.Box(0.0, LIDAR_MAX, shape=LIDAR_SHAPE, dtype=np.float32)
    if camera:
        h, w = camera_shape
        high = np.broadcast_to(
            np.array([1.0, 1.0, 1.0, max_depth_m], dtype=np.float32), (h, w, 4)
        ).copy()
        d["camera"] = spaces.Box(np.zeros_like(high), high, dtype=np.float32)
    return spaces.Dict(d)


def view_obs(raw: dict, space: spaces.Dict, batch: int | None = None) -> dict:
    """NumPy views (no copy) of the extension's ``f32`` bytes in the space's shapes."""
    lead = () if batch is None else (batch,)
    return {
        k: np.frombuffer(raw[k], dtype="<f4").reshape(lead + space[k].shape)
        for k in space.spaces
    }


def as_action(action) -> list[float]:
    """One action as 6 floats; the shape is checked here, finiteness by the plant."""
    a = np.asarray(action, dtype=np.float32)
    if a.shape != (ACTION_DIM,):
        raise ValueError(f"action has shape {a.shape}, expected ({ACTION_DIM},)")
    return a.tolist()
