"""Localizers behind one interface, for the navigator policies and the reproduction of Sec. 4.3.1.

Each takes the robot's own measurements only: wheel odometry ``(x, y, theta)`` in the odom frame, the
lidar scan (ranges in m at bearings in rad, base frame) and the valid reflector returns ``(k, 2)``
``(range m, bearing rad)``, and returns the map-frame pose estimate ``(x, y, theta)``.

* :class:`TrilaterationLocalizer`: reflectors only (Eq. 1-2); it keeps its last fix when fewer than three
  reflectors are identified, and so fails during a reflector outage (Fig. 10).
* :class:`AMCLLocalizer`: nav2-style AMCL on the lidar scan.
* :class:`TAMCLLocalizer`: AMCL re-initialised around the trilateration pose whenever the two disagree
  (the paper's "T-AMCL").
* :class:`ReflectorAMCLLocalizer`: the paper's improved AMCL (Algorithm 1).
* :class:`ScanMatchingLocalizer`: Hector-SLAM-style scan-to-map matching on the given map
  (:class:`~mobimanip.classical.scan_matching.HectorPoseTracker` behind this interface).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import Any

import numpy as np

from mobimanip.classical.amcl import AMCL, AMCLParams
from mobimanip.classical.reflector_amcl import ReflectorAMCL, ReflectorAMCLParams
from mobimanip.classical.reflectors import TriangleLibrary, Trilateration, locate
from mobimanip.classical.scan_matching import HectorPoseTracker
from mobimanip.geometry import wrap_angle
from mobimanip.maps import Landmarks, OccupancyMap

#: Default uncertainty of the start-pose guess (m, m, rad): what an operator's "2D pose estimate" gives.
INITIAL_POSE_STD = (0.10, 0.10, 0.05)


class Localizer(ABC):
    """A pose estimator fed with the robot's measurements, one scan at a time."""

    name = "localizer"

    def __init__(self) -> None:
        self.pose = np.zeros(3)

    @abstractmethod
    def reset(self, initial_pose: np.ndarray) -> None:
        """Start an episode from a map-frame guess of the pose."""

    @abstractmethod
    def update(self, odometry: np.ndarray, ranges: np.ndarray, angles: np.ndarray,
               returns: np.ndarray) -> np.ndarray:
        """Fold in one step's measurements; returns the map-frame pose estimate (and sets ``self.pose``)."""


class TrilaterationLocalizer(Localizer):
    """Reflector trilateration only (Eq. 1-2). Without three identified reflectors it holds its last fix."""

    name = "trilateration"

    def __init__(self, landmarks: Landmarks, tolerance: float = 0.05, range_std: float = 0.004,
                 bearing_std: float = math.radians(0.1)) -> None:
        super().__init__()
        self.library = TriangleLibrary(landmarks, tolerance=tolerance)
        self.range_std, self.bearing_std = range_std, bearing_std

    def fix(self, returns: np.ndarray) -> Trilateration | None:
        """The trilateration of ``returns`` ``(k, 2)``, or None with fewer than three identified reflectors."""
        found = locate(self.library, returns, self.range_std, self.bearing_std)
        return None if found is None else found.trilateration

    def reset(self, initial_pose: np.ndarray) -> None:
        self.pose = np.asarray(initial_pose, float).copy()

    def update(self, odometry, ranges, angles, returns) -> np.ndarray:
        tri = self.fix(returns)
        if tri is not None:
            self.pose = tri.pose.copy()
        return self.pose


class AMCLLocalizer(Localizer):
    """nav2-style AMCL started from a Gaussian around the start-pose guess.

    ``range_max`` (m; a beam that reads it had no return) and ``laser_pose`` (``(x, y, yaw)`` of the scanner
    in the base frame, m and rad) are the scanner's, as it publishes them (:mod:`mobimanip.lidar_info`).
    """

    name = "amcl"

    def __init__(self, occupancy: OccupancyMap, params: AMCLParams | None = None,
                 rng: np.random.Generator | None = None, initial_pose_std=INITIAL_POSE_STD, *,
                 range_max: float, laser_pose: Sequence[float] = (0.0, 0.0, 0.0)) -> None:
        super().__init__()
        self.filter = AMCL(occupancy, params, rng=rng, laser_pose=laser_pose, range_max=range_max)
        self.initial_cov = np.diag(np.square(initial_pose_std))

    def reset(self, initial_pose: np.ndarray) -> None:
        self.filter.initialize(np.asarray(initial_pose, float), self.initial_cov)
        self.pose = np.asarray(initial_pose, float).copy()

    def update(self, odometry, ranges, angles, returns) -> np.ndarray:
        self.filter.update(np.asarray(odometry, float), ranges, angles)
        self.pose = self.filter.estimate()[0]
        return self.pose


class TAMCLLocalizer(AMCLLocalizer):
    """T-AMCL: AMCL whose particle cloud is re-initialised around the trilateration pose ``mu_G`` whenever
    the AMCL estimate and ``mu_G`` differ by more than ``reinit_distance`` or ``reinit_angle``."""

    name = "t-amcl"

    def __init__(self, occupancy: OccupancyMap, landmarks: Landmarks, params: AMCLParams | None = None,
                 rng: np.random.Generator | None = None, initial_pose_std=INITIAL_POSE_STD,
                 reinit_distance: float = 0.05, reinit_angle: float = 0.10, *, range_max: float,
                 laser_pose: Sequence[float] = (0.0, 0.0, 0.0)) -> None:
        super().__init__(occupancy, params, rng, initial_pose_std, range_max=range_max, laser_pose=laser_pose)
        self.trilateration = TrilaterationLocalizer(landmarks)
        self.reinit_distance, self.reinit_angle = reinit_distance, reinit_angle
        self.reinitialisations = 0

    def update(self, odometry, ranges, angles, returns) -> np.ndarray:
        super().update(odometry, ranges, angles, returns)
        tri = self.trilateration.fix(returns)
        if tri is not None:
            gap = np.hypot(*(tri.pose[:2] - self.pose[:2]))
            if gap > self.reinit_distance or abs(wrap_angle(tri.pose[2] - self.pose[2])) > self.reinit_angle:
                cov = tri.cov + np.diag([1e-6, 1e-6, 1e-6])
                self.filter.initialize(tri.pose, cov)
                self.pose = tri.pose.copy()
                self.reinitialisations += 1
        return self.pose


class ReflectorAMCLLocalizer(Localizer):
    """The paper's improved AMCL (Algorithm 1), see :mod:`mobimanip.classical.reflector_amcl`; ``range_max`` and
    ``laser_pose`` as :class:`AMCLLocalizer`'s."""

    name = "reflector-amcl"

    def __init__(self, occupancy: OccupancyMap, landmarks: Landmarks, params: AMCLParams | None = None,
                 reflector_params: ReflectorAMCLParams | None = None, rng: np.random.Generator | None = None,
                 initial_pose_std=INITIAL_POSE_STD, *, range_max: float,
                 laser_pose: Sequence[float] = (0.0, 0.0, 0.0)) -> None:
        super().__init__()
        self.filter = ReflectorAMCL(occupancy, landmarks, params, reflector_params, rng=rng, range_max=range_max,
                                    laser_pose=laser_pose)
        self.initial_cov = np.diag(np.square(initial_pose_std))

    def reset(self, initial_pose: np.ndarray) -> None:
        self.filter.initialize(np.asarray(initial_pose, float), self.initial_cov)
        self.pose = np.asarray(initial_pose, float).copy()

    def update(self, odometry, ranges, angles, returns) -> np.ndarray:
        self.filter.update(np.asarray(odometry, float), ranges, angles, returns)
        self.pose = self.filter.estimate()[0]
        return self.pose


class ScanMatchingLocalizer(Localizer):
    """Hector-SLAM-style scan-to-map matching (Gauss-Newton on a multi-resolution map), odometry-predicted.

    ``range_max``: the scanner's maximum range, m (beams that read it had no return); ``kwargs``: the matcher's.
    """

    name = "scan-matching"

    def __init__(self, occupancy: OccupancyMap, *, range_max: float, **kwargs: Any) -> None:
        super().__init__()
        self.matcher = HectorPoseTracker(occupancy, range_max=range_max, **kwargs)

    def reset(self, initial_pose: np.ndarray) -> None:
        self.matcher.reset(np.asarray(initial_pose, float))
        self.pose = np.asarray(initial_pose, float).copy()

    def update(self, odometry, ranges, angles, returns) -> np.ndarray:
        self.pose = np.asarray(self.matcher.update(np.asarray(odometry, float), ranges, angles), float)
        return self.pose


__all__ = ["AMCLLocalizer", "Localizer", "ReflectorAMCLLocalizer", "ScanMatchingLocalizer", "TAMCLLocalizer",
           "TrilaterationLocalizer"]
