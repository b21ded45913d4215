"""The global planner: a shortest grid path pulled into a few straight legs, and clear refusals."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from mobimanip.classical.global_planner import GlobalPlanner, NoPathError
from mobimanip.maps import FREE, OCCUPIED, OccupancyMap
from mobimanip.maps.geodesic import polyline_length

RES = 0.05
TIP = np.array([5.025, 3.975])  # centre of the top cell of the wall


def _room(wall: bool = True, closed: bool = False) -> OccupancyMap:
    grid = np.full((120, 200), FREE, np.int8)  # 10 m x 6 m
    grid[[0, -1], :] = OCCUPIED
    grid[:, [0, -1]] = OCCUPIED
    if wall:
        grid[0:80, 100] = OCCUPIED  # x = 5 m, from the south edge up to y = 4 m
    if closed:
        grid[:, 100] = OCCUPIED
    return OccupancyMap(grid, RES, (0.0, 0.0, 0.0))


def _over_the_tip(a: np.ndarray, b: np.ndarray, r: float) -> float:
    """Analytical shortest path from a to b round the north side of a disc of radius r about the wall's tip:
    two tangents and the arc between them."""
    da, db = np.hypot(*(a - TIP)), np.hypot(*(b - TIP))
    angle_a, angle_b = math.atan2(*(a - TIP)[::-1]), math.atan2(*(b - TIP)[::-1])
    swept = 2 * math.pi - abs(angle_a - angle_b)  # the long way round, over the top
    return math.sqrt(da**2 - r**2) + math.sqrt(db**2 - r**2) + r * (swept - math.acos(r / da) - math.acos(r / db))


def test_the_path_round_a_wall_has_the_analytical_length_within_one_cell() -> None:
    planner = GlobalPlanner(_room(), inflation=0.3)
    start, goal = np.array([2.0, 1.0, 0.0]), np.array([8.0, 1.0, math.pi])
    path = planner.plan(start, goal)
    np.testing.assert_array_equal(path.waypoints[0], start[:2])
    np.testing.assert_array_equal(path.waypoints[-1], goal[:2])
    assert 3 <= len(path.waypoints) <= 6  # a few legs, not a staircase of cells
    assert path.length == pytest.approx(polyline_length(path.waypoints))
    # The taut string keeps between the inflation and the inflation plus the margin from the tip.
    low = _over_the_tip(start[:2], goal[:2], planner.inflation)
    high = _over_the_tip(start[:2], goal[:2], planner.inflation + planner.margin)
    assert low - RES <= path.length <= high + RES, (low, path.length, high)
    for a, b in itertools.pairwise(path.waypoints):
        assert planner.clearance.segment_clearance(a, b) >= planner.inflation


def test_open_space_is_one_straight_leg() -> None:
    path = GlobalPlanner(_room(wall=False), inflation=0.3).plan((1.0, 1.0, 0.0), (9.0, 5.0, 0.0))
    assert len(path.waypoints) == 2 and path.length == pytest.approx(math.hypot(8.0, 4.0))


def test_an_unreachable_goal_is_refused_naming_both_poses_and_the_inflation() -> None:
    planner = GlobalPlanner(_room(closed=True), inflation=0.3)
    with pytest.raises(NoPathError, match=r"start \(2\.00, 1\.00, 0\.00\) to the goal \(8\.00, 1\.00, 3\.14\) keeps "
                                          r"the inflation 0\.30 m"):
        planner.plan((2.0, 1.0, 0.0), (8.0, 1.0, math.pi))
    with pytest.raises(NoPathError, match=r"goal \(11\.00, 1\.00, 0\.00\).*the goal \(11\.00, 1\.00\) is"):
        GlobalPlanner(_room(), inflation=0.3).plan((2.0, 1.0, 0.0), (11.0, 1.0, 0.0))  # off the map
    with pytest.raises(NoPathError, match=r"start \(11\.00, 1\.00, 0\.00\)"):
        GlobalPlanner(_room(), inflation=0.3).plan((11.0, 1.0, 0.0), (8.0, 1.0, 0.0))
    with pytest.raises(ValueError, match="margin must be a non-negative number of metres, got nan"):
        GlobalPlanner(_room(), inflation=0.3, margin=math.nan)
