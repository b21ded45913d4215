"""Bags: a simulated episode recorded as a robot would log it, and replayed through a policy and its localizer."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import mobimanip  # noqa: F401  (registers the envs)
from mobimanip import policies
from mobimanip.robot_io import BackendEnv
from mobimanip.robot_io import ros_messages as msgs
from mobimanip.robot_io.rosbag import RosbagBackend, _typestore, bag_path, from_typed, to_typed
from mobimanip.training.record_bag import record_bag

pytest.importorskip("rosbags")

ENV_ID = "mobimanip/Localization-v0"


@pytest.mark.parametrize(("env_id", "policy_name", "fmt"), [
    (ENV_ID, "reflector-amcl", "ros1"), (ENV_ID, "reflector-amcl", "ros2"),
    ("mobimanip/Approach-v0", "navigator", "ros1"),  # global localization, people tracking and planning
])
def test_a_replayed_bag_gives_the_localizers_estimates_bit_for_bit(tmp_path, env_id, policy_name, fmt) -> None:
    seed = 3 if env_id == ENV_ID else 100
    record = record_bag(env_id, policy_name, seed, tmp_path, fmt)
    assert record["is_success"] and record["steps"] > 50
    backend = RosbagBackend(bag_path(tmp_path, env_id, policy_name, seed, fmt))
    env = BackendEnv(backend)
    direct = gym.make(env_id)
    try:
        observation, _ = env.reset()
        expected, _ = direct.reset(seed=seed)
        assert all(np.array_equal(observation[k], expected[k]) for k in expected)  # the first observation, exactly
        policy = policies.make(policy_name, env)
        estimates, done, k = [], False, 0
        while not done:
            action, _ = policy.predict(observation, None, np.array([k == 0]), deterministic=True)
            estimates.append(np.asarray(policy.pose_estimate(), float).tolist())
            observation, _, terminated, truncated, _ = env.step(action)
            done, k = terminated or truncated, k + 1
        assert estimates == record["estimates"]  # every step's pose estimate, bit for bit
        assert [c.tolist() for c in backend.commands] == record["commands"]
        assert [c.tolist() for c in backend.recorded_commands] == record["commands"]  # what /cmd_vel carries
    finally:
        env.close()
        direct.close()


def test_messages_survive_the_bag_serialisation() -> None:
    store = _typestore(1)
    ranges = np.array([0.5, 29.999, 30.0, 1.25], np.float32)
    scan = msgs.laser_scan(ranges, -np.pi, np.pi / 2, 0.05, 30.0, 0.125, 4.25, "laser")
    scan["ranges"] = ranges
    typed = to_typed(scan, "sensor_msgs/msg/LaserScan", store)
    back = from_typed(store.deserialize_ros1(store.serialize_ros1(typed, "sensor_msgs/msg/LaserScan"),
                                             "sensor_msgs/msg/LaserScan"))
    assert back["ranges"].dtype == np.float32 and np.array_equal(back["ranges"], ranges)
    assert msgs.stamp_seconds(back, "scan") == pytest.approx(4.25) and back["header"]["frame_id"] == "laser"
    odom = msgs.odometry([1.5, -2.0, 3.0], [0.2, -0.1], 1.0, "odom", "base_link")
    typed = to_typed(odom, "nav_msgs/msg/Odometry", store)
    back = from_typed(store.deserialize_ros1(store.serialize_ros1(typed, "nav_msgs/msg/Odometry"),
                                             "nav_msgs/msg/Odometry"))
    assert np.allclose(msgs.odometry_pose(back), [1.5, -2.0, 3.0]) and back["child_frame_id"] == "base_link"


def test_bags_refuse_what_they_cannot_hold(tmp_path) -> None:
    with pytest.raises(FileNotFoundError, match="no bag"):
        RosbagBackend(tmp_path / "missing.bag")
    with pytest.raises(ValueError, match="a bag carries a base stage's observations"):
        record_bag("mobimanip/TrackGrasp-v0", "state-servo", 0, tmp_path)
    record_bag(ENV_ID, "dead-reckoning", 1, tmp_path)
    with pytest.raises(FileExistsError, match="exists"):
        record_bag(ENV_ID, "dead-reckoning", 1, tmp_path)


PICK_ID = "mobimanip/MobilePick-v0"
#: MobilePick as a robot gives it (joint velocities, a detector on camera frames); the tennis ball pushed at 0.05 m/s
#: (a standing object's learned-detector box stalls the paper's IBVS: TrackGrasp's finding), for a whole success.
PICK_KWARGS = {"detector": "learned", "target": "tennis_ball",
               "arm_world": {"control": "joint_velocity", "object_speed": 0.05}}


def test_a_mobile_pick_bag_replays_the_episode_bit_for_bit(tmp_path) -> None:
    """Driving, docking, parking and the grasp: the replay's observations (the detection computed again from the
    logged frames) are the simulator's, and the policy's estimates and commands the recorded ones."""
    from rosbags.highlevel import AnyReader

    record = record_bag(PICK_ID, "mobile-pick", 3, tmp_path, "ros1", PICK_KWARGS)
    assert record["is_success"] and record["target_object"] == "tennis_ball"
    path = bag_path(tmp_path, PICK_ID, "mobile-pick", 3, "ros1")
    backend = RosbagBackend(path)
    env, direct = BackendEnv(backend), gym.make(PICK_ID, **PICK_KWARGS)
    try:
        observation, _ = env.reset()
        expected, _ = direct.reset(seed=3)
        policy = policies.make("mobile-pick", env)
        estimates, parked_steps, done, k = [], 0, False, 0
        while not done:
            assert all(np.array_equal(observation[key], expected[key]) for key in expected), f"step {k}"
            action, _ = policy.predict(observation, None, np.array([k == 0]), deterministic=True)
            estimates.append(np.asarray(policy.pose_estimate(), float).tolist())
            parked_steps += int(observation["parked"][0])
            observation, _, terminated, truncated, info = env.step(action)
            expected, *_ = direct.step(np.asarray(record["commands"][k], np.float32))
            done, k = terminated or truncated, k + 1
        assert k == record["steps"] and parked_steps > 20
        assert estimates == record["estimates"]  # the navigator's, then the docking localizer's, bit for bit
        assert [c.tolist() for c in backend.commands] == record["commands"]
        assert backend.command_max_difference() == 0.0
        assert info["time"] == pytest.approx(direct.unwrapped.time, abs=1e-4)  # the bag's clock: 0.125 s, then 0.05 s
    finally:
        env.close()
        direct.close()
    with AnyReader([path]) as reader:  # the robot's topics, in the standard types
        types = {c.topic: c.msgtype for c in reader.connections}
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert types["/joint_states"] == "sensor_msgs/msg/JointState"
    assert types["/camera/color/image_raw"] == types["/camera/aligned_depth_to_color/image_raw"] == \
        "sensor_msgs/msg/Image"
    assert types["/gripper/command"] == "control_msgs/msg/GripperCommand"
    assert types["/docking_target"] == types["/move_base_simple/goal"] == "geometry_msgs/msg/PoseStamped"
    assert counts["/scan"] == counts["/joint_states"] == record["steps"] + 1
    assert counts["/camera/color/image_raw"] == parked_steps + 1  # a frame with each parked observation (the last too)
    assert counts["/mobimanip/park"] == 1 and counts["/gripper/command"] == parked_steps


def test_a_mobile_pick_bag_needs_what_a_robot_serves(tmp_path) -> None:
    with pytest.raises(ValueError, match="joint velocities"):
        record_bag(PICK_ID, "mobile-pick", 0, tmp_path)  # the default: TCP twists, the simulator's mask detector
    with pytest.raises(ValueError, match="segmentation mask"):
        record_bag(PICK_ID, "mobile-pick", 0, tmp_path, env_kwargs={"arm_world": {"control": "joint_velocity"}})
