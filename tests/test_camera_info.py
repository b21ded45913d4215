"""The ROS camera_info file the TrackGrasp env writes and the IBVS policies read."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import mobimanip  # noqa: F401
from mobimanip.camera_info import CameraInfo, read_camera_info, write_camera_info


def test_round_trip(tmp_path) -> None:
    K = np.array([[123.0, 0.0, 64.0], [0.0, 124.0, 63.5], [0.0, 0.0, 1.0]])
    path = write_camera_info(CameraInfo(128, 96, K, "cam"), tmp_path / "c.yaml")
    info = read_camera_info(path)
    assert (info.width, info.height, info.frame_id) == (128, 96, "cam")
    np.testing.assert_array_equal(info.K, K)


@pytest.mark.parametrize(("text", "match"), [("[1, 2]", "mapping"), ("image_width: 8\n", "camera_matrix"),
                                             ("image_width: 8\nimage_height: 8\ncamera_matrix: {data: [1, 2]}\n",
                                              "camera_matrix")])
def test_malformed_files_are_named(tmp_path, text: str, match: str) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ValueError, match=match):
        read_camera_info(path)
    with pytest.raises(FileNotFoundError, match=r"missing\.yaml"):
        read_camera_info(tmp_path / "missing.yaml")


def test_track_grasp_publishes_its_camera_intrinsics() -> None:
    env = gym.make("mobimanip/TrackGrasp-v0", obs_mode="detection", camera_size=(96, 64))
    try:
        info = read_camera_info(env.unwrapped.prior_knowledge()["camera_info"])
        assert (info.width, info.height) == (96, 64)
        np.testing.assert_allclose(info.K, env.unwrapped.camera.K)
    finally:
        env.close()
