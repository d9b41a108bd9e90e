"""The vector environments: Gymnasium's SyncVectorEnv over the env, and the native batched one."""

import gymnasium
import numpy as np
import pytest

import aeronav
from conftest import bits

KW = {"preset": "train", "max_steps": 4, "camera": False}


def test_py_008_native_vector_env_equals_sync_vector_env_with_autoreset():
    n = 3
    sync = gymnasium.vector.SyncVectorEnv([lambda: aeronav.make(**KW) for _ in range(n)])
    native = aeronav.make_vec(n, **KW)
    assert native.observation_space == sync.observation_space
    assert native.action_space == sync.action_space
    o1, i1 = sync.reset(seed=10)
    o2, i2 = native.reset(seed=10)
    assert list(i2["seed"]) == [10, 11, 12] == list(i1["seed"])
    rng = np.random.default_rng(0)
    resets = 0
    for _ in range(11):  # crosses two autoresets (episodes of 4 steps)
        a = rng.uniform(-1, 1, size=(n, 6)).astype(np.float32)
        o1, r1, t1, tr1, i1 = sync.step(a)
        o2, r2, t2, tr2, i2 = native.step(a)
        for k in o1:
            assert np.array_equal(bits(o1[k]), bits(o2[k])), k
        assert np.array_equal(r1, r2)
        assert np.array_equal(t1, t2) and np.array_equal(tr1, tr2)
        resets += int("seed" in i2 and i2["_seed"].all())
        if "seed" in i2:
            assert list(i1["seed"][i1["_seed"]]) == list(i2["seed"][i2["_seed"]])
    assert resets == 2


def test_py_008_make_vec_through_gymnasium_and_nan_batch():
    envs = gymnasium.make_vec("AeroNav-v0", num_envs=2, vectorization_mode="vector_entry_point", **KW)
    assert isinstance(envs.unwrapped, aeronav.AeroNavVectorEnv)
    obs, _ = envs.reset(seed=0)
    assert obs["frame"].shape == (2, 20) and obs["lidar"].shape == (2, 32, 32, 8)
    a = np.zeros((2, 6), dtype=np.float32)
    a[1, 3] = np.nan
    with pytest.raises(aeronav.NonFiniteActionError, match="env 1"):
        envs.step(a)
    with pytest.raises(ValueError, match="shape"):
        envs.step(np.zeros((3, 6), dtype=np.float32))
    # The rejected batch moved nothing: both copies are still at step 0.
    _, _, _, _, info = envs.step(np.zeros((2, 6), dtype=np.float32))
    assert list(info["step"]) == [1, 1]
    sync = gymnasium.make_vec("AeroNav-v0", num_envs=2, vectorization_mode="sync", **KW)
    so, _ = sync.reset(seed=0)
    assert np.array_equal(so["frame"], obs["frame"])


def test_py_015_envs_pickle_as_their_configuration_and_curriculum():
    """PY-015: a pickled env (single or native vector) is rebuilt from its configuration and
    curriculum and flies the same episode from the same seed; a running episode is not carried."""
    import pickle

    env = aeronav.make(**KW)
    env.unwrapped.set_training_timesteps(250_000)
    copy = pickle.loads(pickle.dumps(env))
    o1, i1 = env.reset(seed=5)
    o2, i2 = copy.reset(seed=5)
    for k in o1:
        assert np.array_equal(bits(o1[k]), bits(o2[k])), k
    assert i2["params"]["noise_scale"] == pytest.approx(0.6) == i1["params"]["noise_scale"]
    vec = aeronav.make_vec(2, **KW)
    vec.set_training_timesteps(250_000)
    vcopy = pickle.loads(pickle.dumps(vec))
    assert vcopy.num_envs == 2
    v1, _ = vec.reset(seed=7)
    v2, _ = vcopy.reset(seed=7)
    for k in v1:
        assert np.array_equal(bits(v1[k]), bits(v2[k])), k


def test_py_016_native_vector_env_curriculum_equals_sync_call():
    """PY-016: the native vector env's curriculum hook sets every copy's noise scale for its next
    reset exactly as SyncVectorEnv.call("set_training_timesteps", t) does over the env."""
    n = 2
    sync = gymnasium.vector.SyncVectorEnv([lambda: aeronav.make(**KW) for _ in range(n)])
    native = aeronav.make_vec(n, **KW)
    sync.call("set_training_timesteps", 250_000)
    native.set_training_timesteps(250_000)
    o1, i1 = sync.reset(seed=3)
    o2, i2 = native.reset(seed=3)
    for k in o1:
        assert np.array_equal(bits(o1[k]), bits(o2[k])), k
    assert np.allclose(i2["params"]["noise_scale"], 0.6)
    assert np.array_equal(i1["params"]["noise_scale"], i2["params"]["noise_scale"])
    _, i3 = native.reset(seed=3, options={"training_timesteps": 10**7})
    assert np.allclose(i3["params"]["noise_scale"], 1.0)
    with pytest.raises(ValueError):
        native.set_training_timesteps(-1)
    with pytest.raises(ValueError):
        native.reset(options={"bogus": 1})
