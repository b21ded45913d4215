"""The calibration handed to policies (mobimanip.envs.calibration): drawn off the truth as configured."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import mobimanip  # noqa: F401  (registers the envs)
from mobimanip import robot_model
from mobimanip.camera_info import read_camera_info
from mobimanip.classical.kinematics import ArmKinematics
from mobimanip.envs.calibration import draw_calibration
from mobimanip.envs.config import CalibrationConfig, ConfigError

ERRORS = {"calibration_focal_std": 0.005, "calibration_principal_point_std": 2.0,
          "calibration_hand_eye_position_std": 0.002, "calibration_hand_eye_rotation_std": 0.005}


def test_without_errors_policies_get_the_simulators_camera():
    env = gym.make("mobimanip/TrackGrasp-v0", obs_mode="detection")
    files = env.unwrapped.prior_knowledge()
    assert files["robot_urdf"] == robot_model.ROBOT_URDF
    np.testing.assert_array_equal(read_camera_info(files["camera_info"]).K, env.unwrapped.camera.K)
    env.close()


def test_believed_camera_info_and_mounting_are_off_by_the_drawn_error():
    env = gym.make("mobimanip/TrackGrasp-v0", obs_mode="detection", calibration_seed=3, **ERRORS)
    files = env.unwrapped.prior_knowledge()
    K_true = env.unwrapped.camera.K
    believed = draw_calibration(K_true, env.unwrapped.camera.width, env.unwrapped.calibration)
    K = read_camera_info(files["camera_info"]).K
    np.testing.assert_allclose(K, believed.K, rtol=1e-9)
    assert not np.allclose(K, K_true)
    assert np.all(np.abs(K[[0, 1], [0, 1]] / K_true[[0, 1], [0, 1]] - 1) < 5 * 0.005)
    assert np.all(np.abs(K[:2, 2] - K_true[:2, 2]) < 5 * 2.0 * env.unwrapped.camera.width / 640)
    # the believed URDF puts the optical frame at the true one moved by the error, in every arm pose
    true_kin, believed_kin = ArmKinematics(robot_model.ROBOT_URDF), ArmKinematics(files["robot_urdf"])
    frame = robot_model.CAMERA_LINK  # the optical frame, which camera_info is for
    for q in np.random.default_rng(0).uniform(-2, 2, (5, 6)):
        np.testing.assert_allclose(believed_kin.forward(q, frame), true_kin.forward(q, frame) @ believed.optical_error,
                                   atol=1e-9)
        np.testing.assert_allclose(believed_kin.forward(q, "tcp"), true_kin.forward(q, "tcp"), atol=1e-12)
    offset = np.linalg.norm(believed.optical_error[:3, 3])
    assert 0 < offset < 5 * 0.002 * np.sqrt(3)
    env.close()


def test_the_errors_follow_the_configured_spread():
    """Over 400 robots (seeds) the relative focal errors have the configured standard deviation (chi-square, 99.9 %
    bounds: 0.85-1.17 of it), and each seed is one robot: the same seed, the same calibration."""
    config = {"focal_std": 0.004, "principal_point_std": 1.5, "hand_eye_position_std": 0.002,
              "hand_eye_rotation_std": 0.005}
    K = np.array([[123.0, 0, 64], [0, 123.0, 64], [0, 0, 1]])
    draws = [draw_calibration(K, 128, CalibrationConfig(seed=s, **config)) for s in range(400)]
    focal = np.array([d.K[0, 0] / 123.0 - 1 for d in draws])
    shift = np.array([np.linalg.norm(d.optical_error[:3, 3]) for d in draws])
    assert 0.85 < focal.std() / 0.004 < 1.17
    assert 0.85 < np.sqrt(np.mean(shift ** 2) / 3) / 0.002 < 1.17
    again = draw_calibration(K, 128, CalibrationConfig(seed=7, **config))
    np.testing.assert_array_equal(again.K, draws[7].K)


def test_calibration_config_is_validated():
    with pytest.raises(ConfigError, match="focal_std"):
        CalibrationConfig(focal_std=-0.1)
    with pytest.raises(ConfigError, match="seed"):
        CalibrationConfig(seed=-1)
