"""``navigator``: the reference policy of ``mobimanip/Approach-v0`` (paper Sec. 4.2.2, Fig. 8, and beyond it).

One episode runs through a table of phases, each a handler that returns the twist and the next phase:

* ``localize``: global localization from the coarse prior on the first scan
  (:func:`~mobimanip.classical.global_localization.localize_in_box`: a cross-entropy search over the prior box on
  the product of beam likelihoods, 20 000 poses per round, see that module for why), which seeds the paper's
  reflector-enhanced AMCL (:class:`~mobimanip.classical.reflector_amcl.ReflectorAMCL`): plain AMCL on the scan in
  the corridor, Algorithm 1 as soon as three reflectors are identified in the lobby;
* ``plan``: a global path on the robot's map inflated by the chassis' circumscribed radius
  (:class:`~mobimanip.classical.global_planner.GlobalPlanner`), with the obstacles the scan showed and the map
  lacks marked on it when replanning;
* ``follow``: the DWB-like local planner (:class:`~mobimanip.classical.local_planner.LocalPlanner`) along the
  path among the scan's unexplained points; with ``predict_people`` the moving clusters are tracked by
  constant-velocity Kalman filters (:mod:`~mobimanip.classical.people_tracking`) and the rollouts are scored
  against their predicted positions; without it every unexplained point is a static obstacle. No progress for
  ``stuck_time`` seconds: replan, and the next time back up ``backup_distance`` first (``recover``);
* ``dock``: within ``dock_distance`` of the goal, :class:`~mobimanip.classical.navigation.GoToPoseController`
  turns, drives and turns onto the goal pose and stops (guarded: it halts while an unexplained point is in the
  way);
* ``refused``: no path exists; the robot stands still.

It reads only observations and the files a real robot loads (map, landmarks, the lidar's published geometry),
never ``info`` or the simulator.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
from scipy.spatial import cKDTree

from mobimanip.classical.amcl import AMCLParams
from mobimanip.classical.global_localization import GlobalSearchParams, free_cells_in_box, localize_in_box
from mobimanip.classical.global_planner import GlobalPath, GlobalPlanner, NoPathError
from mobimanip.classical.likelihood_field import LikelihoodField
from mobimanip.classical.local_planner import (
    LocalPlanner,
    LocalPlannerParams,
    Person,
    point_along,
    project_onto_polyline,
)
from mobimanip.classical.navigation import GoToPoseController
from mobimanip.classical.obstacle_memory import ObstacleMemory
from mobimanip.classical.people_tracking import PeoplePerception, Track
from mobimanip.classical.reflector_amcl import ReflectorAMCL, ReflectorAMCLParams
from mobimanip.classical.timed_localization import ScanTiming
from mobimanip.geometry import compose, inverse, wrap_angle
from mobimanip.lidar_info import LidarInfo
from mobimanip.maps import OCCUPIED, Landmarks, OccupancyMap
from mobimanip.maps.clearance import ClearanceMap
from mobimanip.policies.base import Policy, episode_rng
from mobimanip.policies.localizing import DOCKING_AMCL, _prior, _scanner
from mobimanip.robot_model import CHASSIS_HALF_WIDTH, CHASSIS_RADIUS, CHASSIS_SIZE

#: The local planner may back up at up to this speed, m/s.
REVERSE_SPEED = 0.15

#: How the navigator keeps its pose after the global fix.
LOCALIZATION_MODES = ("reflector-amcl", "odometry")

#: A turn on the spot keeps the chassis outline this far from the map and the obstacle points, m.
TURN_MARGIN = 0.05
#: The chassis outline in ``base_link`` (m): its rectangle, a point every 4 cm.
_HALF_LENGTH, _HALF_WIDTH = CHASSIS_SIZE[0] / 2, CHASSIS_SIZE[1] / 2
CHASSIS_OUTLINE = np.concatenate(
    [np.stack(np.broadcast_arrays(np.linspace(-_HALF_LENGTH, _HALF_LENGTH, 21), side * _HALF_WIDTH), -1)
     for side in (-1, 1)]
    + [np.stack(np.broadcast_arrays(end * _HALF_LENGTH, np.linspace(-_HALF_WIDTH, _HALF_WIDTH, 13)), -1)
       for end in (-1, 1)])

#: The smallest covariance the tracking filter starts with after the global fix (m, m, rad std): the search's
#: elite can be tighter than the pose really is known.
MIN_FIX_STD = (0.05, 0.05, 0.02)


@dataclass(frozen=True)
class NavigatorParams:
    """Settings of :class:`Navigator`.

    Attributes:
        predict_people: track moving clusters and score trajectories against their predicted positions (ours,
            beyond the paper); False treats every unexplained scan point as a static obstacle.
        localization: ``"reflector-amcl"`` (the paper's filter after the global fix) or ``"odometry"`` (the global
            fix composed with wheel odometry only: dead reckoning, for scale).
        dock_distance: within this distance of the goal (m) the precise docking controller takes over.
        dock_position_tolerance: it stops translating inside this radius of the estimate (m).
        dock_heading_tolerance: and turning inside this heading error (rad).
        plan_margin: the global path's grid keeps the circumscribed radius plus this (m).
        stuck_time: no progress of ``progress_step`` towards the goal for this long (s) triggers a replan.
        progress_step: m.
        moving_speed: a person's track faster than this (m/s) is predicted to walk on, a slower one to stand.
        walking_speed: a track faster than this (m/s) for ``walking_scans`` scans in a row is a person (the
            local planner keeps the people margin from it, walking or standing) until it has stood for
            ``standing_time`` s; others are obstacles (a box seen from a moving robot, or a track that jumped
            from a passer-by to a box, can seem to move for a scan or two).
        walking_scans: scans.
        standing_time: s.
        person_radius: the radius given to a tracked person (m): a body's half width at the lidar's height.
        scan_gap: the clustering distance (m); the 1-degree scan's beams are 0.17 m apart at 10 m.
        backup_distance: how far the recovery backs up when the robot is stuck a second time, m.
        blind_hold_time: a walker's track that stops being measured inside the scanner's blind disc (its
            ``range_min`` plus ``person_radius`` around the scanner) may be a person standing or creeping beside
            the robot, where no scan can see them: the robot brakes and stands for this long after their last
            measurement (s). 2 s is about the time a walker at the crowd's slowest 0.8 m/s takes to cross that
            disc, 2 x (0.5 + 0.25) m / 0.8 m/s = 1.9 s. Only with ``predict_people`` (it needs the tracks).
        shim_angle: the path direction more than this off the heading (rad): turn on the spot first (nav2's
            RotationShimController, whose default is 0.785 rad), down to a quarter of it.
        global_search: the global localization's settings.
        local: the local planner's settings (speeds default to the env's limits).
    """

    predict_people: bool = True
    localization: str = "reflector-amcl"
    dock_distance: float = 0.6
    dock_position_tolerance: float = 0.03
    dock_heading_tolerance: float = math.radians(1.5)
    plan_margin: float = 0.1
    stuck_time: float = 4.0
    progress_step: float = 0.1
    moving_speed: float = 0.25
    walking_speed: float = 0.6
    walking_scans: int = 3
    standing_time: float = 5.0
    person_radius: float = 0.25
    scan_gap: float = 0.25
    shim_angle: float = math.radians(45.0)
    backup_distance: float = 0.4
    blind_hold_time: float = 2.0
    global_search: GlobalSearchParams = field(default_factory=GlobalSearchParams)
    local: LocalPlannerParams | None = None

    def __post_init__(self) -> None:
        if self.localization not in LOCALIZATION_MODES:
            raise ValueError(f"localization must be one of {list(LOCALIZATION_MODES)}, got {self.localization!r}")
        for name in ("dock_distance", "dock_position_tolerance", "dock_heading_tolerance", "stuck_time",
                     "progress_step", "person_radius", "scan_gap", "shim_angle", "backup_distance", "blind_hold_time"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"NavigatorParams.{name} must be a positive number, got {value!r}")


@dataclass
class ApproachState:
    """Per-episode state of one env."""

    phase: str = "localize"
    localizer: ReflectorAMCL | None = None
    pose: np.ndarray = field(default_factory=lambda: np.zeros(3))
    fix: np.ndarray | None = None
    twist: np.ndarray = field(default_factory=lambda: np.zeros(2))
    path: GlobalPath | None = None
    perception: PeoplePerception | None = None
    memory: ObstacleMemory | None = None
    docking: GoToPoseController | None = None
    time: float = 0.0
    best_distance: float = math.inf
    last_progress_time: float = 0.0
    replans: int = 0
    recovery_start: np.ndarray = field(default_factory=lambda: np.zeros(3))
    recovery_time: float = 0.0
    turning: bool = False
    reason: str = ""
    people: list[Person] = field(default_factory=list)
    obstacles: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    walkers: dict[int, float] = field(default_factory=dict)
    walking_streak: dict[int, int] = field(default_factory=dict)
    hold_until: float = -math.inf
    timing: ScanTiming | None = None  # late, skewed scans (the observation's data_age): their time stamps' use


class Navigator(Policy):
    """Global localization, global and local planning, people prediction and docking (module docstring).

    Args:
        observation_space, action_space: Approach-v0's spaces.
        occupancy, landmarks, lidar: the robot's map, reflector landmarks and the lidar's published geometry.
        control_dt: the env step, s.
        params: the navigator's settings.
        seed: seeds the localizers' generators (with the episode's first observation).
        amcl, reflector: AMCL (nav2 names) and Algorithm 1 overrides.
    """

    name = "navigator"

    def __init__(self, observation_space: gym.Space, action_space: gym.spaces.Box, occupancy: OccupancyMap,
                 landmarks: Landmarks, lidar: LidarInfo, control_dt: float, params: NavigatorParams | None = None,
                 seed: int = 0, amcl: dict[str, Any] | None = None, reflector: dict[str, Any] | None = None) -> None:
        super().__init__(observation_space, action_space)
        beams = observation_space["lidar"].shape[0]
        if lidar.num_beams != beams:
            raise ValueError(f"the published lidar has {lidar.num_beams} beams, the lidar observation {beams}")
        self.params = params or NavigatorParams()
        self.occupancy, self.landmarks, self.lidar = occupancy, landmarks, lidar
        self.angles = lidar.angles()
        self.control_dt = float(control_dt)
        self.seed = int(seed)
        self.amcl_params = AMCLParams.from_dict({**DOCKING_AMCL, **(amcl or {})})
        self.reflector_params = ReflectorAMCLParams(**(reflector or {}))
        a = self.amcl_params
        self.field = LikelihoodField(occupancy, a.sigma_hit, a.z_hit, a.z_rand, a.laser_likelihood_max_dist,
                                     lidar.range_max)
        v_max, w_max = float(action_space.high[0]), float(action_space.high[1])
        # A slow reverse lets the robot back away from an unmapped box it stopped in front of (it cannot turn
        # there: its turning circle would touch the box).
        self.local_params = self.params.local or LocalPlannerParams(
            max_linear_speed=v_max, min_linear_speed=-min(v_max, REVERSE_SPEED), max_angular_speed=w_max,
            dt=self.control_dt)
        self.local = LocalPlanner(self.local_params, ClearanceMap(occupancy))
        self.planner = GlobalPlanner(occupancy, CHASSIS_RADIUS, self.params.plan_margin)
        self.dock_kwargs = {"max_linear_speed": min(v_max, 0.3), "max_angular_speed": min(w_max, 0.6),
                            "dt": self.control_dt, "position_tolerance": self.params.dock_position_tolerance,
                            "heading_tolerance": self.params.dock_heading_tolerance, "redrive_factor": 2.0}
        GoToPoseController(**self.dock_kwargs)  # validate now, not mid-episode
        self._prior_cells: dict[tuple[float, ...], np.ndarray] = {}
        self.phases: dict[str, Callable[[dict[str, np.ndarray], ApproachState], np.ndarray]] = {
            "localize": self._localize, "plan": self._plan, "follow": self._follow, "recover": self._recover,
            "dock": self._dock, "refused": self._stand,
        }

    def new_state(self) -> ApproachState:
        return ApproachState()

    def phase(self, env_index: int = 0) -> str | None:
        """The phase of env ``env_index``'s episode (None before its first step)."""
        return self._states[env_index].phase if env_index < len(self._states) else None

    def state(self, env_index: int = 0) -> ApproachState | None:
        """The per-episode state of env ``env_index`` (path, people, obstacles, phase, reason), for plots."""
        return self._states[env_index] if env_index < len(self._states) else None

    # -- the step -----------------------------------------------------------------------------------
    def act(self, observation: dict[str, np.ndarray], state: ApproachState) -> np.ndarray:
        for key in ("odometry", "goal", "start_prior"):
            if not np.isfinite(observation[key]).all():
                raise ValueError(f"observation[{key!r}] is not finite: {observation[key]}")
        if state.fix is not None:
            state.pose = self._track(observation, state)
        command = np.zeros(2)
        for _ in range(len(self.phases)):  # a handler may hand over to the next phase within the step
            before = state.phase
            command = self.phases[before](observation, state)
            if state.phase == before:
                break
        state.twist = np.asarray(command, float)
        state.time += self.control_dt
        return state.twist

    def estimate(self, observation: dict[str, np.ndarray], state: ApproachState) -> np.ndarray:
        """The map-frame pose estimate ``(x, y, theta)`` after this observation: the global fix at an episode's
        first, then the tracking filter (what :class:`~mobimanip.policies.LocalizerObservation` adds)."""
        if state.fix is None:
            self._localize(observation, state)
            return state.pose.copy()
        state.pose = self._track(observation, state)
        return state.pose.copy()

    def _track(self, observation: dict[str, np.ndarray], state: ApproachState) -> np.ndarray:
        """The map-frame pose estimate after this observation."""
        if state.localizer is None:  # dead reckoning from the global fix
            return compose(state.fix, np.asarray(observation["odometry"], float))
        mask = np.asarray(observation["reflector_mask"]).astype(bool)
        returns = np.asarray(observation["reflectors"], float)[mask]
        odometry, ranges = np.asarray(observation["odometry"], float), np.asarray(observation["lidar"], float)
        if "data_age" not in observation:
            state.localizer.update(odometry, ranges, self.angles, returns)
            return state.localizer.estimate()[0]
        # the paper's world: the filter runs at the scan's time on the de-skewed scan, its estimate carried to now
        if state.timing is None:
            state.timing = ScanTiming(self.lidar.angle_min, self.lidar.time_increment, self.lidar.range_max)
        ages = np.asarray(observation["data_age"], float)
        at_scan, ranges, angles, returns = state.timing.prepare(state.time, odometry, float(ages[1]), ranges,
                                                                self.angles, returns, float(ages[0]))
        state.localizer.update(at_scan, ranges, angles, returns)
        return state.timing.carry(state.localizer.estimate()[0], at_scan, odometry)

    # -- phases -------------------------------------------------------------------------------------
    def _localize(self, observation: dict[str, np.ndarray], state: ApproachState) -> np.ndarray:
        prior = tuple(float(v) for v in observation["start_prior"])
        if prior not in self._prior_cells:
            self._prior_cells[prior] = free_cells_in_box(self.occupancy, prior[:2], prior[2:])
        rng = episode_rng(self.seed, observation["lidar"][:8])
        ranges = np.asarray(observation["lidar"], float)
        fix = localize_in_box(self.field, self._prior_cells[prior], self.occupancy.resolution, ranges, self.angles,
                              self.lidar.range_max, self.lidar.laser_pose, rng, self.params.global_search)
        # The fix is of the pose at the first observation, whose odometry is the odom frame's origin.
        state.fix = compose(fix.pose, inverse(np.asarray(observation["odometry"], float)))
        if self.params.localization == "reflector-amcl":
            cov = np.maximum(fix.cov, np.diag(np.square(MIN_FIX_STD)))
            state.localizer = ReflectorAMCL(self.occupancy, self.landmarks, self.amcl_params, self.reflector_params,
                                            rng=rng, **_scanner(self.lidar))
            state.localizer.initialize(fix.pose, (cov + cov.T) / 2)
        state.pose = self._track(observation, state)
        state.perception = PeoplePerception(self.occupancy, self.lidar, gap=self.params.scan_gap,
                                            body_radius=self.params.person_radius)
        state.memory = ObstacleMemory(self.lidar)
        state.phase = "plan"
        return np.zeros(2)

    def _plan(self, observation: dict[str, np.ndarray], state: ApproachState) -> np.ndarray:
        """A path to the goal: on the robot's map first; when replanning, on the map with the obstacles the scan
        showed, kept the circumscribed radius away, else only the half width (a gap the robot passes driving
        straight, the local planner's discs keep it clear), else on the map alone."""
        goal = np.asarray(observation["goal"], float)
        planners = [self.planner]
        if state.replans and len(state.obstacles):
            marked = self._map_with(state.obstacles)
            planners = [GlobalPlanner(marked, CHASSIS_RADIUS, self.params.plan_margin),
                        GlobalPlanner(marked, CHASSIS_HALF_WIDTH + self.params.plan_margin, self.params.plan_margin),
                        self.planner]
        for planner in planners:
            try:
                state.path = planner.plan(state.pose, goal)
                break
            except NoPathError as err:
                state.reason = str(err)
        else:
            state.phase = "refused"
            return np.zeros(2)
        state.best_distance, state.last_progress_time = math.inf, state.time
        state.phase = "follow"
        return np.zeros(2)

    def _follow(self, observation: dict[str, np.ndarray], state: ApproachState) -> np.ndarray:
        goal = np.asarray(observation["goal"], float)
        self._perceive(observation, state)
        distance = float(np.hypot(*(goal[:2] - state.pose[:2])))
        if distance < self.params.dock_distance:
            state.phase = "dock"
            state.docking = GoToPoseController(**self.dock_kwargs)
            return np.zeros(2)
        remaining = self._remaining(state)
        if remaining < state.best_distance - self.params.progress_step:
            state.best_distance, state.last_progress_time = remaining, state.time
        elif state.time - state.last_progress_time > self.params.stuck_time:
            # Stuck: replan with what the scan showed; stuck again, back away first (nav2's BackUp recovery).
            state.replans += 1
            state.phase = "plan" if state.replans % 2 else "recover"
            state.recovery_start, state.recovery_time = state.pose.copy(), state.time
            return np.zeros(2)
        if state.time < state.hold_until:
            state.last_progress_time = state.time  # standing for someone unseen is not being stuck
            state.reason = "holding: a walker's track was lost inside the scanner's blind disc"
            return self.local.brake(state.twist)
        rotation = self._rotation_shim(state)
        if rotation is not None:
            return rotation
        plan = self.local.command(state.pose, state.twist, state.path.waypoints, goal, state.obstacles, state.people)
        state.reason = plan.reason
        return plan.twist

    def _dock(self, observation: dict[str, np.ndarray], state: ApproachState) -> np.ndarray:
        goal = np.asarray(observation["goal"], float)
        self._perceive(observation, state)
        command = state.docking.command(state.pose, goal)
        if command[0] != 0.0 and self._blocked(state, command):
            state.reason = "docking: halted, something unmapped is in the way"
            return np.zeros(2)
        if float(np.hypot(*(goal[:2] - state.pose[:2]))) > 2.0 * self.params.dock_distance:
            state.phase = "plan"  # pushed away (or the estimate jumped): plan again
        return command

    def _recover(self, observation: dict[str, np.ndarray], state: ApproachState) -> np.ndarray:
        """Back straight up by ``backup_distance`` at the reverse speed while that stays collision-free (for at
        most twice the time it takes), then plan again."""
        self._perceive(observation, state)
        back = np.array([-REVERSE_SPEED, 0.0])
        moved = float(np.hypot(*(state.pose[:2] - state.recovery_start[:2])))
        overdue = state.time - state.recovery_time > 2.0 * self.params.backup_distance / -back[0]
        if moved >= self.params.backup_distance or overdue or not self.local.is_safe(
                state.pose, back, state.obstacles, state.people):
            state.phase = "plan"
            state.reason = f"recovery: backed up {moved:.2f} m"
            return np.zeros(2)
        state.reason = "recovery: backing up"
        return back

    def _stand(self, observation: dict[str, np.ndarray], state: ApproachState) -> np.ndarray:
        return np.zeros(2)

    # -- helpers ------------------------------------------------------------------------------------
    def _perceive(self, observation: dict[str, np.ndarray], state: ApproachState) -> None:
        """Update the people tracks and split the scan's unexplained points into obstacles and people."""
        tracks = state.perception.update(np.asarray(observation["lidar"], float), state.pose, self.control_dt)
        points = state.perception.obstacle_points()
        state.people = []
        if self.params.predict_people:
            # A track that has walked is a person, also once it stands (it may walk off any moment); a cluster that
            # never walked (a box, a person who has stood since the robot came) stays an obstacle point.
            p = self.params
            for track in tracks:
                if not track.confirmed:
                    continue
                moving = track.speed > p.moving_speed
                streak = state.walking_streak.get(track.id, 0)
                state.walking_streak[track.id] = streak + 1 if track.speed > p.walking_speed else 0
                if state.walking_streak[track.id] >= p.walking_scans or (moving and track.id in state.walkers):
                    state.walkers[track.id] = state.time
                if track.id in state.walkers and state.time - state.walkers[track.id] <= p.standing_time:
                    velocity = track.velocity.copy() if moving else np.zeros(2)
                    state.people.append((track.position.copy(), velocity, p.person_radius))
                    self._hold_if_hidden(track, state)
        # The points stay obstacles either way: a track is not always a person (a box's cluster, seen from a
        # moving robot, can look as if it moved), and where someone stands now is not free now. The memory keeps
        # what the scanner's blind radius hides as the robot comes close.
        state.obstacles = state.memory.update(points, np.asarray(observation["lidar"], float), state.pose, state.time)

    def _hold_if_hidden(self, track: Track, state: ApproachState) -> None:
        """Hold the robot when a walker's coasting track (not measured this scan) lies inside the scanner's blind
        disc, between its last measured and its predicted position (``blind_hold_time``)."""
        if track.time_since_update <= 0.0:
            return
        sensor = compose(state.pose, np.asarray(self.lidar.laser_pose, float))[:2]
        last_seen = track.position - track.time_since_update * track.velocity
        a, ab = last_seen, track.position - last_seen
        t = float(np.clip((sensor - a) @ ab / float(ab @ ab), 0.0, 1.0)) if float(ab @ ab) > 0 else 0.0
        if float(np.hypot(*(a + t * ab - sensor))) < self.lidar.range_min + self.params.person_radius:
            state.hold_until = max(state.hold_until,
                                   state.time - track.time_since_update + self.params.blind_hold_time)

    def _rotation_shim(self, state: ApproachState) -> np.ndarray | None:
        """Turn on the spot towards the path first when it leaves more than ``shim_angle`` off the heading (nav2's
        RotationShimController: a sampling planner that must turn a long way finds standing still as good as a
        slow arc), if the chassis' turning circle is clear of the map, the unexplained points and the people;
        None hands over to the local planner. The turn is checked over the sector it sweeps."""
        p = self.params
        carrot = point_along(state.path.waypoints, float(project_onto_polyline(state.pose[:2],
                                                                                state.path.waypoints)[1]) + 1.0)
        error = float(wrap_angle(math.atan2(carrot[1] - state.pose[1], carrot[0] - state.pose[0]) - state.pose[2]))
        if abs(error) <= p.shim_angle and not (state.turning and abs(error) > p.shim_angle / 4):
            state.turning = False
            return None
        if not self._turn_is_clear(state, error):
            state.turning = False
            return None
        state.turning = True
        lp = self.local_params
        w0 = float(state.twist[1])
        target = math.copysign(min(lp.max_angular_speed, math.sqrt(2.0 * lp.angular_accel * abs(error)),
                                   abs(error) / self.control_dt), error)
        step = lp.angular_accel * self.control_dt
        omega = w0 + float(np.clip(target - w0, -step, step))
        v0 = float(state.twist[0])
        v = v0 - math.copysign(min(abs(v0), lp.linear_accel * self.control_dt), v0)
        state.reason = f"rotation shim: turning {math.degrees(error):.0f} deg towards the path"
        return np.array([v, omega])

    def _turn_is_clear(self, state: ApproachState, angle: float) -> bool:
        """Whether turning on the spot by ``angle`` (rad, from the estimated pose) keeps the chassis outline 5 cm
        from the map and the remembered obstacle points, and the people margin from the people: the sector
        actually swept, checked every 5 degrees (a full turn needs the whole circumscribed circle free; a turn
        between two chairs may not)."""
        steps = max(2, math.ceil(abs(angle) / math.radians(5.0)) + 1)
        headings = state.pose[2] + np.linspace(0.0, angle, steps)
        c, s = np.cos(headings)[:, None], np.sin(headings)[:, None]
        ox, oy = CHASSIS_OUTLINE[:, 0], CHASSIS_OUTLINE[:, 1]
        outline = np.stack([state.pose[0] + c * ox - s * oy, state.pose[1] + s * ox + c * oy], -1).reshape(-1, 2)
        if float(self.local.clearance.clearance(outline).min()) < TURN_MARGIN:
            return False
        if len(state.obstacles) and float(cKDTree(state.obstacles).query(outline)[0].min()) < TURN_MARGIN:
            return False
        for position, _, radius in state.people:
            if float(np.hypot(*(outline - position).T).min()) < radius + self.local_params.people_margin:
                return False
        return True

    def _remaining(self, state: ApproachState) -> float:
        """Distance still to go along the path from the point of it nearest the robot, m."""
        gap, arc = project_onto_polyline(state.pose[:2], state.path.waypoints)
        return float(gap) + state.path.length - float(arc)

    def _blocked(self, state: ApproachState, command: np.ndarray) -> bool:
        """Whether an unexplained point or a person lies within the chassis' radius of the docking leg's next
        0.5 m in the commanded direction."""
        theta = state.pose[2]
        ahead = state.pose[:2] + math.copysign(0.5, command[0]) * np.array([math.cos(theta), math.sin(theta)])
        points = [state.obstacles] + [p[0][None] for p in state.people]
        points = np.concatenate(points) if points else np.zeros((0, 2))
        if not len(points):
            return False
        a, ab = state.pose[:2], ahead - state.pose[:2]
        t = np.clip((points - a) @ ab / float(ab @ ab), 0.0, 1.0)
        return bool((np.hypot(*(a + t[:, None] * ab - points).T) < CHASSIS_RADIUS + 0.05).any())

    def _map_with(self, points: np.ndarray) -> OccupancyMap:
        """The robot's map with the cells of ``points`` (map frame, m) marked occupied."""
        grid = self.occupancy.grid.copy()
        cells = self.occupancy.world_to_cell(points)
        rows, cols = grid.shape
        inside = (cells[:, 0] >= 0) & (cells[:, 0] < rows) & (cells[:, 1] >= 0) & (cells[:, 1] < cols)
        grid[cells[inside, 0], cells[inside, 1]] = OCCUPIED
        return OccupancyMap(grid, self.occupancy.resolution, self.occupancy.origin)


def make_navigator(env: gym.Env, seed: int = 0, predict_people: bool = True, **kwargs: Any) -> Navigator:
    """The navigator for an Approach-v0 env, from the files it publishes (``predict_people``: see
    :class:`NavigatorParams`; further kwargs: ``amcl``, ``reflector`` overrides)."""
    occupancy, landmarks, lidar = _prior(env)
    return Navigator(env.observation_space, env.action_space, occupancy, landmarks, lidar, env.unwrapped.control_dt,
                     NavigatorParams(predict_people=predict_people), seed=seed, **kwargs)


def make_navigator_static(env: gym.Env, seed: int = 0, **kwargs: Any) -> Navigator:
    """The navigator with people treated as static obstacles (the comparison of the prediction)."""
    return make_navigator(env, seed=seed, predict_people=False, **kwargs)


def make_dead_reckoning_navigator(env: gym.Env, seed: int = 0, **kwargs: Any) -> Navigator:
    """The navigator on the global fix and wheel odometry alone (dead reckoning, for scale)."""
    occupancy, landmarks, lidar = _prior(env)
    return Navigator(env.observation_space, env.action_space, occupancy, landmarks, lidar, env.unwrapped.control_dt,
                     NavigatorParams(localization="odometry"), seed=seed, **kwargs)


__all__ = [
    "LOCALIZATION_MODES",
    "ApproachState",
    "Navigator",
    "NavigatorParams",
    "make_dead_reckoning_navigator",
    "make_navigator",
    "make_navigator_static",
]
