"""TrackGrasp's perception latency (``detection_latency``): detections arrive as late as the config says."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import mobimanip  # noqa: F401  (registers the envs)
from mobimanip.envs.config import ConfigError, DetectionConfig

EXACT = {"obs_mode": "detection", "detection_jitter_px": 0.0, "detection_miss_prob": 0.0,
         "detection_contrast_scale": 0.0, "object_speed": 0.2, "motion": "conveyor", "target": "cube"}
STEP = 0.05  # s: TrackGrasp-v0's control period


def detections(steps: int, seed: int = 2, **kwargs) -> tuple[np.ndarray, gym.Env]:
    env = gym.make("mobimanip/TrackGrasp-v0", **EXACT, **kwargs)
    obs, _ = env.reset(seed=seed)
    rows = [obs["detection"]]
    still = np.zeros(env.action_space.shape, np.float32)
    still[-1] = 1.0  # the gripper open
    for _ in range(steps):
        obs, *_ = env.step(still)
        rows.append(obs["detection"])
    return np.array(rows, float), env


def test_a_latency_of_whole_steps_delivers_the_detection_of_that_many_steps_ago():
    prompt, _ = detections(12)
    late, env = detections(12, detection_latency=0.1)
    assert env.unwrapped.frame_delay_steps == 2 and env.unwrapped.frame_substep is None
    assert prompt[:, 5].all()  # the cube stays in view throughout
    np.testing.assert_array_equal(late[2:], prompt[:-2])
    np.testing.assert_array_equal(late[:2], prompt[[0, 0]])  # before two steps have passed: the first frame


def test_the_measured_lag_is_the_configured_latency_in_control_steps():
    """The camera-to-policy latency of the paper's set-up: a RealSense frame (33 ms) plus SSD300's inference
    (22 ms), 55 ms, taken at the nearest physics substep (54.2 ms). Fitting the delayed box centres to the prompt
    ones shifted by a lag gives that lag, 1.08 control steps (at 384 px the boxes' pixel steps bias the fit by
    under 0.02 steps; at 128 px by 0.1)."""
    steps = 24
    prompt, _ = detections(steps, camera_size=(384, 384))
    late, env = detections(steps, detection_latency=0.055, camera_size=(384, 384))
    assert env.unwrapped.detection_latency == pytest.approx(13 / 240)
    t = np.arange(steps + 1)
    centres = prompt[:, :2]
    assert np.ptp(centres, axis=0).max() > 100  # px: the cube crosses a good part of the view
    lags = np.arange(0.5, 2.0, 0.01)
    fit = [np.mean([(np.interp(t[4:] - lag, t, centres[:, i]) - late[4:, i]) ** 2 for i in (0, 1)]) for lag in lags]
    measured = lags[int(np.argmin(fit))]
    assert measured == pytest.approx(env.unwrapped.detection_latency / STEP, abs=0.05)


def test_detection_latency_is_validated():
    with pytest.raises(ConfigError, match="latency"):
        DetectionConfig(latency=-0.01)


def test_delivered_frames_say_how_old_they_are():
    """``frame_age`` is the time stamp's age: the configured latency once frames flow, and at the start of an episode
    the age of the first frame, which stands in for older ones."""
    env = gym.make("mobimanip/TrackGrasp-v0", **EXACT, detection_latency=0.055)
    obs, _ = env.reset(seed=0)
    assert obs["frame_age"][0] == pytest.approx(0.0)
    still = np.zeros(env.action_space.shape, np.float32)
    ages = []
    for _ in range(5):
        obs, *_ = env.step(still)
        ages.append(float(obs["frame_age"][0]))
    assert ages[0] == pytest.approx(STEP, abs=1e-6)  # the first frame, one step on
    np.testing.assert_allclose(ages[1:], 13 / 240, atol=1e-6)
    assert env.observation_space.contains(obs)
    assert "frame_age" not in gym.make("mobimanip/TrackGrasp-v0", obs_mode="detection").observation_space.spaces
