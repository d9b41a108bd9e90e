"""The flight software's decision step from Python: the same flight stack as
the Rust SIL executive, command for command."""

from pathlib import Path

import numpy as np
import pytest

import aeronav

EPISODE = {"preset": "train", "faults": ["blackout"], "max_steps": 240}


def test_py_012_python_flight_loop_matches_the_rust_executive():
    env = aeronav.make(**EPISODE)
    ep = aeronav.fly_episode(env, aeronav.FlightSoftware("mpc-fdir"), seed=11)
    ref = aeronav.rust_fly("mpc-fdir", 11, **EPISODE)
    ours = np.array([d["command"] for d in ep["decisions"]], dtype=np.float32)
    theirs = np.frombuffer(ref["commands"], dtype="<f4").reshape(-1, 6)
    assert ours.shape == theirs.shape and len(ours) > 0
    # Bit for bit: the same frames through the same stack.
    assert ours.tobytes() == theirs.tobytes()
    assert [d["mode"] for d in ep["decisions"]] == ref["modes"]
    assert ep["outcome"] == ref["outcome"]
    assert ep["total_reward"] == pytest.approx(ref["total_reward"], rel=1e-6)


def test_py_013_decision_carries_mode_scores_and_a_finite_command():
    env = aeronav.make(**EPISODE)
    fs = aeronav.FlightSoftware("mpc-fdir")
    assert fs.method == "mpc-fdir"
    env.reset(seed=2)
    fs.reset(env)
    modes = set()
    for _ in range(40):
        d = fs.step(env)
        assert len(d["command"]) == 6 and np.all(np.isfinite(d["command"]))
        assert np.all(np.abs(d["command"]) <= 1.0)
        assert len(d["channel_scores"]) == 4 and d["tau"] > 0
        modes.add(d["mode"])
        env.step(d["command"])
    # Boot hands over to the nominal policy on a healthy start.
    assert "Nominal" in modes


def test_py_014_flight_software_errors_are_python_exceptions(tmp_path, monkeypatch):
    with pytest.raises(aeronav.InvalidConfigError, match="unknown method"):
        aeronav.FlightSoftware("no-such-method")
    env = aeronav.make(**EPISODE)
    env.reset(seed=1)
    missing = aeronav.FlightSoftware("ta-ppo", weights_dir=str(tmp_path))
    with pytest.raises(aeronav.AeroNavError, match="aeronav train") as raised:
        missing.reset(env)
    # The error names the folder searched and how to name another.
    assert str(tmp_path) in str(raised.value)
    assert "AERONAV_WEIGHTS_DIR" in str(raised.value)
    # Without weights_dir, $AERONAV_WEIGHTS_DIR names the folder.
    monkeypatch.setenv("AERONAV_WEIGHTS_DIR", str(tmp_path / "elsewhere"))
    with pytest.raises(aeronav.AeroNavError, match="elsewhere"):
        aeronav.FlightSoftware("ta-ppo").reset(env)
    fs = aeronav.FlightSoftware("mpc")
    with pytest.raises(aeronav.NotResetError):
        fs.step(env)
    fs.reset(env)
    fs.step(env)
    with pytest.raises(aeronav.AeroNavError, match="step the env first"):
        fs.step(env)
    with pytest.raises(TypeError):
        fs.step(object())


def test_py_020_shipped_weights_fly_from_any_folder(tmp_path, monkeypatch):
    # The wheel carries the shipped weights, so a script in any folder flies them.
    monkeypatch.delenv("AERONAV_WEIGHTS_DIR", raising=False)
    monkeypatch.chdir(tmp_path)
    packaged = aeronav.resolve_weights_dir()
    assert packaged == str(aeronav.flight.PACKAGED_WEIGHTS)
    repo = Path(__file__).resolve().parents[3] / "models" / "weights"
    for name in ("ta-ppo.safetensors", "ta-ppo.calibration.json", "sac-cnn.safetensors"):
        assert (Path(packaged) / name).read_bytes() == (repo / name).read_bytes(), name
    env = aeronav.make(**EPISODE)
    env.reset(seed=3)
    fs = aeronav.FlightSoftware("ta-ppo")
    fs.reset(env)
    d = fs.step(env)
    assert len(d["command"]) == 6 and np.all(np.isfinite(d["command"]))
    # An explicit folder, then $AERONAV_WEIGHTS_DIR, take precedence over the packaged one.
    monkeypatch.setenv("AERONAV_WEIGHTS_DIR", "from-env")
    assert aeronav.resolve_weights_dir() == "from-env"
    assert aeronav.resolve_weights_dir(tmp_path) == str(tmp_path)
