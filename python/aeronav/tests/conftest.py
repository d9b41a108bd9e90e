"""Shared helpers: small episodes (train preset) so the whole suite runs in seconds."""

import numpy as np
import pytest


@pytest.fixture
def actions():
    """A reproducible sequence of actions covering the whole box."""
    rng = np.random.default_rng(1234)
    return rng.uniform(-1.0, 1.0, size=(60, 6)).astype(np.float32)


def bits(a: np.ndarray) -> np.ndarray:
    """The float32 bit patterns, so equality is bit for bit (and NaN-safe)."""
    return np.ascontiguousarray(a, dtype=np.float32).view(np.uint32)
