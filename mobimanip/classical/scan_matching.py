"""Localization by scan-to-map matching in the spirit of Hector-SLAM (pure numpy + OpenCV).

The map is given (no mapping): an :class:`~mobimanip.maps.OccupancyMap` is turned into occupancy
probability grids at several resolutions (:class:`MultiResolutionMap`), and each lidar scan is aligned
with them by Gauss-Newton on the sum of squared "misses" ``(1 - M(S_i(xi)))^2``, coarse to fine
(:class:`HectorMatcher`). :class:`HectorPoseTracker` chains odometry prediction and matching into a
pose tracker for the ``mobimanip/Localization-v0`` observations.

Reference (cited below as *Hector*): S. Kohlbrecher, O. von Stryk, J. Meyer, U. Klingauf, "A Flexible
and Scalable SLAM System with Full 3D Motion Estimation", IEEE SSRR 2011. Sec. IV-A, Eq. (1)-(3): bilinear
map access and its gradient; Sec. IV-B, Eq. (4)-(11): the scan-matching objective, its Gauss-Newton step
and the Jacobian of the endpoint transform; Sec. IV-C: the multi-resolution map pyramid.

Frames and units: poses ``(x, y, theta)`` in metres / radians; the map frame is the OccupancyMap's;
ranges and bearings are in the lidar frame, which coincides with ``base_link`` in 2-D.

Deviations from Hector, for a map that was not built by Hector itself:

* The grid marks whole wall footprints occupied, whereas a Hector map only ever marks the cells where
  beams ended (the faces seen from free space; a wall's inside stays unknown). To keep the maximum of
  ``M`` on the faces the lidar sees, occupied cells without a free 8-neighbour are given the unknown
  value 0.5 (``hide_interior``).
* Beam endpoints are lengthened by half a cell (``endpoint_offset``): a face lies on average on the
  boundary between its free and occupied cells, and the value ``M`` of the occupied cell is attained at
  its centre, half a cell behind that boundary.
* Coarse levels are max-pooled from the finest one (an endpoint anywhere in a coarse cell marks it
  occupied), not mapped separately.
* The blurred map never reaches ``M = 1``, so a plain Gauss-Newton step (which aims at zero residuals)
  overshoots the ridge of a face and oscillates; every step is therefore backtracked (halved) until
  the cost decreases.

Accuracy measured in ``tests/test_scan_matching.py`` (synthetic scans ray-cast on the packaged 0.05 m
lobby map, start 0.15 m / 0.1 rad off): 3.5 mm mean position error without range noise (max 5 mm) and
6 mm with 2 cm range noise (max 8-11 mm over seeds), about a tenth of a cell; heading within 1.5 mrad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from mobimanip.geometry import compose, inverse, wrap_angle
from mobimanip.maps.io import FREE, OCCUPIED, OccupancyMap

__all__ = [
    "HectorMatcher",
    "HectorPoseTracker",
    "MatchResult",
    "MultiResolutionMap",
    "bilinear_value_and_gradient",
    "occupancy_probability",
    "valid_beams",
]

#: Occupancy probability of unknown cells (Hector initialises its grid to 0.5).
UNKNOWN_PROBABILITY = 0.5


def occupancy_probability(grid: np.ndarray, hide_interior: bool = True) -> np.ndarray:
    """Occupancy probability ``M`` per cell of an OccupancyMap grid.

    Args:
        grid: ``(rows, cols)`` int8 grid of :data:`~mobimanip.maps.FREE` / ``OCCUPIED`` / ``UNKNOWN``;
            row 0 is the south edge.
        hide_interior: give occupied cells that have no free 8-neighbour the unknown value, as in a map
            built by Hector (only the faces seen from free space are ever observed occupied).

    Returns:
        ``(rows, cols)`` float64: 1 occupied, 0 free, 0.5 unknown.
    """
    prob = np.full(grid.shape, UNKNOWN_PROBABILITY)
    free = grid == FREE
    occupied = grid == OCCUPIED
    prob[free] = 0.0
    if hide_interior:
        near_free = cv2.dilate(free.astype(np.uint8), np.ones((3, 3), np.uint8), borderType=cv2.BORDER_CONSTANT,
                               borderValue=0).astype(bool)
        occupied &= near_free
    prob[occupied] = 1.0
    return prob


def _max_pool(values: np.ndarray, factor: int) -> np.ndarray:
    """Block maximum over ``factor x factor`` cells; the grid is padded north/east with the unknown value."""
    if factor == 1:
        return values
    rows, cols = values.shape
    out_r, out_c = -(-rows // factor), -(-cols // factor)
    padded = np.full((out_r * factor, out_c * factor), UNKNOWN_PROBABILITY)
    padded[:rows, :cols] = values
    return padded.reshape(out_r, factor, out_c, factor).max(axis=(1, 3))


def bilinear_value_and_gradient(values: np.ndarray, u: np.ndarray, v: np.ndarray
                                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bilinear interpolation of a grid and its analytic gradient (Hector Eq. 1-3).

    The grid samples sit at integer coordinates: ``values[i, j]`` is the value at ``(u, v) = (j, i)``.
    Outside ``[0, cols-1] x [0, rows-1]`` the coordinates are clamped to the border (constant
    continuation) and the gradient along the clamped axis is zero.

    Args:
        values: ``(rows, cols)`` float grid, at least 2 x 2.
        u: ``(n,)`` continuous column coordinates (cells).
        v: ``(n,)`` continuous row coordinates (cells).

    Returns:
        ``(value, dvalue/du, dvalue/dv)``, each ``(n,)``; the derivatives are per cell.
    """
    rows, cols = values.shape
    uc = np.clip(u, 0.0, cols - 1.0)
    vc = np.clip(v, 0.0, rows - 1.0)
    j0 = np.minimum(uc.astype(np.intp), cols - 2)
    i0 = np.minimum(vc.astype(np.intp), rows - 2)
    fu, fv = uc - j0, vc - i0
    flat = values.ravel()
    k00 = i0 * cols + j0
    m00, m01 = flat[k00], flat[k00 + 1]
    m10, m11 = flat[k00 + cols], flat[k00 + cols + 1]
    south = m00 + fu * (m01 - m00)  # along u on row i0
    north = m10 + fu * (m11 - m10)  # along u on row i0 + 1
    value = south + fv * (north - south)
    du = (m01 - m00) + fv * ((m11 - m10) - (m01 - m00))
    dv = north - south
    du = np.where(uc == u, du, 0.0)
    dv = np.where(vc == v, dv, 0.0)
    return value, du, dv


class MultiResolutionMap:
    """Hector's occupancy-probability grids at several resolutions (Hector Sec. IV-C).

    Level 0 has the map's resolution, level ``i`` cells ``2**i`` times larger (max-pooled). Each level
    is lightly Gaussian-blurred so that the bilinear interpolation has a useful basin, and surrounded by
    a border of unknown (0.5) cells; points beyond the border read 0.5 with zero gradient.

    Args:
        occupancy: the given map.
        levels: number of resolutions (>= 1).
        smoothing_sigma: Gaussian blur std in cells of each level (0 disables the blur).
        hide_interior: see :func:`occupancy_probability`.
    """

    def __init__(self, occupancy: OccupancyMap, levels: int = 3, smoothing_sigma: float = 0.5,
                 hide_interior: bool = True) -> None:
        if levels < 1:
            raise ValueError(f"levels must be >= 1, got {levels!r}")
        if smoothing_sigma < 0:
            raise ValueError(f"smoothing_sigma must be >= 0 cells, got {smoothing_sigma!r}")
        base = occupancy_probability(occupancy.grid, hide_interior)
        pad = 2 + math.ceil(3.0 * smoothing_sigma)
        self.levels = int(levels)
        self.smoothing_sigma = float(smoothing_sigma)
        self.grids: list[np.ndarray] = []
        self.resolutions: list[float] = []
        self.origins: list[np.ndarray] = []
        for level in range(self.levels):
            factor = 2**level
            res = occupancy.resolution * factor
            grid = np.pad(_max_pool(base, factor), pad, constant_values=UNKNOWN_PROBABILITY)
            if smoothing_sigma > 0:
                grid = cv2.GaussianBlur(grid, (0, 0), smoothing_sigma, borderType=cv2.BORDER_REPLICATE)
            grid[[0, -1], :] = UNKNOWN_PROBABILITY
            grid[:, [0, -1]] = UNKNOWN_PROBABILITY
            self.grids.append(np.ascontiguousarray(grid))
            self.resolutions.append(res)
            # Map-frame position of the sample grid[0, 0]: the centre of the padded grid's first cell.
            self.origins.append(np.array(occupancy.origin[:2]) + (0.5 - pad) * res)

    def value_and_gradient(self, level: int, points_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Occupancy probability ``M(P_m)`` and its gradient at map-frame points (Hector Eq. 1-3).

        Args:
            level: 0 (finest) to ``levels - 1``.
            points_xy: ``(n, 2)`` map-frame points, metres.

        Returns:
            ``M`` ``(n,)`` in [0, 1] and ``(dM/dx, dM/dy)`` ``(n, 2)`` in 1/m, bilinearly interpolated
            between cell centres.
        """
        pts = np.asarray(points_xy, dtype=float).reshape(-1, 2)
        value, dx, dy = self.sample(level, pts[:, 0], pts[:, 1])
        return value, np.stack([dx, dy], axis=-1)

    def sample(self, level: int, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`value_and_gradient` on separate coordinate arrays: ``(M, dM/dx, dM/dy)``, each ``(n,)``.

        Args:
            level: 0 (finest) to ``levels - 1``.
            x: ``(n,)`` map-frame x, metres.
            y: ``(n,)`` map-frame y, metres.
        """
        inv_res, origin = 1.0 / self.resolutions[level], self.origins[level]
        value, du, dv = bilinear_value_and_gradient(self.grids[level], (x - origin[0]) * inv_res,
                                                    (y - origin[1]) * inv_res)
        return value, du * inv_res, dv * inv_res


@dataclass(frozen=True)
class MatchResult:
    """Result of one scan-to-map match.

    Attributes:
        pose: ``(3,)`` refined pose ``(x m, y m, theta rad)`` of the lidar (= base_link) in the map frame.
        cov: ``(3, 3)`` covariance of ``pose`` (m^2, m rad, rad^2): the inverse Gauss-Newton Hessian of the
            finest level scaled by the residual variance; ``inf`` on the diagonal when it is singular.
        score: mean ``M`` at the endpoints used, after matching, at the finest level (1 = all endpoints
            on occupied cells, 0.5 = unknown, 0 = free space).
        iterations: Gauss-Newton steps taken over all levels.
    """

    pose: np.ndarray
    cov: np.ndarray
    score: float
    iterations: int


def valid_beams(ranges: np.ndarray, angles: np.ndarray, range_min: float, range_max: float) -> np.ndarray:
    """Boolean mask of usable beams: finite range and bearing, ``range_min < range < range_max``."""
    with np.errstate(invalid="ignore"):
        return np.isfinite(ranges) & np.isfinite(angles) & (ranges > range_min) & (ranges < range_max)


def _subsample(indices: np.ndarray, max_count: int) -> np.ndarray:
    """At most ``max_count`` entries of ``indices``, evenly spread (deterministic)."""
    if len(indices) <= max_count:
        return indices
    return indices[np.linspace(0, len(indices) - 1, max_count).round().astype(np.intp)]


def _gauss_newton_system(mmap: MultiResolutionMap, level: int, pose: np.ndarray, scan_xy: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Hessian ``H``, gradient ``b`` and residuals ``1 - M`` at ``pose`` (Hector Eq. 5, 9-11).

    Args:
        mmap: the map pyramid.
        level: its level.
        pose: ``(3,)`` map-frame pose.
        scan_xy: ``(n, 2)`` endpoints in the lidar frame, metres.

    Returns:
        ``H`` (3, 3), ``b = sum J^T (1 - M)`` (3,), residuals (n,); the step is ``H^-1 b``.
    """
    c, s = math.cos(pose[2]), math.sin(pose[2])
    rx = c * scan_xy[:, 0] - s * scan_xy[:, 1]  # R(theta) s_i, Hector Eq. 5
    ry = s * scan_xy[:, 0] + c * scan_xy[:, 1]
    value, gx, gy = mmap.sample(level, rx + pose[0], ry + pose[1])
    residual = 1.0 - value
    # grad M . dS_i/dxi with dS_i/dtheta = (-sin s_x - cos s_y, cos s_x - sin s_y) = (-ry, rx) (Hector Eq. 11).
    jac = np.stack([gx, gy, gy * rx - gx * ry], axis=-1)
    return jac.T @ jac, jac.T @ residual, residual


class HectorMatcher:
    """Coarse-to-fine Gauss-Newton alignment of a scan with a given map (Hector Sec. IV-B, IV-C).

    Minimises ``sum_i (1 - M(S_i(xi)))^2`` over the pose ``xi`` (Hector Eq. 4), starting at the coarsest
    level and handing each level's result to the next finer one. Each step is
    ``dxi = H^-1 sum_i J_i^T (1 - M(S_i(xi)))`` with ``J_i = grad M(S_i) dS_i/dxi`` (Hector Eq. 9-11),
    limited to ``max_step`` and backtracked until the cost decreases.

    Basin of convergence, measured on the packaged lobby map with the defaults (0.05 m cells, 3 levels,
    so 0.2 m cells at the coarsest; 70 starts each, noise-free scans; "converged" = within 2 cm and
    0.01 rad): offsets of 0.3 m / 0.1 rad all converge, 0.5 m / 0.1 rad 97 %, 0.3 m / 0.2 rad 94 %,
    1.0 m / 0.1 rad about 55 % and 1.5 m / 0.1 rad about 15 %; a 4th level (0.4 m cells) widens it
    (1.0 m: about 85 %). A match that ends elsewhere scores clearly lower than the true pose, which is
    what :class:`HectorPoseTracker` relies on to reject it.

    Args:
        occupancy: the given map.
        levels: map resolutions (level ``i`` has cells ``2**i`` times the map's).
        iterations: Gauss-Newton steps per level at most (a level stops early once a step is below
            ``1e-4`` m and ``1e-4`` rad).
        max_beams: at most this many valid beams are used, evenly spread over the valid ones.
        range_max: ranges at or above it are "no return" and ignored, metres.
        range_min: ranges at or below it are ignored, metres.
        smoothing_sigma: map blur, cells (see :class:`MultiResolutionMap`).
        endpoint_offset: beams are lengthened by this, metres; None for half a map cell.
        max_step: ``(metres, radians)``: the largest translation and rotation of one step (Hector limits the
            rotation step likewise).
    """

    def __init__(self, occupancy: OccupancyMap, levels: int = 3, iterations: int = 8, max_beams: int = 360,
                 range_max: float = 30.0, range_min: float = 0.05, smoothing_sigma: float = 0.5,
                 endpoint_offset: float | None = None, max_step: tuple[float, float] = (0.3, 0.2)) -> None:
        if iterations < 1 or max_beams < 3:
            raise ValueError(f"need iterations >= 1 and max_beams >= 3, got {iterations!r}, {max_beams!r}")
        self.map = MultiResolutionMap(occupancy, levels, smoothing_sigma)
        self.iterations = int(iterations)
        self.max_beams = int(max_beams)
        self.range_max, self.range_min = float(range_max), float(range_min)
        self.endpoint_offset = 0.5 * occupancy.resolution if endpoint_offset is None else float(endpoint_offset)
        self.max_step = (float(max_step[0]), float(max_step[1]))

    def scan_points(self, ranges: np.ndarray, angles: np.ndarray) -> np.ndarray:
        """Endpoints ``(n, 2)`` in the lidar frame (metres) of the valid, subsampled, lengthened beams."""
        ranges = np.asarray(ranges, dtype=float).ravel()
        angles = np.asarray(angles, dtype=float).ravel()
        if ranges.shape != angles.shape:
            raise ValueError(f"ranges and angles differ in length: {ranges.shape} vs {angles.shape}")
        keep = _subsample(np.flatnonzero(valid_beams(ranges, angles, self.range_min, self.range_max)),
                          self.max_beams)
        r, a = ranges[keep] + self.endpoint_offset, angles[keep]
        return np.stack([r * np.cos(a), r * np.sin(a)], axis=-1)

    def _refine(self, level: int, pose: np.ndarray, scan: np.ndarray) -> tuple[np.ndarray, int]:
        """Gauss-Newton steps on one level (Hector Eq. 9), each backtracked until the cost decreases.

        The blurred map never reaches ``M = 1``, so a full Gauss-Newton step, which aims at zero
        residuals, overshoots the ridge of a face; halving the step (at most ``4`` times) restores descent.

        Returns:
            The refined pose and the number of accepted steps.
        """
        max_t, max_r = self.max_step
        hessian, b, residual = _gauss_newton_system(self.map, level, pose, scan)
        cost = float(residual @ residual)
        taken = 0
        for _ in range(self.iterations):
            try:
                delta = np.linalg.solve(hessian, b)
            except np.linalg.LinAlgError:
                break
            if not np.isfinite(delta).all():
                break
            norm = math.hypot(delta[0], delta[1])
            if norm > max_t:
                delta[:2] *= max_t / norm
            delta[2] = min(max(delta[2], -max_r), max_r)
            for _ in range(5):
                trial = np.array([pose[0] + delta[0], pose[1] + delta[1], wrap_angle(pose[2] + delta[2])])
                t_hessian, t_b, t_residual = _gauss_newton_system(self.map, level, trial, scan)
                t_cost = float(t_residual @ t_residual)
                if t_cost < cost:
                    break
                delta = 0.5 * delta
            else:
                break
            pose, hessian, b, cost = trial, t_hessian, t_b, t_cost
            taken += 1
            if math.hypot(delta[0], delta[1]) < 1e-4 and abs(delta[2]) < 1e-4:
                break
        return pose, taken

    def match(self, ranges: np.ndarray, angles: np.ndarray, initial_pose: np.ndarray) -> MatchResult:
        """Align one scan with the map.

        Args:
            ranges: ``(n,)`` ranges, metres; NaN, non-positive, ``<= range_min`` and ``>= range_max`` are
                ignored.
            angles: ``(n,)`` beam bearings in the lidar frame, radians.
            initial_pose: ``(3,)`` guess of the lidar pose in the map frame.

        Returns:
            The refined pose; with fewer than 3 usable beams, the initial pose, an infinite covariance and
            score 0.

        Raises:
            ValueError: on a non-finite initial pose or mismatched ``ranges`` / ``angles``.
        """
        pose = np.asarray(initial_pose, dtype=float).reshape(3).copy()
        if not np.isfinite(pose).all():
            raise ValueError(f"initial_pose must be finite, got {initial_pose!r}")
        scan = self.scan_points(ranges, angles)
        if len(scan) < 3:
            return MatchResult(pose, np.diag(np.full(3, np.inf)), 0.0, 0)
        steps = 0
        for level in reversed(range(self.map.levels)):
            pose, taken = self._refine(level, pose, scan)
            steps += taken
        hessian, _, residual = _gauss_newton_system(self.map, 0, pose, scan)
        dof = max(len(residual) - 3, 1)
        try:
            cov = float(residual @ residual) / dof * np.linalg.inv(hessian)
        except np.linalg.LinAlgError:
            cov = np.diag(np.full(3, np.inf))
        if not np.isfinite(cov).all():
            cov = np.diag(np.full(3, np.inf))
        return MatchResult(pose, cov, float(np.mean(1.0 - residual)), steps)


class HectorPoseTracker:
    """Pose tracking on a given map: odometry prediction + Hector scan matching of every scan.

    Each :meth:`update` composes the odometry increment since the previous call onto the last estimate
    (the prediction), matches the scan from there and accepts the match when its score is at least
    ``min_score`` and it moved the prediction by at most ``max_correction``; otherwise the prediction
    is kept. On the packaged lobby map, correct matches score about 0.75 (0.66 with 2 cm range noise),
    while matches that ended away from the truth scored at least 0.19 less.

    Args:
        occupancy: the given map.
        min_score: least match score (mean ``M`` at the endpoints) to accept a match.
        max_correction: ``(metres, radians)``: larger corrections of the prediction are rejected.
        **matcher_kwargs: passed to :class:`HectorMatcher`.
    """

    def __init__(self, occupancy: OccupancyMap, min_score: float = 0.5,
                 max_correction: tuple[float, float] = (0.5, 0.35), **matcher_kwargs: object) -> None:
        self.matcher = HectorMatcher(occupancy, **matcher_kwargs)  # type: ignore[arg-type]
        self.min_score = float(min_score)
        self.max_correction = (float(max_correction[0]), float(max_correction[1]))
        self.pose = np.zeros(3)
        self.last_match: MatchResult | None = None
        self._last_odometry: np.ndarray | None = None

    def reset(self, initial_pose: np.ndarray) -> None:
        """Start a new episode at the map-frame guess ``initial_pose`` ``(x m, y m, theta rad)``."""
        pose = np.asarray(initial_pose, dtype=float).reshape(3)
        if not np.isfinite(pose).all():
            raise ValueError(f"initial_pose must be finite, got {initial_pose!r}")
        self.pose = pose.copy()
        self.last_match = None
        self._last_odometry = None

    def predict(self, odometry_pose: np.ndarray) -> np.ndarray:
        """The last estimate moved by the odometry increment since the previous call (map frame).

        Args:
            odometry_pose: ``(3,)`` odometry pose in the odom frame; a non-finite one is skipped (no motion).
        """
        odom = np.asarray(odometry_pose, dtype=float).reshape(3)
        if not np.isfinite(odom).all():
            return self.pose.copy()
        if self._last_odometry is None:
            self._last_odometry = odom
            return self.pose.copy()
        increment = compose(inverse(self._last_odometry), odom)
        self._last_odometry = odom
        return compose(self.pose, increment)

    def update(self, odometry_pose: np.ndarray, ranges: np.ndarray, angles: np.ndarray) -> np.ndarray:
        """Fuse one odometry reading and one scan.

        Args:
            odometry_pose: ``(3,)`` wheel-odometry pose ``(x, y, theta)`` in the odom frame.
            ranges: ``(n,)`` lidar ranges, metres.
            angles: ``(n,)`` their bearings in the base frame, radians.

        Returns:
            ``(3,)`` pose estimate in the map frame (a copy of :attr:`pose`).
        """
        predicted = self.predict(odometry_pose)
        result = self.matcher.match(ranges, angles, predicted)
        self.last_match = result
        correction = result.pose - predicted
        accepted = (result.score >= self.min_score
                    and math.hypot(correction[0], correction[1]) <= self.max_correction[0]
                    and abs(wrap_angle(correction[2])) <= self.max_correction[1])
        self.pose = result.pose.copy() if accepted else predicted
        return self.pose.copy()
