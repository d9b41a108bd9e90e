"""The Gymnasium environment: API conformance, observation layout, seeding, render, info."""

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import aeronav
from aeronav import FRAME_FIELDS

FIELD = {name: i for i, (name, _, _) in enumerate(FRAME_FIELDS)}


@pytest.mark.filterwarnings("ignore:.*infinity")
def test_py_001_check_env_passes():
    env = aeronav.make("AeroNav-v0", preset="train", render_mode="rgb_array", max_steps=50)
    assert isinstance(env, gymnasium.Env)
    assert isinstance(env.observation_space, gymnasium.spaces.Dict)
    assert all(isinstance(s, gymnasium.spaces.Box) for s in env.observation_space.values())
    assert isinstance(env.action_space, gymnasium.spaces.Box)
    assert env.action_space.shape == (6,)
    check_env(env)


@pytest.mark.filterwarnings("ignore:.*infinity")
def test_py_001_registered_with_gymnasium_make():
    env = gymnasium.make("AeroNav-v0", max_steps=20, render_mode="rgb_array", camera=False)
    check_env(env.unwrapped)
    obs, _ = env.reset(seed=1)
    assert set(obs) == {"frame", "lidar"}
    _, _, _, _, info = env.step(env.action_space.sample())
    assert info["step"] == 1


def test_py_002_observation_is_the_icd_frame_and_payloads(actions):
    # No per-step blackouts, so the LiDAR cadence below is the sensor's own.
    env = aeronav.make(preset="train", faults="evaluation")
    obs, info = env.reset(seed=7)
    assert obs in env.observation_space
    f = obs["frame"]
    start, goal = np.array(info["start_m"]), np.array(info["goal_m"])
    d0 = float(np.linalg.norm(goal - start))
    # A fresh beacon fix at t = 0 with sigma 0.1 m + 1 % of range: well inside 5 sigma.
    assert f[FIELD["beacon.fresh"]] == 1.0
    assert abs(f[FIELD["beacon.range_m"]] - d0) < 5 * (0.1 + 0.01 * d0)
    # The vehicle starts facing the goal within 20 degrees.
    assert abs(f[FIELD["beacon.azimuth_rad"]]) < np.radians(25)
    assert abs(np.linalg.norm(f[6:9]) - 1.0) < 1e-3
    assert obs["lidar"].sum() == f[FIELD["lidar_returns"]]
    for a in actions[:10]:
        obs, _, term, trunc, info = env.step(a)
        assert obs in env.observation_space
        assert obs["frame"][FIELD["beacon.fresh"]] == 0.0  # 1 Hz: no new fix within 10 steps
        assert not (term or trunc)
    # The train preset's LiDAR sweeps every other step.
    _, _, _, _, _ = env.step(actions[10])
    fresh = [env.step(a)[0]["frame"][FIELD["lidar_fresh"]] for a in actions[11:15]]
    assert sorted(fresh) == [0.0, 0.0, 1.0, 1.0]


def test_py_004_same_seed_same_episode_and_unseeded_resets_follow_np_random(actions):
    def run(env, seed):
        obs, info = env.reset(seed=seed)
        frames = [obs["frame"].copy()]
        for a in actions[:20]:
            frames.append(env.step(a)[0]["frame"].copy())
        return np.stack(frames), info

    a, b = aeronav.make(), aeronav.make()
    fa, ia = run(a, 11)
    fb, ib = run(b, 11)
    assert np.array_equal(fa.view(np.uint32), fb.view(np.uint32))
    assert ia["start_m"] == ib["start_m"] and ia["faults"] == ib["faults"]
    fc, _ = run(a, 12)
    assert not np.array_equal(fa, fc)
    # After reset(seed=s), unseeded resets draw their episode seeds from np_random: reproducible.
    a.reset(seed=99)
    b.reset(seed=99)
    sa = [a.reset()[1]["seed"] for _ in range(3)]
    sb = [b.reset()[1]["seed"] for _ in range(3)]
    assert sa == sb and len(set(sa)) == 3 and 99 not in sa


def test_py_006_render_is_the_camera_frame_as_uint8():
    env = aeronav.make(preset="train", render_mode="rgb_array")
    obs, _ = env.reset(seed=5)
    img = env.render()
    h, w = env.observation_space["camera"].shape[:2]
    assert img.dtype == np.uint8 and img.shape == (h, w, 3) == (80, 96, 3)
    expect = np.round(np.clip(obs["camera"][..., :3], 0, 1) * 255).astype(np.uint8)
    assert np.array_equal(img, expect)
    assert aeronav.make().render() is None  # no render_mode
    with pytest.raises(ValueError):
        aeronav.make(render_mode="human")


def test_py_007_info_has_fault_schedule_and_reward_terms(actions):
    env = aeronav.make(preset="train", faults=["bias"])
    _, info = env.reset(seed=3)
    (event,) = info["fault_schedule"]
    assert event["kind"] == "bias" and 10.0 <= event["onset_s"] <= 90.0
    assert event["components"][0]["channel"] == "imu"
    assert event["components"][0]["effect"] == "gyro_bias"
    for i, a in enumerate(actions[:5]):
        env.fault_switch = i == 2
        _, r, _, _, info = env.step(a)
        t = info["reward_terms"]
        assert info["fault_schedule"] == [event]
        assert r == t["total"]
        assert t["fault_switch"] == (1.0 if i == 2 else 0.0)
        assert t["energy"] == pytest.approx(float(np.sum(np.clip(a, -1, 1) ** 2)), rel=1e-5)
        weighted = 10 * t["delta_d_goal"] - 5 * t["c_obs"] - 0.1 * t["energy"] - 2 * t["fault_switch"]
        assert r == pytest.approx(weighted, abs=1e-5)
        assert env.fault_switch is False  # consumed by the step
    assert aeronav.make(faults="none").reset(seed=3)[1]["fault_schedule"] == []


def test_py_009_invalid_configuration_is_a_value_error():
    for kwargs in [
        {"preset": "bogus"},
        {"faults": ["nope"]},
        {"faults": "sometimes"},
        {"faults": []},
        {"max_steps": 0},
        {"noise_scale": 2.0},
        {"step_blackout_p": -0.5},
    ]:
        with pytest.raises(aeronav.InvalidConfigError):
            aeronav.make(**kwargs)
    assert issubclass(aeronav.InvalidConfigError, ValueError)
    with pytest.raises(aeronav.InvalidConfigError):
        aeronav.make("CartPole-v1")
    with pytest.raises(ValueError):
        aeronav.make().reset(seed=1, options={"bogus": 1})


def test_py_010_metrics_evaluate_matches_a_manual_rollout():
    from aeronav.metrics import evaluate

    env = aeronav.make(max_steps=12, faults="evaluation")

    def coast(_obs):
        return np.zeros(6, dtype=np.float32)

    m = evaluate(env, coast, episodes=3, seed=40)
    manual = []
    for s in (40, 41, 42):
        env.reset(seed=s)
        manual.append(sum(env.step(coast(None))[1] for _ in range(12)))
    assert m["mean_reward"] == pytest.approx(np.mean(manual), abs=1e-9)
    assert m["mean_length"] == 12 and m["episodes"] == 3
    # Coasting from rest for 0.6 s gets nowhere near a goal 90-110 m away.
    assert m["success_rate"] == 0.0 and m["mean_final_distance_m"] > 80.0
    with pytest.raises(ValueError):
        evaluate(env, coast, episodes=0)


def test_py_011_curriculum_sets_the_noise_scale_of_the_next_reset():
    env = aeronav.make()
    env.set_training_timesteps(0)
    assert env.reset(seed=1)[1]["params"]["noise_scale"] == pytest.approx(0.2)
    _, info = env.reset(seed=1, options={"training_timesteps": 250_000})
    assert info["params"]["noise_scale"] == pytest.approx(0.6)
    env.set_training_timesteps(10**7)
    assert env.reset(seed=1)[1]["params"]["noise_scale"] == pytest.approx(1.0)
    assert aeronav.make(noise_scale=0.5).reset(seed=1)[1]["params"]["noise_scale"] == 0.5
    with pytest.raises(ValueError):
        env.set_training_timesteps(-1)
