"""The ``ibvs`` and ``ibvs-predictive`` reference policies on TrackGrasp-v0 (paper Sec. 3.2.2)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import mobimanip  # noqa: F401
from mobimanip import policies
from mobimanip.classical.ibvs import pointing_down
from mobimanip.geometry import back_project


@pytest.fixture(scope="module")
def env():
    env = gym.make("mobimanip/TrackGrasp-v0", obs_mode="detection", control="joint_velocity", object_speed=0.0,
                   target="cube")
    yield env
    env.close()


def test_needs_the_detection_observation() -> None:
    env = gym.make("mobimanip/TrackGrasp-v0", obs_mode="state")
    try:
        with pytest.raises(ValueError, match="detection"):
            policies.make("ibvs", env)
    finally:
        env.close()


def test_nan_in_a_detection_raises_a_clear_error(env) -> None:
    policy = policies.make("ibvs", env)
    obs, _ = env.reset(seed=0)
    obs["detection"] = obs["detection"].copy()
    obs["detection"][4] = np.nan
    with pytest.raises(ValueError, match="NaN or inf at index 4"):
        policy.predict(obs)


def test_top_centre_moves_the_box_centre_to_the_far_end_of_a_tall_box(env) -> None:
    policy = policies.make("ibvs", env)
    cx, cy = policy.camera.K[0, 2], policy.camera.K[1, 2]
    # A box 20 px wide and 40 px high below the principal point: the top face is its lowest 20 px.
    np.testing.assert_allclose(policy.top_centre(np.array([cx, cy + 30, 20, 40])), [cx, cy + 40])
    np.testing.assert_allclose(policy.top_centre(np.array([cx, cy - 30, 20, 40])), [cx, cy - 40])
    # Right of the centre and wide: shifted right. A square box is left alone.
    np.testing.assert_allclose(policy.top_centre(np.array([cx + 30, cy, 40, 20])), [cx + 40, cy])
    np.testing.assert_allclose(policy.top_centre(np.array([cx + 5, cy + 30, 20, 20])), [cx + 5, cy + 30])


def test_the_paper_policy_stops_and_waits_while_the_target_is_lost(env) -> None:
    policy = policies.make("ibvs", env)
    obs, _ = env.reset(seed=0)
    obs["detection"] = np.zeros(6, np.float32)
    action, _ = policy.predict(obs, episode_start=np.array([True]))
    np.testing.assert_array_equal(action[:6], 0.0)
    assert action[6] == 1.0  # gripper open


def test_pointing_down_turns_the_optical_axis_vertical_and_keeps_the_heading() -> None:
    tilt = 0.25
    R = np.array([[0.0, -np.cos(tilt), np.sin(tilt)], [-1.0, 0.0, 0.0], [0.0, -np.sin(tilt), -np.cos(tilt)]])
    R = R[:, [1, 0, 2]] * np.array([1, 1, 1])  # any rotation matrix with a tilted z column
    R[:, 1] = np.cross(R[:, 2], R[:, 0])
    down = pointing_down(R)
    np.testing.assert_allclose(down[:, 2], [0.0, 0.0, -1.0], atol=1e-12)
    np.testing.assert_allclose(down @ down.T, np.eye(3), atol=1e-12)
    assert np.degrees(np.arccos(np.clip(np.dot(down[:, 0], R[:, 0]), -1, 1))) < 15.0


@pytest.mark.parametrize("name", ["ibvs", "ibvs-predictive"])
def test_grasps_and_lifts_a_standing_cube(env, name: str) -> None:
    """End to end from the desk view: tracked, approached, closed on and lifted 5 cm for 1 s."""
    policy = policies.make(name, env)
    obs, info = env.reset(seed=1)
    start = np.array([True])
    for _ in range(400):
        action, _ = policy.predict(obs, episode_start=start)
        start = np.array([False])
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    assert info["is_success"], f"{name}: phases {sorted(set(policy._states[0].history['phase']))}"
    assert info["lift_height"] >= 0.05


def test_ee_twist_control_outputs_the_tcp_twist_of_its_joint_velocities() -> None:
    """Both control modes command the same motion: the TCP twist is ``J q_dot`` up to a uniform scale."""
    env = gym.make("mobimanip/TrackGrasp-v0", obs_mode="detection", control="ee_twist", object_speed=0.0,
                   target="cube")
    joint_env = gym.make("mobimanip/TrackGrasp-v0", obs_mode="detection", control="joint_velocity",
                         object_speed=0.0, target="cube")
    try:
        twist_policy, joint_policy = policies.make("ibvs", env), policies.make("ibvs", joint_env)
        obs, _ = env.reset(seed=3)
        twist, _ = twist_policy.predict(obs, episode_start=np.array([True]))
        q_dot, _ = joint_policy.predict(obs, episode_start=np.array([True]))
        J = twist_policy.kinematics.jacobian(obs["joint_pos"].astype(float), "tcp")
        expected = J @ q_dot[:6]
        # The same motion, each scaled as a whole into its own action box (the direction is kept).
        cosine = twist[:6] @ expected / (np.linalg.norm(twist[:6]) * np.linalg.norm(expected))
        assert cosine > 1 - 1e-5
        assert env.action_space.contains(twist) and joint_env.action_space.contains(q_dot)
    finally:
        env.close()
        joint_env.close()


def test_the_approach_stops_above_the_depth_where_a_large_box_would_reach_the_border(env) -> None:
    """A box cut by the image border has a biased centre (2 cm at the grasp, measured), so the approach keeps
    large objects whole in the view and small ones go down to ``approach_depth``."""
    policy = policies.make("ibvs", env)
    p, K, H = policy.params, policy.camera.K, policy.camera.height
    desired = np.array([K[0, 2], K[1, 2] + 30.0])  # the TCP offset puts the target 30 px below the centre
    small = policy._lowest_depth(np.array([64, 94, 10, 10, 0.3, 1.0]), desired, 0.3)
    assert small == pytest.approx(p.approach_depth)
    row = np.array([64, 94, 40, 40, 0.3, 1.0])  # 40 px high: its lower edge is 114 px of 128 now
    floor = policy._lowest_depth(row, desired, 0.3)
    assert floor > p.approach_depth
    # At the floor, the box scaled by 0.3 / floor ends exactly border_px inside the image.
    scale = 0.3 / floor
    assert K[1, 2] + (30.0 + 20.0) * scale == pytest.approx(H - p.border_px)


def test_the_paper_policy_holds_the_seen_velocity_not_its_own_converging_command(env) -> None:
    """Through the blind plunge the plain law holds the target's velocity fitted to where it saw it, which is
    zero for a target standing still however hard the servo is still correcting (its command is not)."""
    policy = policies.make("ibvs", env)
    state = policy.new_state()
    T_bc = np.eye(4)
    T_bc[:3, :3] = np.diag([1.0, -1.0, -1.0])  # optical axis straight down
    T_bc[:3, 3] = [0.5, 0.0, 1.0]
    K = policy.camera.K
    for _ in range(25):
        state.clock += policy.dt
        # The camera moves 5 cm/s in x while the target stands still at (0.52, 0.01, 0.7) in base_link.
        T_bc[0, 3] = 0.5 + 0.05 * state.clock
        in_cam = T_bc[:3, :3].T @ (np.array([0.52, 0.01, 0.7]) - T_bc[:3, 3])
        pixel = K[:2, :2] @ (in_cam[:2] / in_cam[2]) + K[:2, 2]
        policy._remember_motion(state, T_bc, pixel, float(in_cam[2]), np.zeros(3))
    np.testing.assert_allclose(state.hold_velocity, 0.0, atol=1e-9)
    # A target moving at (0.1, -0.05) m/s is fitted exactly.
    state = policy.new_state()
    for _ in range(25):
        state.clock += policy.dt
        target = np.array([0.52 + 0.1 * state.clock, 0.01 - 0.05 * state.clock, 0.7])
        in_cam = T_bc[:3, :3].T @ (target - T_bc[:3, 3])
        pixel = K[:2, :2] @ (in_cam[:2] / in_cam[2]) + K[:2, 2]
        policy._remember_motion(state, T_bc, pixel, float(in_cam[2]), np.zeros(3))
    np.testing.assert_allclose(state.hold_velocity, [0.1, -0.05, 0.0], atol=1e-9)


def test_the_desired_point_lies_straight_below_the_tcp(env) -> None:
    """The desired point back-projects to the point under the TCP at the seen point's height, also with the
    optical axis still tilted (the desk view, about 14 deg)."""
    policy = policies.make("ibvs", env)
    obs, _ = env.reset(seed=0)
    q = obs["joint_pos"].astype(float)
    T_bc = policy.kinematics.forward(q, policy.camera.frame_id)
    depth = 0.25
    desired = policy._desired_point(q, T_bc, np.array([70.0, 90.0]), depth)
    seen = policy._target_in_base(T_bc, np.array([70.0, 90.0]), depth)
    direction = T_bc[:3, :3] @ back_project(desired, 1.0, policy.camera.K)  # the ray through the desired point
    point = T_bc[:3, 3] + direction * (seen[2] - T_bc[2, 3]) / direction[2]  # the ray at the seen height
    np.testing.assert_allclose(point[:2], policy.kinematics.forward(q, "tcp")[:2, 3], atol=1e-9)


def test_after_a_miss_out_of_sight_the_policy_searches_from_the_first_view(env) -> None:
    """The retreat ends in ``search`` when the target is not in view; search moves the joints back to the first
    view and tracks again once it is seen or there."""
    policy = policies.make("ibvs", env)
    obs, _ = env.reset(seed=0)
    state = policy.new_state()
    policy.act(obs, state)  # the first step fixes the first view
    home = state.q_home.copy()
    lost = {**obs, "detection": np.zeros(6, np.float32)}
    moved = {**lost, "joint_pos": (home + np.array([0.2, -0.1, 0.0, 0.0, 0.1, 0.0])).astype(np.float32)}
    state.phase, state.travel = "retreat", 0.0
    policy.act(moved, state)
    assert state.phase == "search"
    action = policy.act(moved, state)
    assert state.phase == "search"
    direction = action[:6] / np.linalg.norm(action[:6])
    np.testing.assert_allclose(direction, -np.array([0.2, -0.1, 0, 0, 0.1, 0]) / np.linalg.norm([0.2, 0.1, 0.1]),
                               atol=1e-6)
    assert action[6] == 1.0  # open
    policy.act(lost, state)  # at the first view: track (and wait) again
    assert state.phase == "track"
    state.phase = "search"
    policy.act({**moved, "detection": obs["detection"]}, state)  # seen on the way: track at once
    assert state.phase == "track"


def test_a_hold_that_does_not_end_the_episode_is_retried(env) -> None:
    """TrackGrasp-v0 ends the episode after the target was held up for 1 s; holding on past ``hold_timeout``
    means the fingers hold something else, so the policy lets go and tries again."""
    policy = policies.make("ibvs", env)
    obs, _ = env.reset(seed=0)
    state = policy.new_state()
    policy.act(obs, state)
    held = {**obs, "gripper": np.array([0.03], np.float32)}
    state.phase, state.phase_time = "hold", policy.params.hold_timeout - 2 * policy.dt
    policy.act(held, state)
    assert state.phase == "hold"
    policy.act(held, state)
    policy.act(held, state)
    assert state.phase == "retreat" and state.attempts == 1
