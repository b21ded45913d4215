"""Likelihood-field laser model of nav2's AMCL, vectorised over particles (pure numpy + OpenCV).

The model is Probabilistic Robotics (Thrun, Burgard, Fox 2005) Table 6.3 ``likelihood_field_range_finder_model``
as nav2 implements it (``nav2_amcl/src/sensors/laser/likelihood_field_model.cpp``):

* every beam endpoint is looked up in a precomputed field of ``pz = z_hit * exp(-d^2 / (2 sigma_hit^2)) +
  z_rand / range_max``, where ``d`` is the distance from the endpoint's cell to the nearest OCCUPIED cell,
  capped at ``max_dist`` (nav2's ``map_update_cspace(map, laser_likelihood_max_dist)``);
* endpoints off the map count as ``d = max_dist``;
* the beams are combined NOT as the product of Table 6.3 but with nav2's ad-hoc sharpening
  ``p = 1 + sum_beams pz^3``, and each particle's weight is multiplied by ``p``.

Frames: particles are ``(x, y, theta)`` in the map frame (metres, radians); ranges are metres and bearings
radians in the robot base frame; the laser's mounting pose is given in the base frame.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import cv2
import numpy as np

from mobimanip.maps.io import OCCUPIED, UNKNOWN, OccupancyMap

#: Particles processed per pass of :meth:`LikelihoodField.scan_weights` (its work arrays then stay in cache).
_CHUNK = 2048


def distance_to_occupied(grid: np.ndarray, resolution: float, max_dist: float) -> np.ndarray:
    """Euclidean distance (m) from every cell centre to the nearest OCCUPIED cell centre, capped at ``max_dist``.

    nav2 computes the same quantity by a brushfire expansion limited to ``max_occ_dist`` (``map_update_cspace``
    in ``nav2_amcl/src/map/map_cspace.cpp``); here it is OpenCV's exact Euclidean distance transform.

    Args:
        grid: ``(rows, cols)`` int8 occupancy grid (:data:`~mobimanip.maps.io.OCCUPIED` marks obstacles).
        resolution: cell size, metres.
        max_dist: cap, metres (``laser_likelihood_max_dist``).

    Returns:
        ``(rows, cols)`` float32 distances in metres, in ``[0, max_dist]``; all ``max_dist`` when the grid has
        no occupied cell.
    """
    free = np.ascontiguousarray(grid != OCCUPIED, dtype=np.uint8)
    if free.all():
        return np.full(grid.shape, max_dist, dtype=np.float32)
    cells = cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return np.minimum(cells * np.float32(resolution), np.float32(max_dist))


def beam_likelihood(dist: np.ndarray | float, z_hit: float, sigma_hit: float, z_rand: float,
                    range_max: float) -> np.ndarray:
    """Per-beam likelihood ``pz = z_hit exp(-d^2 / (2 sigma_hit^2)) + z_rand / range_max`` (nav2, unnormalised).

    Probabilistic Robotics Table 6.3 line 7 without the ``1/(sqrt(2 pi) sigma)`` normalisation (nav2 omits it
    too, see the NOTE in ``likelihood_field_model.cpp``).

    Args:
        dist: distance(s) from the beam endpoint to the nearest obstacle, metres.
        z_hit: weight of the hit component.
        sigma_hit: std of the hit Gaussian, metres.
        z_rand: weight of the uniform random-measurement component.
        range_max: the sensor's maximum range used in the model, metres.

    Returns:
        ``pz`` with the shape of ``dist``, float32.
    """
    d = np.asarray(dist, dtype=np.float64)
    return (z_hit * np.exp(-(d * d) / (2.0 * sigma_hit * sigma_hit)) + z_rand / range_max).astype(np.float32)


def _checked(particles: np.ndarray, ranges: np.ndarray, angles: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(N, 3)`` float64 particles and the beams with a finite range and bearing.

    Raises:
        ValueError: for particles not of shape ``(N, 3)`` or ranges and angles of different lengths.
    """
    particles = np.asarray(particles, dtype=np.float64)
    if particles.ndim != 2 or particles.shape[1] != 3:
        raise ValueError(f"particles must have shape (N, 3), got {particles.shape}")
    ranges = np.asarray(ranges, dtype=np.float64).ravel()
    angles = np.asarray(angles, dtype=np.float64).ravel()
    if ranges.shape != angles.shape:
        raise ValueError(f"ranges and angles must have the same length, got {ranges.shape} and {angles.shape}")
    ok = np.isfinite(ranges) & np.isfinite(angles)
    return particles, ranges[ok], angles[ok]


class LikelihoodField:
    """Precomputed likelihood field of an occupancy map and nav2's per-particle scan weight.

    Args:
        occupancy: the map.
        sigma_hit: std of the hit Gaussian, metres (nav2 ``sigma_hit``).
        z_hit: weight of the hit component (nav2 ``z_hit``).
        z_rand: weight of the random component (nav2 ``z_rand``).
        max_dist: distance cap of the field, metres (nav2 ``laser_likelihood_max_dist``).
        range_max: range used in the ``z_rand / range_max`` term, metres (nav2 uses
            ``min(scan.range_max, laser_max_range)``).
        unknown_is_far: if True (default), UNKNOWN cells get the ``d = max_dist`` value like off-map endpoints.
            nav2 gives UNKNOWN cells their true distance to the nearest obstacle; treating them as far
            penalises endpoints that pass through a wall into unexplored space.

    Attributes:
        grid: ``(rows, cols)`` float32 per-cell ``pz`` (row 0 = south, as the occupancy grid).
        off_map_value: ``pz`` of an endpoint off the map (``d = max_dist``).
    """

    def __init__(self, occupancy: OccupancyMap, sigma_hit: float, z_hit: float, z_rand: float, max_dist: float,
                 range_max: float, unknown_is_far: bool = True) -> None:
        for name, value in (("sigma_hit", sigma_hit), ("max_dist", max_dist), ("range_max", range_max)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value!r}")
        for name, value in (("z_hit", z_hit), ("z_rand", z_rand)):
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
        self.resolution = float(occupancy.resolution)
        self.origin = (float(occupancy.origin[0]), float(occupancy.origin[1]))
        self.range_max = float(range_max)
        dist = distance_to_occupied(occupancy.grid, self.resolution, float(max_dist))
        if unknown_is_far:
            dist[occupancy.grid == UNKNOWN] = np.float32(max_dist)
        self.grid = beam_likelihood(dist, z_hit, sigma_hit, z_rand, range_max)
        self.off_map_value = float(beam_likelihood(max_dist, z_hit, sigma_hit, z_rand, range_max))
        # Cubed field padded by one border cell holding the off-map value: clipping an endpoint's cell into the
        # padded grid then IS the off-map rule, so the hot loop needs no mask.
        rows, cols = self.grid.shape
        padded = np.full((rows + 2, cols + 2), np.float32(self.off_map_value), dtype=np.float32)
        padded[1:-1, 1:-1] = self.grid
        self._cubed = np.ascontiguousarray((padded.astype(np.float64) ** 3).astype(np.float32).ravel())
        self._log = np.ascontiguousarray(np.log(padded.astype(np.float64)).astype(np.float32).ravel())
        self._padded_shape = (rows + 2, cols + 2)
        self._buffers: dict[int, tuple[np.ndarray, ...]] = {}

    def value_at(self, xy: np.ndarray) -> np.ndarray:
        """``pz`` of the cells holding map-frame points ``(..., 2)`` (metres); off-map points get the off-map value."""
        xy = np.asarray(xy, dtype=np.float64)
        rows, cols = self.grid.shape
        col = np.floor((xy[..., 0] - self.origin[0]) / self.resolution)
        row = np.floor((xy[..., 1] - self.origin[1]) / self.resolution)
        inside = (col >= 0) & (col < cols) & (row >= 0) & (row < rows)
        out = np.full(col.shape, self.off_map_value, dtype=np.float32)
        out[inside] = self.grid[row[inside].astype(np.intp), col[inside].astype(np.intp)]
        return out

    def _workspace(self, b: int) -> tuple[np.ndarray, ...]:
        """Work arrays for ``_CHUNK`` particles and ``b`` beams, reused across calls (slice the first rows)."""
        bufs = self._buffers.get(b)
        if bufs is None:
            if len(self._buffers) >= 4:
                self._buffers.clear()
            bufs = (np.empty((_CHUNK, b), np.float32), np.empty((_CHUNK, b), np.float32),
                    np.empty((_CHUNK, b), np.intp), np.empty((_CHUNK, b), np.float32),
                    np.empty((_CHUNK, 3), np.float32), np.empty((_CHUNK, 3), np.float32),
                    np.empty(_CHUNK, np.float32))
            self._buffers[b] = bufs
        return bufs

    def scan_weights(self, particles: np.ndarray, ranges: np.ndarray, angles: np.ndarray,
                     laser_pose: Sequence[float] = (0.0, 0.0, 0.0)) -> np.ndarray:
        """nav2's likelihood-field weight ``p = 1 + sum_beams pz^3`` of every particle.

        All the given beams are used (subsampling and max-range rejection are the caller's job, see
        :meth:`mobimanip.classical.amcl.AMCL.weigh_scan`); beams with a non-finite range or bearing are skipped.

        The endpoint of beam ``j`` from particle ``i`` is ``x_i + r_j cos(theta_i + a_j)`` (and ``sin`` for y),
        expanded as ``cos(theta) cos(a) - sin(theta) sin(a)`` so the trigonometry is ``O(N + B)``; the ``(N, B)``
        endpoint grid coordinates come from two float32 matrix products ``[cos, -sin, x] @ [r cos a; r sin a; 1]``.
        Float32 rounding (about 1e-4 cell) can move an endpoint that lies within that distance of a cell edge
        into the neighbouring cell.

        Args:
            particles: ``(N, 3)`` poses ``(x, y, theta)`` of the robot base in the map frame (m, rad).
            ranges: ``(B,)`` measured ranges, metres.
            angles: ``(B,)`` beam bearings in the base frame, radians.
            laser_pose: ``(x, y, yaw)`` of the laser in the base frame (m, rad).

        Returns:
            ``(N,)`` float64 ``p`` (>= 1).
        """
        particles, ranges, angles = _checked(particles, ranges, angles)
        out = self._beam_sums(particles, ranges, angles, laser_pose, self._cubed)
        out += 1.0
        return out

    def scan_log_likelihood(self, particles: np.ndarray, ranges: np.ndarray, angles: np.ndarray,
                            laser_pose: Sequence[float] = (0.0, 0.0, 0.0)) -> np.ndarray:
        """``sum_beams log pz`` of every particle: the log of Table 6.3's product of beam likelihoods.

        nav2's ``1 + sum pz^3`` (:meth:`scan_weights`) is deliberately flat so that a tracking filter does not
        collapse; for global localization, where the one pose that explains every beam must stand out of
        thousands that explain most of them, the product is the model to use. Arguments as
        :meth:`scan_weights`; returns ``(N,)`` float64 (<= 0).
        """
        return self._beam_sums(*_checked(particles, ranges, angles), laser_pose, self._log)

    def _beam_sums(self, particles: np.ndarray, ranges: np.ndarray, angles: np.ndarray,
                   laser_pose: Sequence[float], table: np.ndarray) -> np.ndarray:
        """``sum_beams table[cell of the endpoint]`` of every particle (finite ranges and angles)."""
        n, b = len(particles), len(ranges)
        if n == 0 or b == 0:
            return np.zeros(n)
        lx, ly, lyaw = (float(v) for v in laser_pose)
        inv_res = 1.0 / self.resolution
        beam = np.empty((3, b), np.float32)
        beam[0] = ranges * np.cos(angles + lyaw) * inv_res
        beam[1] = ranges * np.sin(angles + lyaw) * inv_res
        beam[2] = 1.0
        out = np.empty(n)
        for start in range(0, n, _CHUNK):  # chunks keep the (chunk, B) work arrays in cache
            out[start:start + _CHUNK] = self._chunk_sums(particles[start:start + _CHUNK], beam, lx, ly, inv_res,
                                                         table)
        return out

    def _chunk_sums(self, particles: np.ndarray, beam: np.ndarray, lx: float, ly: float,
                    inv_res: float, table: np.ndarray) -> np.ndarray:
        """``sum_beams table[endpoint cell]`` of at most ``_CHUNK`` particles; ``beam`` is ``[r cos a; r sin a; 1]``
        in cells."""
        n, b = len(particles), beam.shape[1]
        theta = particles[:, 2]
        c, s = np.cos(theta), np.sin(theta)
        u_buf, v_buf, idx, vals, left_u, left_v, sums = (buf[:n] for buf in self._workspace(b))
        # Laser origin in padded-grid cell units (+1 for the border cell).
        left_u[:, 0] = c
        left_u[:, 1] = -s
        left_u[:, 2] = (particles[:, 0] + c * lx - s * ly - self.origin[0]) * inv_res + 1.0
        left_v[:, 0] = s
        left_v[:, 1] = c
        left_v[:, 2] = (particles[:, 1] + s * lx + c * ly - self.origin[1]) * inv_res + 1.0
        np.matmul(left_u, beam, out=u_buf)  # endpoint column coordinate (cells), (n, B)
        np.matmul(left_v, beam, out=v_buf)  # endpoint row coordinate
        rows_p, cols_p = self._padded_shape
        # Clip into the padded grid: anything left of / below / beyond the map lands on the border cell.
        # On non-negative values floor == truncation, and clipping first keeps the cast in range.
        np.clip(u_buf, 0.0, cols_p - 1, out=u_buf)
        np.clip(v_buf, 0.0, rows_p - 1, out=v_buf)
        np.floor(u_buf, out=u_buf)
        np.floor(v_buf, out=v_buf)
        np.multiply(v_buf, np.float32(cols_p), out=v_buf)  # exact: indices < 2^24
        np.add(v_buf, u_buf, out=v_buf)
        np.copyto(idx, v_buf, casting="unsafe")
        np.take(table, idx, out=vals, mode="clip")  # mode="clip" also guards NaN particles
        np.matmul(vals, np.ones(b, np.float32), out=sums)
        return sums
