"""The envs' settings: frozen config dataclasses, keyword arguments and YAML mapped onto them by name."""

from __future__ import annotations

import dataclasses
import math

import gymnasium as gym
import numpy as np
import pytest
import yaml

import mobimanip  # noqa: F401
from mobimanip.envs.config import CHASE_CAMERA, LidarConfig, RenderCamera, RenderConfig
from mobimanip.envs.localization import KWARGS as LOCALIZATION_KWARGS
from mobimanip.envs.localization import LocalizationConfig, LocalizationEnv
from mobimanip.envs.multi import base_arm_v0
from mobimanip.envs.track_grasp import KWARGS as TRACK_GRASP_KWARGS
from mobimanip.envs.track_grasp import TrackGraspConfig, TrackGraspEnv
from mobimanip.sim.sensors import Blackout

LOCALIZATION = "mobimanip/Localization-v0"
TRACK_GRASP = "mobimanip/TrackGrasp-v0"


@pytest.mark.parametrize("make, typo, env_name, match", [
    (lambda **kw: gym.make(TRACK_GRASP, **kw), "obs_mod", "TrackGraspEnv", "obs_mode"),
    (lambda **kw: gym.make(LOCALIZATION, **kw), "lidar_range", "LocalizationEnv", "lidar_range_max"),
    (lambda **kw: base_arm_v0.parallel_env(**kw), "obs_mod", "base_arm_v0", "obs_mode"),
    (lambda **kw: base_arm_v0.parallel_env(**kw), "max_cycle", "base_arm_v0", "max_cycles"),
])
def test_an_unknown_keyword_names_itself_the_env_the_close_match_and_the_valid_names(make, typo, env_name,
                                                                                      match) -> None:
    with pytest.raises(ValueError) as caught:
        make(**{typo: "detection"})
    message = str(caught.value)
    assert f"{env_name}: unknown keyword argument {typo!r}" in message
    assert f"did you mean {match!r}?" in message
    assert "valid: " in message and "render_size" in message  # the valid names are listed


def test_camera_size_given_as_a_string_is_a_clear_error() -> None:
    with pytest.raises(ValueError) as caught:
        gym.make(TRACK_GRASP, camera_size="128x128")
    message = str(caught.value)
    assert "camera_size" in message and "'128x128'" in message and "(width, height)" in message
    assert "1x2" not in message


@pytest.mark.parametrize("env_id, kwargs, words", [
    (LOCALIZATION, {"lidar_range_max": -8.0}, ["lidar_range_max", "LidarConfig.range_max", "-8.0", "(0, 1000]"]),
    (LOCALIZATION, {"lidar_beams": 2.5}, ["lidar_beams", "LidarConfig.num_beams", "2.5", "integer"]),
    (LOCALIZATION, {"odometry_alphas": (0.1, 0.1)}, ["odometry_alphas", "OdometryConfig.alphas", "4 non-negative"]),
    (LOCALIZATION, {"reflector_dropout": 2.0}, ["reflector_dropout", "ReflectorSensorConfig.dropout", "[0, 1]"]),
    (LOCALIZATION, {"distance_range": (5.0, 2.0)}, ["distance_range", "min < max", "(5.0, 2.0)"]),
    (LOCALIZATION, {"kidnap": (-1.0, 5.0, 5.0, 0.0)}, ["kidnap", "time_s >= 0"]),
    (LOCALIZATION, {"slip_std": "small"}, ["slip_std", "BaseConfig.slip_std", "'small'"]),
    (LOCALIZATION, {"settle_steps": True}, ["settle_steps", "integer", "True"]),
    (LOCALIZATION, {"render_size": (320,)}, ["render_size", "RenderConfig.size", "(width, height)"]),
    (LOCALIZATION, {"render_camera": {"pitch": 95.0}}, ["render_camera", "RenderCamera.pitch", "95.0", "[-89, 89]"]),
    (LOCALIZATION, {"render_camera": {"yawn": 5.0}}, ["render_camera", "'yawn'", "did you mean 'yaw'?"]),
    (TRACK_GRASP, {"lighting": "dim"}, ["lighting", "CameraConfig.lighting", "'dim'", "'dark'"]),
    (TRACK_GRASP, {"detection_miss_prob": 1.5}, ["detection_miss_prob", "DetectionConfig.miss_prob", "1.5"]),
    (TRACK_GRASP, {"max_tcp_speed": float("nan")}, ["max_tcp_speed", "ArmControlConfig.max_tcp_speed", "nan"]),
    (TRACK_GRASP, {"target": 3}, ["target", "TrackGraspTaskConfig.target", "3", "object name"]),
])
def test_a_bad_value_names_the_keyword_its_field_the_value_and_what_was_expected(env_id, kwargs, words) -> None:
    with pytest.raises(ValueError) as caught:
        gym.make(env_id, **kwargs)
    for word in words:
        assert word in str(caught.value), (word, str(caught.value))


def test_flat_keywords_reach_the_sensors_they_name() -> None:
    """Distinct values for every noise parameter: each lands where its name says (no positional forwarding)."""
    env = gym.make(LOCALIZATION, lidar_beams=720, lidar_range_noise=0.031, lidar_range_max=12.0, lidar_threads=1,
                   reflector_range_noise=0.0042, reflector_bearing_noise=0.0043, reflector_dropout=0.044,
                   reflector_blackouts=[(1.0, 2.0, 1)], odometry_alphas=(0.011, 0.012, 0.013, 0.014),
                   slip_std=(0.021, 0.022), max_linear_speed=0.41, max_angular_speed=0.91, max_linear_accel=0.81,
                   max_angular_accel=2.1, control_dt=0.25, initial_pose_std=(0.3, 0.2, 0.1), settle_steps=6,
                   position_tolerance=0.02, heading_tolerance=0.03, distance_range=(2.0, 6.0))
    inner = env.unwrapped
    try:
        lidar, reflectors, robot = inner.lidar, inner.reflector_sensor, inner.robot
        assert (lidar.num_beams, lidar.range_noise_std, lidar.range_max, lidar.num_threads) == (720, 0.031, 12.0, 1)
        assert lidar.rate_hz == 4.0 and inner.control_dt == 0.25
        assert (reflectors.range_std, reflectors.bearing_std, reflectors.dropout_prob) == (0.0042, 0.0043, 0.044)
        assert reflectors.range_max == 12.0 and reflectors.blackouts == (Blackout(1.0, 2.0, 1),)
        assert inner.odometry.alphas == (0.011, 0.012, 0.013, 0.014)
        assert robot.slip_std == (0.021, 0.022)
        assert (robot.max_linear_speed, robot.max_angular_speed) == (0.41, 0.91)
        assert (robot.max_linear_accel, robot.max_angular_accel) == (0.81, 2.1)
        np.testing.assert_array_equal(inner.initial_pose_std, [0.3, 0.2, 0.1])
        assert (inner.settle_steps, inner.position_tolerance, inner.heading_tolerance) == (6, 0.02, 0.03)
        assert inner.distance_range == (2.0, 6.0)
        assert np.allclose(env.action_space.high, [0.41, 0.91])
    finally:
        env.close()
    grasp = gym.make(TRACK_GRASP, detection_jitter_px=0.7, detection_miss_prob=0.08, detection_contrast_scale=2.5,
                     camera_size=(96, 64), lighting="dark", control="joint_velocity", control_hz=40.0,
                     max_joint_speed=1.2, lift_height=0.07, hold_time=0.5, object_speed=0.02, turn_std=0.4)
    inner = grasp.unwrapped
    try:
        assert (inner.jitter_px, inner.miss_prob, inner.contrast_scale) == (0.7, 0.08, 2.5)
        assert (inner.camera.width, inner.camera.height, inner.camera.lighting) == (96, 64, "dark")
        assert inner.control == "joint_velocity" and inner.control_dt == 0.025 and inner.substeps == 6
        assert np.allclose(grasp.action_space.high[:6], 1.2)
        assert (inner.lift_height, inner.hold_time, inner.object_speed, inner.turn_std) == (0.07, 0.5, 0.02, 0.4)
    finally:
        grasp.close()


def test_a_part_by_name_a_flat_keyword_and_yaml_give_the_same_config() -> None:
    flat = LOCALIZATION_KWARGS.build({"lidar_range_max": 8.0, "reflector_blackouts": [[1.0, 2.0, 0]]})
    by_part = LOCALIZATION_KWARGS.build({"lidar": {"range_max": 8.0},
                                         "reflectors": {"blackouts": [(1.0, 2.0, 0)]}})
    whole = LOCALIZATION_KWARGS.build({"lidar": LidarConfig(range_max=8.0),
                                       "reflectors": {"blackouts": [Blackout(1.0, 2.0, 0)]}})
    from_yaml = LOCALIZATION_KWARGS.build(yaml.safe_load("lidar:\n  range_max: 8\nreflector_blackouts: [[1, 2, 0]]\n"))
    assert flat == by_part == whole == from_yaml
    assert flat.lidar.range_max == 8.0 and flat.reflectors.blackouts == (Blackout(1.0, 2.0, 0),)
    assert flat.task == LocalizationConfig().task  # the rest keeps its defaults
    with pytest.raises(ValueError, match=r"lidar.range_max is given twice: in lidar= and as lidar_range_max"):
        LOCALIZATION_KWARGS.build({"lidar": {"range_max": 8.0}, "lidar_range_max": 9.0})
    with pytest.raises(ValueError, match=r"lidar must be a LidarConfig or a mapping of its fields"):
        LOCALIZATION_KWARGS.build({"lidar": 8.0})
    with pytest.raises(ValueError, match=r"unknown field 'rang_max'; did you mean 'range_max'"):
        LOCALIZATION_KWARGS.build({"lidar": {"rang_max": 8.0}})


def test_configs_are_frozen_and_typed_once_built() -> None:
    config = TRACK_GRASP_KWARGS.build({"camera_size": [96, 64], "object_speed": 0, "render_camera": {"yaw": 10}})
    assert config.camera.size == (96, 64) and isinstance(config.task.object_speed, float)
    assert config.render.camera == dataclasses.replace(TrackGraspConfig().render.camera, yaw=10.0)  # fields merged
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.camera.size = (8, 8)
    assert TrackGraspConfig().render.camera != CHASE_CAMERA  # TrackGrasp's own default view
    assert LocalizationConfig().render == RenderConfig() and RenderConfig().camera == CHASE_CAMERA


@pytest.mark.parametrize("env_class, table", [(LocalizationEnv, LOCALIZATION_KWARGS),
                                              (TrackGraspEnv, TRACK_GRASP_KWARGS)])
def test_the_docstring_lists_every_keyword_with_its_field_and_default(env_class, table) -> None:
    default = table.config_type()
    for key, (part, name) in table.flat.items():
        assert f"``{key}``: ``{part}.{name}`` = ``{getattr(getattr(default, part), name)!r}``" in env_class.__doc__
    assert "{kwargs_table}" not in env_class.__doc__


def test_render_size_and_camera_are_keywords() -> None:
    env = gym.make(LOCALIZATION, render_mode="rgb_array", render_size=(160, 96),
                   render_camera={"distance": 2.0, "pitch": -60.0})
    env.reset(seed=0)
    frame = env.render()
    camera = env.unwrapped.render_config.camera
    env.close()
    assert frame.shape == (96, 160, 3) and frame.std() > 5
    assert (camera.distance, camera.pitch, camera.target) == (2.0, -60.0, CHASE_CAMERA.target)


def test_the_render_camera_stands_where_its_angles_say() -> None:
    behind = RenderCamera(distance=2.0, yaw=0.0, pitch=0.0, target=(1.0, 0.0, 0.5))
    eye, target = behind.eye_and_target((3.0, 4.0, math.pi / 2))  # the base faces +y
    np.testing.assert_allclose(target, (3.0, 5.0, 0.5), atol=1e-12)
    np.testing.assert_allclose(eye, (3.0, 3.0, 0.5), atol=1e-12)  # 2 m behind the target
    above_left = RenderCamera(distance=2.0, yaw=-90.0, pitch=-30.0, target=(0.0, 0.0, 0.0))
    eye, _ = above_left.eye_and_target((0.0, 0.0, 0.0))  # looks towards -y from the robot's left, 30 deg down
    np.testing.assert_allclose(eye, (0.0, 2.0 * math.cos(math.radians(30)), 1.0), atol=1e-12)
