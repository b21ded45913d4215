"""A memory of the obstacles the scan showed and the map lacks, cleared by ray tracing (nav2's obstacle layer).

The NAV350 reports nothing closer than its minimum range (0.5 m), so a chair that the robot drives up to
vanishes from the scan exactly when it matters: 0.25 m beside the chassis. nav2's costmap keeps what it marked
until a later beam passes through the cell ("clearing" by ray tracing); :class:`ObstacleMemory` does the same for
points: each scan adds its unexplained endpoints (map frame), and a remembered point is forgotten only when the
beam at its bearing now reaches beyond it (so it is gone, e.g. a person who walked on) or after ``max_age``
seconds. A point inside the scanner's blind radius, or behind something nearer, is kept. Points are merged on a
grid of ``cell`` metres so the memory stays small. Pure numpy; map frame, metres, radians, seconds.
"""

from __future__ import annotations

import math

import numpy as np

from mobimanip.geometry import compose, wrap_angle
from mobimanip.lidar_info import LidarInfo


class ObstacleMemory:
    """Remembered obstacle points of one robot's scans.

    Args:
        lidar: the scanner's published geometry (beams, minimum and maximum range, mounting in ``base_link``).
        max_age: a point not seen again for this long is forgotten, s.
        clear_slack: a beam must reach this far beyond a point to clear it, m (range noise and the point's
            own surface).
        cell: points closer than this merge into one, m.
    """

    def __init__(self, lidar: LidarInfo, max_age: float = 10.0, clear_slack: float = 0.15, cell: float = 0.05) -> None:
        for name, value in (("max_age", max_age), ("clear_slack", clear_slack), ("cell", cell)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        self.lidar = lidar
        self.max_age, self.clear_slack, self.cell = float(max_age), float(clear_slack), float(cell)
        self.points = np.zeros((0, 2))
        """``(m, 2)`` remembered points, map frame, m."""
        self.seen = np.zeros(0)
        """``(m,)`` when each was last seen, s."""

    def update(self, new_points: np.ndarray, ranges: np.ndarray, pose_map: np.ndarray, time: float) -> np.ndarray:
        """Add a scan's unexplained endpoints and clear what the scan sees through; returns :attr:`points`.

        Args:
            new_points: ``(k, 2)`` this scan's unexplained endpoints, map frame, m.
            ranges: ``(num_beams,)`` the scan, m.
            pose_map: ``(x, y, theta)`` of ``base_link`` in the map when the scan was taken.
            time: the scan's time, s.
        """
        info = self.lidar
        keep = np.ones(len(self.points), bool)
        if len(self.points):
            sensor = compose(np.asarray(pose_map, float), np.asarray(info.laser_pose, float))
            rel = self.points - sensor[:2]
            distance = np.hypot(rel[:, 0], rel[:, 1])
            bearing = wrap_angle(np.arctan2(rel[:, 1], rel[:, 0]) - sensor[2])
            beam = np.round((bearing - info.angle_min) / info.angle_increment).astype(int) % info.num_beams
            measured = np.asarray(ranges, float)[beam]
            seen_through = (distance > info.range_min + self.clear_slack) & (measured > distance + self.clear_slack)
            keep = ~seen_through & (time - self.seen <= self.max_age)
        points = np.concatenate([self.points[keep], np.asarray(new_points, float).reshape(-1, 2)])
        seen = np.concatenate([self.seen[keep], np.full(len(new_points), float(time))])
        if len(points):  # merge on the grid, keeping the latest sighting of each cell
            order = np.argsort(-seen, kind="stable")
            keys = np.floor(points[order] / self.cell).astype(np.int64)
            _, first = np.unique(keys, axis=0, return_index=True)
            chosen = order[np.sort(first)]
            points, seen = points[chosen], seen[chosen]
        self.points, self.seen = points, seen
        return self.points


__all__ = ["ObstacleMemory"]
