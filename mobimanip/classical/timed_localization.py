"""Localizing on late, skewed scans: latency compensation and de-skewing around any localizer (ours, beyond the paper).

A real scan reaches the localizer after its rotation has ended (latency), and its beams were taken one after the
other while the base moved (skew). The paper's filter treats every scan as taken now, from where the robot is now.
:class:`TimedLocalizer` wraps a :class:`~mobimanip.classical.localizers.Localizer` and, from the time stamps:

1. keeps the odometry track (odometry pose against the time it was taken);
2. **de-skews** the scan: beam ``k`` was taken ``(num_beams - 1 - k) * time_increment`` before the rotation's end;
   the odometry track says where the base was then, so each beam's end point is carried into the frame of the base
   at the rotation's end (its range and bearing recomputed); each reflector return likewise, at the time its bearing
   was swept;
3. hands the inner localizer the odometry **of the scan's time** with the de-skewed scan, so that its estimate is
   the pose at the scan's time;
4. **compensates the latency**: the estimate now is that pose moved by the odometry from the scan's time to its
   latest tick.

Frames: poses ``(x, y, theta)`` in the map frame (estimates) or the odom frame (odometry), m and rad; beams and
returns in the scanner frame (``base_link`` in 2-D). Times in s.
"""

from __future__ import annotations

import math

import numpy as np

from mobimanip.classical.localizers import Localizer
from mobimanip.geometry import compose, interpolate_pose, inverse, wrap_angle


class OdometryTrack:
    """Odometry poses against their times, interpolated between them (the wheels turn smoothly in between).

    Args:
        span: how much history is kept, s.
    """

    def __init__(self, span: float = 2.0) -> None:
        self.span = float(span)
        self.times: list[float] = []
        self.poses: list[np.ndarray] = []

    def add(self, time: float, pose: np.ndarray) -> None:
        """An odometry pose taken at ``time``; older entries beyond ``span`` are dropped."""
        if self.times and time <= self.times[-1]:  # the same tick again: nothing new
            return
        self.times.append(float(time))
        self.poses.append(np.asarray(pose, float).copy())
        while len(self.times) > 2 and self.times[1] < time - self.span:
            del self.times[0], self.poses[0]

    def at(self, time: float | np.ndarray) -> np.ndarray:
        """The odometry pose(s) at ``time`` (a float, or an array of times: rows), clamped to the track's ends."""
        times = np.asarray(self.times)
        poses = np.asarray(self.poses)
        t = np.clip(np.atleast_1d(np.asarray(time, float)), times[0], times[-1])
        if len(times) == 1:
            out = np.repeat(poses[:1], len(t), axis=0)
        else:
            i = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
            out = interpolate_pose(poses[i], poses[i + 1], (t - times[i]) / np.maximum(times[i + 1] - times[i], 1e-12))
            out[:, 2] = wrap_angle(out[:, 2])
        return out[0] if np.ndim(time) == 0 else out


def relative_poses(reference: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """``reference^-1 (+) poses[i]`` for each row of ``poses`` (vectorised :func:`~mobimanip.geometry.compose`)."""
    x0, y0, t0 = (float(v) for v in reference)
    c, s = math.cos(t0), math.sin(t0)
    dx, dy = poses[:, 0] - x0, poses[:, 1] - y0
    return np.c_[c * dx + s * dy, -s * dx + c * dy, wrap_angle(poses[:, 2] - t0)]


def deskew(ranges: np.ndarray, bearings: np.ndarray, beam_poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ranges and bearings measured from ``beam_poses (n, 3)`` (each beam's base pose in the frame of the base at the
    rotation's end), re-expressed from the end pose."""
    x = beam_poses[:, 0] + ranges * np.cos(beam_poses[:, 2] + bearings)
    y = beam_poses[:, 1] + ranges * np.sin(beam_poses[:, 2] + bearings)
    return np.hypot(x, y), np.arctan2(y, x)


class ScanTiming:
    """What a localizer needs to use a late, skewed scan: the odometry of its time and the scan de-skewed to it,
    and, afterwards, the estimate carried to now (steps 1-4 of the module docstring).

    Args:
        angle_min: the scanner's beam 0 bearing, rad.
        time_increment: the time between beams, s (``LaserScan.time_increment``; 0: no skew to remove).
        range_max: beams that read it had no return (left as they are).
    """

    def __init__(self, angle_min: float, time_increment: float, range_max: float) -> None:
        self.angle_min, self.time_increment = float(angle_min), float(time_increment)
        self.range_max = float(range_max)
        self.track = OdometryTrack()

    def reset(self) -> None:
        """A new episode: no odometry yet."""
        self.track = OdometryTrack()

    def _beam_times(self, bearings: np.ndarray, num_beams: int) -> np.ndarray:
        """How long before the rotation's end each bearing was swept, s."""
        fraction = np.mod(bearings - self.angle_min, 2 * math.pi) / (2 * math.pi)
        return (1.0 - fraction) * num_beams * self.time_increment

    def prepare(self, now: float, odometry: np.ndarray, odometry_age: float, ranges: np.ndarray,
                angles: np.ndarray, returns: np.ndarray, scan_age: float
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(odometry at the scan's time, ranges, angles, returns)``, the scan de-skewed to the rotation's end."""
        self.track.add(now - odometry_age, odometry)
        scan_time = now - scan_age
        at_scan = self.track.at(scan_time)
        ranges = np.asarray(ranges, float)
        angles = np.asarray(angles, float)
        returns = np.asarray(returns, float).reshape(-1, 2)
        if self.time_increment > 0:
            hit = ranges < self.range_max
            beam_poses = relative_poses(at_scan, self.track.at(scan_time - self._beam_times(angles, len(angles))))
            r, a = deskew(ranges, angles, beam_poses)
            ranges, angles = np.where(hit, r, ranges), np.where(hit, a, angles)
            if len(returns):
                posts = relative_poses(at_scan, self.track.at(
                    scan_time - self._beam_times(returns[:, 1], len(angles))))
                returns = np.c_[deskew(returns[:, 0], returns[:, 1], posts)]
        return at_scan, ranges, angles, returns

    @staticmethod
    def carry(estimate: np.ndarray, at_scan: np.ndarray, odometry: np.ndarray) -> np.ndarray:
        """The estimate at the scan's time moved on by what odometry saw since (its latest tick)."""
        return compose(estimate, compose(inverse(at_scan), np.asarray(odometry, float)))


class TimedLocalizer:
    """A localizer that knows when its measurements were taken (see the module docstring).

    Args:
        inner: the localizer to run on the de-skewed scans at their own times.
        angle_min, time_increment, range_max: the scanner's (:class:`ScanTiming`).
    """

    def __init__(self, inner: Localizer, angle_min: float, time_increment: float, range_max: float) -> None:
        self.inner = inner
        self.name = f"{inner.name}+timing"
        self.timing = ScanTiming(angle_min, time_increment, range_max)
        self.pose = np.zeros(3)

    @property
    def track(self) -> OdometryTrack:
        """The odometry track (odometry poses against their times)."""
        return self.timing.track

    def reset(self, initial_pose: np.ndarray) -> None:
        """A new episode from the map-frame guess ``initial_pose``."""
        self.inner.reset(initial_pose)
        self.timing.reset()
        self.pose = np.asarray(initial_pose, float).copy()

    def update(self, now: float, odometry: np.ndarray, odometry_age: float, ranges: np.ndarray, angles: np.ndarray,
               returns: np.ndarray, scan_age: float) -> np.ndarray:
        """One step's measurements with their ages (s) at time ``now``; returns the map-frame pose estimate now."""
        at_scan, ranges, angles, returns = self.timing.prepare(now, odometry, odometry_age, ranges, angles, returns,
                                                               scan_age)
        estimate = self.inner.update(at_scan, ranges, angles, returns)
        self.pose = self.timing.carry(estimate, at_scan, odometry)
        return self.pose.copy()


__all__ = ["OdometryTrack", "ScanTiming", "TimedLocalizer", "deskew", "relative_poses"]
