"""Behaviour of mobimanip/Localization-v0: the success criterion, collisions, sensing, base models."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import mobimanip
from mobimanip.geometry import wrap_angle

QUIET = {"initial_pose_std": (0, 0, 0), "odometry_alphas": (0, 0, 0, 0), "slip_std": (0, 0),
         "lidar_range_noise": 0.0, "reflector_range_noise": 0.0, "reflector_bearing_noise": 0.0}


def _stand_still(env: gym.Env, steps: int) -> tuple:
    for _ in range(steps):
        out = env.step(np.zeros(2, np.float32))
        if out[2] or out[3]:
            return out
    return out


def test_stopping_on_the_target_is_success_and_one_centimetre_off_is_not() -> None:
    target = (7.5, 4.0, 0.3)
    for offset, expected in ((0.0, True), (0.0105, True), (0.0115, False)):
        env = gym.make("mobimanip/Localization-v0", start=(7.5 + offset, 4.0, 0.3), target=target, **QUIET)
        env.reset(seed=0)
        _obs, _reward, terminated, truncated, info = _stand_still(env, 10)
        env.close()
        assert terminated and not truncated
        assert info["is_success"] is expected, offset
        assert info["position_error"] == pytest.approx(offset, abs=1e-9)


def test_heading_off_by_more_than_one_degree_fails() -> None:
    env = gym.make("mobimanip/Localization-v0", start=(7.5, 4.0, 0.3 + math.radians(1.05)), target=(7.5, 4.0, 0.3),
                   **QUIET)
    env.reset(seed=0)
    *_, info = _stand_still(env, 10)
    env.close()
    assert not info["is_success"] and info["heading_error"] == pytest.approx(math.radians(1.05), abs=1e-9)


def test_episode_ends_after_settle_steps_of_stillness_only() -> None:
    env = gym.make("mobimanip/Localization-v0", settle_steps=4, **QUIET)
    env.reset(seed=1)
    for _ in range(3):
        assert not env.step(np.zeros(2))[2]
    assert not env.step(np.array([0.1, 0.0]))[2]  # moving resets the count
    for _ in range(3):
        assert not env.step(np.zeros(2))[2]
    assert env.step(np.zeros(2))[2]
    env.close()


def test_driving_into_a_wall_is_a_collision_that_ends_the_episode() -> None:
    # Lobby south wall at y = 0 (thickness 0.15); face it from 1.5 m and drive.
    env = gym.make("mobimanip/Localization-v0", start=(6.5, 1.5, -math.pi / 2), target=(7.5, 4.0, 0.0), **QUIET)
    env.reset(seed=0)
    for _ in range(100):
        _obs, reward, terminated, _truncated, info = env.step(np.array([0.5, 0.0]))
        if terminated:
            break
    env.close()
    assert terminated and info["collision"] and not info["is_success"]
    assert reward < -0.5
    # The bumper stopped it with the chassis (half width 0.405 m forward) short of the wall face at 0.075 m.
    assert 0.075 + 0.405 - 0.07 < info["true_pose"][1] < 0.075 + 0.405 + 0.07


def test_front_beam_and_reflector_returns_match_the_geometry() -> None:
    env = gym.make("mobimanip/Localization-v0", start=(6.5, 1.5, -math.pi / 2), target=(7.5, 4.0, 0.0), **QUIET)
    obs, info = env.reset(seed=0)
    lidar = env.unwrapped.lidar
    front = int(np.argmin(np.abs(lidar.angles)))
    assert obs["lidar"][front] == pytest.approx(1.5 - 0.075, abs=1e-4)  # straight at the south wall face
    n = int(obs["reflector_mask"].sum())
    assert n == info["reflectors_visible"] >= 3
    landmarks = env.unwrapped.world.reflector_positions
    x, y, th = info["true_pose"]
    expected = sorted(
        (math.hypot(px - x, py - y), wrap_angle(math.atan2(py - y, px - x) - th))
        for px, py in landmarks
    )
    measured = sorted(map(tuple, obs["reflectors"][:n].astype(float)))
    assert all(any(abs(m[0] - e[0]) < 1e-4 and abs(m[1] - e[1]) < 1e-5 for e in expected) for m in measured)
    env.close()


def test_blackout_limits_visible_reflectors_during_the_interval() -> None:
    env = gym.make("mobimanip/Localization-v0", reflector_blackouts=[(0.5, 1.5, 2)], **QUIET)
    obs, _ = env.reset(seed=0)
    counts = [int(obs["reflector_mask"].sum())]
    for _ in range(16):
        obs, *_ = env.step(np.array([0.0, 0.2]))
        counts.append(int(obs["reflector_mask"].sum()))
    env.close()
    times = np.arange(17) * 0.125
    inside = (times >= 0.5) & (times < 1.5)
    assert max(np.array(counts)[inside]) <= 2
    assert min(np.array(counts)[~inside]) >= 3


def test_odometry_without_noise_tracks_the_true_motion_exactly() -> None:
    env = gym.make("mobimanip/Localization-v0", **QUIET)
    obs, info = env.reset(seed=4)
    start = np.array(info["true_pose"])
    for v, w in [(0.3, 0.0)] * 5 + [(0.2, 0.6)] * 8 + [(-0.1, -0.3)] * 4:
        obs, *_, info = env.step(np.array([v, w]))
    env.close()
    x, y, th = info["true_pose"]
    c, s = math.cos(start[2]), math.sin(start[2])
    dx, dy = x - start[0], y - start[1]
    expected = np.array([c * dx + s * dy, -s * dx + c * dy, wrap_angle(th - start[2])])
    np.testing.assert_allclose(obs["odometry"], expected, atol=2e-5)


@pytest.mark.parametrize("v", [0.3, -0.2])
def test_dynamic_base_drives_at_the_commanded_speed(v: float) -> None:
    env = gym.make("mobimanip/Localization-v0", base_model="dynamic", start=(3.0, 5.0, 0.0),
                   target=(7.5, 4.0, 0.0), **QUIET)
    _, info = env.reset(seed=0)
    x0 = info["true_pose"][0]
    for _ in range(24):  # 3 s, the first 0.3 s of it accelerating at 1 m/s^2
        *_, info = env.step(np.array([v, 0.0]))
    env.close()
    travelled = info["true_pose"][0] - x0
    assert travelled == pytest.approx(v * (3.0 - 0.5 * abs(v) / 1.0), rel=0.1)
    assert abs(info["true_pose"][1] - 5.0) < 0.05 and abs(info["true_pose"][2]) < 0.05


def test_random_starts_respect_regions_and_distance() -> None:
    env = gym.make("mobimanip/Localization-v0")
    sc = env.unwrapped.scenario
    for seed in range(30):
        _, info = env.reset(seed=seed)
        start, target = np.array(info["true_pose"]), env.unwrapped.target
        assert np.all(start[:2] >= sc.start_region.low) and np.all(start[:2] <= sc.start_region.high)
        assert np.all(target[:2] >= sc.work_area.low) and np.all(target[:2] <= sc.work_area.high)
        assert 1.5 <= info["position_error"] <= 8.0
    env.close()


@pytest.mark.parametrize("kwargs, message", [
    ({"control_dt": 0.0}, "control_dt"),
    ({"settle_steps": 0}, "settle_steps"),
    ({"start": (1.0, float("nan"), 0.0)}, "start"),
    ({"base_model": "hover"}, "base_model"),
    ({"lidar_beams": 0}, "num_beams"),
    ({"reflector_dropout": 2.0}, "reflector_dropout"),
    ({"reflector_blackouts": [(2.0, 1.0, 0)]}, "blackout"),
    ({"render_mode": "ascii"}, "render_mode"),
])
@pytest.mark.filterwarnings("ignore:.*not in the possible render_modes")
def test_bad_kwargs_raise_value_errors_that_name_them(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        gym.make("mobimanip/Localization-v0", **kwargs)


def test_prior_knowledge_files_exist_and_custom_scenarios_get_their_own(tmp_path) -> None:
    env = gym.make("mobimanip/Localization-v0")
    files = env.unwrapped.prior_knowledge()
    assert all(p.is_file() for p in files.values())  # they live as long as the env
    assert {"map_yaml", "landmarks", "robot_urdf", "lidar"} <= files.keys()
    env.close()
    custom = tmp_path / "lobby.yaml"
    custom.write_text(mobimanip.sim.scenario.DEFAULT_SCENARIO.read_text().replace("name: paper_lobby", "name: mine"))
    env = gym.make("mobimanip/Localization-v0", scenario=custom)
    files = env.unwrapped.prior_knowledge()
    assert files["map_yaml"].is_file() and "mobimanip_map_" in str(files["map_yaml"])
    env.close()
    assert not files["map_yaml"].exists()  # removed with the env
