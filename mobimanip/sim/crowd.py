"""Passers-by for Approach-v0: kinematic people who walk between random points of the free space.

Each person is a vertical prism (a polygon circumscribing a disc of :data:`PERSON_RADIUS`, :data:`PERSON_HEIGHT`
tall) in the lidar's ray group, so the lidar sees people and they occlude reflector posts. They have no physics:
:meth:`Crowd.step` computes their motion in numpy and moves their bodies with ``set_base_pose``.

The social model, per person and step (a sampled velocity-obstacle rule, after RVO's sampling variant):

* a goal: a random free point (in the scenario's ``people_regions`` if it names any) that the person reaches in a
  STRAIGHT line with clearance, so nobody needs a path planner; the person walks toward a carrot
  :data:`LOOKAHEAD` m ahead on that line, so after stepping aside it returns to its path;
* a preferred velocity toward the carrot at the person's preferred speed (drawn in ``speed_range`` at reset);
* candidate velocities: the preferred one turned by up to 100 degrees either way at 100 %, 60 % and 30 % of the
  preferred speed, and standing still; each is scored by its deviation from the preferred velocity plus
  :data:`AVOIDANCE_WEIGHT` times the inverse time to collision (within :data:`HORIZON`) with the other people and
  the robot (constant-velocity prediction, comfort gaps :data:`PERSON_GAP` and :data:`ROBOT_GAP`); turning left
  costs :data:`KEEP_RIGHT` more, so two people meeting head-on both step to their right;
* HARD constraints on the chosen step: the person's disc stays off every obstacle cell of the free-space grid
  (clearance >= radius), never overlaps another person and never moves into the robot's disc grown by the
  robot's own step (its speed times dt: a person does not step into the path of a moving machine). A step that would
  break one is replaced by the next best candidate; standing still is always allowed. Physical assumption: a
  person who cannot step without touching someone waits (people do not push), and a robot that drives into a
  standing person is the robot's collision (the env counts it), not the person's.

A person whose goal is within :data:`GOAL_TOLERANCE` or who has been nearly still for :data:`STUCK_TIME` picks a
new goal. All randomness comes from the ``rng`` arguments, so one seed gives one trajectory.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mobimanip.maps import FREE, OccupancyMap
from mobimanip.maps.clearance import ClearanceMap
from mobimanip.sim.client import RAY_GROUP, SimClient
from mobimanip.sim.scenario import Region
from mobimanip.sim.world import _prism_mesh

#: Half the shoulder width of an adult, m: the body disc of a person. Assumption from anthropometry (recalled,
#: not re-measured here): the bideltoid breadth of adult men is about 0.46 m on average and 0.50 m at the 95th
#: percentile, and pedestrian models (Helbing's social force model) use radii of 0.25-0.35 m. At the lidar's
#: 0.30 m the real cross-section is two legs, narrower than this disc: people here occlude somewhat more.
PERSON_RADIUS = 0.25
#: Body height, m (an adult; taller than the walls' scan plane and the reflector posts, so rays cannot pass over).
PERSON_HEIGHT = 1.7
#: Preferred walking speeds, m/s: the issue's range (adults walk at about 1.2-1.4 m/s in the open).
SPEED_RANGE = (0.8, 1.4)
#: Sides of the prism mesh: the polygon lies at most r (1/cos(pi/12) - 1) = 8.8 mm outside the disc.
PERSON_SIDES = 12
#: Extra clearance of a start or goal point beyond the radius, m: a new goal is not pressed against a wall.
PLACE_MARGIN = 0.10
#: A goal is reached within this distance, m.
GOAL_TOLERANCE = 0.3
#: Goals are drawn at least this far away, m (so people cross the room rather than shuffle).
MIN_GOAL_DISTANCE = 2.0
#: Random goal points tried per pick before the person stays put (and tries again at the next step).
GOAL_TRIES = 40
#: Sampling step of the straight-line check of a goal, m: 5x the 0.02 m grid's half cell, so a 20 m line costs 200
#: look-ups; the line then keeps 0.04 m more clearance than the radius asks.
GOAL_LINE_STEP = 0.1
#: A person who found no reachable goal stands this long before it looks again, s (goal draws cost ~0.1 ms each).
RETRY_TIME = 1.0
#: A person slower than this (m/s) for :data:`STUCK_TIME` seconds is stuck and picks a new goal.
STUCK_SPEED = 0.2
STUCK_TIME = 3.0
#: Relaxation time of a walker's velocity towards the one it wants, s (Helbing & Molnar, "Social force model for
#: pedestrian dynamics", Phys. Rev. E 51, 1995: 0.5 s): a step changes the velocity by at most the top speed
#: times dt over this (2.8 m/s^2 at 1.4 m/s), so nobody turns on the spot from a walk.
RELAXATION_TIME = 0.5
#: How far ahead on its path a person aims, m.
LOOKAHEAD = 1.0
#: Comfort gap kept between people's discs, m, and between a person and the robot's disc, m (Hall's "intimate"
#: distance is 0.45 m between bodies; these are what people accept while passing in a lobby).
PERSON_GAP = 0.15
ROBOT_GAP = 0.30
#: Distance that a person is placed from the robot's start and goal at reset, metres (beyond the robot's radius).
PEOPLE_KEEP_CLEAR = 1.0
#: Time-to-collision horizon, s: threats further ahead cost nothing.
HORIZON = 3.0
#: Weight of the inverse time to collision against the velocity deviation, m (a collision 1 s ahead costs as much
#: as a 1 m/s deviation).
AVOIDANCE_WEIGHT = 1.0
#: Extra cost of turning left, m/s: the keep-right convention breaks head-on symmetry.
KEEP_RIGHT = 0.05
#: Inverse time to collision for an intruder already inside the comfort gap and closing in, 1/s.
_INSIDE_INV_TTC = 10.0
#: :meth:`Crowd.distance_to` when there is nobody, m.
FAR = 1.0e6

_TURNS = np.radians([0.0, -15.0, 15.0, -30.0, 30.0, -50.0, 50.0, -75.0, 75.0, -100.0, 100.0])
_FRACTIONS = (1.0, 0.6, 0.3)
# Candidate k: turn _CAND_TURN[k] (rad, positive = left) at _CAND_FRACTION[k] of the preferred speed; the last
# candidate stands still.
_CAND_TURN = np.r_[np.tile(_TURNS, len(_FRACTIONS)), 0.0]
_CAND_FRACTION = np.r_[np.repeat(_FRACTIONS, len(_TURNS)), 0.0]
_CAND_COS, _CAND_SIN = np.cos(_CAND_TURN) * _CAND_FRACTION, np.sin(_CAND_TURN) * _CAND_FRACTION
_CAND_LEFT = KEEP_RIGHT * (_CAND_TURN > 0)
_CANDIDATES = _CAND_COS + 1j * _CAND_SIN  # candidate velocity / preferred velocity
# |candidate - preferred| / preferred speed: the deviation depends on the candidate alone.
_CAND_DEV = np.abs(_CANDIDATES - 1.0)
_STAND = len(_CAND_TURN) - 1
_PARKED = (0.0, 0.0, -100.0)  # below the floor, out of every ray's reach
_IDENTITY = (0.0, 0.0, 0.0, 1.0)


@dataclass(frozen=True)
class CrowdState:
    """A copy of a crowd's Python-side state, for :meth:`Crowd.restore` beside ``SimClient.restore_state``.

    Points and velocities are complex ``x + iy`` (map frame, m and m/s), one per person.
    """

    positions: np.ndarray
    velocities: np.ndarray
    speeds: np.ndarray
    starts: np.ndarray
    goals: np.ndarray
    units: np.ndarray
    lengths: np.ndarray
    still_time: np.ndarray


class Crowd:
    """``count`` kinematic people walking in the free space of a map.

    Bodies are named ``person_0`` ... ``person_{count-1}`` (see ``prefix``); they are in ``RAY_GROUP`` (seen by the
    lidar, occluding reflector posts) and collide with nothing physical. Call :meth:`reset` before :meth:`step`.
    After ``SimClient.restore_state`` call :meth:`restore` with a :meth:`snapshot` taken with the saved state:
    pybullet's restoreState puts the poses back but not the ray cast's bounding boxes; restore sets them again.

    Args:
        sim: the simulator client.
        free_space: the ground-truth occupancy grid people walk on (e.g. ``World.collision_grid``, or with the
            clutter marked by :func:`~mobimanip.sim.world.with_boxes`); only FREE cells are walkable.
        count: number of people (0 allowed).
        regions: map-frame rectangles where people pick their goals; empty = anywhere in the free space.
        radius: body disc radius, m (:data:`PERSON_RADIUS`).
        height: body height, m.
        speed_range: ``(low, high)`` preferred walking speed, m/s.
        prefix: body names are ``<prefix>_<k>`` (two crowds in one simulator need two prefixes).

    Raises:
        ValueError: on a negative count, a non-positive radius or height, a bad speed range, or a free space (or
            a region) without room for a person.
    """

    def __init__(self, sim: SimClient, free_space: OccupancyMap, count: int = 3, regions: Sequence[Region] = (),
                 radius: float = PERSON_RADIUS, height: float = PERSON_HEIGHT,
                 speed_range: tuple[float, float] = SPEED_RANGE, prefix: str = "person") -> None:
        if isinstance(count, bool) or not isinstance(count, int | np.integer) or count < 0:
            raise ValueError(f"count: expected a number of people >= 0, got {count!r}")
        if not (radius > 0 and math.isfinite(radius)):
            raise ValueError(f"radius: expected a positive body radius in metres, got {radius!r}")
        if not (height > 0 and math.isfinite(height)):
            raise ValueError(f"height: expected a positive body height in metres, got {height!r}")
        low, high = (float(v) for v in speed_range)
        if not (0 < low <= high and math.isfinite(high)):
            raise ValueError(f"speed_range: expected (low, high) m/s with 0 < low <= high, got {speed_range!r}")
        self.sim = sim
        self.count = int(count)
        self.regions = tuple(regions)
        self.radius = float(radius)
        self.height = float(height)
        self.speed_range = (low, high)
        self.names = tuple(f"{prefix}_{k}" for k in range(self.count))
        self._free_space: OccupancyMap | None = None
        self._set_free_space(free_space)  # may raise: before any body exists
        verts, tris = _prism_mesh((0.0, 0.0), self.radius, self.height, PERSON_SIDES)
        with sim.no_rendering():
            for name in self.names:
                sim.add_mesh(name, verts, tris, _PARKED, color=(0.25, 0.35, 0.65, 1.0))
                sim.set_collision_group(name, RAY_GROUP, RAY_GROUP)  # rays only: nothing physical touches them
        # State in complex map-frame coordinates x + iy, m and m/s.
        zeros = np.zeros(self.count, complex)
        self._z, self._v_z, self._start_z, self._goal_z = zeros.copy(), zeros.copy(), zeros.copy(), zeros.copy()
        self._unit = zeros.copy()  # unit vector start -> goal (0 when they coincide)
        self._length = np.zeros(self.count)  # |goal - start|, m
        self._speed = np.zeros(self.count)
        self._still = np.zeros(self.count)
        # Buffers of the others each person reacts to: the people, then the robot (last entry, set per step).
        self._others = np.zeros(self.count + 1, complex)
        self._others_v = np.zeros(self.count + 1, complex)
        self._reach = np.full(self.count + 1, (2 * self.radius + PERSON_GAP) ** 2)  # squared comfort distance, m^2
        self._touch = np.full(self.count + 1, 2 * self.radius)  # contact distance, m
        self._diagonal = np.eye(self.count, dtype=bool)
        self._ready = False

    # -- free space ---------------------------------------------------------------------------
    def _set_free_space(self, free_space: OccupancyMap) -> None:
        if free_space is self._free_space:
            return
        self._free_space = free_space
        self.clearance_map = ClearanceMap(free_space)
        xs, ys = free_space.cell_centers()
        ok = (free_space.grid == FREE) & (self.clearance_map.clearance(np.stack([xs, ys], -1))
                                          >= self.radius + PLACE_MARGIN)
        self._spawn_points = np.stack([xs[ok], ys[ok]], -1)
        if self.regions:
            inside = np.zeros(len(self._spawn_points), bool)
            for k, region in enumerate(self.regions):
                here = np.all((self._spawn_points >= region.low) & (self._spawn_points <= region.high), axis=1)
                if self.count and not here.any():
                    raise ValueError(f"regions[{k}] (center {region.center}, size {region.size}) holds no free point "
                                     f"with {self.radius + PLACE_MARGIN:g} m clearance for a person's goal")
                inside |= here
            self._goal_points = self._spawn_points[inside]
        else:
            self._goal_points = self._spawn_points
        if self.count and len(self._spawn_points) == 0:
            raise ValueError(f"free_space has no point with {self.radius + PLACE_MARGIN:g} m clearance for a person")

    # -- episode ------------------------------------------------------------------------------
    def reset(self, rng: np.random.Generator, keep_clear: Sequence[tuple[Sequence[float], float]] = (),
              free_space: OccupancyMap | None = None) -> None:
        """Place everyone at random in the free space with a preferred speed and a goal.

        Args:
            rng: the source of every random draw.
            keep_clear: ``((x, y), radius)`` discs (map frame, m) no person's disc may overlap, e.g. the robot's
                start and its goal.
            free_space: a new walkable grid for this episode (e.g. with this episode's clutter); None keeps the
                current one.

        Raises:
            RuntimeError: if the people do not fit (1000 random draws per person failed).
        """
        if free_space is not None:
            self._set_free_space(free_space)
        discs = [(np.asarray(c, float)[:2], float(r)) for c, r in keep_clear]
        placed: list[np.ndarray] = []
        for k in range(self.count):
            draws = self._spawn_points[rng.integers(len(self._spawn_points), size=1000)]
            ok = np.ones(len(draws), bool)
            for centre, r in discs:
                ok &= np.hypot(*(draws - centre).T) >= self.radius + r
            for other in placed:
                ok &= np.hypot(*(draws - other).T) >= 2 * self.radius + PLACE_MARGIN
            if not ok.any():
                raise RuntimeError(f"could not place person_{k} of {self.count} in the free space clear of the "
                                   f"others and of keep_clear={keep_clear!r}")
            placed.append(draws[int(np.argmax(ok))])
        xy = np.array(placed, float).reshape(self.count, 2)
        self._z = xy[:, 0] + 1j * xy[:, 1]
        self._v_z = np.zeros(self.count, complex)
        self._clear = np.zeros(self.count)  # lower bound on each one's wall clearance, m (0: not known yet)
        self._wait = np.zeros(self.count)  # time before a person who found no goal looks again, s
        self._speed = rng.uniform(*self.speed_range, size=self.count)
        self._still = np.zeros(self.count)
        self._start_z, self._goal_z = self._z.copy(), self._z.copy()
        self._unit, self._length = np.zeros(self.count, complex), np.zeros(self.count)
        for i in range(self.count):
            self._pick_goal(i, rng)
        self._ready = True
        self.place_bodies()

    def _pick_goal(self, i: int, rng: np.random.Generator) -> None:
        """A new straight-line goal for person ``i`` (it stays put for now if none of the draws is reachable)."""
        here = np.array([self._z[i].real, self._z[i].imag])
        self._start_z[i], self._goal_z[i], self._still[i] = self._z[i], self._z[i], 0.0
        self._unit[i], self._length[i] = 0.0, 0.0
        draws = self._goal_points[rng.integers(len(self._goal_points), size=GOAL_TRIES)]
        far = draws[np.hypot(*(draws - here).T) >= MIN_GOAL_DISTANCE]
        goal = None
        if len(far):  # every draw's straight line in one look-up, sampled at GOAL_LINE_STEP or finer
            lengths = np.hypot(*(far - here).T)
            n = max(math.ceil(float(lengths.max()) / GOAL_LINE_STEP), 1)
            s = np.linspace(0.0, 1.0, n + 1)[:, None, None]
            line = here + s * (far - here)  # (n + 1, draws, 2)
            bound = self.clearance_map.clearance_at(line[..., 0], line[..., 1]).min(axis=0) - 0.5 * lengths / n
            clear = np.flatnonzero(bound >= self.radius)
            goal = far[clear[0]] if len(clear) else None
        if goal is None and len(far):
            # None is in sight: walk toward the first draw as far as its line stays clear (one look-up).
            step = 0.5 * self.clearance_map.occupancy.resolution
            s = np.linspace(0.0, 1.0, max(math.ceil(np.hypot(*(far[0] - here)) / step), 1) + 1)[:, None]
            samples = here + s * (far[0] - here)
            blocked = np.flatnonzero(self.clearance_map.clearance(samples) < self.radius + step)
            end = samples[max(int(blocked[0]) - 1, 0)] if len(blocked) else samples[-1]
            goal = end if np.hypot(*(end - here)) >= GOAL_TOLERANCE + LOOKAHEAD else None
        if goal is None:
            self._wait[i] = RETRY_TIME  # stand, and look again a little later
            return
        path = complex(goal[0] - here[0], goal[1] - here[1])
        self._goal_z[i] = complex(goal[0], goal[1])
        self._length[i] = abs(path)
        self._unit[i] = path / abs(path)

    def place_bodies(self) -> None:
        for name, p in zip(self.names, self._z.tolist(), strict=True):
            self.sim.set_base_pose(name, (p.real, p.imag, 0.0), _IDENTITY)

    # -- stepping -----------------------------------------------------------------------------
    def step(self, dt: float, rng: np.random.Generator, robot_xy: Sequence[float] | None = None,
             robot_velocity: Sequence[float] = (0.0, 0.0), robot_radius: float = 0.0) -> None:
        """Walk everyone for ``dt`` seconds and move their bodies.

        Args:
            dt: time step, s.
            rng: the source of the new goals' draws.
            robot_xy: the robot's centre after its own step, map frame, m; None: no robot.
            robot_velocity: the robot's ``(vx, vy)``, map frame, m/s (for the people's prediction).
            robot_radius: radius of the disc that holds the robot's footprint, m.
        """
        if not self._ready:
            raise RuntimeError("Crowd.step before Crowd.reset")
        n = self.count
        if n == 0:
            return
        # Complex coordinates x + iy (map frame): a turn is a product and a distance an abs, so each line below
        # is one numpy call for both axes (stepping costs numpy's per-call overhead, not arithmetic).
        z, r = self._z, self.radius
        # Goals reached, or stuck for STUCK_TIME: pick new ones.
        self._wait -= dt
        renew = ((np.abs(self._goal_z - z) < GOAL_TOLERANCE) | (self._still >= STUCK_TIME)) & (self._wait <= 0)
        if renew.any():
            for i in np.flatnonzero(renew):
                self._pick_goal(int(i), rng)
        # Preferred velocity: toward a carrot LOOKAHEAD ahead on the straight path start -> goal.
        along = np.minimum(np.maximum((self._unit.conjugate() * (z - self._start_z)).real + LOOKAHEAD, 0.0),
                           self._length)
        carrot = self._start_z + along * self._unit - z
        dist = np.abs(carrot)
        pref = carrot * (np.minimum(self._speed, dist / dt) / np.maximum(dist, 1e-9))  # 0 at the carrot: it stands
        cand = pref[:, None] * _CANDIDATES                         # (n, K) turned and slowed; the last stands
        # Bounded acceleration: each candidate is reached from the current velocity by at most RELAXATION's change
        # in one step (the last one, standing still, is the safety valve and stays as it is).
        change = cand - self._v_z[:, None]
        size = np.abs(change)
        limit = self.speed_range[1] * dt / RELAXATION_TIME
        cand = np.where(size > limit, self._v_z[:, None] + change * (limit / np.maximum(size, 1e-12)), cand)
        cand[:, _STAND] = 0.0
        # The others (m,): every person, then the robot (if any). A person's own entry drops out by itself: its
        # offset is 0, so it is never closing in, nor is a step away from it ever "into" it.
        others, other_v = self._others, self._others_v
        others[:n], other_v[:n] = z, self._v_z
        if robot_xy is None:
            others, other_v, reach, touch = others[:n], other_v[:n], self._reach[:n], self._touch[:n]
        else:
            others[n] = robot_xy[0] + 1j * robot_xy[1]
            other_v[n] = robot_velocity[0] + 1j * robot_velocity[1]
            reach, touch = self._reach, self._touch
            # Nobody steps where the robot's next step could take it: its disc grown by its own step (a person does
            # not walk into the path of a moving machine at the last moment; the robot cannot brake in 0.125 s).
            robot_step = abs(other_v[n]) * dt
            reach[n], touch[n] = (r + robot_radius + ROBOT_GAP + robot_step) ** 2, r + robot_radius + robot_step
        rel = others - z[:, None]                                  # (n, m) the others relative to each person
        now = np.abs(rel)
        w = cand[:, :, None] - other_v                             # (n, K, m) relative velocities
        b = (rel.conjugate()[:, None, :] * w).real                 # > 0: closing in
        a = w.real**2 + w.imag**2
        c = (now**2 - reach)[:, None, :]                           # <= 0: inside the comfort gap
        disc = b * b - a * c
        # 1 / (time to the comfort gap) = a / (b - sqrt(disc)) = (b + sqrt(disc)) / c; capped for intruders.
        inv_ttc = np.minimum(((b > 0) & (disc >= 0)) * (b + np.sqrt(np.maximum(disc, 0.0))) / np.maximum(c, 1e-12),
                             _INSIDE_INV_TTC)
        score = (self._speed[:, None] * _CAND_DEV + _CAND_LEFT
                 + AVOIDANCE_WEIGHT * np.maximum(inv_ttc.max(axis=2) - 1.0 / HORIZON, 0.0))
        # Hard constraints on each candidate's end point: walls, and the others' current discs.
        new = z[:, None] + cand * dt
        # Walls. The clearance bound drops by at most a step plus one cell diagonal between two points a step
        # apart, so while everyone's bound (from the last look-up) exceeds r by that much, no look-up is needed.
        decay = self.speed_range[1] * dt + self.clearance_map.slack
        fast = bool((self._clear >= r + decay).all())
        if fast:
            feasible = np.ones(cand.shape, bool)
        else:
            clear = self.clearance_map.clearance_at(new.real, new.imag)
            feasible = clear >= r
        gap = np.abs(new[:, :, None] - others)
        feasible &= ~((gap < touch) & (gap < now[:, None, :])).any(axis=2)  # into a disc, unless out of an overlap
        feasible[:, -1] = True  # standing still is always allowed
        choice = np.argmin(np.where(feasible, score, np.inf), axis=1)
        rows = np.arange(n)
        moved = new[rows, choice]
        # Two people stepping into the same spot: both wait; repeat until no two discs overlap (terminates: the
        # configuration before the step had none). Only people within two steps of touching can clash.
        near = (now[:, :n] < 2 * r + 2 * self.speed_range[1] * dt).sum() > n  # the diagonal (0) counts n
        while near:
            d = np.abs(moved[:, None] - moved)
            d[self._diagonal] = np.inf
            clash = (d < 2 * r).any(axis=1) & (choice != _STAND)
            if not clash.any():
                break
            moved[clash] = z[clash]
            choice[clash] = _STAND
        self._clear = self._clear - decay if fast else clear[rows, choice]
        self._v_z = (moved - z) / dt
        self._still = np.where(np.abs(self._v_z) < STUCK_SPEED, self._still + dt, 0.0)
        self._z = moved
        self.place_bodies()

    # -- queries ------------------------------------------------------------------------------
    @property
    def positions(self) -> np.ndarray:
        """``(count, 2)`` body centres, map frame, m (a copy)."""
        return np.stack([self._z.real, self._z.imag], axis=1)

    @property
    def velocities(self) -> np.ndarray:
        """``(count, 2)`` velocities over the last step, map frame, m/s (a copy)."""
        return np.stack([self._v_z.real, self._v_z.imag], axis=1)

    @property
    def goals(self) -> np.ndarray:
        """``(count, 2)`` current goals, map frame, m (a copy)."""
        return np.stack([self._goal_z.real, self._goal_z.imag], axis=1)

    def distance_to(self, points_xy: np.ndarray) -> float:
        """Smallest distance from map-frame points ``(k, 2)`` (e.g. the robot's outline) to any person's disc, m.

        Negative when a point is inside a disc; :data:`FAR` when there is nobody (or no point).
        """
        points = np.asarray(points_xy, float).reshape(-1, 2)
        if self.count == 0 or len(points) == 0:
            return FAR
        return float(np.abs((points[:, 0] + 1j * points[:, 1])[:, None] - self._z).min()) - self.radius

    def centre_distance(self, x: float, y: float) -> float:
        """Smallest distance from the map-frame point ``(x, y)`` to any person's centre, m; :data:`FAR` when there
        is nobody. With a disc of radius ``R`` around the point holding some points, ``centre_distance - R -
        radius`` is a lower bound on :meth:`distance_to` of them (the cheap test before the exact one)."""
        if self.count == 0:
            return FAR
        return float(np.abs(self._z - complex(x, y)).min())

    def touches(self, points_xy: np.ndarray) -> bool:
        """Whether any map-frame point ``(k, 2)`` lies in a person's disc (edge included)."""
        return self.distance_to(points_xy) <= 0.0

    def snapshot(self) -> CrowdState:
        """The Python-side state (``SimClient.save_state`` keeps the bodies' poses, not this)."""
        return CrowdState(self._z.copy(), self._v_z.copy(), self._speed.copy(), self._start_z.copy(),
                          self._goal_z.copy(), self._unit.copy(), self._length.copy(), self._still.copy())

    def restore(self, state: CrowdState) -> None:
        """Go back to a :meth:`snapshot` and move the bodies there (which also refreshes their bounding boxes for
        ray casts, which ``SimClient.restore_state`` leaves stale)."""
        self._z, self._v_z, self._speed = state.positions.copy(), state.velocities.copy(), state.speeds.copy()
        self._start_z, self._goal_z = state.starts.copy(), state.goals.copy()
        self._unit, self._length, self._still = state.units.copy(), state.lengths.copy(), state.still_time.copy()
        self._clear = np.zeros(self.count)  # look the clearance up again at the next step
        self._wait = np.zeros(self.count)
        self._ready = True
        self.place_bodies()


__all__ = ["FAR", "PERSON_HEIGHT", "PERSON_RADIUS", "SPEED_RANGE", "Crowd", "CrowdState"]
