"""Building the map: Hector-style SLAM (an occupancy grid from scans, scan matching against it) and the reflector
survey on its poses, as the paper built its map with Gmapping and marked the reflectors on it (Sec. 3.1.1).

* :class:`OccupancyGridMapper`: a log-odds grid; each integrated scan marks the cells its beams cross free and
  the cells they end in occupied, with hector_mapping's update factors (free 0.4, occupied 0.9); exported as a
  tri-state :class:`~mobimanip.maps.OccupancyMap` as hector_mapping publishes its grid (a cell is occupied where
  its log-odds are positive, free where negative, unknown where never seen).
* :class:`HectorSLAM`: predicts each pose by odometry, matches the scan against the map built so far
  (:class:`~mobimanip.classical.scan_matching.HectorMatcher`), and integrates the scan whenever the pose has moved
  hector_mapping's update thresholds (0.4 m or 0.9 rad) since the last integration.
* :class:`ReflectorSurvey`: the reflector returns of the mapping run, carried into the map frame on the SLAM poses,
  clustered and averaged: each landmark's survey error arises from the mapping run's own pose errors.

Reference: S. Kohlbrecher et al., "A Flexible and Scalable SLAM System with Full 3D Motion Estimation", IEEE SSRR
2011 (the matcher, Sec. IV); the parameters are hector_mapping's ROS defaults. Frames: poses ``(x, y, theta)`` of
the scanner (``base_link`` in 2-D) in the map frame, m and rad; ranges and bearings in the scanner frame.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from mobimanip.classical.scan_matching import HectorMatcher, valid_beams
from mobimanip.geometry import compose, inverse, wrap_angle
from mobimanip.maps.io import FREE, OCCUPIED, UNKNOWN, Landmarks, OccupancyMap


def logit(p: float) -> float:
    """Log-odds of probability ``p``."""
    return math.log(p / (1.0 - p))


#: hector_mapping's ``update_factor_free`` and ``update_factor_occupied`` (probabilities), as log-odds.
FREE_UPDATE = logit(0.4)
OCCUPIED_UPDATE = logit(0.9)
#: Log-odds are clamped to this magnitude, so a cell can still change its mind after many scans.
CLAMP = 10.0


class OccupancyGridMapper:
    """A log-odds occupancy grid over a fixed extent of the map frame.

    Args:
        low: ``(x, y)`` lower-left corner of the extent, m.
        high: ``(x, y)`` upper-right corner, m.
        resolution: cell size, m.
        range_max: beams at or beyond it had no return: they mark nothing, m.
        range_min: shorter beams are ignored, m.
    """

    def __init__(self, low: Sequence[float], high: Sequence[float], resolution: float = 0.05,
                 range_max: float = 30.0, range_min: float = 0.05) -> None:
        if not resolution > 0:
            raise ValueError(f"resolution must be > 0, got {resolution!r}")
        if not (high[0] > low[0] and high[1] > low[1]):
            raise ValueError(f"need high > low in x and y, got low {tuple(low)}, high {tuple(high)}")
        self.resolution = float(resolution)
        self.origin = (float(low[0]), float(low[1]), 0.0)
        cols = math.ceil((high[0] - low[0]) / resolution)
        rows = math.ceil((high[1] - low[1]) / resolution)
        self.log_odds = np.zeros((rows, cols), np.float32)
        self.range_max, self.range_min = float(range_max), float(range_min)

    def _cells(self, xy: np.ndarray) -> np.ndarray:
        """Map-frame points to fractional ``(col, row)`` cell coordinates (cv2's x, y)."""
        return (xy - np.array(self.origin[:2])) / self.resolution

    def integrate(self, pose: np.ndarray, ranges: np.ndarray, angles: np.ndarray) -> None:
        """Integrate one scan taken at ``pose``: the area its beams swept is free, their end cells occupied.

        The swept area is the polygon through the beam endpoints (a beam without a return contributes the scanner's
        position, so it clears nothing), filled at once; then each end cell gets the occupied update.
        """
        ranges = np.asarray(ranges, float).ravel()
        angles = np.asarray(angles, float).ravel()
        x, y, th = (float(v) for v in pose)
        hit = valid_beams(ranges, angles, self.range_min, self.range_max)
        reach = np.where(hit, ranges, 0.0)
        ends = np.c_[x + reach * np.cos(th + angles), y + reach * np.sin(th + angles)]
        swept = np.zeros(self.log_odds.shape, np.uint8)
        polygon = np.round(self._cells(ends) * 16).astype(np.int32)  # 4 fractional bits
        cv2.fillPoly(swept, [polygon], 1, lineType=cv2.LINE_8, shift=4)
        self.log_odds[swept.astype(bool)] += FREE_UPDATE
        cells = np.floor(self._cells(ends[hit])).astype(int)
        rows, cols = self.log_odds.shape
        inside = (cells[:, 0] >= 0) & (cells[:, 0] < cols) & (cells[:, 1] >= 0) & (cells[:, 1] < rows)
        cells = np.unique(cells[inside], axis=0)
        # an end cell was also swept by the polygon's edge: undo that, then mark it occupied
        self.log_odds[cells[:, 1], cells[:, 0]] += OCCUPIED_UPDATE - FREE_UPDATE * swept[cells[:, 1], cells[:, 0]]
        np.clip(self.log_odds, -CLAMP, CLAMP, out=self.log_odds)

    def occupancy_map(self) -> OccupancyMap:
        """The grid as hector_mapping publishes it: occupied where the log-odds are positive, free where negative,
        unknown where no scan has reached."""
        grid = np.full(self.log_odds.shape, UNKNOWN, np.int8)
        grid[self.log_odds > 0] = OCCUPIED
        grid[self.log_odds < 0] = FREE
        return OccupancyMap(grid, self.resolution, self.origin)


class HectorSLAM:
    """Scan matching against the map being built, and integration of the scans into it.

    Args:
        mapper: the grid to build (its extent must hold the run).
        initial_pose: the map-frame pose of the first scan (where the map frame is anchored).
        update_distance: integrate a scan once the pose moved this far since the last integration, m.
        update_angle: or turned this much, rad.
        min_score: a match scoring less (mean occupancy at the beam ends) keeps the odometry prediction.
        **matcher_kwargs: :class:`~mobimanip.classical.scan_matching.HectorMatcher`'s.
    """

    def __init__(self, mapper: OccupancyGridMapper, initial_pose: Sequence[float], update_distance: float = 0.4,
                 update_angle: float = 0.9, min_score: float = 0.3, **matcher_kwargs: object) -> None:
        self.mapper = mapper
        self.pose = np.asarray(initial_pose, float).reshape(3).copy()
        self.update_distance, self.update_angle = float(update_distance), float(update_angle)
        self.min_score = float(min_score)
        self.matcher_kwargs = {"range_max": mapper.range_max, **matcher_kwargs}
        self.matcher: HectorMatcher | None = None
        self._last_odometry: np.ndarray | None = None
        self._integrated_at: np.ndarray | None = None
        self.scores: list[float] = []

    def update(self, odometry_pose: np.ndarray, ranges: np.ndarray, angles: np.ndarray) -> np.ndarray:
        """One odometry reading and one scan: the map-frame pose estimate (and the map, when due)."""
        odometry = np.asarray(odometry_pose, float).reshape(3)
        if self._last_odometry is not None:
            self.pose = compose(self.pose, compose(inverse(self._last_odometry), odometry))
        self._last_odometry = odometry
        if self.matcher is not None:
            result = self.matcher.match(ranges, angles, self.pose)
            self.scores.append(result.score)
            if result.score >= self.min_score:
                self.pose = result.pose.copy()
        moved = self._integrated_at is None or (
            math.hypot(*(self.pose[:2] - self._integrated_at[:2])) >= self.update_distance
            or abs(wrap_angle(self.pose[2] - self._integrated_at[2])) >= self.update_angle)
        if moved:
            self.mapper.integrate(self.pose, ranges, angles)
            self._integrated_at = self.pose.copy()
            self.matcher = HectorMatcher(self.mapper.occupancy_map(), **self.matcher_kwargs)  # type: ignore[arg-type]
        return self.pose.copy()


@dataclass
class _Sighting:
    total: np.ndarray
    count: int


class ReflectorSurvey:
    """Reflector positions in the map frame from a mapping run's returns and its SLAM poses.

    Each return is carried into the map frame on the pose estimate of its scan and joined to the nearest landmark
    candidate within ``join_radius`` (else it starts a new one); a candidate's position is the mean of its returns.

    Args:
        join_radius: m.
    """

    def __init__(self, join_radius: float = 0.3) -> None:
        self.join_radius = float(join_radius)
        self._candidates: list[_Sighting] = []

    def add(self, pose: np.ndarray, ranges: np.ndarray, bearings: np.ndarray) -> None:
        """The returns ``(range m, bearing rad)`` of one scan taken at the map-frame ``pose``."""
        x, y, th = (float(v) for v in pose)
        for r, b in zip(np.asarray(ranges, float), np.asarray(bearings, float), strict=True):
            point = np.array([x + r * math.cos(th + b), y + r * math.sin(th + b)])
            nearest, best = None, self.join_radius
            for candidate in self._candidates:
                distance = float(np.hypot(*(candidate.total / candidate.count - point)))
                if distance < best:
                    nearest, best = candidate, distance
            if nearest is None:
                self._candidates.append(_Sighting(point.copy(), 1))
            else:
                nearest.total += point
                nearest.count += 1

    def candidates(self, min_count: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """``(positions (k, 2) m, sightings (k,))`` of the candidates seen at least ``min_count`` times."""
        kept = [c for c in self._candidates if c.count >= min_count]
        return (np.array([c.total / c.count for c in kept]).reshape(-1, 2), np.array([c.count for c in kept], int))

    def landmarks(self, marked: np.ndarray, radius: float, max_offset: float = 0.3) -> Landmarks:
        """The landmark file an operator writes: for each post she marks (``marked (n, 2)``, where she placed it,
        in the map frame as far as she can tell), the surveyed candidate nearest to it within ``max_offset``.

        Raises:
            ValueError: for a marked post that no candidate lies near (the mapping run never saw it).
        """
        positions, _ = self.candidates()
        chosen = []
        for i, post in enumerate(np.asarray(marked, float).reshape(-1, 2)):
            if not len(positions):
                raise ValueError("the mapping run saw no reflector")
            distance = np.hypot(*(positions - post).T)
            k = int(np.argmin(distance))
            if distance[k] > max_offset:
                raise ValueError(f"post {i} at {tuple(np.round(post, 2))}: no surveyed reflector within "
                                 f"{max_offset} m (nearest {distance[k]:.2f} m); the mapping run did not see it")
            chosen.append(positions[k])
        return Landmarks(np.arange(len(chosen)), np.array(chosen).reshape(-1, 2), float(radius))


__all__ = ["HectorSLAM", "OccupancyGridMapper", "ReflectorSurvey", "logit"]
