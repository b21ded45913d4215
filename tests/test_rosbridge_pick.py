"""MobilePick over rosbridge: the arm's topics (joint states, colour and depth images, joint velocities, the gripper,
the parking mode) with the real roslibpy client against the loopback server, whose simulator stands in as the robot."""

from __future__ import annotations

import time
import warnings

import gymnasium as gym
import numpy as np
import pytest

import mobimanip  # noqa: F401  (registers the envs)
from mobimanip import policies
from mobimanip.lidar_info import write_lidar_info
from mobimanip.robot_io import BackendEnv, SimBackend
from mobimanip.robot_io import ros_messages as msgs
from mobimanip.robot_io.loopback import LOOPBACK_WATCHDOG_S, SimRobotServer
from mobimanip.robot_io.profile import RobotProfile
from mobimanip.robot_io.rosbridge import TASK_KEYS, RobotLinkError, RosBridgeBackend

pytest.importorskip("roslibpy")

ENV_ID = "mobimanip/MobilePick-v0"
#: What a robot can serve: joint velocities for the UR driver, a detector that reads camera frames. The tennis ball
#: is pushed at TrackGrasp's 0.05 m/s: the learned detector's box on a standing object stalls the paper's IBVS (the
#: finding of TrackGrasp's velocity sweep), and this test wants a whole successful episode.
PICK_KWARGS = {"detector": "learned", "target": "tennis_ball",
               "arm_world": {"control": "joint_velocity", "object_speed": 0.05}}
SEED = 3


@pytest.fixture
def robot(tmp_path):
    """A loopback server with MobilePick-v0 (rendering its camera) reset on SEED, a profile that reaches it, and the
    operator's task inputs."""
    env = gym.make(ENV_ID, **{**PICK_KWARGS, "obs_mode": "rgbd"})
    files = env.unwrapped.prior_knowledge()
    write_lidar_info(env.unwrapped.lidar_info(), tmp_path / "lidar.yaml")
    server = SimRobotServer(env, RobotProfile(host="127.0.0.1"))
    first = server.reset(seed=SEED)
    prior = {"map_yaml": files["map_yaml"], "landmarks": files["landmarks"], "lidar": tmp_path / "lidar.yaml",
             "camera_info": files["camera_info"], "robot_urdf": files["robot_urdf"]}
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*neither wss:// nor rosbridge authentication")
        profile = RobotProfile(host="127.0.0.1", port=server.port, prior=prior, watchdog_timeout=LOOPBACK_WATCHDOG_S)
    task = {key: first[key] for key in TASK_KEYS if key in first}
    task["target_object"] = env.unwrapped.target_name
    yield server, profile, task
    server.close()


def _connect(profile: RobotProfile) -> BackendEnv:
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*neither wss:// nor rosbridge authentication")
        return BackendEnv(RosBridgeBackend(ENV_ID, profile, PICK_KWARGS))


def _published(server: SimRobotServer, role: str) -> list:
    name = server.profile.topics[role].name
    return [m for _, op, topic, m in server.received if op == "publish" and topic == name]


def test_a_whole_mobile_pick_episode_over_rosbridge_is_the_simulators_episode(robot) -> None:
    """Step for step the same observations (the detection computed on this side from the images on the wire) and
    actions as on the sim backend, through parking and the grasp, to the same success judged behind the server."""
    server, profile, task = robot
    env = _connect(profile)
    sim = BackendEnv(SimBackend.make(ENV_ID, **PICK_KWARGS))
    try:
        policy, reference = policies.make("mobile-pick", env), policies.make("mobile-pick", sim)
        obs, _ = env.reset(options=task)
        expected, _ = sim.reset(seed=SEED)
        parked_steps = 0
        for k in range(1000):
            assert obs.keys() == expected.keys()
            assert all(np.array_equal(obs[key], expected[key]) for key in expected), f"step {k}"
            action, _ = policy.predict(obs, episode_start=np.array([k == 0]))
            ref_action, _ = reference.predict(expected, episode_start=np.array([k == 0]))
            assert np.array_equal(action, ref_action), f"step {k}"
            parked_steps += int(expected["parked"][0])  # commands sent while parked
            obs, *_ = env.step(action)
            expected, _, terminated, truncated, info = sim.step(ref_action)
            if terminated or truncated:
                break
    finally:
        env.close()
        sim.close()
    assert info["is_success"] and server.last_outcome[3]["is_success"]
    assert all(info[s] for s in ("navigation", "localization", "detection", "grasp")) and parked_steps > 20
    # the arm's commands on the wire, field by field as the ROS definitions have them
    [park] = _published(server, "park")
    assert tuple(park) == msgs.FIELDS["std_msgs/Bool"] and park["data"] is True
    velocities = _published(server, "joint_velocity")
    assert all(tuple(m) == msgs.FIELDS["std_msgs/Float64MultiArray"] and len(m["data"]) == 6 for m in velocities)
    assert max(abs(v) for m in velocities for v in m["data"]) <= 1.5  # the env's joint-speed bound
    gripper = _published(server, "gripper")
    assert all(tuple(m) == msgs.FIELDS["control_msgs/GripperCommand"] for m in gripper)
    assert {m["position"] for m in gripper} >= {0.0, 0.085} and {m["max_effort"] for m in gripper} == {110.0}
    assert len(gripper) == parked_steps  # the gripper is commanded only while parked


def test_the_arm_messages_have_the_ros_fields_and_read_back() -> None:
    state = msgs.joint_state(["a", "b", "gap"], [0.1, -0.2, 0.04], [0.0, 0.5, 0.0], 2.5)
    assert tuple(state) == msgs.FIELDS["sensor_msgs/JointState"]
    q, qd = msgs.joint_readings({**state, "name": ["gap", "b", "a"], "position": [0.04, -0.2, 0.1],
                                 "velocity": [0.0, 0.5, 0.0]}, ["a", "b", "gap"])  # any order
    assert np.allclose(q, [0.1, -0.2, 0.04]) and np.allclose(qd, [0.0, 0.5, 0.0])
    rgb = np.arange(4 * 3 * 3, dtype=np.uint8).reshape(4, 3, 3)
    color = msgs.image(rgb, "rgb8", 1.0, "camera_color_optical_frame")
    assert tuple(color) == msgs.FIELDS["sensor_msgs/Image"] and color["step"] == 9 and color["is_bigendian"] == 0
    assert np.array_equal(msgs.image_array(color, (3, 4), "color"), rgb)
    bgr = msgs.image(rgb[..., ::-1], "bgr8", 1.0, "cam")
    assert np.array_equal(msgs.image_array(bgr, (3, 4), "color"), rgb)
    depth = np.array([[0.5, 1.25, 2.0]] * 4, np.float32)
    assert np.array_equal(msgs.image_array(msgs.image(depth, "32FC1", 1.0, "cam"), (3, 4), "depth"), depth)
    millimetres = msgs.image(np.array([[500, 0, 2000]] * 4, np.uint16), "16UC1", 1.0, "cam")
    assert np.allclose(msgs.image_array(millimetres, (3, 4), "depth"), [[0.5, 0.0, 2.0]] * 4)
    nan = msgs.image(np.array([[np.nan, 1.0, 1.0]] * 4, np.float32), "32FC1", 1.0, "cam")
    assert msgs.image_array(nan, (3, 4), "depth")[0, 0] == 0.0  # REP 118: no measurement
    command = msgs.float64_array([0.1, 0.2])
    assert tuple(command) == msgs.FIELDS["std_msgs/Float64MultiArray"]
    assert np.allclose(msgs.float64_array_values(command, 2), [0.1, 0.2])
    assert msgs.gripper_command_values(msgs.gripper_command(0.04, 110.0)) == (0.04, 110.0)
    assert msgs.boolean_value(msgs.boolean(True)) is True


@pytest.mark.parametrize("bad, expected", [
    ({"encoding": "mono8"}, "encoding 'mono8'; expected one of ['rgb8', 'bgr8']"),
    ({"width": 64}, "the camera's camera_info says"),
    ({"data": "AAAA"}, "bytes of data"),
    ({"step": 1}, "Image.step"),
])
def test_a_malformed_image_is_an_error_never_a_detection(bad, expected) -> None:
    color = msgs.image(np.zeros((128, 128, 3), np.uint8), "rgb8", 1.0, "cam")
    with pytest.raises(msgs.MalformedMessageError, match=expected.replace("[", r"\[").replace("(", r"\(")):
        msgs.image_array({**color, **bad}, (128, 128), "color")


@pytest.mark.parametrize("fault", ["image_encoding", "joint_missing", "joint_nan", "stall"])
def test_a_fault_on_the_arms_topics_stops_the_robot_and_no_command_follows(robot, fault) -> None:
    server, profile, task = robot
    env = _connect(profile)
    try:
        env.reset(options=task)
        env.step(np.r_[0.3, 0.0, np.zeros(7), 0.0].astype(np.float32))
        before = len(server.commands())
        names = [*profile.arm_joints, profile.gripper_joint]
        if fault == "image_encoding":
            image = msgs.image(np.zeros((128, 128, 3), np.uint8), "rgb8", 9.0, profile.camera_frame)
            server.inject("color", {**image, "encoding": "yuv422"})
        elif fault == "joint_missing":
            server.inject("joint_states", msgs.joint_state(names[:-1], [0.0] * 6, [0.0] * 6, 9.0))
        elif fault == "joint_nan":
            server.inject("joint_states", msgs.joint_state(names, [0.0, float("nan"), *[0.0] * 5], [0.0] * 7, 9.0))
        else:
            server.stalled = True
        with pytest.raises(RobotLinkError) as err:
            for _ in range(3):
                env.step(np.r_[0.3, 0.0, np.zeros(7), 0.0].astype(np.float32))
        expected = {"image_encoding": "encoding 'yuv422'", "joint_missing": "no joint 'finger_gap'",
                    "joint_nan": "expected a finite number", "stall": "no scan"}[fault]
        assert expected in str(err.value) and "stopped" in str(err.value)
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and not any(not c.any() for _, c in server.commands()[before:]):
            time.sleep(0.01)
        assert any(not c.any() for _, c in server.commands()[before:])  # the stop went out
        moving = [c for _, c in server.commands()[before:] if c.any()]
        assert len(moving) <= 1  # at most the command in flight when the fault came
        assert all(not any(m["data"]) for m in _published(server, "joint_velocity")[-1:])  # the arm too
    finally:
        env.close()


def test_a_robot_cannot_serve_the_simulators_shortcuts(robot) -> None:
    _, profile, task = robot
    with pytest.raises(ValueError, match="the UR driver takes joint velocities"):
        RosBridgeBackend(ENV_ID, profile, {"detector": "learned"})  # TCP twists
    with pytest.raises(ValueError, match="'mask' detector reads a segmentation mask"):
        RosBridgeBackend(ENV_ID, profile, {"arm_world": {"control": "joint_velocity"}})
    prior = {k: v for k, v in profile.prior.items() if k != "camera_info"}
    with pytest.raises(ValueError, match=r"no prior-knowledge file \['camera_info'\]"):
        RosBridgeBackend(ENV_ID, RobotProfile(host="127.0.0.1", port=profile.port, prior=prior), PICK_KWARGS)
    env = _connect(profile)
    try:
        with pytest.raises(ValueError, match=r"target_object.*one of \['yida_bottle'"):
            env.reset(options={k: v for k, v in task.items() if k != "target_object"})
    finally:
        env.close()
