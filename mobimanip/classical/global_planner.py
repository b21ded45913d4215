"""Global path planning on the robot's occupancy map: a shortest grid path, pulled straight.

:class:`GlobalPlanner` asks :class:`~mobimanip.maps.geodesic.GeodesicMap` (the one home of grid shortest paths:
scipy's :func:`~scipy.sparse.csgraph.dijkstra` on the 8-connected grid, the well-kept library implementation
here, since scikit-image is not installed) for a shortest path over the cells that keep ``inflation + margin``
from the obstacles, then pulls it straight: from each kept point it extends a straight leg as far along the
path as :meth:`ClearanceMap.segment_clearance` stays at least ``inflation``, so the robot follows a few straight
legs instead of a staircase of cells. The local planner (:mod:`mobimanip.classical.local_planner`) follows the
legs among the obstacles the map does not hold. Pure numpy + scipy; the map frame, metres and radians.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mobimanip.maps.geodesic import GeodesicMap, UnreachableGoalError, polyline_length, pull_taut
from mobimanip.maps.io import OccupancyMap


class NoPathError(ValueError):
    """No path keeps the inflation from the obstacles between the start and the goal."""


@dataclass(frozen=True)
class GlobalPath:
    """A planned path.

    Attributes:
        waypoints: ``(k, 2)`` map-frame positions in metres, in driving order: ``waypoints[0]`` is the start's
            position, ``waypoints[-1]`` the goal's; the points between are where a straight leg turns.
        length: the polyline's length, metres.
    """

    waypoints: np.ndarray
    length: float


class GlobalPlanner:
    """Shortest paths that keep the robot's inflation radius from the obstacles of its map.

    Args:
        occupancy: the robot's map.
        inflation: every straight leg keeps at least this clearance (a lower bound,
            :meth:`ClearanceMap.segment_clearance`) from the obstacles, metres: e.g. the chassis' half width plus
            a tracking margin.
        margin: the grid search uses only cells whose centres keep ``inflation + margin`` (metres), so that the
            legs between neighbouring cells keep ``inflation`` despite the clearance bound's slack, and the path
            does not graze the walls. The default, 0.1 m, is one cell diagonal plus a quarter cell of slack on a
            5 cm map with some room to spare.

    Raises:
        ValueError: for an inflation or margin that is not a non-negative number of metres.
    """

    def __init__(self, occupancy: OccupancyMap, inflation: float, margin: float = 0.1) -> None:
        for name, value in (("inflation", inflation), ("margin", margin)):
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a non-negative number of metres, got {value!r}")
        self.inflation, self.margin = float(inflation), float(margin)
        self.geodesic = GeodesicMap(occupancy, self.inflation + self.margin)
        self.clearance = self.geodesic.clearance

    def leg_is_clear(self, a: np.ndarray, b: np.ndarray) -> bool:
        """Whether the straight leg ``a -> b`` (map frame, metres) keeps :attr:`inflation` from the obstacles."""
        return self.clearance.segment_clearance(a, b) >= self.inflation

    def plan(self, start_pose: np.ndarray, goal_pose: np.ndarray) -> GlobalPath:
        """A path from the map-frame pose ``start_pose`` to ``goal_pose`` (``(x, y, theta)``, metres, radians;
        the headings are ignored: the local planner and the final docking take care of them).

        A start or goal that lies in no traversable cell is joined to the nearest one within ``inflation +
        margin`` of it.

        Raises:
            NoPathError: naming both poses and the inflation, when the goal or the start is farther than that from
                every traversable cell, or no traversable path joins them.
        """
        start, goal = np.asarray(start_pose, float), np.asarray(goal_pose, float)
        try:
            field = self.geodesic.distance_field(goal[:2])
            cells = field.path(start[:2])
            _, offset = self.geodesic.entry(start[:2])
            if float(offset) > self.geodesic.inflation:
                raise UnreachableGoalError(f"the start is {float(offset):.2f} m from the nearest traversable cell")
        except UnreachableGoalError as err:
            raise NoPathError(
                f"no path from the start {_pose_text(start)} to the goal {_pose_text(goal)} keeps the inflation "
                f"{self.inflation:.2f} m (+ {self.margin:.2f} m margin) from the obstacles: {err}") from err
        waypoints = pull_taut(np.vstack([start[:2], cells, goal[:2]]), self.clearance, self.inflation)
        return GlobalPath(waypoints, polyline_length(waypoints))


def _pose_text(pose: np.ndarray) -> str:
    heading = f", {pose[2]:.2f}" if len(pose) > 2 else ""
    return f"({pose[0]:.2f}, {pose[1]:.2f}{heading})"


__all__ = ["GlobalPath", "GlobalPlanner", "NoPathError"]
