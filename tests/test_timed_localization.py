"""Latency compensation and de-skewing around a localizer (mobimanip.classical.timed_localization)."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import mobimanip  # noqa: F401  (registers the envs)
from mobimanip import policies
from mobimanip.classical.localizers import Localizer
from mobimanip.classical.timed_localization import OdometryTrack, TimedLocalizer, deskew, relative_poses
from mobimanip.geometry import compose, unicycle_step


def test_the_odometry_track_interpolates_and_clamps():
    track = OdometryTrack()
    for k in range(5):
        track.add(0.1 * k, np.array([0.2 * k, 0.0, 0.1 * k]))
    np.testing.assert_allclose(track.at(0.15), [0.3, 0.0, 0.15])
    np.testing.assert_allclose(track.at(np.array([-1.0, 9.0])), [[0.0, 0.0, 0.0], [0.8, 0.0, 0.4]])


def test_deskew_puts_every_beam_where_the_end_pose_would_have_seen_it():
    """Beams cast from the poses of a turning, driving scanner, de-skewed with those poses, meet the same world
    points as beams cast from the end pose."""
    rng = np.random.default_rng(0)
    points = rng.uniform(-5, 5, (50, 2))
    end = np.array([0.3, -0.2, 0.4])
    beam_poses_world = np.array([unicycle_step(end, (-0.5, -1.0), 0.125 * (1 - f)) for f in np.linspace(0, 1, 50)])
    # the range and bearing each beam measured, from its own pose
    measured = []
    for pose_w, point in zip(beam_poses_world, points, strict=True):
        c, s = math.cos(pose_w[2]), math.sin(pose_w[2])
        d = point - pose_w[:2]
        measured.append((math.hypot(*d), math.atan2(-s * d[0] + c * d[1], c * d[0] + s * d[1])))
    measured = np.array(measured)
    ranges, bearings = deskew(measured[:, 0], measured[:, 1], relative_poses(end, beam_poses_world))
    c, s = math.cos(end[2]), math.sin(end[2])
    d = points - end[:2]
    np.testing.assert_allclose(ranges, np.hypot(d[:, 0], d[:, 1]), atol=1e-12)
    np.testing.assert_allclose(bearings, np.arctan2(-s * d[:, 0] + c * d[:, 1], c * d[:, 0] + s * d[:, 1]),
                               atol=1e-12)


class _OdometryPlusOffset(Localizer):
    """A stand-in localizer that knows the map-to-odom offset exactly: its estimate is the pose of the odometry
    it is handed."""

    name = "offset"

    def __init__(self, offset: np.ndarray) -> None:
        super().__init__()
        self.offset = offset
        self.seen: list[np.ndarray] = []

    def reset(self, initial_pose: np.ndarray) -> None:
        self.pose = np.asarray(initial_pose, float)

    def update(self, odometry, ranges, angles, returns):
        self.seen.append(np.asarray(odometry, float))
        self.pose = compose(self.offset, odometry)
        return self.pose


def test_the_estimate_is_carried_from_the_scans_time_to_now():
    """The inner localizer gets the odometry of the scan's time (0.125 s ago); the pose handed out is the pose now."""
    offset = np.array([1.0, 2.0, 0.3])
    inner = _OdometryPlusOffset(offset)
    timed = TimedLocalizer(inner, -math.pi, 0.0, 30.0)
    timed.reset(offset)
    odometry = np.zeros(3)
    for k in range(12):
        now = 0.125 * k
        pose = timed.update(now, odometry, 0.0, np.full(8, 30.0), np.linspace(-3, 3, 8), np.zeros((0, 2)), 0.125)
        np.testing.assert_allclose(pose, compose(offset, odometry), atol=1e-12)  # where the robot is now
        if k >= 1:
            np.testing.assert_allclose(inner.seen[-1], timed.track.at(now - 0.125), atol=1e-12)
        odometry = unicycle_step(odometry, (0.4, 0.6), 0.125)


@pytest.mark.parametrize("env_id", ["mobimanip/Localization-v0"])
def test_in_the_ideal_world_the_plus_filter_is_the_papers(env_id):
    """No time stamps and no skew: reflector-amcl-plus estimates what reflector-amcl does."""
    env = gym.make(env_id)
    plain, plus = policies.make("reflector-amcl", env), policies.make("reflector-amcl-plus", env)
    obs, _ = env.reset(seed=2)
    for k in range(20):
        start = np.array([k == 0])
        action, _ = plain.predict(obs, episode_start=start)
        plus.predict(obs, episode_start=start)
        np.testing.assert_allclose(plus.pose_estimate(), plain.pose_estimate(), atol=1e-9)
        obs, *_ = env.step(action)
    env.close()


def test_the_navigator_uses_the_time_stamps_of_the_papers_world():
    """Approach-v1 (late scans, the wheel drive, a built map): the navigator reaches the goal; it did not, 8-10
    degrees off, before its filter ran at the scans' own times (development seeds 0-2)."""
    env = gym.make("mobimanip/Approach-v1")
    navigator = policies.make("navigator", env)
    obs, info = env.reset(seed=0)
    done, k = False, 0
    while not done:
        action, _ = navigator.predict(obs, episode_start=np.array([k == 0]))
        obs, _, terminated, truncated, info = env.step(action)
        done, k = terminated or truncated, k + 1
    assert info["is_success"] and info["collision"] == "none"
    env.close()
