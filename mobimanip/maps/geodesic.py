"""Grid shortest paths on an occupancy map: the one home of the 8-connected grid graph and geodesic distances.

The env's reward and SPL (the path length to the goal from anywhere) and the global planner's paths both come
from here, so that they measure one and the same thing. A cell is *traversable* when its centre is at least
``inflation`` metres from the nearest obstacle cell centre (:attr:`ClearanceMap.centre_distance`); the graph joins
each traversable cell to its 8 neighbours that are traversable (a diagonal edge whenever both end cells are, the
semantics :class:`~mobimanip.classical.navigation.RoutePlanner` has always had), with edge weights in metres.
The shortest paths are scipy's :func:`scipy.sparse.csgraph.dijkstra` (a well-kept library implementation;
scikit-image's ``MCP`` is not installed here). Pure numpy + scipy.

The 8-connected (octile) metric, ``cos(phi) + (sqrt(2) - 1) sin(phi)`` per metre at ``phi <= 45`` degrees off a
grid axis, overestimates a straight Euclidean distance by at most ``sqrt(4 - 2 sqrt(2)) - 1 = 8.2 %`` (at 22.5
degrees) and never underestimates it.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix, csr_matrix
from scipy.sparse.csgraph import dijkstra

from mobimanip.maps.clearance import ClearanceMap
from mobimanip.maps.io import OccupancyMap

#: The four neighbour offsets ``(d_row, d_col)`` whose edges (both ways) make the 8-connected grid.
_OFFSETS = ((0, 1), (1, 0), (1, 1), (1, -1))


class UnreachableGoalError(ValueError):
    """The goal (or a start) lies farther than one inflation radius from every traversable cell, or no
    traversable path joins them."""


def grid_graph(traversable: np.ndarray, resolution: float) -> csr_matrix:
    """The symmetric 8-connected graph over the traversable cells of a grid.

    Node ``row * cols + col`` is cell ``(row, col)``. An edge joins two 4- or diagonal neighbours whenever both
    cells are traversable (a diagonal does not need the two cells beside it); its weight is the distance between
    the cell centres, ``resolution`` or ``sqrt(2) resolution`` metres. Non-traversable cells are isolated nodes.

    Args:
        traversable: ``(rows, cols)`` boolean grid.
        resolution: cell size, metres.

    Returns:
        ``(rows * cols, rows * cols)`` CSR matrix of edge weights in metres.

    Raises:
        ValueError: for a grid that is not 2-D or a resolution that is not a positive number of metres.
    """
    ok = np.asarray(traversable, dtype=bool)
    if ok.ndim != 2:
        raise ValueError(f"traversable must be a 2-D (rows, cols) grid, got shape {ok.shape}")
    if not (math.isfinite(resolution) and resolution > 0):
        raise ValueError(f"resolution must be a positive number of metres, got {resolution!r}")
    rows, cols = ok.shape
    index = np.arange(rows * cols).reshape(rows, cols)
    heads, tails, weights = [], [], []
    for dr, dc in _OFFSETS:
        a = (slice(0, rows - dr), slice(max(-dc, 0), cols - max(dc, 0)))
        b = (slice(dr, rows), slice(max(dc, 0), cols - max(-dc, 0)))
        both = ok[a] & ok[b]
        heads.append(index[a][both])
        tails.append(index[b][both])
        weights.append(np.full(int(both.sum()), resolution * math.hypot(dr, dc)))
    h, t, w = np.concatenate(heads), np.concatenate(tails), np.concatenate(weights)
    return coo_matrix((np.r_[w, w], (np.r_[h, t], np.r_[t, h])), shape=(rows * cols,) * 2).tocsr()


def polyline_length(points: np.ndarray) -> float:
    """Length of the polyline through ``(k, 2)`` points, metres (0 for fewer than two points)."""
    points = np.asarray(points, float)
    return float(np.hypot(*np.diff(points, axis=0).T).sum()) if len(points) > 1 else 0.0


def pull_taut(points: np.ndarray, clearance: ClearanceMap, min_clearance: float, sweeps: int = 3,
              bisections: int = 12) -> np.ndarray:
    """Pull a grid path ``(k, 2)`` (map frame, metres) taut while every straight leg keeps ``min_clearance``.

    First string pulling: from each kept point the leg extends as far along the path as
    :meth:`ClearanceMap.segment_clearance` stays at least ``min_clearance`` (consecutive points are always kept,
    so the result ends where the path does). Then each turning point (a cell centre, a little off the taut
    string round a corner) is pulled towards the chord of its neighbours while both its legs stay clear, and
    dropped when the chord itself is clear. The result is the any-angle path a robot drives, and its length
    (:func:`polyline_length`) the path length that the 8-connected grid overestimates by up to 8 %.
    """
    def clear(a: np.ndarray, b: np.ndarray) -> bool:
        return clearance.segment_clearance(a, b) >= min_clearance

    points = np.asarray(points, float)
    kept, i, last = [0], 0, len(points) - 1
    while i < last:
        j = i + 1
        while j < last and clear(points[i], points[j + 1]):
            j += 1
        kept.append(j)
        i = j
    taut = [points[k] for k in kept]
    for _ in range(sweeps):
        i = 1
        while i < len(taut) - 1:
            before, point, after = taut[i - 1], taut[i], taut[i + 1]
            if clear(before, after):
                del taut[i]
                continue
            chord = after - before
            t = np.clip(np.dot(point - before, chord) / max(float(np.dot(chord, chord)), 1e-18), 0.0, 1.0)
            target = before + t * chord
            lo, hi = 0.0, 1.0
            for _ in range(bisections):
                mid = 0.5 * (lo + hi)
                moved = point + mid * (target - point)
                lo, hi = (mid, hi) if clear(before, moved) and clear(moved, after) else (lo, mid)
            taut[i] = point + lo * (target - point)
            i += 1
    return np.vstack(taut)


class GeodesicField:
    """Shortest-path distances to one goal over a :class:`GeodesicMap` (built by :meth:`GeodesicMap.distance_field`).

    Attributes:
        goal_xy: the goal as given, map frame, metres.
        goal_cell: the traversable cell ``(row, col)`` the search started from (the goal's own cell, or the
            nearest traversable one when the goal's cell is not).
        cell_distance: ``(rows, cols)`` path length from each cell centre to the goal cell's centre, metres
            (``inf`` for cells not connected to it, non-traversable cells included).
    """

    def __init__(self, geodesic: GeodesicMap, goal_xy: np.ndarray, goal_cell: np.ndarray,
                 distance: np.ndarray, predecessors: np.ndarray) -> None:
        self._map = geodesic
        self.goal_xy = np.asarray(goal_xy, float)
        self.goal_cell = goal_cell
        self.cell_distance = distance.reshape(geodesic.occupancy.shape)
        self._predecessors = predecessors
        self._table: np.ndarray | None = None

    def distance(self, xy: np.ndarray) -> np.ndarray:
        """Path length from map-frame points ``(..., 2)`` to the goal, metres.

        A point in a traversable cell gets its cell's value; a point elsewhere (also outside the grid) gets the
        straight distance to the centre of the nearest traversable cell plus that cell's value, so the field is
        defined everywhere; a point whose cell is not connected to the goal gets ``inf``.
        """
        cells, offset = self._map.entry(xy)
        return self.cell_distance[cells[..., 0], cells[..., 1]] + offset

    def lookup(self, x: float, y: float) -> float:
        """:meth:`distance` of one map-frame point (m) from a table of the cells, in a few microseconds (an env
        step asks it once): the value of the point's cell, whose way in from a non-traversable cell starts at
        the cell's centre instead of the point (a difference of at most half a cell diagonal)."""
        if self._table is None:
            xs, ys = self._map.centres
            cells, offset = self._map.entry(np.stack([xs, ys], axis=-1))
            self._table = self.cell_distance[cells[..., 0], cells[..., 1]] + offset
        occupancy = self._map.occupancy
        rows, cols = occupancy.shape
        col = min(max(math.floor((x - occupancy.origin[0]) / occupancy.resolution), 0), cols - 1)
        row = min(max(math.floor((y - occupancy.origin[1]) / occupancy.resolution), 0), rows - 1)
        return float(self._table[row, col])

    def length(self, start_xy: np.ndarray) -> float:
        """:meth:`distance` of one map-frame point ``(2,)``, metres (``inf`` when not connected)."""
        return float(self.distance(np.asarray(start_xy, float)[:2]))

    def path(self, start_xy: np.ndarray) -> np.ndarray:
        """The cell centres ``(k, 2)`` (map frame, metres) of a shortest path from the start's entry cell (its
        own, or the nearest traversable one) to the goal cell, in driving order.

        Raises:
            UnreachableGoalError: when the start's entry cell is not connected to the goal.
        """
        start_xy = np.asarray(start_xy, float)[:2]
        cell, _ = self._map.entry(start_xy)
        cols = self._map.occupancy.shape[1]
        node, sink = int(cell[0] * cols + cell[1]), int(self.goal_cell[0] * cols + self.goal_cell[1])
        if not np.isfinite(self.cell_distance[cell[0], cell[1]]):
            raise UnreachableGoalError(
                f"no path joins the start ({start_xy[0]:.2f}, {start_xy[1]:.2f}) to the goal ({self.goal_xy[0]:.2f}, "
                f"{self.goal_xy[1]:.2f}) through cells {self._map.inflation:.2f} m from the obstacles")
        nodes = [node]
        while nodes[-1] != sink:
            nodes.append(int(self._predecessors[nodes[-1]]))
        rows_cols = np.divmod(np.asarray(nodes), cols)
        xs, ys = self._map.centres
        return np.stack([xs[rows_cols], ys[rows_cols]], axis=-1)

    def taut_path(self, start_xy: np.ndarray, min_clearance: float) -> np.ndarray:
        """The shortest path from ``start_xy`` to the goal pulled taut (:func:`pull_taut`) with legs that keep
        ``min_clearance``: ``(k, 2)`` map frame, metres, from the start to the goal as given.

        Raises:
            UnreachableGoalError: when the start's entry cell is not connected to the goal.
        """
        start_xy = np.asarray(start_xy, float)[:2]
        points = np.vstack([start_xy, self.path(start_xy), self.goal_xy[:2]])
        return pull_taut(points, self._map.clearance, min_clearance)


class GeodesicMap:
    """The traversable cells of an occupancy map for a robot of a given inflation radius, and their grid graph.

    Args:
        occupancy: the map.
        inflation: cells whose centre is at least this far from every obstacle cell centre are traversable,
            metres (``>= 0``).

    Raises:
        ValueError: for an inflation that is not a non-negative number of metres.
    """

    def __init__(self, occupancy: OccupancyMap, inflation: float) -> None:
        if not (math.isfinite(inflation) and inflation >= 0):
            raise ValueError(f"inflation must be a non-negative number of metres, got {inflation!r}")
        self.occupancy = occupancy
        self.inflation = float(inflation)
        self.clearance = ClearanceMap(occupancy)
        self.traversable = self.clearance.centre_distance >= self.inflation
        """``(rows, cols)`` boolean: the cells the paths may use."""
        self.graph = grid_graph(self.traversable, occupancy.resolution)
        self.centres = occupancy.cell_centers()
        """``(xs, ys)``, each ``(rows, cols)``: the map-frame cell centres, metres."""
        if self.traversable.any():
            self._nearest = ndimage.distance_transform_edt(~self.traversable, return_indices=True)[1]
        else:
            self._nearest = None

    def entry(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The traversable cell nearest each map-frame point ``(..., 2)`` and the way in from the point.

        Returns:
            ``cells (..., 2)`` int ``(row, col)`` (a point's own cell when it is traversable; else the traversable
            cell nearest to the point's cell, the grid's edge cell for a point outside it), and ``offset (...)``:
            0 in a traversable cell, else the straight distance from the point to that cell's centre, metres.

        Raises:
            UnreachableGoalError: when the map has no traversable cell at all.
        """
        if self._nearest is None:
            raise UnreachableGoalError(f"no cell of the map is {self.inflation:.2f} m from the obstacles")
        xy = np.asarray(xy, float)
        rows, cols = self.occupancy.shape
        own = self.occupancy.world_to_cell(xy)
        row, col = np.clip(own[..., 0], 0, rows - 1), np.clip(own[..., 1], 0, cols - 1)
        cells = np.stack([self._nearest[0][row, col], self._nearest[1][row, col]], axis=-1)
        inside = (own[..., 0] == row) & (own[..., 1] == col) & self.traversable[row, col]
        xs, ys = self.centres
        away = np.hypot(xy[..., 0] - xs[cells[..., 0], cells[..., 1]], xy[..., 1] - ys[cells[..., 0], cells[..., 1]])
        return cells, np.where(inside, 0.0, away)

    def distance_field(self, goal_xy: np.ndarray) -> GeodesicField:
        """Run Dijkstra once from the goal over the traversable cells.

        A goal in a non-traversable cell is snapped to the nearest traversable cell when that cell's centre lies
        within one inflation radius of it. Measured on a 540 x 220-cell map (5 cm cells, walls and 40 pillars, the
        shared 2-core dev machine under load): 36-66 ms per field, plus 160-220 ms once for the map (clearance,
        graph, nearest-cell table) in the constructor; 10k :meth:`GeodesicField.distance` look-ups take ~5 ms.

        Args:
            goal_xy: map-frame ``(x, y)`` (a pose's heading is ignored), metres.

        Raises:
            UnreachableGoalError: naming the goal and the inflation, when no traversable cell lies within one
                inflation radius of the goal.
        """
        goal_xy = np.asarray(goal_xy, float)[:2]
        if not np.all(np.isfinite(goal_xy)):
            raise ValueError(f"goal must be a finite map-frame (x, y), got {goal_xy.tolist()}")
        cell, offset = self.entry(goal_xy)
        if float(offset) > self.inflation:
            raise UnreachableGoalError(
                f"the goal ({goal_xy[0]:.2f}, {goal_xy[1]:.2f}) is {float(offset):.2f} m from the nearest cell "
                f"that keeps the inflation of {self.inflation:.2f} m from the obstacles (at most the inflation "
                f"is allowed)")
        cols = self.occupancy.shape[1]
        distance, predecessors = dijkstra(self.graph, indices=int(cell[0] * cols + cell[1]), return_predecessors=True)
        return GeodesicField(self, goal_xy, cell, distance, predecessors)


__all__ = ["GeodesicField", "GeodesicMap", "UnreachableGoalError", "grid_graph"]
