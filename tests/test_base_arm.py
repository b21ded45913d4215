"""``base_arm_v0``: PettingZoo's API and seed tests, determinism, bad input, the driven base, the reference policy."""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterator

import numpy as np
import pytest
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test

from mobimanip.envs.multi import base_arm_v0
from mobimanip.envs.multi.base_arm import BaseArmParallelEnv, wheel_odometry
from mobimanip.geometry import unicycle_step
from mobimanip.policies.base_arm import (
    ARM_CHOICES,
    UR5E_REACH,
    BaseArmReferencePolicy,
    CentringArmPolicy,
    ManipulabilityBasePolicy,
    carry_by_odometry,
    make_base_arm,
)
from mobimanip.sim.robot import ARM_DESK_VIEW

#: The arm held still, gripper open.
HOLD_ARM = np.r_[np.zeros(6), 1.0].astype(np.float32)


@pytest.fixture(scope="module")
def env() -> Iterator[BaseArmParallelEnv]:
    made = base_arm_v0.parallel_env()
    yield made
    made.close()


def _equal(a: object, b: object) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_equal(a[k], b[k]) for k in a)
    if isinstance(a, (tuple, list)):
        return len(a) == len(b) and all(_equal(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, np.ndarray):
        return a.dtype == b.dtype and np.array_equal(a, b)
    return a == b


def _rollout(env: BaseArmParallelEnv, seed: int, steps: int) -> list:
    for i, agent in enumerate(env.possible_agents):
        env.action_space(agent).seed(seed + i)
    obs, _ = env.reset(seed=seed)
    trace = [obs]
    for _ in range(steps):
        obs, rewards, terminations, truncations, _ = env.step(
            {agent: env.action_space(agent).sample() for agent in env.agents})
        trace.append((obs, rewards, terminations, truncations))
        if not env.agents:
            trace.append(env.reset()[0])
    return trace


def _base_pose(env: BaseArmParallelEnv) -> np.ndarray:
    return np.array(env.track_env._info(False)["base_pose"])


def _in_base(pose: np.ndarray, point: np.ndarray) -> np.ndarray:
    """A world point's horizontal coordinates in the base frame at ``pose``."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    dx, dy = point[0] - pose[0], point[1] - pose[1]
    return np.array([c * dx + s * dy, -s * dx + c * dy, point[2]])


# -- PettingZoo's own tests -------------------------------------------------------------------------
def test_module_convention_and_spaces(env: BaseArmParallelEnv) -> None:
    assert base_arm_v0.raw_env is BaseArmParallelEnv
    assert env.possible_agents == ["base", "arm"]
    assert env.metadata["name"] == "base_arm_v0"
    base_act, arm_act = env.action_space("base"), env.action_space("arm")
    assert base_act.shape == (2,) and np.allclose(base_act.high, [0.3, 0.5])
    assert arm_act.shape == (7,)
    assert set(env.observation_space("arm").spaces) == {"joint_pos", "joint_vel", "gripper", "detection"}
    assert set(env.observation_space("base").spaces) == {"odometry", "joint_pos", "manipulability", "detection"}
    assert env.observation_space("base") is env.observation_space("base")
    with pytest.raises(KeyError, match="unknown agent 'wheel'"):
        env.action_space("wheel")


@pytest.mark.parametrize("num_cycles", [25, pytest.param(1000, marks=pytest.mark.slow)])
def test_parallel_api_test_passes_without_warnings(num_cycles: int) -> None:
    """It sets ``max_cycles = num_cycles``: episodes run until they terminate or reach it. 1000 is its default
    (two episodes of up to 1000 steps: minutes, so among the slow tests)."""
    par_env = base_arm_v0.parallel_env()
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            parallel_api_test(par_env, num_cycles=num_cycles)
        assert [str(w.message) for w in caught] == []
        assert par_env.max_cycles == num_cycles and par_env.agents == [] and 0 < par_env.num_moves <= num_cycles
        with pytest.raises(RuntimeError, match="call reset"):
            par_env.step({})
    finally:
        par_env.close()


def test_parallel_seed_test_at_its_default_length() -> None:
    """500 cycles: a whole episode (400 steps) of random actions, in which the target leaves the camera's view;
    every ``info`` value is finite (NaN != NaN failed the comparison), the flag says when it is unseen."""
    parallel_seed_test(base_arm_v0.parallel_env)


@pytest.mark.filterwarnings("ignore:Observation is not a NumPy array", "ignore:Observation space for each agent",
                            "ignore:We recommend agents to be named", "ignore:Agents have different observation")
def test_aec_api_test_at_its_default_length() -> None:
    """The AEC test's warnings are recommendations (Box spaces, ``player_0`` names) that Dict observations of a
    base and an arm cannot follow."""
    aec = base_arm_v0.env()
    try:
        api_test(aec)
    finally:
        aec.close()


def test_gymnasium_checks_the_driven_track_grasp_env() -> None:
    from gymnasium.utils.env_checker import check_env

    from mobimanip.envs.multi.base_arm import MobileTrackGraspEnv

    inner = MobileTrackGraspEnv(obs_mode="detection")
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            check_env(inner, skip_render_check=True)
        assert [str(w.message) for w in caught] == []
    finally:
        inner.close()


def test_same_seed_and_actions_give_bitwise_identical_rollouts(env: BaseArmParallelEnv) -> None:
    twin = base_arm_v0.parallel_env()
    try:
        first = _rollout(env, 11, 30)
        assert not np.array_equal(first[-1][0]["base"]["odometry"], np.zeros(2))  # the base did move
        other = _rollout(env, 12, 3)  # another seed after a moving episode ...
        again = _rollout(env, 11, 30)  # ... and back: the restored scene and weld step as the first time
        fresh = _rollout(twin, 11, 30)
    finally:
        twin.close()
    assert _equal(first, again) and _equal(first, fresh)
    assert not _equal(first[0], other[0])


def test_truncated_after_max_cycles_with_shared_reward_and_infos() -> None:
    short = base_arm_v0.parallel_env(max_cycles=3)
    try:
        obs, infos = short.reset(seed=0)
        for _ in range(3):
            obs, rewards, terminations, truncations, infos = short.step({"base": np.zeros(2), "arm": HOLD_ARM})
        assert rewards["base"] == rewards["arm"] and math.isfinite(rewards["base"])
        assert truncations == {"base": True, "arm": True} and terminations == {"base": False, "arm": False}
        assert short.agents == []
        assert infos["base"] == infos["arm"] and infos["base"] is not infos["arm"]
        assert {"is_success", "tracking_error_px", "manipulability", "grasped", "base_pose", "base_twist",
                "base_blocked"} <= infos["arm"].keys()
        for agent in short.possible_agents:
            assert short.observation_space(agent).contains(obs[agent])
    finally:
        short.close()
    with pytest.raises(ValueError, match="max_base_speed"):
        base_arm_v0.parallel_env(max_base_speed=2.0)


# -- bad input ----------------------------------------------------------------------------------
def test_nan_or_missing_actions_raise_and_never_reach_the_physics(env: BaseArmParallelEnv) -> None:
    twin = base_arm_v0.parallel_env()
    try:
        env.reset(seed=7)
        twin.reset(seed=7)
        good = {"base": np.array([-0.1, 0.2], np.float32), "arm": HOLD_ARM}
        bad_base = {"base": np.array([0.1, np.nan], np.float32), "arm": HOLD_ARM}
        bad_arm = {"base": good["base"], "arm": np.r_[np.zeros(3), np.inf, np.zeros(3)].astype(np.float32)}
        with pytest.raises(ValueError, match=r"agent 'base'.*nan at index 1"):
            env.step(bad_base)
        with pytest.raises(ValueError, match=r"agent 'arm'.*inf at index 3"):
            env.step(bad_arm)
        with pytest.raises(ValueError, match=r"missing \['arm'\]"):
            env.step({"base": good["base"]})
        with pytest.raises(ValueError, match=r"unknown \['gripper'\]"):
            env.step({**good, "gripper": HOLD_ARM})
        with pytest.raises(ValueError, match="shape"):
            env.step({"base": np.zeros(3), "arm": HOLD_ARM})
        for _ in range(5):  # the rejected actions left no trace
            obs, *_ = env.step(good)
            twin_obs, *_ = twin.step(good)
            assert _equal(obs, twin_obs)
    finally:
        twin.close()


# -- the driven base ------------------------------------------------------------------------------
def test_base_drives_the_commanded_twist_and_the_arm_rides_along(env: BaseArmParallelEnv) -> None:
    obs, _ = env.reset(seed=0)
    robot = env.track_env.robot
    pose0, tcp0 = _base_pose(env), robot.link_pose("tcp")[0]
    tcp_in_base0 = _in_base(pose0, tcp0)
    for _ in range(20):  # 1 s backwards at 0.1 m/s (ahead is the desk)
        obs, _, _, _, infos = env.step({"base": np.array([-0.1, 0.0], np.float32), "arm": HOLD_ARM})
    pose1, tcp1 = _base_pose(env), robot.link_pose("tcp")[0]
    assert pose1[0] - pose0[0] == pytest.approx(-0.1, rel=0.1)
    assert abs(pose1[1] - pose0[1]) < 1e-3 and abs(pose1[2]) < 1e-2
    assert obs["base"]["odometry"][0] == pytest.approx(-0.1, abs=0.005)
    assert np.linalg.norm((tcp1 - tcp0) - np.r_[pose1[:2] - pose0[:2], 0.0]) < 0.01  # the TCP moved with it
    for _ in range(20):  # then 1 s of turning at 0.3 rad/s on the spot
        obs, _, _, _, infos = env.step({"base": np.array([0.0, 0.3], np.float32), "arm": HOLD_ARM})
    pose2 = _base_pose(env)
    assert pose2[2] - pose1[2] == pytest.approx(0.3, rel=0.1)
    assert np.hypot(*(pose2[:2] - pose1[:2])) < 0.01
    assert obs["base"]["odometry"][1] == pytest.approx(0.3, abs=0.02)
    assert np.linalg.norm(_in_base(pose2, robot.link_pose("tcp")[0]) - tcp_in_base0) < 0.015  # and turned with it
    assert not infos["arm"]["base_blocked"]


def test_base_stops_short_of_the_desk(env: BaseArmParallelEnv) -> None:
    env.reset(seed=0)
    pose0 = _base_pose(env)
    blocked = []
    for _ in range(20):  # 1 s at full speed towards the desk, 4.5 cm ahead of the chassis
        *_, infos = env.step({"base": np.array([0.3, 0.0], np.float32), "arm": HOLD_ARM})
        blocked.append(infos["base"]["base_blocked"])
    assert any(blocked)
    assert 0.0 < _base_pose(env)[0] - pose0[0] < 0.05
    assert env.track_env.sim.contact_count("robot", "desk") == 0


def test_render_follows_the_base() -> None:
    seen = base_arm_v0.parallel_env(render_mode="rgb_array")
    try:
        seen.reset(seed=0)
        frame = seen.render()
        assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8 and frame.std() > 5
    finally:
        seen.close()
        seen.close()


def test_the_robot_limits_and_records_a_driven_base_through_public_methods() -> None:
    """What the weld-driven base needs of the robot: ``limit_twist`` and ``set_base_state`` (no private reach)."""
    scene = base_arm_v0.parallel_env()
    try:
        robot = scene.track_env.robot
        robot.set_base_state((1.0, 2.0, 0.5))
        assert np.array_equal(robot.pose, [1.0, 2.0, 0.5]) and np.array_equal(robot.twist, [0.0, 0.0])
        dt = 0.1  # from rest, 1 m/s^2 and 2.5 rad/s^2 allow 0.1 m/s and 0.25 rad/s; the command is clipped first
        assert np.allclose(robot.limit_twist(np.array([5.0, -5.0]), dt), [0.1, -0.25])
        robot.set_base_state((1.0, 2.0, 0.5), (0.45, 0.9))
        assert np.allclose(robot.limit_twist(np.array([5.0, 5.0]), dt), [0.5, 1.0])  # the speed limits
        position, _ = scene.track_env.sim.base_pose("robot")
        assert abs(position[0] - 1.0) > 0.1  # set_base_state moved nothing in the simulator
    finally:
        scene.close()


def test_unicycle_and_wheel_odometry() -> None:
    assert np.allclose(unicycle_step((1.0, 2.0, 0.0), (0.5, 0.0), 2.0), (2.0, 2.0, 0.0))
    quarter = unicycle_step((0.0, 0.0, 0.0), (math.pi / 2, math.pi / 2), 1.0)  # a quarter circle of radius 1
    assert np.allclose(quarter, (1.0, 1.0, math.pi / 2))
    r, b = 0.1, 0.4
    assert np.allclose(wheel_odometry((2.0, 4.0), r, b), (0.3, 0.5))
    point = np.array([1.0, 0.0, 0.3])  # carry_by_odometry undoes the base's motion
    assert np.allclose(carry_by_odometry(point, (0.5, 0.0), 1.0), (0.5, 0.0, 0.3))
    assert np.allclose(carry_by_odometry(point, (math.pi / 2, math.pi / 2), 1.0), (-1.0, 0.0, 0.3), atol=1e-12)


# -- the reference policy -------------------------------------------------------------------------
def _base_obs(policy: ManipulabilityBasePolicy, q: np.ndarray, depth: float, u_offset: float = 0.0) -> dict:
    K = policy.camera.K
    return {"odometry": np.zeros(2, np.float32), "joint_pos": np.asarray(q, np.float32),
            "manipulability": np.array([policy.kinematics.manipulability(q)], np.float32),
            "detection": np.array([K[0, 2] + u_offset, K[1, 2], 10.0, 10.0, depth, 1.0], np.float32)}


def test_base_policy_moves_only_when_the_arm_nears_its_workspace_edge(env: BaseArmParallelEnv) -> None:
    policy = make_base_arm(env, arm="centring").base_policy
    limits = policy.params
    q_view = np.array(ARM_DESK_VIEW)  # the start pose: comfortable
    q_folded = q_view + np.array([0.0, 0.0, 0.65, 0.0, 0.0, 0.0])  # elbow folded towards pi
    q_stretched = np.array([2.702, -0.792, 0.8, -2.001, -1.467, -1.999])
    target = np.array([0.7, 0.0, 0.4])
    assert policy.workspace(q_view, target).manipulability > limits.manipulability_high
    assert policy.workspace(q_folded, target).manipulability < limits.manipulability_low
    assert policy.workspace(q_stretched, target).tcp_distance > limits.reach_high * UR5E_REACH

    start = np.array([True])
    comfortable, _ = policy.predict(_base_obs(policy, q_view, 0.45), episode_start=start)
    assert np.array_equal(comfortable, [0.0, 0.0])
    blind = _base_obs(policy, q_folded, 0.45)
    blind["detection"][:] = 0.0
    nothing, _ = policy.predict(blind, episode_start=start)
    assert np.array_equal(nothing, [0.0, 0.0])  # no target estimate: stand still

    folded, _ = policy.predict(_base_obs(policy, q_folded, 0.3), episode_start=start)
    folded_target = policy._states[0].target
    assert policy.workspace(q_folded, folded_target).target_distance < limits.comfort * UR5E_REACH
    assert folded[0] < -0.05  # the target is too near: back up

    far, _ = policy.predict(_base_obs(policy, q_stretched, 0.35), episode_start=start)
    far_state = policy.workspace(q_stretched, policy._states[0].target)
    assert far_state.target_distance > limits.comfort * UR5E_REACH and far_state.bearing < -0.05  # ahead, right
    assert far[0] > 0.05 and far[1] < -0.02  # drive towards it and turn right, where it is
    assert env.action_space("base").contains(far)


def test_base_policy_backs_up_when_the_arm_folds_over_a_near_target() -> None:
    """A canned start: the target still at the desk's near edge; the centring arm folds over it."""
    scene = base_arm_v0.parallel_env(object_speed=0.0, target="cube", detection_miss_prob=0.0)
    policy = make_base_arm(scene, arm="centring")
    results = {}
    try:
        for use_base in (False, True):
            obs, _ = scene.reset(seed=0)
            policy.reset()
            inner = scene.track_env
            xy = inner.base_pose[:2] + np.array([0.52, 0.0])
            inner._target_xy = xy.copy()
            inner.sim.set_base_pose(inner.target_name, (xy[0], xy[1], inner._target_z), (0.0, 0.0, 0.0, 1.0))
            pose0, moving = _base_pose(scene), []
            for _ in range(70):
                actions = policy.act(obs)
                if not use_base:
                    actions["base"] = np.zeros(2, np.float32)
                obs, _, _, _, infos = scene.step(actions)
                moving.append(bool(np.any(actions["base"])))
            history = policy.base_policy._states[0].history
            assert all(e for e, m in zip(history["engaged"], moving, strict=True) if m)  # moves only when engaged
            results[use_base] = (infos["arm"], _base_pose(scene) - pose0, moving)
    finally:
        scene.close()
    still, still_motion, _ = results[False]
    driven, driven_motion, moving = results[True]
    assert still["manipulability"] < 0.005  # alone, the arm ends near-singular
    assert np.allclose(still_motion, 0.0, atol=1e-4)
    assert driven["manipulability"] > 0.03  # with the base backing up it stays well-conditioned
    assert -0.45 < driven_motion[0] < -0.15 and abs(driven_motion[2]) < 0.05
    assert not any(moving[-10:])  # and then it stands still again
    assert driven["tracking_error_px"] < 10.0


def test_joint_policy_with_the_default_and_a_plugged_in_arm(env: BaseArmParallelEnv) -> None:
    default = make_base_arm(env)  # the paper's IBVS grasp as the arm
    assert type(default.arm_policy).__name__ == "IBVSGraspPolicy"
    files = env.prior_knowledge()
    plugged = BaseArmReferencePolicy(default.base_policy,
                                     CentringArmPolicy(env.observation_space("arm"), env.action_space("arm"),
                                                       files["camera_info"], files["robot_urdf"]))
    for policy in (default, plugged):
        obs, _ = env.reset(seed=3)
        policy.reset()
        for _ in range(15):
            actions = policy.act(obs)
            for agent in env.possible_agents:
                assert env.action_space(agent).contains(actions[agent])
            obs, rewards, *_ = env.step(actions)
            assert math.isfinite(rewards["arm"])
    with pytest.raises(KeyError, match="lack the agents"):
        plugged.act({"arm": obs["arm"]})
    with pytest.raises(TypeError, match="predict"):
        BaseArmReferencePolicy(default.base_policy, object())


def test_joint_policy_predict_is_the_policy_interface(env: BaseArmParallelEnv) -> None:
    """``predict(agent observations, state, episode_start) -> (agent actions, state)`` as every policy has it;
    :meth:`act` after ``reset`` is the same without the flags."""
    via_act, via_predict, fresh = make_base_arm(env), make_base_arm(env), make_base_arm(env)
    obs, _ = env.reset(seed=3)
    via_act.reset()
    sentinel = object()
    for step in range(10):
        expected = via_act.act(obs)
        actions, state = via_predict.predict(obs, state=sentinel, episode_start=np.array([step == 0]))
        assert state is sentinel and _equal(actions, expected)
        obs, *_ = env.step(actions)
    restarted, _ = via_predict.predict(obs, episode_start=True)  # a new episode: as a fresh policy's first step
    first, _ = fresh.predict(obs)  # no flags at the first call: an episode starts
    assert _equal(restarted, first)
    with pytest.raises(ValueError, match="episode_start must be one flag"):
        via_predict.predict(obs, episode_start=np.array([True, False]))
    with pytest.raises(KeyError, match="lack the agents"):
        via_predict.predict({"arm": obs["arm"]})


class _PublicFace:
    """Only the public interface of ``base_arm_v0`` that a policy may read (no ``track_env``)."""

    def __init__(self, env: BaseArmParallelEnv) -> None:
        self.observation_space, self.action_space = env.observation_space, env.action_space
        self.prior_knowledge = env.prior_knowledge
        self.control_dt, self.control = env.control_dt, env.control


def test_make_base_arm_reads_only_the_envs_public_interface(env: BaseArmParallelEnv) -> None:
    face = _PublicFace(env)
    for arm in ARM_CHOICES:
        assert make_base_arm(face, arm=arm).arm_policy.action_space is env.action_space("arm")
    ibvs = make_base_arm(face, arm="ibvs-predictive").arm_policy
    assert ibvs.name == "ibvs-predictive" and ibvs.control == env.control == "ee_twist"
    assert ibvs.dt == env.control_dt and ibvs.observation_space is env.observation_space("arm")
