"""The rosbridge backend, with the real roslibpy client against a rosbridge-protocol server on 127.0.0.1 that has the
simulator standing in as the robot (``robot_io.loopback``)."""

from __future__ import annotations

import dataclasses
import time
import warnings

import gymnasium as gym
import numpy as np
import pytest

import mobimanip  # noqa: F401  (registers the envs)
from mobimanip import policies
from mobimanip.lidar_info import write_lidar_info
from mobimanip.robot_io import BackendEnv
from mobimanip.robot_io import ros_messages as msgs
from mobimanip.robot_io.loopback import LOOPBACK_WATCHDOG_S, SimRobotServer
from mobimanip.robot_io.profile import RobotProfile, load_profile
from mobimanip.robot_io.rosbridge import RobotLinkError, RosBridgeBackend

pytest.importorskip("roslibpy")

ENV_ID = "mobimanip/Localization-v0"
TASK = ("initial_pose", "target")
SEED = 3


@pytest.fixture
def robot(tmp_path):
    """A loopback server with Localization-v0 reset on SEED, and a profile that reaches it."""
    env = gym.make(ENV_ID)
    files = env.unwrapped.prior_knowledge()
    write_lidar_info(env.unwrapped.lidar_info(), tmp_path / "lidar.yaml")
    server = SimRobotServer(env, RobotProfile(host="127.0.0.1"), secret="s3cret")
    first = server.reset(seed=SEED)
    profile = RobotProfile(host="127.0.0.1", port=server.port, secret_env="MOBIMANIP_TEST_ROSAUTH",
                           watchdog_timeout=LOOPBACK_WATCHDOG_S,
                           prior={"map_yaml": files["map_yaml"], "landmarks": files["landmarks"],
                                  "lidar": tmp_path / "lidar.yaml"})
    yield server, profile, {key: first[key] for key in TASK}
    server.close()


@pytest.fixture(autouse=True)
def _secret(monkeypatch):
    monkeypatch.setenv("MOBIMANIP_TEST_ROSAUTH", "s3cret")


def _connect(profile: RobotProfile) -> BackendEnv:
    return BackendEnv(RosBridgeBackend(ENV_ID, profile))


def _wait(condition, timeout: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout
    while not condition() and time.monotonic() < deadline:
        time.sleep(0.01)
    return condition()


def test_an_episode_over_rosbridge_is_the_simulators_episode(robot) -> None:
    """The same seed through the loopback link and on the env itself: the same commands, step for step, and the
    same outcome, judged by the simulator behind the server."""
    server, profile, task = robot
    env = _connect(profile)
    direct = gym.make(ENV_ID)
    try:
        policy, reference = policies.make("reflector-amcl", env), policies.make("reflector-amcl", direct)
        obs, _ = env.reset(options=task)
        expected, _ = direct.reset(seed=SEED)
        assert all(np.array_equal(obs[k], expected[k]) for k in expected)
        state = ref_state = None
        for k in range(400):
            action, state = policy.predict(obs, state, np.array([k == 0]), deterministic=True)
            ref_action, ref_state = reference.predict(expected, ref_state, np.array([k == 0]), deterministic=True)
            assert np.array_equal(action, ref_action), f"step {k}"
            obs, *_ = env.step(action)
            expected, _, terminated, truncated, info = direct.step(ref_action)
            if terminated or truncated:
                break
        assert terminated and info["is_success"]
        assert server.last_outcome[1] and server.last_outcome[3]["is_success"]  # the "robot" docked too
    finally:
        env.close()
        direct.close()


def test_messages_on_the_wire_have_the_ros_fields() -> None:
    scan = msgs.laser_scan(np.array([1.0, 30.0, 2.5]), -np.pi, 0.1, 0.05, 30.0, 0.125, 12.5, "laser")
    assert tuple(scan) == msgs.FIELDS["sensor_msgs/LaserScan"]
    assert scan["header"] == {"seq": 0, "stamp": {"secs": 12, "nsecs": 500_000_000}, "frame_id": "laser"}
    assert msgs.header(12.5, "laser", ros_version=2) == {"stamp": {"sec": 12, "nanosec": 500_000_000},
                                                         "frame_id": "laser"}
    assert scan["angle_max"] == pytest.approx(-np.pi + 0.2) and scan["time_increment"] == pytest.approx(0.125 / 3)
    odom = msgs.odometry([1.0, 2.0, 0.5], [0.1, 0.2], 3.0, "odom", "base_link")
    assert tuple(odom) == msgs.FIELDS["nav_msgs/Odometry"] and len(odom["pose"]["covariance"]) == 36
    assert set(odom["pose"]["pose"]) == {"position", "orientation"} and set(odom["twist"]["twist"]) == {"linear",
                                                                                                      "angular"}
    assert np.allclose(msgs.odometry_pose(odom), [1.0, 2.0, 0.5])
    twist = msgs.twist(0.3, -0.2)
    assert tuple(twist) == msgs.FIELDS["geometry_msgs/Twist"]
    assert twist == {"linear": {"x": 0.3, "y": 0.0, "z": 0.0}, "angular": {"x": 0.0, "y": 0.0, "z": -0.2}}
    returns = np.array([[2.0, 0.5], [3.0, -1.0]] + [[0.0, 0.0]] * 14, np.float32)
    poses = msgs.reflector_poses(returns, np.r_[1, 1, [0] * 14], 3.0, "laser")
    assert tuple(poses) == msgs.FIELDS["geometry_msgs/PoseArray"] and len(poses["poses"]) == 2
    back, mask = msgs.reflector_returns(poses, 16)
    assert mask.sum() == 2 and np.allclose(back[:2], [[3.0, -1.0], [2.0, 0.5]], atol=1e-6)  # by bearing


def test_the_commands_on_the_wire_are_twists_within_the_limits(robot) -> None:
    server, profile, task = robot
    env = _connect(profile)
    try:
        env.reset(options=task)
        for _ in range(5):
            env.step(np.array([3.0, -3.0]))  # far beyond the limits
    finally:
        env.close()
    assert _wait(lambda: len([1 for _, op, _, _ in server.received if op == "publish"]) == 6)
    sent = [m for t, op, topic, m in server.received if op == "publish"]  # five commands and the stop at close
    assert all(set(m) == {"linear", "angular"} and set(m["linear"]) == set(m["angular"]) == {"x", "y", "z"}
               for m in sent)
    v = [m["linear"]["x"] for m in sent]
    assert v[:5] == pytest.approx([0.125, 0.25, 0.375, 0.5, 0.5])  # 1 m/s^2 over 0.125 s steps, to 0.5 m/s
    assert sent[-1] == msgs.twist(0.0, 0.0)


@pytest.mark.parametrize("fault", ["stall", "drop", "nan_ranges", "beam_count", "quaternion", "wrong_frame"])
def test_a_fault_on_the_link_stops_the_robot_and_no_command_follows(robot, fault) -> None:
    server, profile, task = robot
    env = _connect(profile)
    try:
        env.reset(options=task)
        env.step(np.array([0.3, 0.0]))
        before = len(server.commands())
        if fault == "stall":
            server.stalled = True
        elif fault == "drop":
            server.drop()
        else:
            good = server.env.unwrapped
            ranges = np.full(good.lidar_info().num_beams, 5.0)
            scan = msgs.laser_scan(ranges, -np.pi, 2 * np.pi / len(ranges), 0.05, 30.0, 0.125, 9.0, "laser")
            if fault == "nan_ranges":
                scan["ranges"][7] = float("nan")
                server.inject("scan", scan)
            elif fault == "beam_count":
                scan["ranges"] = scan["ranges"][:-3]
                server.inject("scan", scan)
            elif fault == "wrong_frame":
                scan["header"]["frame_id"] = "camera"
                server.inject("scan", scan)
            else:
                odom = msgs.odometry([1.0, 1.0, 0.0], [0.0, 0.0], 9.0, "odom", "base_link")
                odom["pose"]["pose"]["orientation"] = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 0.0}
                server.inject("odom", odom)
        with pytest.raises(RobotLinkError) as err:
            for _ in range(3):
                env.step(np.array([0.3, 0.0]))
        expected = {"stall": "no scan", "drop": "dropped", "nan_ranges": "NaN", "beam_count": "beams",
                    "quaternion": "unit quaternion", "wrong_frame": "frame"}[fault]
        assert expected in str(err.value) and "stopped" in str(err.value)
        if fault != "drop":  # a dropped link carries nothing; the robot's own command timeout stops it
            assert _wait(lambda: any(not c.any() for _, c in server.commands()[before:]))
        after = server.commands()[before:]
        # Nothing but stops after the fault (the steps that raised sent none; the command before it may be there).
        moving = [c for _, c in after if c.any()]
        assert len(moving) <= 1
        with pytest.raises(RobotLinkError):
            env.step(np.array([0.3, 0.0]))
        assert len([c for _, c in server.commands()[before:] if c.any()]) == len(moving)
    finally:
        env.close()


def test_the_watchdog_stop_goes_out_when_the_scans_stop(robot) -> None:
    """A stalled robot: the watchdog's zero twist arrives without any call of the policy (its own thread)."""
    server, profile, task = robot
    profile = dataclasses.replace(profile, watchdog_timeout=0.2)  # the robot's own timeout, measured here
    env = _connect(profile)
    try:
        env.reset(options=task)
        env.step(np.array([0.3, 0.0]))
        server.stalled = True
        env.backend.apply(np.array([0.3, 0.0]))  # a command the stalled robot does not answer
        sent = time.monotonic()
        assert _wait(lambda: any(not c.any() for t, c in server.commands() if t >= sent), timeout=3.0)
        stop_time = next(t for t, c in server.commands() if t >= sent and not c.any())
        assert stop_time - sent >= 0.9 * profile.watchdog_timeout  # not before the timeout
    finally:
        env.close()


def test_commands_of_a_client_that_did_not_authenticate_do_nothing(robot, monkeypatch) -> None:
    server, profile, task = robot
    monkeypatch.setenv("MOBIMANIP_TEST_ROSAUTH", "wrong")
    env = _connect(profile)
    try:
        env.reset(options=task)
        with pytest.raises(RobotLinkError, match="no scan"):
            env.step(np.array([0.3, 0.0]))  # ignored by the server: it never steps, so no scan comes
        assert server.commands() and server.last_outcome is None  # it came, and moved nothing
    finally:
        env.close()


def test_the_operator_gives_what_the_robot_cannot_sense(robot) -> None:
    _, profile, task = robot
    env = _connect(profile)
    try:
        with pytest.raises(ValueError, match=r"needs reset\(options=...\) with \['target'\]"):
            env.reset(options={"initial_pose": task["initial_pose"]})
        with pytest.raises(ValueError, match="finite"):
            env.reset(options={**task, "target": [1.0, float("nan"), 0.0]})
    finally:
        env.close()


def test_profiles_are_checked_and_never_hold_a_secret(tmp_path) -> None:
    example = load_profile("example")
    assert example.url.startswith("wss://") and example.secret_env
    bad = tmp_path / "bad.yml"
    bad.write_text("host: robot.local\nspeed: 3\n")
    with pytest.raises(ValueError, match=r"unknown profile keys \['speed'\]"):
        load_profile(bad)
    bad.write_text("host: robot.local\nsecret: hunter2\n")
    with pytest.raises(ValueError, match="never goes in the profile"):
        load_profile(bad)
    with pytest.raises(FileNotFoundError, match="robot profile not found"):
        load_profile(tmp_path / "missing.yml")
    with pytest.raises(ValueError, match="port"):
        RobotProfile(host="robot.local", port=70000)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        RobotProfile(host="robot.local").warn_if_open()
    assert any("anyone on that network" in str(w.message) for w in caught)
    with pytest.raises(KeyError, match="MOBIMANIP_NOT_SET"):
        RobotProfile(host="robot.local", secret_env="MOBIMANIP_NOT_SET").secret()


def test_mobimanip_run_over_the_loopback_link_gives_the_simulators_outcome() -> None:
    from mobimanip.training.run_robot import run_policy

    over_link = run_policy(ENV_ID, "reflector-amcl", "loopback", episodes=1, seed=SEED, progress=False)
    direct = run_policy(ENV_ID, "reflector-amcl", "sim", episodes=1, seed=SEED, progress=False)
    assert [(r["steps"], r["is_success"]) for r in over_link] == [(r["steps"], r["is_success"]) for r in direct]
    with pytest.raises(ValueError, match="needs --profile"):
        run_policy(ENV_ID, "reflector-amcl", "ros", progress=False)


def test_the_watchdog_bench_measures_each_stall_from_the_last_scan() -> None:
    from mobimanip.training.bench_watchdog import bench_watchdog, format_watchdog

    report = bench_watchdog(trials=2, progress=False)
    assert len(report["to_wire_ms"]) == len(report["sent_ms"]) == 2
    # Never before the timeout, and the wire after the send; the 250 ms bound is the bench's to show.
    assert all(w >= s >= 0.9 * report["timeout_ms"] for w, s in zip(report["to_wire_ms"], report["sent_ms"],
                                                                     strict=True))
    assert "stop on the robot's wire" in format_watchdog(report)
