"""The wheel-level drive model (mobimanip.sim.drive) against closed forms, and the env's ``base_model="wheels"``."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import mobimanip  # noqa: F401  (registers the envs)
from mobimanip.geometry import unicycle_step, wrap_angle
from mobimanip.sim.drive import WheelDrive, WheelGeometry

NOMINAL = WheelGeometry(0.0825, 0.0825, 0.40)


def test_an_ideal_drive_is_the_unicycle():
    drive = WheelDrive(NOMINAL, motor_delay=0.0, motor_time_constant=0.0)
    drive.place(np.array([1.0, 2.0, 0.3]))
    pose = np.array([1.0, 2.0, 0.3])
    for v, w in [(0.3, 0.0), (0.3, 0.5), (-0.2, -1.0), (0.0, 0.7)]:
        drive.step((v, w), 0.125)
        pose = unicycle_step(pose, (v, w), 0.125)
        np.testing.assert_allclose(drive.pose, pose, atol=1e-12)
        np.testing.assert_allclose(drive.encoder_pose, pose, atol=1e-12)
        np.testing.assert_allclose(drive.twist, (v, w), atol=1e-12)


@pytest.mark.parametrize(("delay", "tau"), [(0.02, 0.05), (0.0, 0.1), (0.06, 0.0)])
def test_a_step_command_travels_as_dead_time_and_lag_say(delay, tau):
    """From rest, a step to v0 moves the base v0 [(T - d) - tau (1 - exp(-(T - d) / tau))] by time T > d."""
    drive = WheelDrive(NOMINAL, motor_delay=delay, motor_time_constant=tau, substeps=50)
    drive.place(np.zeros(3))
    v0, dt = 0.4, 0.05
    for k in range(1, 9):
        drive.step((v0, 0.0), dt)
        t = k * dt - delay
        expected = 0.0 if t <= 0 else v0 * (t - (tau * (1 - math.exp(-t / tau)) if tau else 0.0))
        assert drive.pose[0] == pytest.approx(expected, abs=1e-9)
        assert drive.pose[1] == pytest.approx(0.0, abs=1e-12)


def test_unequal_wheels_curve_a_straight_command_that_the_encoders_call_straight():
    """The right wheel 0.5 % larger: commanded straight, the base turns at v (e_R - e_L) / b (Borenstein's type-A
    error) while the encoders, read with the nominal geometry, report a straight line."""
    drive = WheelDrive(NOMINAL, motor_delay=0.0, motor_time_constant=0.0)
    drive.calibrate(WheelGeometry(NOMINAL.left_radius, NOMINAL.right_radius * 1.005, NOMINAL.separation))
    drive.place(np.zeros(3))
    v, dt, steps = 0.5, 0.125, 80  # 5 m
    for _ in range(steps):
        drive.step((v, 0.0), dt)
    wheel = v / NOMINAL.left_radius
    yaw_rate = (NOMINAL.right_radius * 1.005 - NOMINAL.left_radius) * wheel / NOMINAL.separation
    assert drive.pose[2] == pytest.approx(yaw_rate * steps * dt, rel=1e-9)
    assert drive.encoder_pose[1] == pytest.approx(0.0, abs=1e-12) and drive.encoder_pose[2] == 0.0
    assert drive.pose[2] > math.radians(3)  # 6.2 m of travel... 3.6 degrees off: what odometry never sees


def test_a_wider_track_turns_less_than_commanded():
    """The true track 2 % wider: a turn in place of 2 pi by the nominal geometry turns 2 pi / 1.02 (type-B error);
    the encoders report the full turn."""
    drive = WheelDrive(NOMINAL, motor_delay=0.0, motor_time_constant=0.0)
    drive.calibrate(WheelGeometry(NOMINAL.left_radius, NOMINAL.right_radius, NOMINAL.separation * 1.02))
    drive.place(np.zeros(3))
    for _ in range(16):
        drive.step((0.0, math.pi), 0.125)
    assert wrap_angle(drive.encoder_pose[2]) == pytest.approx(0.0, abs=1e-9)  # a whole turn
    assert wrap_angle(drive.pose[2]) == pytest.approx(wrap_angle(2 * math.pi / 1.02), abs=1e-9)


def test_bad_drive_settings_are_refused():
    with pytest.raises(ValueError, match="motor_delay"):
        WheelDrive(NOMINAL, motor_delay=-0.01, motor_time_constant=0.05)
    with pytest.raises(ValueError, match="substeps"):
        WheelDrive(NOMINAL, 0.0, 0.0, substeps=0)


EXACT_ODOMETRY = {"odometry_alphas": (0.0, 0.0, 0.0, 0.0), "base_model": "wheels"}


def drive_env(seed: int, steps: int = 40, **kwargs) -> tuple[gym.Env, list[dict], list[dict]]:
    env = gym.make("mobimanip/Localization-v0", **EXACT_ODOMETRY, **kwargs)
    obs, info = env.reset(seed=seed)
    observations, infos = [obs], [info]
    for _ in range(steps):
        obs, _, terminated, truncated, info = env.step(np.array([0.3, 0.15], np.float32))
        observations.append(obs)
        infos.append(info)
        if terminated or truncated:
            break
    return env, observations, infos


def odometry_in_map(observations: list[dict], infos: list[dict]) -> np.ndarray:
    """The odometry poses carried into the map frame at the start pose (the odom frame starts at (0, 0, 0))."""
    x0, y0, th0 = infos[0]["true_pose"]
    c, s = math.cos(th0), math.sin(th0)
    odo = np.array([o["odometry"] for o in observations], float)
    return np.c_[x0 + c * odo[:, 0] - s * odo[:, 1], y0 + s * odo[:, 0] + c * odo[:, 1], odo[:, 2] + th0]


def test_wheels_env_odometry_is_exact_with_true_geometry_and_drifts_with_calibration_errors():
    _, observations, infos = drive_env(3, wheel_radius_std=0.0, wheel_separation_std=0.0)
    truth = np.array([i["true_pose"] for i in infos], float)
    odometry = odometry_in_map(observations, infos)
    np.testing.assert_allclose(odometry[:, :2], truth[:, :2], atol=1e-4)  # float32 observations
    np.testing.assert_allclose(wrap_angle(odometry[:, 2] - truth[:, 2]), 0.0, atol=1e-5)
    assert np.hypot(*(truth[-1, :2] - truth[0, :2])) > 1.3  # 5 s at 0.3 m/s on an arc: a 1.42 m chord
    drifts = []
    for seed in range(4):
        _, observations, infos = drive_env(seed, wheel_separation_std=0.02)
        truth = np.array([i["true_pose"] for i in infos], float)
        drifts.append(abs(float(wrap_angle(odometry_in_map(observations, infos)[-1, 2] - truth[-1, 2]))))
    assert max(drifts) > math.radians(0.5)  # a 2 % track error over a quarter turn and more


def test_wheels_env_redraws_the_calibration_each_episode_from_the_seed():
    env = gym.make("mobimanip/Localization-v0", base_model="wheels")
    drawn = []
    for seed in (0, 1, 0):
        env.reset(seed=seed)
        drawn.append(env.unwrapped.robot.wheel_drive.true)
    assert drawn[0] == drawn[2] != drawn[1]
    errors = [g.separation / 0.40 - 1 for g in drawn]
    assert all(abs(e) < 0.05 for e in errors)  # five standard deviations of the default 1 %
