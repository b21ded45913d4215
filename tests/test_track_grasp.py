"""Behaviour of mobimanip/TrackGrasp-v0: the moving target, detections, control modes, bad kwargs."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import mobimanip  # noqa: F401
from mobimanip import robot_model
from mobimanip.protocol import test_seeds

ENV_ID = "mobimanip/TrackGrasp-v0"


def _still(env: gym.Env) -> np.ndarray:
    """No arm motion, gripper open."""
    action = np.zeros(env.action_space.shape, np.float32)
    action[6] = 1.0
    return action


@pytest.mark.parametrize("motion", ["linear", "conveyor", "random_walk"])
def test_target_moves_at_the_commanded_speed_on_the_desk(motion: str) -> None:
    env = gym.make(ENV_ID, target="cube", motion=motion, object_speed=0.05)
    _, info = env.reset(seed=1)
    start = np.array(info["target_position"])
    path = [start]
    for _ in range(20):  # 1 s
        *_, info = env.step(_still(env))
        path.append(np.array(info["target_position"]))
    env.close()
    steps = np.linalg.norm(np.diff(np.array(path)[:, :2], axis=0), axis=1)
    # 0.05 m/s x 0.05 s per step (a bounce or a conveyor wrap makes one step shorter or jump)
    assert np.median(steps) == pytest.approx(0.05 * 0.05, rel=0.05)
    assert abs(path[-1][2] - start[2]) < 1e-3  # it slides upright on the desk
    if motion == "conveyor":
        assert np.all(np.diff(np.array(path)[:, 1])[np.abs(np.diff(np.array(path)[:, 1])) < 0.1] > 0)


def test_detection_box_is_centred_on_the_targets_projection() -> None:
    env = gym.make(ENV_ID, target="tennis_ball", obs_mode="detection", object_speed=0.0, detection_jitter_px=0.0,
                   detection_miss_prob=0.0)
    obs, info = env.reset(seed=0)
    u, v, w, h, depth, valid = obs["detection"]
    camera = env.unwrapped.camera
    assert valid == 1.0 and w > 3 and h > 3
    K = camera.K
    # tracking_error_px is the projected centre's distance from the principal point
    assert np.hypot(u - K[0, 2], v - K[1, 2]) == pytest.approx(info["tracking_error_px"], abs=2.0)
    in_cam = env.unwrapped._target_cam  # the target centre in the optical frame, as observed
    assert in_cam[2] - 0.0335 - 0.01 < depth < in_cam[2]  # the ball's near surface, not its centre
    env.close()
    missed = gym.make(ENV_ID, target="tennis_ball", obs_mode="detection", object_speed=0.0, detection_miss_prob=1.0)
    obs, _ = missed.reset(seed=0)
    missed.close()
    assert np.array_equal(obs["detection"], np.zeros(6, np.float32))


def test_ee_twist_moves_the_tcp_along_the_command() -> None:
    env = gym.make(ENV_ID, object_speed=0.0)
    env.reset(seed=0)
    robot = env.unwrapped.robot
    before, _ = robot.link_pose(robot_model.TCP_LINK)
    action = _still(env)
    action[2] = 0.1  # up at 0.1 m/s
    for _ in range(10):  # 0.5 s
        env.step(action)
    after, _ = robot.link_pose(robot_model.TCP_LINK)
    env.close()
    assert after[2] - before[2] == pytest.approx(0.05, rel=0.25)
    assert np.hypot(*(after[:2] - before[:2])) < 0.01


def test_rgbd_frames_have_the_configured_size_and_lighting() -> None:
    means = {}
    for lighting in ("high", "dark"):
        env = gym.make(ENV_ID, obs_mode="rgbd", camera_size=(96, 64), lighting=lighting)
        obs, _ = env.reset(seed=0)
        env.close()
        assert obs["rgb"].shape == (64, 96, 3) and obs["depth"].shape == (64, 96, 1)
        assert 0.2 < float(np.median(obs["depth"])) < 1.0  # the desk top below the camera
        means[lighting] = float(obs["rgb"].mean())
    assert means["dark"] < 0.6 * means["high"]


@pytest.mark.parametrize("kwargs, message", [
    ({"target": "teapot"}, "target"),
    ({"obs_mode": "pixels"}, "obs_mode"),
    ({"control": "torque"}, "control"),
    ({"motion": "orbit"}, "motion"),
    ({"control_hz": 7.0}, "control_hz"),
    ({"max_joint_speed": 4.0}, "max_joint_speed"),
    ({"object_speed": -0.1}, "object_speed"),
])
def test_bad_kwargs_are_named(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        gym.make(ENV_ID, **kwargs)


def test_an_unseen_target_gives_a_finite_error_and_a_flag() -> None:
    """NaN in ``info`` broke PettingZoo's seed test and every average: unseen reads the half-diagonal, flagged."""
    env = gym.make(ENV_ID, target="cube", object_speed=0.0, control="joint_velocity")
    _, info = env.reset(seed=0)
    assert info["target_visible"] and 0.0 <= info["tracking_error_px"] < 64 * 2**0.5
    action = _still(env)
    action[0] = 1.5  # swing the shoulder: the wrist camera turns away from the desk
    seen = []
    for _ in range(20):
        *_, info = env.step(action)
        assert np.isfinite(info["tracking_error_px"])
        if not info["target_visible"]:
            assert info["tracking_error_px"] == pytest.approx(np.hypot(64, 64))  # the 128 px image's half-diagonal
        seen.append(info["target_visible"])
    env.close()
    assert seen[0] and not seen[-1]


def _project(view: tuple, projection: tuple, point: np.ndarray, size: tuple[int, int]) -> tuple[float, float]:
    """Pixel ``(u, v)`` of a world point in an OpenGL view (column-major matrices, as pybullet gives them)."""
    clip = np.reshape(projection, (4, 4), order="F") @ np.reshape(view, (4, 4), order="F") @ np.r_[point, 1.0]
    x, y = clip[:2] / clip[3]
    return (x + 1) / 2 * size[0], (1 - y) / 2 * size[1]


def test_the_default_render_frames_the_desk_and_the_hand() -> None:
    env = gym.make(ENV_ID, render_mode="rgb_array", target="tennis_ball", object_speed=0.0)
    env.reset(seed=0)
    inner = env.unwrapped
    try:
        width, height = inner.render_config.size
        assert env.render().shape == (height, width, 3)
        view, projection = inner.render_matrices()
        _, _, segmentation = inner.sim.camera_image(width, height, view, projection, {}, segmentation=True)
        ball_pixels = int((segmentation == inner.sim.bodies["tennis_ball"]).sum())
        tcp, _ = inner.robot.link_pose(robot_model.TCP_LINK)
        u, v = _project(view, projection, tcp, (width, height))
        eye, _ = inner.render_config.camera.eye_and_target(inner.robot.pose)
        desk = inner.scenario.desk
        corners = [(desk.center[0] + dx * desk.size[0] / 2, desk.center[1] + dy * desk.size[1] / 2, desk.size[2])
                   for dx in (-1, 1) for dy in (-1, 1)]
        inside = [0 <= cu < width and 0 <= cv < height
                  for cu, cv in (_project(view, projection, np.array(c), (width, height)) for c in corners)]
    finally:
        env.close()
    assert ball_pixels >= 100  # a 6.7 cm ball some 14 px across (the first release's chase view showed none)
    assert 0.05 * width < u < 0.95 * width and 0.05 * height < v < 0.95 * height  # the hand is in view
    assert np.linalg.norm(tcp - eye) < 1.5  # and near: the 85 mm gripper spans over 10 px
    assert sum(inside) >= 2  # the desk fills the frame's lower part


def test_substeps_follow_the_simulators_time_step(monkeypatch: pytest.MonkeyPatch) -> None:
    """The physics rate has one home, ``SimClient.time_step``: at 120 Hz a 20 Hz env takes 6 substeps."""
    import mobimanip.envs.base
    from mobimanip.envs.track_grasp import TrackGraspEnv
    from mobimanip.sim.client import SimClient

    class CoarseSim(SimClient):
        def __init__(self, gui: bool = False) -> None:
            super().__init__(gui, time_step=1.0 / 120.0)

    monkeypatch.setattr(mobimanip.envs.base, "SimClient", CoarseSim)
    env = TrackGraspEnv(control_hz=20.0)
    try:
        assert env.substeps == 6 and env.substeps * env.sim.time_step == pytest.approx(env.control_dt)
    finally:
        env.close()
    with pytest.raises(ValueError, match=r"control_hz must divide the 120 Hz physics rate"):
        TrackGraspEnv(control_hz=240.0)


def test_detection_memory_keeps_the_last_valid_detection_and_its_age() -> None:
    """``DetectionMemory``: a missed frame keeps the last valid detection and the joints it was seen from, and the
    age counts the env's seconds since it; a reset forgets it."""
    from mobimanip.envs.wrappers import DETECTION_AGE_MAX, DetectionMemory

    env = DetectionMemory(gym.make("mobimanip/TrackGrasp-v0", obs_mode="detection", detection_miss_prob=0.5))
    try:
        dt = env.unwrapped.control_dt
        obs, _ = env.reset(seed=int(test_seeds(1, offset=402)[0]))
        assert env.observation_space.contains(obs)
        seen = [obs["detection"][5] > 0.5]
        kept = obs["last_detection"].copy()
        for _ in range(40):
            obs, *_ = env.step(np.zeros(env.action_space.shape, np.float32))
            assert env.observation_space.contains(obs)
            seen.append(obs["detection"][5] > 0.5)
            if seen[-1]:
                np.testing.assert_array_equal(obs["last_detection"], obs["detection"])
                np.testing.assert_array_equal(obs["joint_pos_at_detection"], obs["joint_pos"])
                assert obs["detection_age"][0] == 0.0
                kept = obs["last_detection"].copy()
            elif any(seen):
                np.testing.assert_array_equal(obs["last_detection"], kept)
                misses = len(seen) - 1 - max(i for i, s in enumerate(seen) if s)
                assert obs["detection_age"][0] == pytest.approx(min(misses * dt, DETECTION_AGE_MAX))
        assert 5 <= sum(seen) <= 36  # half the frames missed: both cases met
        obs, _ = env.reset(seed=int(test_seeds(1, offset=403)[0]))
        if obs["detection"][5] < 0.5:
            np.testing.assert_array_equal(obs["last_detection"], np.zeros(6))
            assert obs["detection_age"][0] == DETECTION_AGE_MAX
    finally:
        env.close()
    with pytest.raises(ValueError, match="detection"):
        DetectionMemory(gym.make("mobimanip/TrackGrasp-v0", obs_mode="state"))


def test_a_docked_base_pose_parks_the_base_there_and_the_grasp_still_works() -> None:
    """MobilePick hands the docking stage's pose to the grasp: the base stands there (the weld moved with it), the
    nominal pose given explicitly changes nothing, and a pose beyond the desk view's calibration is refused."""
    from mobimanip import policies
    from mobimanip.envs.track_grasp import BASE_POSE_TOLERANCE

    env = gym.make("mobimanip/TrackGrasp-v0", obs_mode="state")
    unwrapped = env.unwrapped
    nominal = unwrapped.nominal_base_pose.copy()

    def rollout(options, seed):
        obs, _ = env.reset(seed=seed, options=options)
        policy, trace = policies.make("state-servo", env), [obs]
        for k in range(400):
            action, _ = policy.predict(obs, None, np.array([k == 0]))
            obs, _, terminated, truncated, info = env.step(action)
            trace.append(obs)
            if terminated or truncated:
                break
        return trace, info

    try:
        plain, _ = rollout(None, 2)
        explicit, _ = rollout({"base_pose": nominal}, 2)
        assert len(plain) == len(explicit)
        assert all(np.array_equal(a[k], b[k]) for a, b in zip(plain, explicit, strict=True) for k in a)
        docked = nominal + np.array([0.011, -0.008, np.radians(1.0)])  # a docking at about the paper's tolerance
        for seed in (0, 1):
            _, info = rollout({"base_pose": docked}, seed)
            assert info["is_success"]
            position, _ = unwrapped.sim.base_pose("robot")
            assert np.allclose(position[:2], docked[:2], atol=2e-3) and np.allclose(info["true_pose"], docked)
        _, info = rollout(None, 0)
        assert np.allclose(info["true_pose"], nominal)  # the next episode parks at the nominal pose again
        too_far, too_turned = nominal + np.array([BASE_POSE_TOLERANCE[0] + 0.01, 0, 0]), nominal + np.array([0, 0, 0.2])
        for bad in (too_far, too_turned, [np.nan, 0, 0], [1, 2]):
            with pytest.raises(ValueError, match="base_pose"):
                env.reset(seed=0, options={"base_pose": bad})
    finally:
        env.close()
