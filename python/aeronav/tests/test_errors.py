"""Bad inputs from Python become clear exceptions, never a crash, and leave the state alone."""

import math

import numpy as np
import pytest

import aeronav


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("index", [0, 5])
def test_py_005_non_finite_action_raises_value_error_and_changes_nothing(bad, index, actions):
    env, ref = aeronav.make(), aeronav.make()
    env.reset(seed=21)
    ref.reset(seed=21)
    env.step(actions[0])
    ref.step(actions[0])
    a = actions[1].copy()
    a[index] = bad
    with pytest.raises(aeronav.NonFiniteActionError, match=f"component {index} is not finite"):
        env.step(a)
    assert issubclass(aeronav.NonFiniteActionError, ValueError)
    # The rejected step was not taken: the next step matches a run that never saw it.
    o1, r1, *_ = env.step(actions[1])
    o2, r2, *_ = ref.step(actions[1])
    assert r1 == r2 and np.array_equal(o1["frame"], o2["frame"])


def test_py_005_wrong_shape_and_lifecycle_errors(actions):
    env = aeronav.make(max_steps=3)
    with pytest.raises(aeronav.NotResetError):
        env.step(actions[0])
    env.reset(seed=1)
    for bad in [np.zeros(5), np.zeros((2, 6)), []]:
        with pytest.raises(ValueError, match="shape"):
            env.step(bad)
    with pytest.raises(ValueError):
        env.step(["a"] * 6)
    for a in actions[:2]:
        assert env.step(a)[3] is False
    _, _, term, trunc, _ = env.step(actions[2])
    assert trunc and not term
    with pytest.raises(aeronav.EpisodeOverError):
        env.step(actions[3])
    assert issubclass(aeronav.EpisodeOverError, aeronav.AeroNavError)
    env.reset(seed=2)
    env.step(actions[3])


def test_py_005_out_of_range_action_is_clipped_not_rejected(actions):
    env = aeronav.make()
    env.reset(seed=4)
    _, _, _, _, info = env.step(np.full(6, 3.0, dtype=np.float32))
    assert info["action_clipped"] and info["reward_terms"]["energy"] == pytest.approx(6.0)
