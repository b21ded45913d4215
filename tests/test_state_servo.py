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


def test_it_takes_over_from_states_another_policy_led_to():
    """DAgger's teacher must act well where the learner went: after 1.5 s of random arm motion (the policy watching
    but not acting), it still grasps and lifts the target."""
    env = gym.make(ENV_ID, obs_mode="state")
    try:
        policy = policies.make("state-servo", env)
        env.action_space.seed(0)
        obs, _ = env.reset(seed=1)
        q_start = obs["joint_pos"].copy()
        for step in range(400):
            action, _ = policy.predict(obs, episode_start=np.array([step == 0]))
            if step < 30:
                action = env.action_space.sample()
            obs, _, terminated, truncated, info = env.step(action)
            if step == 29:
                assert np.linalg.norm(obs["joint_pos"] - q_start) > 0.05  # the arm was led elsewhere
            if terminated or truncated:
                break
        assert info["is_success"], (info["target"], info["lift_height"])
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
