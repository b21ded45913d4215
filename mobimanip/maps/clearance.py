"""Clearance on an occupancy map: how far a point or a straight segment stays from every obstacle.

One home for the question "does a disc or a corridor of this radius touch an obstacle?", asked by the
env's start sampler (on the simulator's ground-truth grid) and by the docking planner (on the map the
robot loads). Obstacles are the cells that are not :data:`~mobimanip.maps.io.FREE` (occupied and
unknown) and everything outside the grid. Pure numpy + scipy.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from mobimanip.maps.io import FREE, OccupancyMap


class ClearanceMap:
    """The distance from every cell of an occupancy map to the nearest obstacle cell.

    :meth:`clearance` is a LOWER bound on the distance from a map-frame point to the nearest obstacle
    cell (the whole square of the cell, not its centre): the distance transform between cell centres
    minus one cell diagonal (half a diagonal from the point to its cell's centre, half from the obstacle
    cell's centre to its nearest corner). A disc of radius ``r`` centred on ``xy`` is therefore free of
    obstacle cells whenever ``clearance(xy) >= r``; the bound errs on the safe side by at most one and a
    half cell diagonals (``1.5 * slack``).

    Args:
        occupancy: the map.
    """

    def __init__(self, occupancy: OccupancyMap) -> None:
        self.occupancy = occupancy
        # One ring of obstacle cells around the grid: outside the map counts as an obstacle.
        free = np.pad(occupancy.grid == FREE, 1, constant_values=False)
        self.centre_distance = ndimage.distance_transform_edt(free)[1:-1, 1:-1] * occupancy.resolution
        """``(rows, cols)`` distance from each cell centre to the nearest obstacle cell centre, metres."""
        self.slack = math.sqrt(2.0) * occupancy.resolution
        """One cell diagonal, metres: what :meth:`clearance` subtracts from the centre distance."""
        # The bound itself, with a ring of ``-slack`` (outside the grid: in an obstacle) around it.
        self._padded = np.pad(self.centre_distance - self.slack, 1, constant_values=-self.slack)

    def clearance(self, xy: np.ndarray) -> np.ndarray:
        """Lower bound on the distance from map-frame points ``(..., 2)`` to any obstacle, metres.

        Points outside the grid get ``-slack`` (they are in an obstacle).
        """
        xy = np.asarray(xy, dtype=float)
        return self.clearance_at(xy[..., 0], xy[..., 1])

    def clearance_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """:meth:`clearance` for map-frame coordinates given as two arrays of one shape, metres.

        The same bound with fewer temporaries (the crowd asks it for every candidate step of every person).
        """
        occupancy = self.occupancy
        rows, cols = occupancy.shape
        # The cell of OccupancyMap.world_to_cell, shifted by one into the padded table; outside (and NaN, which
        # fmax drops) -> the pad ring.
        col = np.fmin(np.fmax(np.floor((x - occupancy.origin[0]) / occupancy.resolution), -1), cols)
        row = np.fmin(np.fmax(np.floor((y - occupancy.origin[1]) / occupancy.resolution), -1), rows)
        return self._padded[row.astype(np.intp) + 1, col.astype(np.intp) + 1]

    def clearance_of_point(self, x: float, y: float) -> float:
        """:meth:`clearance` of one map-frame point ``(x, y)``, metres, in scalar arithmetic (the same cell and
        bound; a step's collision test asks it once)."""
        occupancy = self.occupancy
        rows, cols = occupancy.shape
        if not (math.isfinite(x) and math.isfinite(y)):
            return -self.slack
        col = min(max(math.floor((x - occupancy.origin[0]) / occupancy.resolution), -1), cols)
        row = min(max(math.floor((y - occupancy.origin[1]) / occupancy.resolution), -1), rows)
        return float(self._padded[row + 1, col + 1])

    def segment_clearance(self, a: np.ndarray, b: np.ndarray, step: float | None = None) -> float:
        """Lower bound on the distance from the segment ``a -> b`` (map-frame ``(x, y)``, metres) to any obstacle.

        The segment is sampled every ``step`` metres at most (default half a cell); a point between two samples
        is at most half a step from one, which the bound subtracts. A coarser step is cheaper and more
        conservative by the difference in half steps.
        """
        a, b = np.asarray(a, float)[:2], np.asarray(b, float)[:2]
        step = 0.5 * self.occupancy.resolution if step is None else float(step)
        if not step > 0:
            raise ValueError(f"step: expected a positive sampling step in metres, got {step!r}")
        length = float(np.hypot(*(b - a)))
        n = max(math.ceil(length / step), 1)
        s = np.linspace(0.0, 1.0, n + 1)[:, None]
        return float(self.clearance(a + s * (b - a)).min()) - (0.5 * length / n)


__all__ = ["ClearanceMap"]
