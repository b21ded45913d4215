"""A sampling local planner for a differential-drive base, in the spirit of nav2's DWB (dynamic window approach).

Each control period :meth:`LocalPlanner.command` samples the *dynamic window* (the twists reachable from the current
one within one period under the acceleration limits, clipped to the speed limits), rolls every sample out as a
constant-twist arc over the horizon (:func:`mobimanip.geometry.unicycle_step`, vectorised over samples and times),
rejects the rollouts on which a footprint disc touches the static map (:class:`ClearanceMap`), a scan point the map
does not hold (a :class:`scipy.spatial.cKDTree` over the points) or a predicted person at the matching time, and
scores the rest with weighted critics: distance to the global path, distance to a carrot point ahead on the path
(progress), heading towards the carrot, clearance, and people proximity. It returns the best twist; when nothing is
feasible it brakes at the acceleration limits (a rotation in place is among the samples and is chosen only when its
rollout is collision-free).

Safety: a rollout is rejected when any disc comes within the margin (``obstacle_margin`` for the map and scan points,
``people_margin`` beyond a person's radius); a disc already inside a margin (an estimate jump, a person who stepped
close) may move but never closer than it is. Because the horizon covers the stopping time
(``horizon >= max_linear_speed / linear_accel``, checked), slowing down by one period's deceleration stays feasible
in front of a static obstacle, so the robot stops before contact instead of running out of options.

It does not dock precisely: the caller hands over to :class:`~mobimanip.classical.navigation.GoToPoseController`
within about 0.5 m of the goal; the planner slows down towards the goal (``goal_slowdown_distance``) so that the
handover is gentle. Map frame, metres, radians, seconds; the base frame has x forward. Pure numpy + scipy.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, fields

import numpy as np
from scipy.spatial import cKDTree

from mobimanip.geometry import unicycle_step, wrap_angle
from mobimanip.maps.clearance import ClearanceMap
from mobimanip.robot_model import CHASSIS_SIZE

#: A predicted person: ``(position (2,), velocity (2,), radius)`` in the map frame (m, m/s, m); at rollout time
#: ``t`` the person is at ``position + t * velocity``.
Person = tuple[np.ndarray, np.ndarray, float]


def rectangle_discs(length: float = CHASSIS_SIZE[0], width: float = CHASSIS_SIZE[1], count: int = 3) -> np.ndarray:
    """Discs that cover a rectangle centred on the base, ``count`` of them evenly along its length (base x).

    Each disc covers a ``length / count`` by ``width`` slice: centred on the slice, radius half its diagonal.

    Args:
        length: along base x, metres (default: the chassis, 0.810 m).
        width: along base y, metres (default: 0.493 m).
        count: number of discs (3 for the chassis: radius 0.281 m; the single circumscribed disc is 0.474 m).

    Returns:
        ``(count, 3)`` rows ``(x, y, radius)`` in the base frame, metres.

    Raises:
        ValueError: for a size that is not a positive number of metres or a count below 1.
    """
    for name, value in (("length", length), ("width", width)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a positive number of metres, got {value!r}")
    if int(count) != count or count < 1:
        raise ValueError(f"count must be a positive integer, got {count!r}")
    piece = length / count
    xs = -0.5 * length + piece * (np.arange(count) + 0.5)
    return np.stack([xs, np.zeros(count), np.full(count, 0.5 * math.hypot(piece, width))], axis=-1)


@dataclass(frozen=True)
class LocalPlannerParams:
    """Limits, sampling and critic weights of :class:`LocalPlanner`.

    Attributes:
        max_linear_speed: m/s (> 0).
        min_linear_speed: m/s, in ``[-max_linear_speed, 0]``; below 0 allows a small reverse.
        max_angular_speed: rad/s (> 0).
        linear_accel: linear acceleration and deceleration limit, m/s^2 (> 0).
        angular_accel: rad/s^2 (> 0).
        dt: control period, s; the dynamic window is ``twist +- accel * dt``.
        horizon: rollout duration, s; at least ``dt`` and at least the stopping time ``max_linear_speed /
            linear_accel``.
        linear_samples: number of linear speeds sampled across the window (>= 2; 0 is added when in the window).
        angular_samples: number of yaw rates sampled across the window (>= 2; 0 is added when in the window).
        path_weight: weight of the distance from the rollout's end to the path (per metre).
        progress_weight: weight of the distance from the rollout's end to the carrot (per metre).
        heading_weight: weight of ``(1 - cos(heading error)) / 2`` at the rollout's end towards the carrot.
        clearance_weight: weight of ``max(0, clearance_scale - gap) / clearance_scale`` for the smallest gap to the
            map and scan points.
        people_weight: weight of ``max(0, people_scale - gap) / people_scale`` for the smallest gap to a person.
        obstacle_margin: gap kept from the map and the scan points beyond the footprint discs, m.
        people_margin: gap kept from a predicted person beyond the discs and the person's radius, m.
        clearance_scale: gaps to obstacles below this cost clearance, m (> 0).
        people_scale: gaps to people below this cost proximity, m (> 0).
        carrot_distance: the carrot lies this far along the path beyond the robot's projection onto it, m (> 0).
        goal_slowdown_distance: within this distance of the goal the speed limit falls linearly with the distance
            (and never exceeds ``sqrt(2 linear_accel distance)``), m (> 0).
    """

    max_linear_speed: float = 0.5
    min_linear_speed: float = 0.0
    max_angular_speed: float = 1.0
    linear_accel: float = 0.5
    angular_accel: float = 1.5
    dt: float = 0.125
    horizon: float = 2.0
    linear_samples: int = 7
    angular_samples: int = 15
    path_weight: float = 1.0
    progress_weight: float = 2.0
    heading_weight: float = 0.3
    clearance_weight: float = 0.5
    people_weight: float = 1.0
    obstacle_margin: float = 0.05
    people_margin: float = 0.3
    clearance_scale: float = 0.4
    people_scale: float = 1.0
    carrot_distance: float = 1.5
    goal_slowdown_distance: float = 1.0

    def __post_init__(self) -> None:
        for item in fields(self):
            value = getattr(self, item.name)
            if not (isinstance(value, (int, float)) and math.isfinite(value)):
                raise ValueError(f"{item.name} must be a finite number, got {value!r}")
        positive = ("max_linear_speed", "max_angular_speed", "linear_accel", "angular_accel", "dt", "horizon",
                    "clearance_scale", "people_scale", "carrot_distance", "goal_slowdown_distance")
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("path_weight", "progress_weight", "heading_weight", "clearance_weight", "people_weight",
                     "obstacle_margin", "people_margin"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        if not -self.max_linear_speed <= self.min_linear_speed <= 0:
            raise ValueError(f"min_linear_speed must be in [-max_linear_speed, 0] = [{-self.max_linear_speed}, 0] "
                             f"m/s, got {self.min_linear_speed!r}")
        for name in ("linear_samples", "angular_samples"):
            value = getattr(self, name)
            if int(value) != value or value < 2:
                raise ValueError(f"{name} must be an integer >= 2, got {value!r}")
        if self.horizon < self.dt:
            raise ValueError(f"horizon must be at least dt = {self.dt} s, got {self.horizon!r}")
        stopping = self.max_linear_speed / self.linear_accel
        if self.horizon < stopping - 1e-12:
            raise ValueError(f"horizon must cover the stopping time max_linear_speed / linear_accel = {stopping:.3f} s "
                             f"(else braking can run out of feasible rollouts), got {self.horizon!r}")


@dataclass(frozen=True)
class LocalPlan:
    """What :meth:`LocalPlanner.command` chose.

    Attributes:
        twist: ``(v, omega)`` to command, m/s and rad/s.
        feasible: whether a collision-free rollout was found (False: braking).
        reason: one line saying why.
        critics: the weighted critic costs of the chosen rollout (empty when none was feasible).
        trajectory: ``(t, 3)`` map-frame poses of the chosen rollout at ``dt, 2 dt, ...`` (empty when braking).
    """

    twist: np.ndarray
    feasible: bool
    reason: str
    critics: dict[str, float] = field(default_factory=dict)
    trajectory: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))


def project_onto_polyline(points: np.ndarray, path: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance from points ``(..., 2)`` to the polyline through ``path (k, 2)``, and the arc length of the nearest
    point on it (from ``path[0]``), both metres."""
    points, path = np.asarray(points, float), np.asarray(path, float)
    if len(path) == 1:
        return np.hypot(*np.moveaxis(points - path[0], -1, 0)), np.zeros(points.shape[:-1])
    a, d = path[:-1], np.diff(path, axis=0)
    lengths = np.hypot(d[:, 0], d[:, 1])
    rel = points[..., None, :] - a  # (..., k-1, 2)
    t = np.clip(np.einsum("...si,si->...s", rel, d) / np.maximum(lengths**2, 1e-18), 0.0, 1.0)
    gaps = np.hypot(*np.moveaxis(rel - t[..., None] * d, -1, 0))
    nearest = np.argmin(gaps, axis=-1)[..., None]
    starts = np.r_[0.0, np.cumsum(lengths)[:-1]]
    arc = starts[nearest[..., 0]] + np.take_along_axis(t, nearest, -1)[..., 0] * lengths[nearest[..., 0]]
    return np.take_along_axis(gaps, nearest, -1)[..., 0], arc


def point_along(path: np.ndarray, arc: float) -> np.ndarray:
    """The point ``(2,)`` at arc length ``arc`` metres along the polyline ``path (k, 2)`` (clamped to its ends)."""
    path = np.asarray(path, float)
    cumulative = np.r_[0.0, np.cumsum(np.hypot(*np.diff(path, axis=0).T))]
    return np.array([np.interp(arc, cumulative, path[:, 0]), np.interp(arc, cumulative, path[:, 1])])


class LocalPlanner:
    """Dynamic-window sampling planner (see the module docstring).

    Args:
        params: limits, sampling and weights.
        clearance: the clearance of the robot's map.
        footprint_discs: ``(n, 3)`` rows ``(x, y, radius)`` in the base frame (m) covering the chassis; default
            :func:`rectangle_discs` (three discs over the 0.810 x 0.493 m chassis).

    Measured on the shared 2-core dev machine while two other test processes ran on it (default params, 105
    samples x 16 steps x 3 discs): 4-7 ms per :meth:`command` with no scan points and no people; 16-21 ms with
    385 scan points scattered over the free space near the robot and 5 people (most of it the k-d tree query of
    the 5040 disc centres). Scan points in the map's obstacle cells, or out of the rollouts' reach, are dropped
    before the tree is built, so a scan of mapped walls costs little.
    """

    def __init__(self, params: LocalPlannerParams, clearance: ClearanceMap,
                 footprint_discs: np.ndarray | None = None) -> None:
        discs = rectangle_discs() if footprint_discs is None else np.asarray(footprint_discs, float)
        if discs.ndim != 2 or discs.shape[1] != 3 or len(discs) == 0 or not np.all(np.isfinite(discs)):
            raise ValueError(f"footprint_discs must be a finite (n, 3) array of (x, y, radius), got {discs!r}")
        if np.any(discs[:, 2] <= 0):
            raise ValueError(f"footprint disc radii must be > 0 m, got {discs[:, 2].tolist()}")
        self.params, self.clearance, self.discs = params, clearance, discs
        steps = max(1, round(params.horizon / params.dt))
        self.times = params.dt * np.arange(1, steps + 1)
        """``(t,)`` rollout times, s."""

    # -- the window ---------------------------------------------------------------------------------------
    def _window(self, twist: np.ndarray, goal_distance: float) -> np.ndarray:
        """``(s, 2)`` sampled twists reachable within one period, within the speed limits and the goal slowdown."""
        p = self.params
        v0, w0 = float(twist[0]), float(twist[1])
        v_lo, v_hi = np.clip([v0 - p.linear_accel * p.dt, v0 + p.linear_accel * p.dt],
                             p.min_linear_speed, p.max_linear_speed)
        w_lo, w_hi = np.clip([w0 - p.angular_accel * p.dt, w0 + p.angular_accel * p.dt],
                             -p.max_angular_speed, p.max_angular_speed)
        cap = min(p.max_linear_speed * goal_distance / p.goal_slowdown_distance,
                  math.sqrt(2.0 * p.linear_accel * goal_distance))
        v_hi = max(v_lo, min(v_hi, cap))
        vs, ws = np.linspace(v_lo, v_hi, p.linear_samples), np.linspace(w_lo, w_hi, p.angular_samples)
        vs = np.unique(np.r_[vs, 0.0] if v_lo <= 0.0 <= v_hi else vs)
        ws = np.unique(np.r_[ws, 0.0] if w_lo <= 0.0 <= w_hi else ws)
        v, w = np.meshgrid(vs, ws, indexing="ij")
        return np.stack([v.ravel(), w.ravel()], axis=-1)

    def _disc_centres(self, poses: np.ndarray) -> np.ndarray:
        """``(..., n, 2)`` map-frame disc centres of map-frame poses ``(..., 3)``."""
        c, s = np.cos(poses[..., 2])[..., None], np.sin(poses[..., 2])[..., None]
        dx, dy = self.discs[:, 0], self.discs[:, 1]
        return np.stack([poses[..., 0:1] + c * dx - s * dy, poses[..., 1:2] + s * dx + c * dy], axis=-1)

    def _obstacle_gaps(self, centres: np.ndarray, tree: cKDTree | None) -> np.ndarray:
        """``(...)`` gap from each disc ``(..., n, 2)`` to the map and the scan points beyond its radius, m."""
        gaps = self.clearance.clearance(centres)
        if tree is not None:
            # Gaps beyond the clearance scale (and the margin) matter to no critic nor check: bound the search.
            reach = max(self.params.clearance_scale, self.params.obstacle_margin) + float(self.discs[:, 2].max())
            points = tree.query(centres.reshape(-1, 2), k=1, distance_upper_bound=reach)[0].reshape(centres.shape[:-1])
            gaps = np.minimum(gaps, points)
        return gaps - self.discs[:, 2]

    def _obstacle_tree(self, pose: np.ndarray, obstacles_xy: np.ndarray | None) -> cKDTree | None:
        """A k-d tree over the scan points that matter: those in free cells of the map (a point in an obstacle cell
        is already seen by the map check) within reach of any rollout; None when there are none."""
        if obstacles_xy is None:
            return None
        points = np.asarray(obstacles_xy, float).reshape(-1, 2)
        p = self.params
        reach = (max(p.max_linear_speed, -p.min_linear_speed) * p.horizon + float(np.hypot(*self.discs[:, :2].T).max())
                 + float(self.discs[:, 2].max()) + max(p.clearance_scale, p.obstacle_margin))
        keep = (np.hypot(*(points - pose[:2]).T) <= reach) & (self.clearance.clearance(points) > -self.clearance.slack)
        return cKDTree(points[keep]) if keep.any() else None

    # -- the command --------------------------------------------------------------------------------------
    def command(self, pose: np.ndarray, twist: np.ndarray, path_xy: np.ndarray, goal_pose: np.ndarray,
                obstacles_xy: np.ndarray | None = None, people: Sequence[Person] = ()) -> LocalPlan:
        """The twist for this control period.

        Args:
            pose: the estimated map-frame pose ``(x, y, theta)``, m and rad.
            twist: the current (last commanded) ``(v, omega)``, m/s and rad/s.
            path_xy: ``(k, 2)`` the global path's waypoints, map frame, m (k >= 1).
            goal_pose: ``(x, y, theta)`` of the goal; its position is where the robot slows down to.
            obstacles_xy: ``(m, 2)`` map-frame scan points of obstacles the map may not hold, m (None or empty:
                none).
            people: predicted people (:data:`Person`), map frame.

        Returns:
            The chosen :class:`LocalPlan`.

        Raises:
            ValueError: for a pose, twist or goal of the wrong shape or not finite, or an empty path.
        """
        p = self.params
        pose, twist, goal = (np.asarray(a, float).reshape(-1) for a in (pose, twist, goal_pose))
        path_xy = np.asarray(path_xy, float).reshape(-1, 2)
        for name, value, size in (("pose", pose, 3), ("twist", twist, 2), ("goal_pose", goal, 3)):
            if value.shape != (size,) or not np.all(np.isfinite(value)):
                raise ValueError(f"{name} must be {size} finite numbers, got {value.tolist()}")
        if len(path_xy) == 0:
            raise ValueError("path_xy must hold at least one (x, y) waypoint, got none")
        samples = self._window(twist, float(np.hypot(*(goal[:2] - pose[:2]))))
        poses, gaps, ok, people_gap = self._check(pose, samples, obstacles_xy, people)
        if not ok.any():
            return LocalPlan(self.brake(twist), False, "no collision-free rollout in the dynamic window: braking")

        _, arc = project_onto_polyline(pose[:2], path_xy)
        carrot = point_along(path_xy, float(arc) + p.carrot_distance)
        end = poses[ok, -1]
        path_distance, _ = project_onto_polyline(end[:, :2], path_xy)
        to_carrot = carrot - end[:, :2]
        heading_error = wrap_angle(np.arctan2(to_carrot[:, 1], to_carrot[:, 0]) - end[:, 2])
        critics = {
            "path": p.path_weight * path_distance,
            "progress": p.progress_weight * np.hypot(to_carrot[:, 0], to_carrot[:, 1]),
            "heading": p.heading_weight * 0.5 * (1.0 - np.cos(heading_error)),
            "clearance": p.clearance_weight * np.maximum(0.0, p.clearance_scale - gaps[ok].min(axis=(1, 2)))
            / p.clearance_scale,
            "people": p.people_weight * np.maximum(0.0, p.people_scale - people_gap[ok]) / p.people_scale,
        }
        best = int(np.argmin(sum(critics.values())))
        chosen = samples[ok][best]
        return LocalPlan(chosen.copy(), True, f"best of {int(ok.sum())}/{len(samples)} collision-free rollouts",
                         {name: float(cost[best]) for name, cost in critics.items()}, poses[ok][best])

    def _check(self, pose: np.ndarray, samples: np.ndarray, obstacles_xy: np.ndarray | None,
               people: Sequence[Person]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Roll the twists ``samples (s, 2)`` out from ``pose``; returns their poses ``(s, t, 3)``, the footprint
        discs' gaps to the map and the scan points ``(s, t, n)``, which are collision-free ``(s,)`` and their
        smallest gap to a person ``(s,)`` (``inf`` without people)."""
        p = self.params
        poses = unicycle_step(pose, samples[:, None, :], self.times)  # (s, t, 3)
        centres = self._disc_centres(poses)  # (s, t, n, 2)

        tree = self._obstacle_tree(pose, obstacles_xy)
        gaps = self._obstacle_gaps(centres, tree)  # (s, t, n)
        now = self._obstacle_gaps(self._disc_centres(pose), tree)  # (n,)
        ok = np.all(gaps >= np.minimum(p.obstacle_margin, np.maximum(now, 0.0)), axis=(1, 2))
        people_gap = np.full(len(samples), np.inf)
        if len(people):
            positions = np.array([person[0] for person in people], float).reshape(-1, 2)
            velocities = np.array([person[1] for person in people], float).reshape(-1, 2)
            radii = np.array([person[2] for person in people], float) + self.discs[:, 2][:, None]  # (n, P)
            future = positions + self.times[:, None, None] * velocities  # (t, P, 2)
            gap = np.hypot(*np.moveaxis(centres[:, :, :, None] - future[None, :, None], -1, 0)) - radii  # (s,t,n,P)
            gap_now = np.hypot(*np.moveaxis(self._disc_centres(pose)[:, None] - positions, -1, 0)) - radii  # (n, P)
            ok &= np.all(gap >= np.minimum(p.people_margin, np.maximum(gap_now, 0.0)), axis=(1, 2, 3))
            people_gap = gap.min(axis=(1, 2, 3))
        return poses, gaps, ok, people_gap

    def is_safe(self, pose: np.ndarray, twist: np.ndarray, obstacles_xy: np.ndarray | None = None,
                people: Sequence[Person] = ()) -> bool:
        """Whether holding ``twist`` ``(v, omega)`` from the map-frame ``pose`` over the horizon keeps the margins
        from the map, the scan points and the predicted people (the check :meth:`command` applies)."""
        pose, twist = np.asarray(pose, float).reshape(3), np.asarray(twist, float).reshape(1, 2)
        return bool(self._check(pose, twist, obstacles_xy, people)[2][0])

    def brake(self, twist: np.ndarray) -> np.ndarray:
        """The twist one period of maximum deceleration closer to a standstill."""
        p = self.params
        v, w = float(twist[0]), float(twist[1])
        return np.array([v - math.copysign(min(abs(v), p.linear_accel * p.dt), v),
                         w - math.copysign(min(abs(w), p.angular_accel * p.dt), w)])


__all__ = ["LocalPlan", "LocalPlanner", "LocalPlannerParams", "Person", "point_along", "project_onto_polyline",
           "rectangle_discs"]
