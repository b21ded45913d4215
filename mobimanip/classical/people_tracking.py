"""Lidar people tracking: scan points the map does not explain, clustered and tracked at constant velocity.

The reference navigator of ``mobimanip/Approach-v0`` predicts the people in the lobby instead of treating them as
static obstacles. This module is its perception: one chain per scan,

1. :func:`scan_points`: the endpoints of the valid beams in the map frame;
2. :class:`MapExplainer` / :func:`unexplained`: the endpoints farther than ``threshold`` from every OCCUPIED map
   cell (people and unmapped furniture; the local planner takes them as obstacles);
3. :func:`cluster`: their connected components under a gap distance, kept when person-sized;
4. :class:`PeopleTracker`: one 2-D :class:`~mobimanip.classical.prediction.ConstantVelocityKalman` per track,
   global-nearest-neighbour association by the Hungarian method (``scipy.optimize.linear_sum_assignment``) inside
   a chi-square gate, M-of-N confirmation and deletion after a coasting time (Blackman & Popoli, *Design and
   Analysis of Modern Tracking Systems*, Artech House 1999, Ch. 6 and 7; Bar-Shalom, Li & Kirubarajan 2001,
   Sec. 6.3.2 for the model);
5. :meth:`PeopleTracker.predicted_positions`: the constant-velocity positions over the planning horizon.

:class:`PeoplePerception` chains the five for a :class:`~mobimanip.lidar_info.LidarInfo` scanner.

Frames and units: every point, position and velocity is in the map frame (m, m/s); ``pose_map`` is
``(x, y, theta)`` of ``base_link`` in the map (m, rad); ``laser_pose`` is ``(x, y, yaw)`` of the scanner in
``base_link`` (m, rad), as :attr:`LidarInfo.laser_pose <mobimanip.lidar_info.LidarInfo.laser_pose>`; beam bearings
are in the scanner's frame (rad); times are seconds.

Measured cost (``perf_counter``, best of 20 scans, a 30 m x 20 m map at 0.05 m, five people and two unmapped
boxes in view, seven tracks) on the shared 2-core development machine, where a 4x4 matmul takes 4-6 us (about 6x
a desktop core): 5.5 ms per scan at 360 beams and 7 ms at 1440 (``scan_points`` 0.2 ms, the map look-up 0.2 ms,
clustering 2.2 ms, the tracker 2.8-3.3 ms). Nearly all of it is fixed per-call overhead of scipy (``cKDTree``,
``connected_components``' sparse validation) and the per-track Python of the filters (about 0.4 ms per track
here), not per-beam work; scaled by that machine factor the chain is about 1 ms. Batching the tracks' predict and
update into one array operation is the next step if it must be faster.

Imports numpy, scipy, OpenCV (through the distance field) and the map, geometry and lidar-info leaves: no simulator.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.sparse import coo_array
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from mobimanip.classical.likelihood_field import distance_to_occupied
from mobimanip.classical.prediction import ConstantVelocityKalman, chi2_quantile, process_noise
from mobimanip.geometry import compose
from mobimanip.lidar_info import LidarInfo
from mobimanip.maps.io import OccupancyMap

__all__ = [
    "Cluster",
    "MapExplainer",
    "PeoplePerception",
    "PeopleTracker",
    "Track",
    "cluster",
    "predict",
    "scan_points",
    "unexplained",
]

#: Mean offset of the scan points of a circle from its centre, towards the scanner, in units of the radius: the
#: beams sample the visible half circle uniformly in lateral offset (far-range limit), whose mean depth is pi/4.
VISIBLE_ARC_OFFSET = math.pi / 4.0

#: Cost of an assignment outside the gate: dominates every gated cost, so the Hungarian solution maximises the
#: number of gated pairs first; such pairs are dropped afterwards.
_INFEASIBLE = 1e9


def _positive(name: str, value: float, allow_zero: bool = False, allow_inf: bool = False) -> float:
    """``float(value)``; ValueError naming it unless it is > 0 (>= 0 with ``allow_zero``), finite unless allowed."""
    value = float(value)
    ok = (value >= 0.0 if allow_zero else value > 0.0) and (math.isfinite(value) or (allow_inf and value > 0))
    if not ok:
        expected = (">= 0" if allow_zero else "> 0") + ("" if allow_inf else " and finite")
        raise ValueError(f"{name} must be {expected}, got {value}")
    return value


def _as_points(points: np.ndarray, name: str = "points") -> np.ndarray:
    """``points`` as a float ``(m, 2)`` array; ValueError naming the shape or the first non-finite row."""
    pts = np.asarray(points, dtype=float)
    if pts.size == 0:
        return np.zeros((0, 2))
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"{name} must have shape (m, 2), got {pts.shape}")
    bad = np.flatnonzero(~np.isfinite(pts).all(axis=1))
    if bad.size:
        raise ValueError(f"{name}[{int(bad[0])}] is not finite ({pts[bad[0]].tolist()})")
    return pts


def _pose3(name: str, pose: Sequence[float]) -> np.ndarray:
    """``pose`` as a finite float ``(3,)`` array ``(x, y, theta)``; ValueError naming it otherwise."""
    arr = np.asarray(pose, dtype=float).reshape(-1)
    if arr.shape != (3,) or not np.isfinite(arr).all():
        raise ValueError(f"{name} must be 3 finite numbers (x, y, theta) [m, m, rad], got {np.asarray(pose).tolist()}")
    return arr


# --------------------------------------------------------------------------------------------- scan points
def scan_points(ranges: np.ndarray, angles: np.ndarray, pose_map: Sequence[float], laser_pose: Sequence[float],
                range_max: float, range_min: float = 0.0) -> np.ndarray:
    """Map-frame endpoints of the valid beams of one scan.

    A beam is valid when its range is finite and ``range_min <= r < range_max`` (a beam with no return reads
    ``range_max``, as :class:`~mobimanip.lidar_info.LidarInfo` documents). The scanner's map pose is
    ``pose_map (+) laser_pose`` (:func:`mobimanip.geometry.compose`); beam ``k`` ends at
    ``laser_xy + r_k (cos(yaw + a_k), sin(yaw + a_k))``.

    Args:
        ranges: ``(B,)`` measured ranges [m].
        angles: ``(B,)`` beam bearings in the scanner's frame [rad] (``LidarInfo.angles()``).
        pose_map: ``(x, y, theta)`` of ``base_link`` in the map frame [m, m, rad].
        laser_pose: ``(x, y, yaw)`` of the scanner in ``base_link`` [m, m, rad] (``LidarInfo.laser_pose``).
        range_max: the scanner's maximum range [m]; beams reading it or more are dropped.
        range_min: the scanner's minimum range [m]; shorter readings are dropped.

    Returns:
        ``(m, 2)`` endpoints in the map frame [m], in beam order.

    Raises:
        ValueError: for ranges and angles of different shapes, a malformed pose or a bad range limit.
    """
    ranges = np.asarray(ranges, dtype=float).reshape(-1)
    angles = np.asarray(angles, dtype=float).reshape(-1)
    if ranges.shape != angles.shape:
        raise ValueError(f"ranges and angles must have the same length, got {ranges.shape} and {angles.shape}")
    range_max = _positive("range_max", range_max)
    range_min = _positive("range_min", range_min, allow_zero=True)
    if range_min >= range_max:
        raise ValueError(f"range_min must be < range_max, got {range_min} and {range_max}")
    laser = compose(_pose3("pose_map", pose_map), _pose3("laser_pose", laser_pose))
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(ranges) & (ranges >= range_min) & (ranges < range_max)
    r, bearing = ranges[valid], angles[valid] + laser[2]
    return np.stack([laser[0] + r * np.cos(bearing), laser[1] + r * np.sin(bearing)], axis=-1)


# ------------------------------------------------------------------------------------------ map explanation
class MapExplainer:
    """Distance from map-frame points to the nearest OCCUPIED cell, precomputed once per map.

    The field is :func:`~mobimanip.classical.likelihood_field.distance_to_occupied` (exact Euclidean distance
    between cell centres, capped at ``max_dist``); a point takes the value of the cell that holds it, so the
    distance is quantised by at most ``resolution * sqrt(2) / 2``. Points off the map read ``max_dist``: the map
    explains nothing there. UNKNOWN cells are not obstacles.

    Args:
        occupancy: the map.
        max_dist: cap of the field [m]; thresholds must stay below it.

    Attributes:
        max_dist: the cap [m].
    """

    def __init__(self, occupancy: OccupancyMap, max_dist: float = 1.0) -> None:
        self.max_dist = _positive("max_dist", max_dist)
        self.resolution = _positive("occupancy.resolution", occupancy.resolution)
        self.origin = (float(occupancy.origin[0]), float(occupancy.origin[1]))
        dist = distance_to_occupied(occupancy.grid, self.resolution, self.max_dist)
        rows, cols = dist.shape
        # One border cell of max_dist: clipping a point's cell into the padded grid is then the off-map rule.
        self._padded = np.full((rows + 2, cols + 2), np.float32(self.max_dist), dtype=np.float32)
        self._padded[1:-1, 1:-1] = dist

    def distance(self, points: np.ndarray) -> np.ndarray:
        """``(m,)`` distance [m] from each map-frame point ``(m, 2)`` [m] to the nearest occupied cell, capped."""
        pts = _as_points(points)
        rows, cols = self._padded.shape
        col = np.clip(np.floor((pts[:, 0] - self.origin[0]) / self.resolution) + 1, 0, cols - 1).astype(np.intp)
        row = np.clip(np.floor((pts[:, 1] - self.origin[1]) / self.resolution) + 1, 0, rows - 1).astype(np.intp)
        return self._padded[row, col].astype(float)

    def unexplained_mask(self, points: np.ndarray, threshold: float = 0.2) -> np.ndarray:
        """``(m,)`` bool: True where a point lies farther than ``threshold`` [m] from every occupied cell.

        Raises:
            ValueError: for a threshold outside ``[0, max_dist)``.
        """
        threshold = _positive("threshold", threshold, allow_zero=True)
        if threshold >= self.max_dist:
            raise ValueError(f"threshold must be < max_dist = {self.max_dist} m, got {threshold}")
        return self.distance(points) > threshold


def unexplained(points: np.ndarray, occupancy: OccupancyMap | MapExplainer, threshold: float = 0.2) -> np.ndarray:
    """The map-frame points that the map does not explain: farther than ``threshold`` from every occupied cell.

    The default 0.2 m allows for the localisation error (a few cm and a fraction of a degree, i.e. about 0.1 m at
    10 m) plus the field's cell quantisation; a person standing closer than that to a wall merges into it.

    Args:
        points: ``(m, 2)`` map-frame points [m].
        occupancy: a :class:`MapExplainer` (precomputed: use it per scan) or an OccupancyMap (the field is then
            recomputed on every call).
        threshold: distance above which a point is unexplained [m].

    Returns:
        ``(k, 2)`` the unexplained points, in input order.
    """
    explainer = occupancy if isinstance(occupancy, MapExplainer) else MapExplainer(occupancy)
    pts = _as_points(points)
    return pts[explainer.unexplained_mask(pts, threshold)]


# -------------------------------------------------------------------------------------------------- clusters
@dataclass(frozen=True)
class Cluster:
    """A connected group of scan points in the map frame.

    Attributes:
        points: ``(count, 2)`` the member points [m].
        centroid: ``(2,)`` mean of the points [m].
        diameter: largest distance between two points [m].
        count: number of points.
    """

    points: np.ndarray
    centroid: np.ndarray
    diameter: float
    count: int

    def center(self, sensor_xy: Sequence[float], radius: float) -> np.ndarray:
        """Centre of a circle of ``radius`` [m] seen as this cluster from ``sensor_xy`` (map frame, m).

        A scanner sees the near half of a round body; the centroid of those points lies ``pi/4 * radius`` in
        front of the centre (:data:`VISIBLE_ARC_OFFSET`; for 0.25 m it is 0.196 m, and the exact value is 0.199 m
        at 8 m, 0.206 m at 2 m and 0.215 m at 1 m). The centroid is pushed back by that much along the line of
        sight; ``radius = 0`` returns the centroid.

        Returns:
            ``(2,)`` the estimated centre [m].
        """
        radius = _positive("radius", radius, allow_zero=True)
        ray = self.centroid - np.asarray(sensor_xy, dtype=float)
        norm = float(np.hypot(ray[0], ray[1]))
        if radius == 0.0 or norm == 0.0:
            return self.centroid.copy()
        return self.centroid + (VISIBLE_ARC_OFFSET * radius / norm) * ray


def cluster(points: np.ndarray, gap: float = 0.15, min_points: int = 3, max_diameter: float = 1.0) -> list[Cluster]:
    """Connected components of the points under the gap distance, kept when their size is a person's.

    Two points are linked when at most ``gap`` apart (``cKDTree.query_pairs``) and the components are
    ``scipy.sparse.csgraph.connected_components`` of that graph. With the NAV350's 0.25 deg beams neighbouring
    endpoints on one surface lie 0.035 m apart at 8 m and 0.13 m at 30 m, so 0.15 m joins one body at any range
    but splits two people whose surfaces are 0.15 m apart. (A 1 deg scanner spaces them 0.15 m apart at 8.6 m:
    raise ``gap`` for such a scanner.)

    Kept clusters: at least ``min_points`` points (one or two isolated returns are mixed pixels at edges or
    noise; a 0.5 m wide person still covers 3 beams of 0.25 deg at 30 m) and a diameter below ``max_diameter``
    (shoulders are about 0.5 m and a walking person's legs at most about 0.8 m apart; walls, counters and long
    furniture the map lacks are longer and stay obstacles only). Pass ``min_points=1, max_diameter=math.inf`` to
    keep every component.

    Args:
        points: ``(m, 2)`` points [m] (any frame; the map frame here).
        gap: linking distance [m].
        min_points: smallest kept cluster.
        max_diameter: kept clusters are strictly smaller [m].

    Returns:
        The kept clusters, ordered by their first point in ``points`` (beam order for scan points).

    Raises:
        ValueError: for a malformed point array or a non-positive parameter.
    """
    pts = _as_points(points)
    gap = _positive("gap", gap)
    max_diameter = _positive("max_diameter", max_diameter, allow_inf=True)
    if isinstance(min_points, bool) or not isinstance(min_points, int | np.integer) or min_points < 1:
        raise ValueError(f"min_points must be an integer >= 1, got {min_points!r}")
    m = len(pts)
    if m == 0:
        return []
    pairs = cKDTree(pts).query_pairs(gap, output_type="ndarray")
    graph = coo_array((np.ones(len(pairs), np.int8), (pairs[:, 0], pairs[:, 1])), shape=(m, m))
    n, labels = connected_components(graph, directed=False)
    counts = np.bincount(labels, minlength=n)
    order = np.argsort(labels, kind="stable")
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    sorted_pts = pts[order]
    low = np.minimum.reduceat(sorted_pts, starts, axis=0)
    high = np.maximum.reduceat(sorted_pts, starts, axis=0)
    # The diameter is at least the longer bounding-box side: reject on that before the exact pairwise maximum.
    candidates = np.flatnonzero((counts >= min_points) & ((high - low).max(axis=1) < max_diameter))
    out = []
    for label in candidates:  # labels follow the first appearance of each component, hence input order
        members = sorted_pts[starts[label]:starts[label] + counts[label]]
        diff = members[:, None, :] - members[None, :, :]  # numpy: scipy's pdist costs ~0.1 ms per call in overhead
        diameter = float(np.sqrt(np.einsum("ijk,ijk->ij", diff, diff).max()))
        if diameter < max_diameter:
            out.append(Cluster(members, members.mean(axis=0), diameter, int(counts[label])))
    return out


# -------------------------------------------------------------------------------------------------- tracking
@dataclass(frozen=True)
class Track:
    """A snapshot of one tracked target, in the map frame.

    Attributes:
        id: track number, unique over the tracker's life (from 1, in birth order).
        position: ``(2,)`` estimated position [m].
        velocity: ``(2,)`` estimated velocity [m/s].
        covariance: ``(4, 4)`` covariance of ``(position, velocity)`` [m^2, m^2/s, m^2/s^2].
        confirmed: whether the track passed the M-of-N confirmation.
        age: time since the track's birth [s].
        time_since_update: time since its last associated measurement [s] (0 when measured this scan).
    """

    id: int
    position: np.ndarray
    velocity: np.ndarray
    covariance: np.ndarray
    confirmed: bool
    age: float
    time_since_update: float

    @property
    def speed(self) -> float:
        """``|velocity|`` [m/s]; unmapped furniture gives tracks of about 0 (the caller treats slow ones as static)."""
        return float(np.hypot(self.velocity[0], self.velocity[1]))


def predict(track: Track, t: float | np.ndarray) -> np.ndarray:
    """Constant-velocity position ``position + velocity * t`` of ``track`` ``t`` seconds after its snapshot.

    Args:
        track: the snapshot.
        t: look-ahead [s], a scalar or a ``(T,)`` array (may be 0).

    Returns:
        ``(2,)`` for a scalar ``t``, else ``(T, 2)`` [m, map frame].

    Raises:
        ValueError: for a non-finite look-ahead.
    """
    times = np.asarray(t, dtype=float)
    if not np.isfinite(times).all():
        raise ValueError(f"t must be finite, got {t}")
    return track.position + times[..., None] * track.velocity


@dataclass
class _TrackState:
    """The tracker's private record of one track: its filter and its hit history."""

    id: int
    kf: ConstantVelocityKalman
    history: list[bool] = field(default_factory=lambda: [True])
    confirmed: bool = False
    age: float = 0.0

    def snapshot(self) -> Track:
        """The public, immutable view of the track now."""
        return Track(self.id, self.kf.position, self.kf.velocity, self.kf.covariance, self.confirmed, self.age,
                     self.kf.coasting_time)


class PeopleTracker:
    """Multi-target tracker of people (and unmapped static furniture) from cluster positions, map frame.

    Each track is a 2-D :class:`~mobimanip.classical.prediction.ConstantVelocityKalman` (DWNA model). A scan's
    measurements are assigned to the predicted tracks by the Hungarian method on the cost
    ``NIS + ln det S`` (the negative log-likelihood up to a constant, Blackman & Popoli Sec. 6.2: the plain NIS
    would let an uncertain, young track steal a confirmed track's measurement), with pairs whose NIS exceeds
    the chi-square gate excluded. An unassigned measurement starts a tentative track; a track is confirmed once
    ``confirm_hits`` of its last ``confirm_window`` scans were hits (M-of-N logic, Blackman & Popoli Sec. 7.3),
    a tentative track that cannot reach that within its first ``confirm_window`` scans is dropped, and a
    confirmed track is deleted after coasting longer than ``delete_after`` without a measurement. Everything is
    deterministic: the same inputs give the same tracks and ids.

    Args:
        dt: nominal scan period [s] (0.125 for the NAV350 at 8 Hz), used when :meth:`update` gets no ``dt``.
        measurement_std: per-axis std of a cluster's centre [m]. 0.05 m: the centre of a 0.25 m body from a
            dozen beams of 0.01-0.02 m range noise scatters by 1-2 cm, the visible-arc correction is off by up to
            2 cm at 1 m, and the localisation error adds a few cm.
        accel_std: DWNA process noise ``sqrt(q)`` [m/s^2]. 1 m/s^2: walkers start and stop within about a second
            from 1.2-1.4 m/s and turn on 1-2 m radii (0.7-1.5 m/s^2), and Bar-Shalom's rule of thumb takes 0.5-1
            times the largest expected acceleration.
        initial_velocity_std: per-axis std of a new track's velocity prior around 0 [m/s]; 1 m/s covers a
            standing box and a 1.4 m/s walker within 1.4 sigma.
        gate_probability: probability mass of the chi-square gate on the NIS (2 dof).
        confirm_hits: hits needed for confirmation (M).
        confirm_window: scans over which they are counted (N >= M).
        delete_after: coasting time after which a confirmed track is deleted [s]; 1 s bridges a passer-by's
            occlusion.

    Attributes:
        gate: the NIS threshold (``chi2.ppf(gate_probability, 2)``).
    """

    def __init__(self, dt: float = 0.125, measurement_std: float = 0.05, accel_std: float = 1.0,
                 initial_velocity_std: float = 1.0, gate_probability: float = 0.99, confirm_hits: int = 3,
                 confirm_window: int = 4, delete_after: float = 1.0) -> None:
        self.dt = _positive("dt", dt)
        self.measurement_std = _positive("measurement_std", measurement_std)
        self.accel_std = _positive("accel_std", accel_std, allow_zero=True)
        self.initial_velocity_std = _positive("initial_velocity_std", initial_velocity_std)
        self.gate = chi2_quantile(gate_probability, 2)
        for name, value in (("confirm_hits", confirm_hits), ("confirm_window", confirm_window)):
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        if confirm_hits > confirm_window:
            raise ValueError(f"confirm_hits must be <= confirm_window, got {confirm_hits} > {confirm_window}")
        self.confirm_hits, self.confirm_window = int(confirm_hits), int(confirm_window)
        self.delete_after = _positive("delete_after", delete_after, allow_zero=True)
        self._tracks: list[_TrackState] = []
        self._next_id = 1

    def reset(self) -> None:
        """Drop every track; ids start again from 1."""
        self._tracks = []
        self._next_id = 1

    def tracks(self, confirmed_only: bool = False) -> list[Track]:
        """Snapshots of the live tracks, by id (confirmed ones only if asked)."""
        return [s.snapshot() for s in self._tracks if s.confirmed or not confirmed_only]

    def _new_track(self, z: np.ndarray) -> _TrackState:
        kf = ConstantVelocityKalman(dim=2, accel_std=self.accel_std, measurement_std=self.measurement_std,
                                    initial_velocity_std=self.initial_velocity_std, max_coast=math.inf,
                                    gate=math.inf)  # the tracker gates; the filter takes what it is given
        kf.update(z)
        state = _TrackState(self._next_id, kf)
        state.confirmed = self.confirm_hits == 1
        self._next_id += 1
        return state

    def associate(self, measurements: np.ndarray) -> list[tuple[int, int]]:
        """Gated Hungarian assignment of measurements to the tracks as they stand (already predicted).

        Args:
            measurements: ``(k, 2)`` positions [m, map frame].

        Returns:
            ``(track index, measurement index)`` pairs, by track index; indices into the live tracks and
            ``measurements``.
        """
        z = _as_points(measurements, "measurements")
        if not self._tracks or len(z) == 0:
            return []
        p = np.stack([s.kf.position for s in self._tracks])
        S = np.stack([s.kf.covariance[:2, :2] for s in self._tracks]) + self.measurement_std**2 * np.eye(2)
        S_inv = np.linalg.inv(S)
        y = z[None, :, :] - p[:, None, :]
        nis = np.einsum("nki,nij,nkj->nk", y, S_inv, y)
        cost = nis + np.log(np.linalg.det(S))[:, None]
        gated = nis <= self.gate
        rows, cols = linear_sum_assignment(np.where(gated, cost, _INFEASIBLE))
        return [(int(r), int(c)) for r, c in zip(rows, cols, strict=True) if gated[r, c]]

    def update(self, measurements: Sequence[Cluster] | np.ndarray, dt: float | None = None) -> list[Track]:
        """One scan: predict every track over ``dt``, associate, update, confirm, delete, start new tracks.

        Args:
            measurements: the scan's clusters (their centroids are used; pass
                ``[c.center(sensor_xy, r) for c in clusters]`` as an array for round bodies) or a ``(k, 2)`` array
                of positions [m, map frame].
            dt: time since the previous scan [s]; defaults to the nominal ``dt``.

        Returns:
            Snapshots of all live tracks after the scan, by id (tentative ones included: see ``confirmed``).

        Raises:
            ValueError: for a non-positive ``dt`` or malformed measurements.
        """
        dt = self.dt if dt is None else _positive("dt", dt)
        if len(measurements) and isinstance(measurements[0], Cluster):
            z = np.stack([c.centroid for c in measurements])  # type: ignore[union-attr]
        else:
            z = _as_points(np.asarray(measurements, dtype=float), "measurements")
        for state in self._tracks:
            state.kf.predict(dt)
            state.age += dt
        pairs = dict(self.associate(z))
        used = set(pairs.values())
        survivors = []
        for i, state in enumerate(self._tracks):
            hit = i in pairs
            if hit:
                state.kf.update(z[pairs[i]])
            state.history.append(hit)
            if not state.confirmed:
                window = state.history[-self.confirm_window:]
                if sum(window) >= self.confirm_hits:
                    state.confirmed = True
                elif len(state.history) >= self.confirm_window:
                    continue  # could not confirm within its first window: a false alarm
            elif state.kf.coasting_time > self.delete_after:
                continue
            del state.history[:-self.confirm_window]
            survivors.append(state)
        survivors.extend(self._new_track(z[k]) for k in range(len(z)) if k not in used)
        self._tracks = survivors
        return self.tracks()

    def predicted_positions(self, times: Sequence[float] | np.ndarray, confirmed_only: bool = False) -> np.ndarray:
        """Constant-velocity positions of the tracks at look-ahead ``times`` after the last scan.

        Args:
            times: ``(T,)`` look-ahead times [s].
            confirmed_only: only the confirmed tracks.

        Returns:
            ``(n, T, 2)`` positions [m, map frame], rows in the order of :meth:`tracks` with the same flag.
        """
        t = np.asarray(times, dtype=float).reshape(-1)
        if not np.isfinite(t).all():
            raise ValueError(f"times must be finite, got {t.tolist()}")
        states = [s for s in self._tracks if s.confirmed or not confirmed_only]
        if not states:
            return np.zeros((0, len(t), 2))
        x = np.stack([s.kf.state for s in states])
        return x[:, None, :2] + t[None, :, None] * x[:, None, 2:]

    def predicted_covariances(self, times: Sequence[float] | np.ndarray, confirmed_only: bool = False) -> np.ndarray:
        """Covariances of :meth:`predicted_positions`: the position block of ``F(t) P F(t)^T + Q(t)``.

        Args:
            times: ``(T,)`` look-ahead times [s], >= 0.
            confirmed_only: only the confirmed tracks.

        Returns:
            ``(n, T, 2, 2)`` [m^2], to inflate the people for the planner.
        """
        t = np.asarray(times, dtype=float).reshape(-1)
        if not (np.isfinite(t).all() and (t >= 0).all()):
            raise ValueError(f"times must be finite and >= 0, got {t.tolist()}")
        states = [s for s in self._tracks if s.confirmed or not confirmed_only]
        if not states:
            return np.zeros((0, len(t), 2, 2))
        P = np.stack([s.kf.covariance for s in states])
        pp, pv, vv = P[:, None, :2, :2], P[:, None, :2, 2:], P[:, None, 2:, 2:]
        tt = t[None, :, None, None]
        q_pp = np.stack([process_noise(ti, 2, self.accel_std)[:2, :2] for ti in t]) if len(t) else np.zeros((0, 2, 2))
        return pp + tt * (pv + np.swapaxes(pv, -1, -2)) + tt**2 * vv + q_pp[None]


# ------------------------------------------------------------------------------------------------ the chain
class PeoplePerception:
    """The whole chain for one scanner: scan -> unexplained points -> clusters -> tracks.

    Args:
        occupancy: the static map.
        lidar_info: the scanner (beams, range limits, mounting).
        threshold: :func:`unexplained` distance [m].
        gap: :func:`cluster` linking distance [m].
        min_points: :func:`cluster` smallest kept cluster.
        max_diameter: :func:`cluster` size limit [m].
        body_radius: radius of a person's body at the scan height [m], for :meth:`Cluster.center`; 0 tracks
            the raw centroids.
        tracker: the tracker (default: ``PeopleTracker(dt=lidar_info.scan_time)``).

    Attributes:
        explainer: the precomputed :class:`MapExplainer`.
        tracker: the :class:`PeopleTracker`.
        clusters: the kept clusters of the last scan.
    """

    def __init__(self, occupancy: OccupancyMap, lidar_info: LidarInfo, threshold: float = 0.2, gap: float = 0.15,
                 min_points: int = 3, max_diameter: float = 1.0, body_radius: float = 0.25,
                 tracker: PeopleTracker | None = None) -> None:
        self.lidar_info = lidar_info
        self.explainer = MapExplainer(occupancy, max_dist=max(1.0, 2.0 * float(threshold)))
        self.threshold, self.gap, self.min_points, self.max_diameter = threshold, gap, min_points, max_diameter
        self.body_radius = _positive("body_radius", body_radius, allow_zero=True)
        self.tracker = tracker if tracker is not None else PeopleTracker(dt=lidar_info.scan_time)
        self._angles = lidar_info.angles()
        self._obstacles = np.zeros((0, 2))
        self.clusters: list[Cluster] = []

    def update(self, ranges: np.ndarray, pose_map: Sequence[float], dt: float | None = None) -> list[Track]:
        """Process one scan taken at ``pose_map`` (``base_link`` in the map, m, rad); returns the live tracks.

        Args:
            ranges: ``(num_beams,)`` ranges [m].
            pose_map: ``(x, y, theta)`` of ``base_link`` in the map [m, m, rad], e.g. the localizer's estimate.
            dt: time since the previous scan [s]; defaults to the tracker's nominal period.
        """
        info = self.lidar_info
        ranges = np.asarray(ranges, dtype=float).reshape(-1)
        if ranges.shape != self._angles.shape:
            raise ValueError(f"ranges must have the scanner's {info.num_beams} beams, got {ranges.shape}")
        points = scan_points(ranges, self._angles, pose_map, info.laser_pose, info.range_max, info.range_min)
        self._obstacles = points[self.explainer.unexplained_mask(points, self.threshold)]
        self.clusters = cluster(self._obstacles, self.gap, self.min_points, self.max_diameter)
        sensor = compose(_pose3("pose_map", pose_map), np.asarray(info.laser_pose, dtype=float))[:2]
        centres = np.array([c.center(sensor, self.body_radius) for c in self.clusters]).reshape(-1, 2)
        return self.tracker.update(centres, dt)

    def obstacle_points(self) -> np.ndarray:
        """``(m, 2)`` the unexplained points of the last scan [m, map frame] (people, unmapped furniture)."""
        return self._obstacles.copy()

    def predicted_positions(self, times: Sequence[float] | np.ndarray, confirmed_only: bool = False) -> np.ndarray:
        """:meth:`PeopleTracker.predicted_positions` of the tracker."""
        return self.tracker.predicted_positions(times, confirmed_only)
