"""ObstacleMemory: what the scanner's blind radius hides is remembered; what a beam passes through is forgotten."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mobimanip.classical.obstacle_memory import ObstacleMemory
from mobimanip.lidar_info import LidarInfo

LIDAR = LidarInfo(num_beams=360, angle_min=-math.pi, angle_increment=2 * math.pi / 360, range_min=0.5,
                  range_max=30.0, scan_time=0.125)


def _scan_with(point: np.ndarray | None, pose: np.ndarray) -> np.ndarray:
    """A scan that sees nothing but ``point`` (when it lies beyond the minimum range)."""
    ranges = np.full(LIDAR.num_beams, LIDAR.range_max)
    if point is not None:
        rel = point - pose[:2]
        r = float(np.hypot(*rel))
        k = round((math.atan2(rel[1], rel[0]) - pose[2] - LIDAR.angle_min) / LIDAR.angle_increment) % 360
        if r >= LIDAR.range_min:
            ranges[k] = r
    return ranges


def test_a_point_inside_the_blind_radius_is_kept_and_a_cleared_one_forgotten() -> None:
    memory = ObstacleMemory(LIDAR)
    chair = np.array([2.0, 0.0])
    pose = np.array([0.0, 0.0, 0.0])
    memory.update(chair[None], _scan_with(chair, pose), pose, 0.0)
    near = np.array([1.7, 0.0, 0.0])  # 0.3 m from the chair: inside the 0.5 m blind radius
    kept = memory.update(np.zeros((0, 2)), _scan_with(None, near), near, 1.0)
    assert len(kept) == 1 and np.allclose(kept[0], chair)
    far = np.array([0.0, 0.0, 0.0])  # back where the beam would see it: the chair has gone
    assert len(memory.update(np.zeros((0, 2)), _scan_with(None, far), far, 2.0)) == 0


def test_a_point_behind_something_nearer_is_kept_and_old_points_expire() -> None:
    memory = ObstacleMemory(LIDAR, max_age=3.0)
    box = np.array([3.0, 0.0])
    pose = np.array([0.0, 0.0, 0.0])
    memory.update(box[None], _scan_with(box, pose), pose, 0.0)
    occluder = np.array([1.0, 0.0])
    assert len(memory.update(np.zeros((0, 2)), _scan_with(occluder, pose), pose, 1.0)) == 1
    assert len(memory.update(np.zeros((0, 2)), _scan_with(occluder, pose), pose, 3.5)) == 0


def test_points_merge_on_the_grid_and_bad_settings_are_refused() -> None:
    memory = ObstacleMemory(LIDAR, cell=0.05)
    pose = np.zeros(3)
    points = np.array([[2.001, 0.001], [2.004, 0.003], [2.5, 0.0]])
    assert len(memory.update(points, _scan_with(None, pose), pose, 0.0)) == 2
    with pytest.raises(ValueError, match="max_age"):
        ObstacleMemory(LIDAR, max_age=0.0)
