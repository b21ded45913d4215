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
