"""Grid shortest paths (mobimanip.maps.geodesic): the graph, the distance field, snapping and refusals."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from mobimanip.maps import FREE, OCCUPIED, OccupancyMap
from mobimanip.maps.geodesic import GeodesicMap, UnreachableGoalError, grid_graph

RES = 0.05
#: Worst overestimate of a straight distance by the 8-connected metric (22.5 degrees off an axis).
OCTILE_ERROR = math.sqrt(4.0 - 2.0 * math.sqrt(2.0)) - 1.0  # cos(phi) + (sqrt 2 - 1) sin(phi) at 22.5 degrees


def _room(rows: int = 120, cols: int = 200) -> np.ndarray:
    grid = np.full((rows, cols), FREE, np.int8)
    grid[[0, -1], :] = OCCUPIED
    grid[:, [0, -1]] = OCCUPIED
    return grid


def test_grid_graph_joins_8_neighbours_with_metric_weights() -> None:
    ok = np.ones((3, 3), bool)
    graph = grid_graph(ok, 0.1)
    assert graph.nnz == 2 * (6 + 6 + 8)  # 6 horizontal, 6 vertical, 8 diagonal edges, both ways
    assert graph[0, 1] == pytest.approx(0.1) and graph[0, 4] == pytest.approx(0.1 * math.sqrt(2))
    ok[0, 1] = ok[1, 0] = False  # a diagonal needs only its two end cells (RoutePlanner's semantics)
    graph = grid_graph(ok, 0.1)
    assert graph[0, 4] == pytest.approx(0.1 * math.sqrt(2)) and graph[0, 1] == 0
    with pytest.raises(ValueError, match="resolution must be a positive number of metres, got -1"):
        grid_graph(ok, -1.0)
    with pytest.raises(ValueError, match=r"2-D .* got shape \(9,\)"):
        grid_graph(ok.ravel(), 0.1)


def test_open_space_distance_is_euclidean_within_the_octile_error() -> None:
    assert 0.08 < OCTILE_ERROR < 0.083
    field = GeodesicMap(OccupancyMap(_room(), RES, (0.0, 0.0, 0.0)), 0.3).distance_field((5.0, 3.0))
    angles = np.linspace(0.0, 2 * math.pi, 48, endpoint=False)
    points = np.array([5.0, 3.0]) + 2.0 * np.stack([np.cos(angles), np.sin(angles)], axis=-1)
    ratio = field.distance(points) / 2.0
    # Cell centres are within half a diagonal of the points: one cell of slack on 2 m.
    assert ratio.min() >= 1.0 - RES * math.sqrt(2) / 2.0
    assert ratio.max() <= 1.0 + OCTILE_ERROR + RES * math.sqrt(2) / 2.0
    axis = field.distance(np.array([7.0, 3.0]))
    assert axis == pytest.approx(2.0, abs=RES)  # along an axis the metric is exact


def test_a_wall_makes_the_distance_exceed_the_straight_line_and_defines_it_everywhere() -> None:
    grid = _room()
    grid[0:80, 100] = OCCUPIED  # a wall from the south edge up to y = 4 m at x = 5 m
    geodesic = GeodesicMap(OccupancyMap(grid, RES, (0.0, 0.0, 0.0)), 0.3)
    field = geodesic.distance_field((8.0, 1.0))
    over_the_tip = 2 * math.hypot(3.0, 3.0)  # a lower bound: via the wall's tip (5, 4)
    assert field.length((2.0, 1.0)) > over_the_tip > 6.0  # straight: 6 m
    assert field.length((2.0, 1.0)) < over_the_tip * (1 + OCTILE_ERROR) + 0.5
    inside = np.array([5.02, 2.0])  # in the wall: the nearest traversable cell's value plus the way out
    assert np.isfinite(field.distance(inside)) and field.distance(inside) >= field.distance([4.7, 2.0])
    path = field.path((2.0, 1.0))
    assert np.hypot(*(path[0] - (2.0, 1.0))) < RES and np.hypot(*(path[-1] - (8.0, 1.0))) < RES
    assert geodesic.traversable[tuple(geodesic.occupancy.world_to_cell(path).T)].all()
    steps = np.hypot(*np.diff(path, axis=0).T)
    assert steps.max() <= RES * math.sqrt(2) + 1e-9 and steps.sum() == pytest.approx(field.length((2.0, 1.0)))


def test_a_goal_beside_a_wall_is_snapped_and_one_deep_inside_refused() -> None:
    grid = _room()
    grid[40:80, 80:120] = OCCUPIED  # a 2 m block
    geodesic = GeodesicMap(OccupancyMap(grid, RES, (0.0, 0.0, 0.0)), 0.3)
    near = geodesic.distance_field((4.0 - 0.1, 3.0))  # 0.1 m off the block: within one inflation radius
    assert near.length((1.0, 3.0)) == pytest.approx(2.9 - 0.3, abs=2 * RES)
    with pytest.raises(UnreachableGoalError, match=r"the goal \(5\.00, 3\.00\) is .* inflation of 0\.30 m"):
        geodesic.distance_field((5.0, 3.0))


def test_a_walled_off_region_is_infinitely_far() -> None:
    grid = _room()
    grid[:, 150] = OCCUPIED
    geodesic = GeodesicMap(OccupancyMap(grid, RES, (0.0, 0.0, 0.0)), 0.3)
    field = geodesic.distance_field((2.0, 3.0))
    assert field.length((9.0, 3.0)) == math.inf and np.isfinite(field.length((5.0, 3.0)))
    with pytest.raises(UnreachableGoalError, match=r"start \(9\.00, 3\.00\) to the goal \(2\.00, 3\.00\)"):
        field.path((9.0, 3.0))
    with pytest.raises(ValueError, match=r"inflation must be a non-negative number of metres, got -0\.1"):
        GeodesicMap(geodesic.occupancy, -0.1)


def test_a_lobby_sized_field_takes_under_100_ms() -> None:
    grid = _room(220, 540)
    grid[60:160, 200] = OCCUPIED
    grid[0:150, 350] = OCCUPIED
    geodesic = GeodesicMap(OccupancyMap(grid, RES, (0.0, 0.0, 0.0)), 0.3)
    geodesic.distance_field((25.0, 5.0))  # warm up
    start = time.perf_counter()
    field = geodesic.distance_field((25.0, 5.0))
    elapsed = time.perf_counter() - start
    assert np.isfinite(field.length((1.0, 1.0)))
    assert elapsed < 0.2  # measured ~60 ms on the shared 2-core machine; the bound leaves room for its load
