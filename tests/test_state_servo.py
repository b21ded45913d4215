"""``state-servo``: position-based servoing on TrackGrasp-v0's state observation, the teacher of learned agents."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import mobimanip  # noqa: F401  (registers the envs)
from mobimanip import policies
from mobimanip.policies.state_servo import StateServoParams

ENV_ID = "mobimanip/TrackGrasp-v0"


def _episode(env: gym.Env, policy, seed: int) -> dict:
    obs, info = env.reset(seed=seed)
    policy.reset()
    start = True
    while True:
        action, _ = policy.predict(obs, episode_start=np.array([start]))
        start = False
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            return info


@pytest.mark.parametrize("control", ["ee_twist", "joint_velocity"])
def test_it_grasps_and_lifts_the_moving_target(control):
    """Development seeds 0-2 (a cube, a stick, a bottle at 0.05 m/s); the stick is taller than the fingers reach."""
    env = gym.make(ENV_ID, obs_mode="state", control=control)
    try:
        policy = policies.make("state-servo", env)
        infos = [_episode(env, policy, seed) for seed in (0, 1, 2)]
        assert all(i["is_success"] for i in infos), [(i["target"], i["lift_height"]) for i in infos]
        assert all(i["time"] < 10.0 for i in infos)  # well inside the 20 s limit
    finally:
        env.close()


def test_its_action_depends_on_the_observations_only():
    """Two policies fed the same observations act alike, whoever moved the arm: what a DAgger teacher needs."""
    env = gym.make(ENV_ID, obs_mode="state")
    try:
        a, b = policies.make("state-servo", env), policies.make("state-servo", env)
        obs, _ = env.reset(seed=4)
        rng = np.random.default_rng(0)
        for step in range(30):
            act_a, _ = a.predict(obs, episode_start=np.array([step == 0]))
            act_b, _ = b.predict(obs, episode_start=np.array([step == 0]))
            np.testing.assert_array_equal(act_a, act_b)
            obs, *_ = env.step(env.action_space.sample() if rng.random() < 0.5 else act_a)
    finally:
        env.close()


def test_it_needs_the_state_observation():
    env = gym.make(ENV_ID, obs_mode="detection")
    try:
        with pytest.raises(ValueError, match="obs_mode='state'"):
            policies.make("state-servo", env)
    finally:
        env.close()
    assert policies.required_env_kwargs("state-servo") == {"obs_mode": "state"}


@pytest.mark.parametrize(("field", "value"), [("gain", 0.0), ("close_radius", -0.01), ("velocity_smoothing", 1.5)])
def test_bad_settings_are_refused(field, value):
    with pytest.raises(ValueError, match=f"StateServoParams.{field}"):
        StateServoParams(**{field: value})
