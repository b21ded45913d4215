"""Lidar timing (motion distortion, latency) and odometry at its own rate, each measured against its model."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import mobimanip  # noqa: F401  (registers the envs)
from mobimanip.envs.config import ConfigError, LidarConfig, OdometryConfig
from mobimanip.geometry import wrap_angle

EXACT = {"reflector_range_noise": 0.0, "reflector_bearing_noise": 0.0, "lidar_range_noise": 0.0,
         "slip_std": (0.0, 0.0), "odometry_alphas": (0.0, 0.0, 0.0, 0.0)}
SCAN = 0.125  # s: Localization-v0's step, one NAV350 rotation


def rollout(actions: list[np.ndarray], seed: int = 4, **kwargs) -> tuple[list[dict], list[dict], gym.Env]:
    env = gym.make("mobimanip/Localization-v0", **EXACT, **kwargs)
    obs, info = env.reset(seed=seed)
    observations, infos = [obs], [info]
    for action in actions:
        obs, _, terminated, truncated, info = env.step(action)
        assert not (terminated or truncated)
        observations.append(obs)
        infos.append(info)
    return observations, infos, env


def returns(obs: dict) -> np.ndarray:
    n = int(obs["reflector_mask"].sum())
    return obs["reflectors"][:n].astype(float)


def swept_returns(env: gym.Env, start_pose: np.ndarray, end_pose: np.ndarray) -> np.ndarray:
    """What a scan taken while the base moved from ``start_pose`` to ``end_pose`` (map frame) shows of each post, by
    physics rather than by the sensor's code: the rotation passes the post at the fraction ``f`` of the scan where
    the post's bearing, seen from the pose ``f`` of the way, equals the beam angle ``angle_min + 2 pi f``; solved
    by fixed-point iteration. Rows ``(range, bearing)``, sorted by bearing."""
    sensing = env.unwrapped.sensing
    angle_min = sensing.lidar.angle_min
    origin_start, origin_end = (sensing.robot.lidar_origin(p)[:2] for p in (start_pose, end_pose))
    yaw_start, turn = float(start_pose[2]), float(wrap_angle(end_pose[2] - start_pose[2]))
    rows = []
    for post in np.asarray(env.unwrapped.world.reflector_positions, float):
        f = 1.0
        for _ in range(20):
            origin = origin_start + f * (origin_end - origin_start)
            bearing = float(wrap_angle(math.atan2(*(post - origin)[::-1]) - (yaw_start + f * turn)))
            f = float(np.mod(bearing - angle_min, 2 * math.pi) / (2 * math.pi))
        rows.append((float(np.hypot(*(post - origin))), bearing))
    return np.array(sorted(rows, key=lambda row: row[1]))


def nearest_rows(rows: np.ndarray, seen: np.ndarray) -> np.ndarray:
    """For each reported return (``seen``), the row of ``rows`` nearest in bearing."""
    return np.array([rows[int(np.argmin(np.abs(wrap_angle(rows[:, 1] - b))))] for _, b in seen])


@pytest.mark.parametrize(("action", "what"), [((0.0, 0.8), "turning"), ((0.4, 0.0), "driving")])
def test_a_scan_taken_while_moving_sees_each_post_from_where_the_scanner_was(action, what):
    """Each post's return is its range and bearing from the pose the scanner had when its rotation swept the post:
    the distortion of a scan, against the speed x scan period it comes from."""
    actions = [np.array(action, np.float32)] * 12
    still_obs, infos, env = rollout(actions)
    moving_obs, moving_infos, _ = rollout(actions, lidar_motion_distortion=True)
    assert moving_infos[-1]["true_pose"] == infos[-1]["true_pose"]  # what is seen changes, not the motion
    start, end = (np.asarray(infos[i]["true_pose"], float) for i in (-2, -1))
    seen, ideal = returns(moving_obs[-1]), returns(still_obs[-1])
    assert len(seen) == len(ideal) >= 3
    expected = nearest_rows(swept_returns(env, start, end), seen)
    np.testing.assert_allclose(seen[:, 0], expected[:, 0], atol=1e-3)  # m
    np.testing.assert_allclose(wrap_angle(seen[:, 1] - expected[:, 1]), 0.0, atol=5e-4)  # rad
    # the distortion itself is as large as the motion makes it: up to the whole step's turn or travel
    shift = np.abs(wrap_angle(seen[:, 1] - ideal[:, 1])) if what == "turning" else np.abs(seen[:, 0] - ideal[:, 0])
    step = abs(wrap_angle(end[2] - start[2])) if what == "turning" else float(np.hypot(*(end[:2] - start[:2])))
    assert step > 0.04 and 0.3 * step < shift.max() < 1.3 * step
    # without distortion, every post from the end pose (the helper's own check: no motion, no sweep)
    np.testing.assert_allclose(ideal, nearest_rows(swept_returns(env, end, end), ideal), atol=1e-6)


def test_latency_delivers_the_scan_of_a_step_ago_and_says_how_old():
    actions = [np.array([0.3, 0.4], np.float32)] * 8
    prompt, _, _ = rollout(actions)
    late, _, env = rollout(actions, lidar_latency=0.1)  # under one rotation: delivered with the next scan
    assert env.unwrapped.sensing.latency_scans == 1
    for k in range(1, len(actions) + 1):
        for key in ("lidar", "reflectors", "reflector_mask"):
            np.testing.assert_array_equal(late[k][key], prompt[k - 1][key])
        np.testing.assert_array_equal(late[k]["odometry"], prompt[k]["odometry"])  # odometry is not late
        assert late[k]["data_age"][0] == pytest.approx(SCAN)
    np.testing.assert_array_equal(late[0]["lidar"], prompt[0]["lidar"])  # at reset, the standing robot's first scan
    assert "data_age" not in prompt[0]
    assert env.observation_space.contains(late[-1])


def test_odometry_at_its_own_rate_is_the_latest_ticks():
    """At 50 Hz the odometry handed over with a scan at t is that of the tick floor(50 t) / 50, up to 20 ms old,
    the base's track between steps interpolated."""
    actions = [np.array([0.3, 0.5], np.float32)] * 8
    synced, _, _ = rollout(actions)
    ticked, _, _ = rollout(actions, odometry_rate=50.0)
    for k in range(1, len(actions) + 1):
        t = k * SCAN
        tick = math.floor(t * 50 + 1e-9) / 50
        age = t - tick
        assert ticked[k]["data_age"][1] == pytest.approx(age, abs=1e-6)
        assert 0 <= age < 0.02
        f = (tick - (k - 1) * SCAN) / SCAN
        p0, p1 = (synced[j]["odometry"].astype(float) for j in (k - 1, k))
        expected = np.r_[p0[:2] + f * (p1[:2] - p0[:2]), p0[2] + f * wrap_angle(p1[2] - p0[2])]
        np.testing.assert_allclose(ticked[k]["odometry"], expected, atol=1e-6)
        np.testing.assert_array_equal(ticked[k]["lidar"], synced[k]["lidar"])
    assert len({round(float(o["data_age"][1]), 6) for o in ticked[1:]}) > 2  # the tick's phase drifts


def test_timing_configs_reject_bad_values():
    with pytest.raises(ConfigError, match="latency"):
        LidarConfig(latency=-0.1)
    with pytest.raises(ConfigError, match="motion_distortion"):
        LidarConfig(motion_distortion="yes")
    with pytest.raises(ConfigError, match="rate_hz"):
        OdometryConfig(rate_hz=-1.0)


def test_lidar_info_publishes_the_beams_time_increment():
    env = gym.make("mobimanip/Localization-v0", lidar_motion_distortion=True)
    info = env.unwrapped.sensing.lidar_info()
    assert info.time_increment == pytest.approx(SCAN / info.num_beams)
    assert gym.make("mobimanip/Localization-v0").unwrapped.sensing.lidar_info().time_increment == 0.0
