"""Camera calibration files in the ROS ``camera_calibration`` YAML format (what a RealSense driver publishes).

A policy reads the wrist camera's intrinsics from such a file, in simulation as on the real robot.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from mobimanip.yaml_files import read_yaml_mapping


@dataclass(frozen=True)
class CameraInfo:
    """Pinhole intrinsics of an undistorted camera.

    Attributes:
        width: image width, px.
        height: image height, px.
        K: ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` in px, for the optical frame (x right, y down, z forward).
        frame_id: the optical frame's name in the robot URDF.
    """

    width: int
    height: int
    K: np.ndarray
    frame_id: str = "camera_optical_frame"


def write_camera_info(info: CameraInfo, path: str | Path, name: str = "wrist_camera") -> Path:
    """Write ``info`` as a ROS camera_info YAML (plumb-bob model with zero distortion)."""
    path = Path(path)
    K = np.asarray(info.K, float)
    P = np.hstack([K, np.zeros((3, 1))])
    doc = {
        "image_width": int(info.width), "image_height": int(info.height), "camera_name": name,
        "frame_id": info.frame_id,
        "camera_matrix": {"rows": 3, "cols": 3, "data": [float(v) for v in K.ravel()]},
        "distortion_model": "plumb_bob",
        "distortion_coefficients": {"rows": 1, "cols": 5, "data": [0.0] * 5},
        "rectification_matrix": {"rows": 3, "cols": 3, "data": [float(v) for v in np.eye(3).ravel()]},
        "projection_matrix": {"rows": 3, "cols": 4, "data": [float(v) for v in P.ravel()]},
    }
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def read_camera_info(path: str | Path) -> CameraInfo:
    """Read a ROS camera_info YAML; errors name the file and the field that is missing or malformed."""
    path = Path(path)
    doc = read_yaml_mapping(path, "camera info", expected="a camera_info mapping")
    try:
        width, height = int(doc["image_width"]), int(doc["image_height"])
        K = np.array(doc["camera_matrix"]["data"], float).reshape(3, 3)
    except (KeyError, TypeError, ValueError) as err:
        raise ValueError(f"{path}: needs image_width, image_height and a 3x3 camera_matrix.data ({err})") from err
    if width < 1 or height < 1 or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ValueError(f"{path}: bad intrinsics: {width}x{height}, K={K.tolist()}")
    return CameraInfo(width, height, K, str(doc.get("frame_id", "camera_optical_frame")))
