"""The camera calibration a policy is handed, drawn off the simulator's own (``CalibrationConfig``).

A real robot's ``camera_info`` comes from a checkerboard calibration and its hand-eye pose from a hand-eye
calibration; both are off by their residual errors, and the robot's software believes them. The v1 worlds hand
policies such a calibration: intrinsics ``K`` with focal length and principal point errors, and a URDF whose camera
mounting (the ``camera_optical_joint``, so the optical frame's pose in the flange) is off by a small rigid motion.
The simulator keeps rendering with the true camera.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from mobimanip.envs.config import CalibrationConfig

#: The joint whose origin places the optical frame on the camera body (the hand-eye pose's last link).
OPTICAL_JOINT = "camera_optical_joint"

#: Image width the principal-point error is stated for, px.
REFERENCE_WIDTH = 640


@dataclass(frozen=True)
class BelievedCalibration:
    """What the robot believes: ``K`` (px) and the optical frame's error ``T_true_believed`` (4x4, the believed
    optical frame in the true one: a policy that maps a point from the believed frame maps it this far off)."""

    K: np.ndarray
    optical_error: np.ndarray


def draw_calibration(K: np.ndarray, width: int, config: CalibrationConfig) -> BelievedCalibration:
    """The believed calibration of a camera with true intrinsics ``K`` and image ``width`` (px)."""
    rng = np.random.default_rng(config.seed)
    focal, principal, position, rotation = (rng.standard_normal(2), rng.standard_normal(2), rng.standard_normal(3),
                                            rng.standard_normal(3))
    believed = np.array(K, float)
    believed[0, 0] *= 1 + config.focal_std * focal[0]
    believed[1, 1] *= 1 + config.focal_std * focal[1]
    believed[:2, 2] += config.principal_point_std * width / REFERENCE_WIDTH * principal
    error = np.eye(4)
    error[:3, :3] = Rotation.from_rotvec(config.hand_eye_rotation_std * rotation).as_matrix()
    error[:3, 3] = config.hand_eye_position_std * position
    return BelievedCalibration(believed, error)


def _origin_matrix(origin: ET.Element) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", [float(v) for v in origin.get("rpy", "0 0 0").split()]).as_matrix()
    T[:3, 3] = [float(v) for v in origin.get("xyz", "0 0 0").split()]
    return T


def write_believed_urdf(urdf: str | Path, out: str | Path, optical_error: np.ndarray) -> Path:
    """A copy of ``urdf`` whose optical frame sits at ``T_optical @ optical_error`` on the camera body.

    Raises:
        ValueError: if the URDF has no :data:`OPTICAL_JOINT` with an ``origin``.
    """
    tree = ET.parse(urdf)
    joint = tree.getroot().find(f"joint[@name='{OPTICAL_JOINT}']")
    origin = None if joint is None else joint.find("origin")
    if origin is None:
        raise ValueError(f"{urdf}: no joint {OPTICAL_JOINT!r} with an <origin> to put the calibration error on")
    T = _origin_matrix(origin) @ np.asarray(optical_error, float)
    origin.set("xyz", " ".join(repr(float(v)) for v in T[:3, 3]))
    origin.set("rpy", " ".join(repr(float(v)) for v in Rotation.from_matrix(T[:3, :3]).as_euler("xyz")))
    out = Path(out)
    tree.write(out, encoding="unicode")
    return out


__all__ = ["BelievedCalibration", "draw_calibration", "write_believed_urdf"]
