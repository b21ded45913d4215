"""Go-to-pose control for a differential-drive base: turn, drive, creep, turn; and a route around obstacles.

Precise docking on an estimated pose: :class:`GoToPoseController` turns towards the target, drives with a
speed profile that respects the deceleration limit, creeps the last centimetres, then turns on the spot to
the target heading and stops. :class:`DockingController` wraps it with the occupancy map the robot loads:
when the chassis has room to turn at both ends (its circumscribed radius plus a margin) and the straight
leg between keeps its half width plus the margin from every obstacle, the robot drives exactly as without
a map; otherwise :class:`RoutePlanner` finds waypoints around the obstacles (Dijkstra on the map inflated
by the turning radius, then line-of-sight shortcuts) and the robot turns, drives and turns between them,
or, when no such path exists, it refuses and stands still. Nothing here reads ground truth: the pose it
gets is the localizer's estimate. Pure numpy + scipy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from scipy import ndimage
from scipy.sparse.csgraph import dijkstra

from mobimanip.geometry import wrap_angle
from mobimanip.maps.clearance import ClearanceMap
from mobimanip.maps.geodesic import grid_graph, pull_taut


@dataclass
class GoToPoseController:
    """Turn-drive-turn controller with a slow final approach.

    Args:
        max_linear_speed: m/s.
        max_angular_speed: rad/s.
        linear_decel: deceleration used to plan the stop, m/s^2 (below the base's limit).
        angular_decel: rad/s^2.
        dt: control period, seconds (commands never overshoot within one period).
        position_tolerance: the controller stops translating inside this radius of the estimate, metres.
        heading_tolerance: and stops turning inside this heading error, radians.
        heading_gate: turn on the spot while the bearing to the target is off by more than this, radians.
        reverse_distance: closer than this, a target behind the robot is reached by backing up, metres.
        redrive_factor: once aligning, drive again only if the estimate drifts beyond this many
            position tolerances (hysteresis against estimate jitter).
        max_redrives: at most this many such corrections per episode, so that a jittery estimate cannot
            keep the robot circling the target.
        align_angular_speed: yaw-rate limit of the final turn to the target heading and of the turns
            within ``reverse_distance`` of the target, rad/s (None: the maximum).
        memoryless: decide the phase from the current pose alone (drive beyond ``position_tolerance``, align
            inside it, stop once also within ``heading_tolerance``), without the hysteresis, the redrive count
            and the latched stop: the command is then a function of the pose, as a teacher's labels must be
            when a learner imitates it on states of its own (DAgger), whose history the teacher's phase would
            otherwise carry.
        pulse_align: align the final heading by pulses the base settles from: once the heading error is within
            one period's turn at ``align_angular_speed``, command it as one period's turn, hold still for
            ``settle_steps`` periods, look again, and repeat (up to ``max_pulses`` times) until the error is inside
            ``heading_tolerance``. A drive with a lag keeps turning after its last command (speed x lag), and a
            continuous turn that stops when the estimate reaches the tolerance ends beyond it by that much; a
            drive whose speed loop has unit gain does turn one pulse's angle in total, coast included. Without
            it (the default), the first time inside the tolerance ends the alignment.
        settle_steps: periods held still after a pulse before the heading is looked at again.
        max_pulses: pulses per alignment; then the alignment ends where it is.
    """

    max_linear_speed: float = 0.5
    max_angular_speed: float = 1.0
    linear_decel: float = 0.6
    angular_decel: float = 1.5
    dt: float = 0.125
    position_tolerance: float = 0.002
    heading_tolerance: float = math.radians(0.2)
    heading_gate: float = 0.25
    reverse_distance: float = 0.4
    redrive_factor: float = 3.0
    max_redrives: int = 3
    align_angular_speed: float | None = None
    memoryless: bool = False
    pulse_align: bool = False
    settle_steps: int = 1
    max_pulses: int = 4

    def __post_init__(self) -> None:
        for name in ("settle_steps", "max_pulses"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < (0 if name == "settle_steps" else 1):
                raise ValueError(f"{name} must be an integer >= {0 if name == 'settle_steps' else 1}, got {value!r}")
        self.reset()

    def reset(self) -> None:
        """Forget the phase (call at the start of every episode)."""
        self.phase = "drive"
        self.redrives = 0
        self.pulses = 0
        self.settling = 0
        self.moving = True  # the pulsed alignment lets the base settle before its first pulse

    def _speed(self, distance: float, limit: float, decel: float) -> float:
        """Largest speed that can still stop within ``distance`` and does not overshoot in one period."""
        return min(limit, math.sqrt(2.0 * decel * distance), distance / self.dt)

    def command(self, pose: np.ndarray, target: np.ndarray) -> np.ndarray:
        """Twist ``(v m/s, omega rad/s)`` that takes the (estimated) map-frame ``pose`` to ``target``."""
        dx, dy = target[0] - pose[0], target[1] - pose[1]
        distance = math.hypot(dx, dy)
        if self.memoryless:
            self.phase = "drive" if distance > self.position_tolerance else "align"
        elif self.phase == "drive" and distance <= self.position_tolerance:
            self.phase = "align"
        elif (self.phase in ("align", "done") and distance > self.redrive_factor * self.position_tolerance
              and self.redrives < self.max_redrives):
            self.phase = "drive"
            self.redrives += 1
        if self.phase == "drive":
            self.moving = True
            bearing = float(wrap_angle(math.atan2(dy, dx) - pose[2]))
            direction = 1.0
            if distance < self.reverse_distance and abs(bearing) > math.pi / 2:
                bearing, direction = float(wrap_angle(bearing + math.pi)), -1.0
            near = distance < self.reverse_distance and self.align_angular_speed is not None
            turn_limit = self.align_angular_speed if near else self.max_angular_speed
            omega = math.copysign(self._speed(abs(bearing), turn_limit, self.angular_decel), bearing)
            if abs(bearing) > self.heading_gate:
                return np.array([0.0, omega])
            v = self._speed(distance, self.max_linear_speed, self.linear_decel) * math.cos(bearing)
            return np.array([direction * v, omega if distance > 0.05 else 0.5 * omega])
        heading_error = float(wrap_angle(target[2] - pose[2]))
        limit = self.max_angular_speed if self.align_angular_speed is None else self.align_angular_speed
        if self.pulse_align and self.phase != "done":
            return self._pulse(heading_error, limit)
        if self.phase == "done" or abs(heading_error) <= self.heading_tolerance:
            self.phase = "done"
            return np.zeros(2)
        return self._turn(heading_error, limit)

    def _turn(self, heading_error: float, limit: float) -> np.ndarray:
        """Turn on the spot towards the heading, slowing down to stop on it (``limit``: rad/s)."""
        return np.array([0.0, math.copysign(self._speed(abs(heading_error), limit, self.angular_decel), heading_error)])

    def _pulse(self, heading_error: float, limit: float) -> np.ndarray:
        """One period of the pulsed alignment (see ``pulse_align``): the twist to command."""
        if self.settling > 0:  # the base is still coasting from the last pulse
            self.settling -= 1
            return np.zeros(2)
        if abs(heading_error) <= self.heading_tolerance:
            return np.zeros(2)  # inside: hold, and look again next period (the estimate may still move)
        if self.pulses >= self.max_pulses:
            self.phase = "done"
            return np.zeros(2)
        if abs(heading_error) > limit * self.dt:  # too far for one pulse: turn on, slowing down, as without pulses
            self.moving = True
            return self._turn(heading_error, limit)
        if self.moving:  # from a drive or a continuous turn: let it coast out, then look again
            self.moving = False
            self.settling = self.settle_steps
            return self._pulse(heading_error, limit) if self.settle_steps == 0 else np.zeros(2)
        self.pulses += 1
        self.settling = self.settle_steps
        return np.array([0.0, heading_error / self.dt])


@dataclass(frozen=True)
class Route:
    """How the robot gets from its start to the target.

    Attributes:
        status: ``"direct"`` (the straight path is clear), ``"detour"`` (waypoints around obstacles) or
            ``"refused"`` (no path keeps the clearance; the robot stands still).
        waypoints: ``(k, 2)`` map-frame positions in metres, in driving order, ending at the target's
            position; empty when refused.
        reason: one line saying why (for logs and the policy's state).
    """

    status: Literal["direct", "detour", "refused"]
    waypoints: np.ndarray
    reason: str


class RoutePlanner:
    """Turn-drive-turn routes on an occupancy map that keep the chassis clear of every obstacle on it.

    The model of what the chassis sweeps: turning on the spot, the disc of its circumscribed ``radius``;
    driving straight, a corridor of its ``half_width`` on each side of the leg (the controller turns until
    it faces the leg's end within its heading gate before it drives, so the skewed chassis at the leg's
    start stays inside the turning disc). A route keeps ``margin`` more than that, for the estimate's and
    the tracking's error, measured with :meth:`ClearanceMap.clearance` (a lower bound):

    * every point where the robot turns (start, waypoints, goal) keeps :attr:`turn_clearance`;
    * every straight leg keeps :attr:`drive_clearance`.

    Args:
        clearance: the clearance of the robot's map.
        radius: the chassis' circumscribed radius (half its diagonal), metres.
        half_width: half the chassis' width, metres (at most ``radius``).
        margin: clearance kept beyond what the chassis sweeps, metres.

    Raises:
        ValueError: for a size or margin that is not a finite positive (margin: non-negative) number, or a
            half width above the radius.
    """

    def __init__(self, clearance: ClearanceMap, radius: float, half_width: float, margin: float = 0.05) -> None:
        for name, value in (("radius", radius), ("half_width", half_width)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number of metres, got {value!r}")
        if half_width > radius:
            raise ValueError(f"half_width must be at most the circumscribed radius {radius!r} m, got {half_width!r}")
        if not (math.isfinite(margin) and margin >= 0):
            raise ValueError(f"margin must be a non-negative number of metres, got {margin!r}")
        self.clearance = clearance
        self.radius, self.half_width, self.margin = float(radius), float(half_width), float(margin)
        self.turn_clearance = self.radius + self.margin
        """Clearance (lower bound) kept where the robot turns on the spot, metres."""
        self.drive_clearance = self.half_width + self.margin
        """Clearance (lower bound) kept along every straight leg, metres."""
        self._graph = None
        self._nearest: np.ndarray | None = None
        self._centres: tuple[np.ndarray, np.ndarray] | None = None

    # -- checks -----------------------------------------------------------------------------------
    def can_turn_at(self, xy: np.ndarray) -> bool:
        """Whether the robot can turn on the spot at map-frame ``xy`` (metres; a pose's heading is ignored)
        keeping :attr:`turn_clearance`."""
        return bool(self.clearance.clearance(np.asarray(xy, float)[:2]) >= self.turn_clearance)

    def leg_is_clear(self, a: np.ndarray, b: np.ndarray) -> bool:
        """Whether driving straight from ``a`` to ``b`` (map frame, metres) keeps :attr:`drive_clearance`."""
        return self.clearance.segment_clearance(a, b) >= self.drive_clearance

    # -- the grid ---------------------------------------------------------------------------------
    def _traversable(self) -> np.ndarray:
        """Cells the grid search may use: room to turn, one cell deeper inside the free space than
        :attr:`turn_clearance` (so that the legs between the centres of neighbouring cells keep it too)."""
        clearance = self.clearance
        need = self.turn_clearance + clearance.occupancy.resolution
        return clearance.centre_distance - clearance.slack >= need

    def _grid_graph(self):
        """Sparse 8-connected graph of the traversable cells (edge weights in metres), built once."""
        if self._graph is None:
            self._graph = grid_graph(self._traversable(), self.clearance.occupancy.resolution)
        return self._graph

    def _entry(self, xy: np.ndarray) -> np.ndarray | None:
        """The traversable cell ``(row, col)`` nearest to map-frame ``xy`` (its own when traversable)."""
        if self._nearest is None:
            ok = self._traversable()
            if not ok.any():
                return None
            self._nearest = ndimage.distance_transform_edt(~ok, return_indices=True)[1]
        rows, cols = self.clearance.occupancy.shape
        cell = self.clearance.occupancy.world_to_cell(xy)
        return self._nearest[:, int(np.clip(cell[0], 0, rows - 1)), int(np.clip(cell[1], 0, cols - 1))]

    def _cell_centre(self, cell: np.ndarray) -> np.ndarray:
        """Map-frame centre ``(x, y)`` of the cell ``(row, col)``, metres."""
        if self._centres is None:
            self._centres = self.clearance.occupancy.cell_centers()
        return np.array([self._centres[0][cell[0], cell[1]], self._centres[1][cell[0], cell[1]]])

    def _cell_path(self, start_cell: np.ndarray, goal_cell: np.ndarray) -> list[np.ndarray] | None:
        """Shortest traversable cell path ``[(row, col), ...]`` from one cell to another, or None."""
        cols = self.clearance.occupancy.shape[1]
        source, sink = int(start_cell[0] * cols + start_cell[1]), int(goal_cell[0] * cols + goal_cell[1])
        dist, pred = dijkstra(self._grid_graph(), indices=source, return_predecessors=True)
        if not np.isfinite(dist[sink]):
            return None
        nodes = [sink]
        while nodes[-1] != source:
            nodes.append(int(pred[nodes[-1]]))
        return [np.array(divmod(n, cols)) for n in reversed(nodes)]

    # -- planning ---------------------------------------------------------------------------------
    def plan(self, start: np.ndarray, goal: np.ndarray, max_reverse: float = 0.0) -> Route:
        """Route from the map-frame pose ``start`` to the pose ``goal`` (``(x, y, theta)``, metres, radians).

        Direct when the robot can turn on the spot at both ends and the straight leg between is clear.
        Otherwise the route is: from a start without room to turn, straight out along its heading (ahead,
        or back by less than ``max_reverse`` metres) to the nearest point with room; then waypoints along
        a shortest 8-connected path over the cells with room to turn, kept only where a straight leg
        must turn (line-of-sight shortcuts); and into a goal without room to turn, straight along the
        goal's heading (so the robot arrives facing it). Refused when there is no straight way out (or
        in), or no path.
        """
        start, goal = np.asarray(start, float), np.asarray(goal, float)
        if self.can_turn_at(start) and self.can_turn_at(goal) and self.leg_is_clear(start[:2], goal[:2]):
            return Route("direct", goal[None, :2].copy(), "the straight path is clear")
        ends = []
        for name, pose in (("start", start), ("target", goal)):
            out = pose[:2] if self.can_turn_at(pose) else self._straight_out(pose, max_reverse, name == "target")
            if out is None:
                room = float(self.clearance.clearance(pose[:2]))
                return _refused(f"the {name} ({pose[0]:.2f}, {pose[1]:.2f}) has {room:.2f} m of clearance on the "
                                f"map, less than the {self.turn_clearance:.2f} m needed to turn, and no straight way "
                                f"out that keeps {self.drive_clearance:.2f} m")
            ends.append(out)
        first, last = ends
        if self.leg_is_clear(first, last):
            middle = np.vstack([first, last])
        else:
            cells = [self._entry(xy) for xy in (first, last)]
            path = None if cells[0] is None or cells[1] is None else self._cell_path(*cells)
            if path is None:
                return _refused(f"no path from the start to the target keeps {self.turn_clearance:.2f} m from "
                                f"the obstacles on the map")
            middle = np.vstack([first, *(self._cell_centre(c) for c in path), last])
            if not (self.leg_is_clear(middle[0], middle[1]) and self.leg_is_clear(middle[-2], middle[-1])):
                return _refused("no clear leg joins the start or the target to the free space")
        waypoints = list(self._shortcut(middle))  # from ``first`` to ``last``
        if np.array_equal(first, start[:2]):
            waypoints = waypoints[1:]  # the start is where the robot is, not a waypoint
        if not np.array_equal(last, goal[:2]):
            waypoints.append(goal[:2])
        return Route("detour", np.vstack(waypoints),
                     "the straight path is blocked or leaves no room to turn at its ends")

    def _straight_out(self, pose: np.ndarray, max_reverse: float, arriving: bool) -> np.ndarray | None:
        """The nearest point on the line of ``pose``'s heading that has room to turn and is joined to
        ``pose`` by a clear leg; None if there is none within twice :attr:`turn_clearance`.

        Leaving a start (``arriving`` false) the robot drives ahead, or backs up by less than
        ``max_reverse``; arriving at a goal it drives in from behind, or backs in from ahead by less than
        ``max_reverse``: either way it never turns where it has no room to.
        """
        heading = np.array([math.cos(pose[2]), math.sin(pose[2])])
        backing = 1.0 if arriving else -1.0  # the side reached by backing up
        step = 0.5 * self.clearance.occupancy.resolution
        for distance in np.arange(step, 2.0 * self.turn_clearance, step):
            for side in (-backing, backing):
                if side == backing and distance >= max_reverse:
                    continue
                point = pose[:2] + side * distance * heading
                if self.can_turn_at(point) and self.leg_is_clear(pose[:2], point):
                    return point
        return None

    def _shortcut(self, points: np.ndarray) -> np.ndarray:
        """Keep only the farthest points in line of sight: from each kept point, extend the leg as long
        as it keeps :attr:`drive_clearance` (every point has room to turn); string pulling without tightening."""
        return pull_taut(points, self.clearance, self.drive_clearance, sweeps=0)


def _refused(reason: str) -> Route:
    return Route("refused", np.zeros((0, 2)), reason)


@dataclass
class DockingController:
    """:class:`GoToPoseController` on a route that keeps the chassis clear of the obstacles on the map.

    At the first command of an episode it plans from the (estimated) pose with ``planner``. A direct
    route is driven by one :class:`GoToPoseController` exactly as without a map. On a detour, each
    intermediate waypoint is approached by a fresh controller (turn on the spot, drive; a waypoint
    straight ahead or just behind, as the way out of a start without room to turn, is reached without
    turning) until within ``waypoint_tolerance``; the next leg then starts with a turn on the spot, and
    the last leg docks at the target with the target heading. A refused route commands zero twist for
    the whole episode.

    Args:
        planner: the route planner on the robot's map.
        waypoint_tolerance: an intermediate waypoint is passed within this distance, metres.
        controller_kwargs: :class:`GoToPoseController` arguments (every leg uses them).
    """

    planner: RoutePlanner
    waypoint_tolerance: float = 0.02
    controller_kwargs: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.waypoint_tolerance) and self.waypoint_tolerance > 0):
            raise ValueError(f"waypoint_tolerance must be a positive number of metres, got {self.waypoint_tolerance!r}")
        GoToPoseController(**self.controller_kwargs)  # validate now, not mid-episode
        self.reset()

    def reset(self) -> None:
        """Forget the route and the phase (call at the start of every episode)."""
        self.route: Route | None = None
        self.leg = 0
        self._controller = GoToPoseController(**self.controller_kwargs)

    @property
    def phase(self) -> str:
        """``"refused"``, ``"waypoint"`` (on an intermediate leg) or the final leg's controller phase."""
        if self.route is not None and self.route.status == "refused":
            return "refused"
        if self.route is not None and self.leg < len(self.route.waypoints) - 1:
            return "waypoint"
        return self._controller.phase

    def command(self, pose: np.ndarray, target: np.ndarray) -> np.ndarray:
        """Twist ``(v m/s, omega rad/s)`` that takes the (estimated) map-frame ``pose`` to ``target``."""
        if self.route is None:
            self.route = self.planner.plan(pose, target, max_reverse=self._controller.reverse_distance)
        if self.route.status == "refused":
            return np.zeros(2)
        waypoints = self.route.waypoints
        while self.leg < len(waypoints) - 1:
            waypoint = waypoints[self.leg]
            if math.hypot(waypoint[0] - pose[0], waypoint[1] - pose[1]) > self.waypoint_tolerance:
                return self._controller.command(pose, np.r_[waypoint, pose[2]])
            self.leg += 1
            self._controller = GoToPoseController(**self.controller_kwargs)
        return self._controller.command(pose, target)
