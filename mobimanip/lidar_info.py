"""The 2-D lidar's published geometry as a YAML file: what a localizer needs to know about the scanner.

ROS publishes it with every ``sensor_msgs/LaserScan`` (``angle_min``, ``angle_increment``, ``range_min``,
``range_max``) and the mounting in ``/tf``; here it is one file that ``prior_knowledge()["lidar"]`` names, so
that a localizer takes the scanner's range and beams from the sensor, in simulation as on the real robot,
never from a copy of a default (as the wrist camera's intrinsics come from ``camera_info``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from mobimanip.yaml_files import read_yaml_mapping


@dataclass(frozen=True)
class LidarInfo:
    """A planar scanner's beams and mounting.

    Beam ``k`` points at bearing ``angle_min + k * angle_increment`` in the scanner's frame (x forward,
    counter-clockwise positive), as a ROS ``LaserScan``.

    Attributes:
        num_beams: beams per scan.
        angle_min: bearing of beam 0, rad.
        angle_increment: bearing step between beams, rad.
        range_min: minimum range, m.
        range_max: maximum range, m: a beam with no return reads it.
        scan_time: time between scans, s.
        mount_xyz: position of the scanner's frame in ``base_link``, m.
        mount_yaw: yaw of the scanner's frame in ``base_link``, rad.
        frame_id: the scanner's frame in the robot URDF.
        time_increment: time between two beams' measurements, s (``LaserScan.time_increment``; 0 for a scan whose
            beams are all taken at once, as in the ideal world).
    """

    num_beams: int
    angle_min: float
    angle_increment: float
    range_min: float
    range_max: float
    scan_time: float
    mount_xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mount_yaw: float = 0.0
    frame_id: str = "lidar_link"
    time_increment: float = 0.0

    def angles(self) -> np.ndarray:
        """``(num_beams,)`` beam bearings in the scanner's frame, rad."""
        return self.angle_min + self.angle_increment * np.arange(self.num_beams)

    @property
    def laser_pose(self) -> tuple[float, float, float]:
        """``(x, y, yaw)`` of the scanner in ``base_link`` (m, rad), as AMCL's ``laser_pose`` takes it."""
        return (self.mount_xyz[0], self.mount_xyz[1], self.mount_yaw)


def write_lidar_info(info: LidarInfo, path: str | Path) -> Path:
    """Write ``info`` as YAML (``LaserScan`` field names; floats written exactly)."""
    path = Path(path)
    x, y, z = (float(v) for v in info.mount_xyz)
    doc = {
        "frame_id": info.frame_id, "num_beams": int(info.num_beams), "angle_min": float(info.angle_min),
        "angle_max": float(info.angle_min + (info.num_beams - 1) * info.angle_increment),
        "angle_increment": float(info.angle_increment), "range_min": float(info.range_min),
        "range_max": float(info.range_max), "scan_time": float(info.scan_time),
        "time_increment": float(info.time_increment),
        "mounting": {"parent": "base_link", "x": x, "y": y, "z": z, "yaw": float(info.mount_yaw)},
    }
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def read_lidar_info(path: str | Path) -> LidarInfo:
    """Read a lidar YAML; errors name the file and the field that is missing or malformed."""
    path = Path(path)
    doc = read_yaml_mapping(path, "lidar info", expected="a lidar info mapping")
    try:
        mounting = doc["mounting"]
        info = LidarInfo(int(doc["num_beams"]), float(doc["angle_min"]), float(doc["angle_increment"]),
                         float(doc["range_min"]), float(doc["range_max"]), float(doc["scan_time"]),
                         (float(mounting["x"]), float(mounting["y"]), float(mounting["z"])), float(mounting["yaw"]),
                         str(doc.get("frame_id", "lidar_link")), float(doc.get("time_increment", 0.0)))
    except (KeyError, TypeError, ValueError) as err:
        raise ValueError(f"{path}: needs num_beams, angle_min, angle_increment, range_min, range_max, scan_time "
                         f"and mounting.x/y/z/yaw ({type(err).__name__}: {err})") from err
    numbers = (info.angle_min, info.angle_increment, info.range_min, info.range_max, info.scan_time, *info.mount_xyz,
               info.mount_yaw, info.time_increment)
    if not all(math.isfinite(v) for v in numbers):
        raise ValueError(f"{path}: every number must be finite, got {numbers}")
    if info.time_increment < 0 or info.time_increment * info.num_beams > info.scan_time * (1 + 1e-9):
        raise ValueError(f"{path}: expected 0 <= time_increment <= scan_time / num_beams, got {info.time_increment}")
    if info.num_beams < 1 or info.angle_increment <= 0 or not 0 <= info.range_min < info.range_max:
        raise ValueError(f"{path}: expected num_beams >= 1, angle_increment > 0 and 0 <= range_min < range_max, "
                         f"got {info.num_beams}, {info.angle_increment}, {info.range_min}, {info.range_max}")
    return info


__all__ = ["LidarInfo", "read_lidar_info", "write_lidar_info"]
