"""Behaviour of mobimanip/TrackGraspGoal-v0: the goal-conditioned TrackGrasp for HER (panda-gym's interface)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import mobimanip  # noqa: F401
from mobimanip.envs import TrackGraspGoalEnv
from mobimanip.geometry import compose, inverse
from mobimanip.protocol import test_seeds

ENV_ID = "mobimanip/TrackGraspGoal-v0"
BASE_ID = "mobimanip/TrackGrasp-v0"
GOAL_KEYS = {"observation", "achieved_goal", "desired_goal"}


def _record(env: gym.Env, seed: int, steps: int) -> tuple[list[dict], list[float], list[dict]]:
    """``steps`` random steps from ``reset(seed=seed)`` (resetting after an episode's end): observations after each
    step, rewards, infos."""
    env.action_space.seed(seed)
    env.reset(seed=seed)
    observations, rewards, infos = [], [], []
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        observations.append(obs)
        rewards.append(reward)
        infos.append(info)
        if terminated or truncated:
            env.reset()
    return observations, rewards, infos


@pytest.mark.parametrize("obs_mode, size", [("state", 16), ("detection", 19)])
def test_the_observation_has_the_three_documented_entries(obs_mode: str, size: int) -> None:
    env = gym.make(ENV_ID, obs_mode=obs_mode)
    try:
        obs, _ = env.reset(seed=test_seeds(1)[0])
        space = env.observation_space
        assert isinstance(env.unwrapped, TrackGraspGoalEnv)
        assert set(obs) == set(space.spaces) == GOAL_KEYS
        assert space["observation"].shape == (size,)
        assert space["achieved_goal"].shape == space["desired_goal"].shape == (3,)
        assert all(obs[key].dtype == np.float32 and obs[key].shape == space[key].shape for key in GOAL_KEYS)
        assert space.contains(obs)
        parts = env.unwrapped.observation_parts
        assert [key for key, _ in parts[:3]] == ["joint_pos", "joint_vel", "gripper"]
        assert parts[-1][0] == ("target_cam" if obs_mode == "state" else "detection")
        assert parts[-1][1].stop == size
    finally:
        env.close()


@pytest.mark.parametrize("obs_mode", ["state", "detection"])
def test_observation_is_the_base_envs_flattened_and_nothing_else_changes(obs_mode: str) -> None:
    """No more ground truth than TrackGrasp-v0 gives in the mode (besides the goals); same dynamics and info."""
    seed = test_seeds(1, offset=1)[0]
    goal, base = gym.make(ENV_ID, obs_mode=obs_mode), gym.make(BASE_ID, obs_mode=obs_mode)
    try:
        goal.action_space.seed(seed)
        pairs = [(goal.reset(seed=seed), base.reset(seed=seed))]
        for _ in range(40):
            action = goal.action_space.sample()
            pairs.append((goal.step(action), base.step(action)))
        parts = goal.unwrapped.observation_parts
        for goal_result, base_result in pairs:
            goal_obs, base_obs = goal_result[0], base_result[0]
            assert set(base_obs) == {key for key, _ in parts}
            for key, where in parts:
                assert np.array_equal(goal_obs["observation"][where], base_obs[key].ravel())
            assert goal_result[-1] == base_result[-1]  # info, is_success included, keeps its meaning
            assert goal_result[2:-1] == base_result[2:-1]  # terminated, truncated
    finally:
        goal.close()
        base.close()


def test_goals_are_the_object_centre_and_the_lift_point_in_the_parked_base_frame() -> None:
    env = gym.make(ENV_ID)
    try:
        for seed in test_seeds(3, offset=2):
            obs, info = env.reset(seed=seed)
            x, y, _ = compose(inverse(np.array(info["true_pose"])), np.r_[info["target_position"][:2], 0.0])
            centre = np.array([x, y, info["target_position"][2]])
            np.testing.assert_allclose(obs["achieved_goal"], centre, atol=1e-6)
            lift = env.unwrapped.lift_height
            np.testing.assert_allclose(obs["desired_goal"] - obs["achieved_goal"], [0.0, 0.0, lift], atol=1e-6)
            assert info["lift_height"] == pytest.approx(0.0, abs=1e-3)  # standing on the desk at reset
            assert env.unwrapped.compute_reward(obs["achieved_goal"], obs["desired_goal"], info) == -1.0
    finally:
        env.close()


def test_compute_reward_is_the_distance_to_the_ray_above_the_desired_goal() -> None:
    env = gym.make(ENV_ID)
    dense = gym.make(ENV_ID, reward_type="dense", distance_threshold=0.03)
    try:
        inner, inner_dense = env.unwrapped, dense.unwrapped
        desired = np.array([0.7, -0.1, 0.5], np.float32)
        achieved = desired + np.array([[0.0, 0.0, 0.3],     # higher than asked: reached
                                       [0.0, 0.0, -0.019],  # within 2 cm below
                                       [0.0, 0.0, -0.05],   # resting: lift_height below
                                       [0.015, 0.0, 0.1],   # above, 1.5 cm aside
                                       [0.03, 0.04, 0.0]],  # 5 cm aside
                                      np.float32)
        goals = np.broadcast_to(desired, achieved.shape)
        np.testing.assert_array_equal(inner.compute_reward(achieved, goals, [{}] * 5), [0, 0, -1, 0, -1])
        np.testing.assert_allclose(inner_dense.compute_reward(achieved, goals, None),
                                   [0.0, -0.019, -0.05, -0.015, -0.05], atol=1e-6)
        single = inner.compute_reward(achieved[2], desired, {})
        assert isinstance(single, float) and single == -1.0
        assert inner_dense.distance_threshold == 0.03 and inner_dense.reward_type == "dense"
    finally:
        env.close()
        dense.close()


@pytest.mark.parametrize("reward_type", ["sparse", "dense"])
def test_compute_reward_equals_the_step_reward_on_recorded_transitions(reward_type: str) -> None:
    env = gym.make(ENV_ID, reward_type=reward_type, max_episode_steps=40)
    try:
        observations, rewards, infos = _record(env, test_seeds(1, offset=5)[0], 100)
        inner = env.unwrapped
        achieved = np.array([o["achieved_goal"] for o in observations])
        desired = np.array([o["desired_goal"] for o in observations])
        rewards = np.array(rewards)
        for info_batch in (np.array(infos), infos):  # SB3 passes an object array of dicts; a list works too
            batch = inner.compute_reward(achieved, desired, info_batch)
            assert batch.shape == (len(rewards),)
            np.testing.assert_array_equal(batch, rewards)
        for obs, reward, info in zip(observations, rewards, infos, strict=True):
            assert inner.compute_reward(obs["achieved_goal"], obs["desired_goal"], info) == reward
    finally:
        env.close()
    if reward_type == "dense":
        assert np.all(rewards < 0) and np.ptp(rewards) > 0  # a real signal, minus the distance in metres
    else:
        assert set(np.unique(rewards)) <= {-1.0, 0.0}


def test_same_seed_and_actions_give_the_same_goals_and_rewards() -> None:
    seed = test_seeds(1, offset=6)[0]
    a, b, c = gym.make(ENV_ID, reward_type="dense"), gym.make(ENV_ID, reward_type="dense"), gym.make(ENV_ID)
    try:
        run_a, run_b = _record(a, seed, 60), _record(b, seed, 60)
        other = c.reset(seed=seed + 1)[0]
    finally:
        a.close()
        b.close()
        c.close()
    assert run_a[1] == run_b[1] and run_a[2] == run_b[2]
    for x, y in zip(run_a[0], run_b[0], strict=True):
        assert all(np.array_equal(x[key], y[key]) for key in GOAL_KEYS)
    assert not np.array_equal(other["achieved_goal"], run_a[0][0]["achieved_goal"])


def test_the_reference_grasp_reaches_the_goal_and_every_success_step_has_reward_zero() -> None:
    """The ``ibvs`` grasp (on TrackGrasp-v0, in lockstep) lifts some 12 cm: above the goal, which counts."""
    from mobimanip import policies

    seed = test_seeds(1, offset=7)[0]
    goal = gym.make(ENV_ID, obs_mode="detection", object_speed=0.0)
    base = gym.make(BASE_ID, obs_mode="detection", object_speed=0.0)
    policy = policies.make("ibvs", base)
    try:
        obs, _ = base.reset(seed=seed)
        goal.reset(seed=seed)
        state, steps = None, []
        for _ in range(200):
            action, state = policy.predict(obs, state)
            obs, _, terminated, truncated, _ = base.step(action)
            steps.append(goal.step(action))
            if terminated or truncated:
                break
        inner = goal.unwrapped
        lift_needed = inner.lift_height - inner.distance_threshold
    finally:
        goal.close()
        base.close()
    rewards = np.array([s[1] for s in steps])
    lifts = np.array([s[-1]["lift_height"] for s in steps])
    assert steps[-1][-1]["is_success"] and steps[-1][2]
    assert all(s[1] == 0.0 for s in steps if s[-1]["is_success"])
    clear = np.abs(lifts - lift_needed) > 1e-4  # away from the float32 rounding at the threshold
    np.testing.assert_array_equal((rewards == 0.0)[clear], (lifts >= lift_needed)[clear])
    assert 0 < np.sum(rewards == 0.0) < len(rewards)


def test_her_replay_buffer_trains_tqc_on_it() -> None:
    """stable-baselines3's HerReplayBuffer with sb3-contrib's TQC: learns a few steps; its relabelled rewards are
    the env's compute_reward of the stored goals."""
    import torch
    from sb3_contrib import TQC
    from stable_baselines3 import HerReplayBuffer

    torch.set_num_threads(1)
    env = gym.make(ENV_ID, max_episode_steps=50)  # HER samples whole episodes only: end some before learning_starts
    try:
        model = TQC("MultiInputPolicy", env, replay_buffer_class=HerReplayBuffer,
                    replay_buffer_kwargs={"n_sampled_goal": 4, "goal_selection_strategy": "future"},
                    learning_starts=100, batch_size=64, buffer_size=1000, policy_kwargs={"net_arch": [32, 32]},
                    seed=test_seeds(1, offset=8)[0], device="cpu", verbose=0)
        model.learn(total_timesteps=300)
        assert model.num_timesteps == 300
        batch = model.replay_buffer.sample(256)
        achieved = batch.next_observations["achieved_goal"].numpy()
        desired = batch.next_observations["desired_goal"].numpy()
        rewards = batch.rewards.numpy().ravel()
        assert np.array_equal(rewards, env.unwrapped.compute_reward(achieved, desired, None).astype(np.float32))
        assert np.any(rewards == 0.0)  # relabelled goals: places the (slowly moving) object reached soon after
        action, _ = model.predict(env.reset(seed=0)[0], deterministic=True)
        assert env.action_space.contains(action)
    finally:
        env.close()


@pytest.mark.parametrize("kwargs, message", [
    ({"obs_mode": "rgbd"}, r"obs_mode .*must be one of \['state', 'detection'\] \(HER stores flat vectors.*got 'rgbd'"),
    ({"reward_type": "shaped"}, r"reward_type .*one of \['sparse', 'dense'\], got 'shaped'"),
    ({"distance_threshold": 0.0}, r"distance_threshold .*> 0 \(m\), got 0.0"),
    ({"distance_threshold": 0.05}, r"distance_threshold .*< lift_height = 0.05 \(m\).*got 0.05"),
    ({"lift_height": 0.01}, r"distance_threshold .*< lift_height = 0.01 \(m\).*got 0.02"),
    ({"goal": {"reward_typ": "dense"}}, r"unknown field 'reward_typ'.*did you mean 'reward_type'"),
])
def test_bad_kwargs_are_refused_with_a_clear_message(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        gym.make(ENV_ID, **kwargs)
