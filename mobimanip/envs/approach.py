"""``mobimanip/Approach-v0``: from the corridor, across the lobby among walking people, to the work area."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces

from mobimanip import robot_model
from mobimanip.envs.base import MAP_RESOLUTION, MobimanipEnv, validate_action
from mobimanip.envs.base_sensing import (
    BASE_SENSING_KWARGS,
    BaseSensing,
    clear_disc,
    is_still,
    pose_errors,
    uniform_pose,
)
from mobimanip.envs.config import (
    BaseConfig,
    KwargTable,
    LidarConfig,
    MapConfig,
    OdometryConfig,
    PeopleConfig,
    ReflectorSensorConfig,
    RenderConfig,
    check_integer,
    check_number,
    check_numbers,
    document_kwargs,
    fail,
)
from mobimanip.envs.realism import APPROACH_REALISM, with_realism
from mobimanip.lidar_info import LidarInfo, write_lidar_info
from mobimanip.maps.geodesic import GeodesicField, GeodesicMap, polyline_length
from mobimanip.sim.clutter import Clutter
from mobimanip.sim.crowd import PEOPLE_KEEP_CLEAR, Crowd
from mobimanip.sim.scenario import Box, Region
from mobimanip.sim.world import points_in_obstacle, rasterize, with_boxes

#: Clearance kept around the chassis' turning circle at the start and the goal, metres.
TURN_MARGIN = 0.10
#: The geodesic distance's grid keeps the chassis' circumscribed radius plus this from the obstacles, metres;
#: its straight legs keep the radius (as the navigator's global planner: one cell diagonal and some slack).
GEODESIC_MARGIN = 0.10
#: What the cheap disc bounds of a step's collision and person-distance tests keep in hand for rounding, metres
#: (far above float64's error on lobby coordinates, far below any distance that matters).
BOUND_MARGIN = 1e-6


@dataclass(frozen=True)
class ApproachTaskConfig:
    """The navigation task of Approach-v0.

    Attributes:
        control_dt: seconds per env step (0.125 s = one NAV350 scan at 8 Hz).
        position_tolerance: success bound on the true position error, m (10 cm: inside it, Localization-v0's
            precise docking takes over).
        heading_tolerance: success bound on the true heading error, rad (5 degrees).
        settle_steps: consecutive still steps inside the tolerances that end the episode in success.
        start: fixed start pose ``(x, y, theta)`` (map frame, m and rad) or None: uniform in the scenario's
            ``approach_start_region`` with uniform heading.
        goal: fixed goal pose or None: uniform in the scenario's ``work_area`` with uniform heading.
        start_prior: the coarse prior given to the policy, ``(x_min, y_min, x_max, y_max)`` in the map frame
            (m), with uniform heading; None: the start region itself. It must contain every start the env
            can draw (checked at construction).
        time_limit_factor: the episode is truncated after ``factor * shortest_path / max_linear_speed +
            time_limit_margin`` seconds.
        time_limit_margin: s.
        progress_weight: reward per metre of progress along the geodesic distance to the goal.
        collision_penalty: subtracted on a collision (which ends the episode).
        success_bonus: added on success.
    """

    control_dt: float = 0.125
    position_tolerance: float = 0.10
    heading_tolerance: float = math.radians(5.0)
    settle_steps: int = 2
    start: tuple[float, float, float] | None = None
    goal: tuple[float, float, float] | None = None
    start_prior: tuple[float, float, float, float] | None = None
    time_limit_factor: float = 3.0
    time_limit_margin: float = 30.0
    progress_weight: float = 1.0
    collision_penalty: float = 10.0
    success_bonus: float = 10.0

    def __post_init__(self) -> None:
        check_number(self, "control_dt", low=0.0, low_open=True, high=10.0, unit="s")
        check_number(self, "position_tolerance", low=0.0, low_open=True, unit="m")
        check_number(self, "heading_tolerance", low=0.0, low_open=True, high=math.pi, unit="rad")
        check_integer(self, "settle_steps", low=1, high=100_000)
        for name in ("start", "goal"):
            if getattr(self, name) is not None:
                check_numbers(self, name, 3, what="finite numbers: a pose (x, y, theta) or None", unit="m, m, rad")
        if self.start_prior is not None:
            check_numbers(self, "start_prior", 4, what="finite numbers (x_min, y_min, x_max, y_max) or None",
                          unit="m")
            x0, y0, x1, y1 = self.start_prior
            if not (x0 < x1 and y0 < y1):
                fail(self, "start_prior", "(x_min, y_min, x_max, y_max) with x_min < x_max and y_min < y_max (m)")
        check_number(self, "time_limit_factor", low=1.0, high=100.0)
        check_number(self, "time_limit_margin", low=0.0, high=3600.0, unit="s")
        for name in ("progress_weight", "collision_penalty", "success_bonus"):
            check_number(self, name, low=0.0, high=1e6)


@dataclass(frozen=True)
class ClutterConfig:
    """Unmapped obstacles: boxes (chairs, carts) dropped in the free space, not on the robot's map.

    Attributes:
        count: how many.
    """

    count: int = 2

    def __post_init__(self) -> None:
        check_integer(self, "count", low=0, high=20)


def _approach_lidar() -> LidarConfig:
    # 360 beams (1 degree): what a navigation stack uses of the NAV350's 0.25-degree contour.
    return LidarConfig(num_beams=360)


@dataclass(frozen=True)
class ApproachConfig:
    """Every setting of Approach-v0, one part per dataclass; the defaults are the env's."""

    task: ApproachTaskConfig = field(default_factory=ApproachTaskConfig)
    base: BaseConfig = field(default_factory=BaseConfig)
    lidar: LidarConfig = field(default_factory=_approach_lidar)
    reflectors: ReflectorSensorConfig = field(default_factory=ReflectorSensorConfig)
    odometry: OdometryConfig = field(default_factory=OdometryConfig)
    people: PeopleConfig = field(default_factory=PeopleConfig)
    clutter: ClutterConfig = field(default_factory=ClutterConfig)
    map: MapConfig = field(default_factory=MapConfig)
    render: RenderConfig = field(default_factory=RenderConfig)


#: The env's keyword arguments: each names one field of one part of :class:`ApproachConfig`.
KWARGS = KwargTable("ApproachEnv", ApproachConfig, {
    **BASE_SENSING_KWARGS,
    "control_dt": ("task", "control_dt"),
    "map_source": ("map", "source"),
    "map_seed": ("map", "seed"),
    "landmark_survey_std": ("map", "landmark_survey_std"),
    "num_people": ("people", "count"),
    "people_speed_range": ("people", "speed_range"),
    "num_obstacles": ("clutter", "count"),
    "position_tolerance": ("task", "position_tolerance"),
    "heading_tolerance": ("task", "heading_tolerance"),
    "settle_steps": ("task", "settle_steps"),
    "start": ("task", "start"),
    "goal": ("task", "goal"),
    "start_prior": ("task", "start_prior"),
    "time_limit_factor": ("task", "time_limit_factor"),
    "render_size": ("render", "size"),
    "render_camera": ("render", "camera"),
})

#: The values of ``info["collision"]``.
COLLISION_KINDS = ("none", "static", "person")


class ApproachEnv(MobimanipEnv):
    """Navigation from the corridor to the work area among walking people (paper Sec. 4.2.2, Fig. 8).

    ## Description
    The robot starts at an unknown pose in the scenario's ``approach_start_region`` (the paper's corridor,
    which has no reflectors) and must stop at a goal pose in the ``work_area``, where Localization-v0's
    precise docking takes over. It is not told its start pose, only a coarse prior (a box, any heading), so
    it must localize globally on the scan. People walk about at 0.8-1.4 m/s between random points of the free
    space; they block the lidar, occlude reflector posts, step aside for each other and for the robot, and
    count as collisions if touched. Boxes (chairs, carts) that are not on the robot's map stand in the way.

    ## Action Space
    ``Box([-v_max, -w_max], [v_max, w_max], float32)``: the base twist ``(v, omega)`` in m/s and rad/s (base
    frame). Actions outside the box are clipped to it; NaN or infinite actions raise ``ValueError``.

    ## Observation Space
    A ``Dict``:

    * ``lidar`` ``(lidar_beams,)`` float32: ranges in metres, beam ``k`` at bearing ``-pi + k * 2pi/lidar_beams``
      in the base frame; no return reads ``lidar_range_max`` (geometry in ``prior_knowledge()["lidar"]``).
    * ``reflectors`` ``(16, 2)`` float32 and ``reflector_mask`` ``(16,)``: the visible posts' ``(range m,
      bearing rad)``, without ids (as in Localization-v0).
    * ``odometry`` ``(3,)`` float32: wheel-odometry pose ``(x, y, theta)`` in the odom frame (zero at reset).
    * ``goal`` ``(3,)`` float32: the goal pose in the map frame.
    * ``start_prior`` ``(4,)`` float32: ``(x_min, y_min, x_max, y_max)``, map frame, m: the box the start lies
      in (any heading), constant through the episode.

    ## Rewards
    ``progress_weight`` x the decrease of the geodesic distance to the goal (m, on the map of walls, furniture
    and the episode's unmapped boxes inflated by the chassis' circumscribed radius), ``-collision_penalty`` on
    a collision, ``+success_bonus`` on success.

    ## Starting State
    Start uniform in ``approach_start_region``, goal uniform in ``work_area``, both with uniform heading and room
    to turn on the spot (the chassis' circumscribed circle plus 0.1 m). The unmapped boxes are dropped at
    random in the free space, never where they would cut every path from the start to the goal. People start
    at random free places at least 1 m from the robot's start and goal.

    ## Episode End
    Terminated on success (the robot has been still, ``|v| <= 0.002`` m/s and ``|omega| <= 0.005`` rad/s
    commanded, for ``settle_steps`` steps within ``position_tolerance`` and ``heading_tolerance`` of the goal)
    or on a collision (static or person). Truncated after ``time_limit_factor * shortest_path_length /
    max_linear_speed + time_limit_margin`` seconds (and by the registration's ``TimeLimit`` of 4000 steps).

    ## Arguments
    ``render_mode`` and ``scenario`` (a scenario YAML path; None for the paper's lobby), then keywords that map by
    name onto the fields of :class:`ApproachConfig`'s parts: :class:`ApproachTaskConfig` (``task``),
    :class:`~mobimanip.envs.config.BaseConfig` (``base``), :class:`~mobimanip.envs.config.LidarConfig` (``lidar``;
    360 beams by default), :class:`~mobimanip.envs.config.ReflectorSensorConfig` (``reflectors``),
    :class:`~mobimanip.envs.config.OdometryConfig` (``odometry``), :class:`~mobimanip.envs.config.PeopleConfig`
    (``people``),
    :class:`ClutterConfig` (``clutter``) and :class:`~mobimanip.envs.config.RenderConfig` (``render``). An
    unknown keyword raises ``ValueError``.

    {kwargs_table}

    ## Info
    ``is_success``; ``collision`` (``"none"``, ``"static"`` or ``"person"``); ``path_length`` (m driven so far);
    ``shortest_path_length`` (m, geodesic start-goal on the inflated map, taut); ``spl`` (success weighted by
    path length: ``is_success * shortest / max(path, shortest)``); ``time_to_goal`` (s: the episode time at
    success, else the time so far); ``min_person_distance`` (m, the smallest gap between the chassis and a
    person so far; the lidar's range when there are no people); ``true_pose``; ``position_error`` (m);
    ``heading_error`` (rad); ``time`` (s). For evaluation only.

    ## Version History
    * v0: initial release.
    * v1: ``realism="paper"``, the paper's world of docs/realism.md.
    """

    kwargs_table: ClassVar[KwargTable] = KWARGS

    drives_base: ClassVar[bool] = True

    def __init__(self, render_mode: str | None = None, scenario: str | Path | None = None, realism: str = "ideal",
                 **kwargs: Any) -> None:
        """
        Args:
            render_mode: ``"rgb_array"``, ``"human"`` or None.
            scenario: scenario YAML path; None for the paper's lobby.
            realism: ``"ideal"`` (the v0 worlds) or ``"paper"`` (the v1 worlds: the imperfections of
                :mod:`mobimanip.envs.realism`, under any keyword given here).
            **kwargs: the keywords of the class docstring's table, or whole parts.

        Raises:
            ValueError: for an unknown keyword, a bad value, or a ``start_prior`` that does not contain the starts.
        """
        self.realism = realism
        self.config: ApproachConfig = self.kwargs_table.build(with_realism(APPROACH_REALISM, realism, kwargs))
        super().__init__(render_mode, scenario, self.config.base, self.config.render)
        try:
            self._configure(self.config)
        except BaseException:
            self.close()
            raise

    def _configure(self, config: ApproachConfig) -> None:
        task, sc = config.task, self.scenario
        self.task = task
        self.control_dt = task.control_dt
        self._configure_map(config.map)
        self.sensing = BaseSensing(self.sim, sc, self.robot, self.world.reflector_positions, config.lidar,
                                   config.reflectors, config.odometry, task.control_dt)
        self.start_region: Region = sc.approach_start_region
        self.fixed_start = None if task.start is None else np.asarray(task.start, float)
        self.fixed_goal = None if task.goal is None else np.asarray(task.goal, float)
        self.start_prior = self._check_prior(task.start_prior)
        self.radius = robot_model.CHASSIS_RADIUS
        # The free space at the map's resolution: what people avoid and where geodesic distances are taken.
        self.static_grid = rasterize(sc, MAP_RESOLUTION)
        self.crowd = Crowd(self.sim, self.static_grid, config.people.count, regions=sc.people_regions,
                           speed_range=config.people.speed_range)
        self.clutter = Clutter(self.sim, self.static_grid, config.clutter.count)

        v_max, w_max = self.robot.max_linear_speed, self.robot.max_angular_speed
        self.action_space = spaces.Box(np.array([-v_max, -w_max], np.float32),
                                       np.array([v_max, w_max], np.float32), dtype=np.float32)
        sensors, pose_box = self.sensing.observation_spaces(sc)
        prior_box = spaces.Box(np.r_[pose_box.low[:2], pose_box.low[:2]], np.r_[pose_box.high[:2], pose_box.high[:2]],
                               dtype=np.float32)
        self.observation_space = spaces.Dict({**sensors, "goal": pose_box, "start_prior": prior_box})
        self._snapshot()
        self.goal = np.zeros(3)
        self.time = 0.0
        self.time_limit = 0.0
        self._collision = "none"
        self._success = False
        self.path_length = 0.0
        self.shortest_path_length = 0.0
        self.min_person_distance = self.sensing.lidar.range_max
        self._still_steps = 0
        self._geodesic: GeodesicField | None = None

    def _check_prior(self, prior: tuple[float, float, float, float] | None) -> np.ndarray:
        """The prior box as an array, checked to contain every start the env can draw."""
        region = self.start_region
        if prior is None:
            return np.array([*region.low, *region.high], float)
        box = np.asarray(prior, float)
        if self.fixed_start is not None:
            x, y = self.fixed_start[:2]
            if not (box[0] <= x <= box[2] and box[1] <= y <= box[3]):
                raise ValueError(f"ApproachEnv: start_prior {tuple(prior)} excludes the fixed start ({x:g}, {y:g}); "
                                 f"the prior must contain the true start")
        elif not (box[0] <= region.low[0] and box[1] <= region.low[1] and region.high[0] <= box[2]
                  and region.high[1] <= box[3]):
            raise ValueError(f"ApproachEnv: start_prior {tuple(prior)} does not contain the start region "
                             f"{(*region.low, *region.high)} of {self.scenario.source}; the prior must contain "
                             f"every start the env draws")
        return box

    def _prior_in_map(self) -> np.ndarray:
        """The prior box in the map frame: the box around the world box's corners carried into it."""
        x0, y0, x1, y1 = self.start_prior
        corners = np.array([self.to_map(np.array([x, y, 0.0]))[:2] for x in (x0, x1) for y in (y0, y1)])
        return np.r_[corners.min(axis=0), corners.max(axis=0)]

    def lidar_info(self) -> LidarInfo:
        """The scanner's geometry as a real robot's driver publishes it (beams, range, mounting in base_link)."""
        return self.sensing.lidar_info()

    def prior_knowledge(self) -> dict[str, Path]:
        """The base class's files (map, landmarks, URDF) plus ``lidar``: the scanner's published geometry."""
        files = super().prior_knowledge()
        path = self._files_dir() / "lidar.yaml"
        if not path.is_file():
            write_lidar_info(self.lidar_info(), path)
        files["lidar"] = path
        return files

    # -- sampling -------------------------------------------------------------------------------
    def _sample_ends(self) -> tuple[np.ndarray, np.ndarray]:
        """Start and goal poses with room to turn on the spot (ground-truth grid)."""
        clearance, turn = self.world.collision_clearance, self.radius + TURN_MARGIN
        sc = self.scenario
        for _ in range(2000):
            start = self.fixed_start if self.fixed_start is not None else uniform_pose(self.start_region,
                                                                                      self.np_random)
            goal = self.fixed_goal if self.fixed_goal is not None else uniform_pose(sc.work_area, self.np_random)
            fixed = self.fixed_start is not None and self.fixed_goal is not None
            if fixed or (clear_disc(clearance, start, turn) and clear_disc(clearance, goal, turn)):
                return start.copy(), goal.copy()
        raise RuntimeError(f"{sc.source}: found no start and goal with room to turn in 2000 draws; check "
                           f"approach_start_region and work_area")

    def _place_clutter(self, start: np.ndarray, goal: np.ndarray) -> GeodesicField:
        """Drop the unmapped boxes; returns the geodesic field to the goal on the map with them."""
        keep = self.radius + TURN_MARGIN + 0.3

        def allowed(box: Box) -> bool:
            reach = keep + math.hypot(*box.extent)
            return all(math.hypot(box.center[0] - p[0], box.center[1] - p[1]) > reach for p in (start, goal))

        for _ in range(50):
            self.clutter.reset(self.np_random, allowed)
            self._free_space = with_boxes(self.static_grid, self.clutter.boxes)
            field_ = GeodesicMap(self._free_space, self.radius + GEODESIC_MARGIN).distance_field(goal[:2])
            if math.isfinite(field_.length(start[:2])):
                self._episode_grid = with_boxes(self.world.collision_grid, self.clutter.boxes)
                slack = self.world.collision_clearance.slack  # a box's cells: centres in it, squares a diagonal out
                self._box_discs = [(b.center[0], b.center[1], math.hypot(b.size[0] / 2, b.size[1] / 2) + slack)
                                   for b in self.clutter.boxes]
                return field_
        raise RuntimeError(f"{self.scenario.source}: no placement of {len(self.clutter.boxes)} boxes in 50 draws "
                           f"leaves a path from {start[:2]} to {goal[:2]}")

    # -- gym API --------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        self._restore()
        start, self.goal = self._sample_ends()
        self._geodesic = self._place_clutter(start, self.goal)
        self.robot.set_pose(start)
        self.robot.calibrate_wheels(self.np_random)
        self.sensing.reset()
        person_clear = PEOPLE_KEEP_CLEAR + self.radius
        self.crowd.reset(self.np_random, keep_clear=[(tuple(start[:2]), person_clear),
                                                     (tuple(self.goal[:2]), person_clear)],
                         free_space=self._free_space)
        taut = self._geodesic.taut_path(start[:2], self.radius)
        self.shortest_path_length = float(polyline_length(taut))
        self.time_limit = (self.task.time_limit_factor * self.shortest_path_length / self.robot.max_linear_speed
                           + self.task.time_limit_margin)
        self.time = 0.0
        self.path_length = 0.0
        self._still_steps = 0
        self._collision = "none"
        self._success = False
        self.min_person_distance = self.sensing.lidar.range_max
        self._update_person_distance()
        self._distance = self._geodesic_distance()
        self._goal_f32 = self.to_map(self.goal, taught=True).astype(np.float32)  # the map frame: as taught there
        self._prior_f32 = self._prior_in_map().astype(np.float32)
        return self._observe(), self._info()

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        return self.step_checked(validate_action(action, self.action_space))

    def step_checked(self, command: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """:meth:`step` with a twist ``(v m/s, omega rad/s)`` already checked and clipped into ``action_space`` (by
        ``validate_action``; MobilePick checks its whole action once)."""
        dt = self.control_dt
        before = self.robot.pose.copy()
        encoder_before = self.robot.encoder_pose
        self.robot.drive(command, dt, self.np_random)
        # The outline only where a disc bound leaves the question open (seldom): see _clear_of_obstacles.
        footprint: np.ndarray | None = None
        static_hit = False
        if not self._clear_of_obstacles():
            footprint = self.robot.footprint()
            static_hit = points_in_obstacle(self._episode_grid, footprint)
        if static_hit:
            self._collision = "static"
        elif self._person_gap_bound() <= 0.0:
            footprint = self.robot.footprint() if footprint is None else footprint
            if self.crowd.touches(footprint):
                self._collision = "person"
        if self._collision != "none":  # the bumper stops the robot where it touched
            self.robot.bump_back(before)
            footprint = None
        pose = self.robot.pose
        self.path_length += math.hypot(pose[0] - before[0], pose[1] - before[1])
        self.sensing.odometry.update(encoder_before, self.robot.encoder_pose, self.np_random)
        self.crowd.step(dt, self.np_random, pose[:2], self.robot.ground_velocity, self.radius)
        self.time += dt
        self._update_person_distance(footprint)
        obs = self._observe()
        still = is_still(command)
        pos_err, head_err = self._errors()
        inside = pos_err < self.task.position_tolerance and head_err < self.task.heading_tolerance
        self._still_steps = self._still_steps + 1 if (still and inside) else 0
        self._success = self._collision == "none" and self._still_steps >= self.task.settle_steps
        distance = self._geodesic_distance()
        reward = self.task.progress_weight * (self._distance - distance)
        self._distance = distance
        reward += self.task.success_bonus if self._success else 0.0
        reward -= self.task.collision_penalty if self._collision != "none" else 0.0
        terminated = self._success or self._collision != "none"
        truncated = not terminated and self.time >= self.time_limit - 1e-9
        return obs, float(reward), terminated, truncated, self._info((pos_err, head_err))

    def raw_step_calls(self, poses: np.ndarray | None = None) -> Any:
        """What simulating the world costs per step, with precomputed inputs: place the base, walk the people (their
        motion model and bodies: the people are simulated kinematically, as pybullet simulates TrackGrasp-v0's
        physics) and cast one batched scan.

        ``mobimanip bench`` times it to get the simulator's limit on this env's step rate; ``poses`` ``(k, 3)`` (map
        frame) are cycled through (default: the current pose). It walks the env's own people on (a bench resets
        the env afterwards).
        """
        from mobimanip.sim.client import RAY_GROUP

        lidar = self.sensing.lidar
        next_inputs = self.sensing.scan_replay(self.robot.pose if poses is None else poses)
        rng = np.random.default_rng(0)
        dt, radius, still = self.control_dt, self.radius, (0.0, 0.0)

        def call() -> None:
            position, quaternion, ray_from, ray_to = next_inputs()
            self.sim.set_base_pose("robot", position, quaternion)
            self.crowd.step(dt, rng, position[:2], still, radius)
            self.sim.raw_ray_test(ray_from, ray_to, RAY_GROUP, lidar.num_threads)

        return call

    # -- helpers ----------------------------------------------------------------------------------
    def _geodesic_distance(self) -> float:
        """Geodesic distance from the robot to the goal on the inflated map with the unmapped boxes, m."""
        value = self._geodesic.lookup(float(self.robot.pose[0]), float(self.robot.pose[1]))
        return value if math.isfinite(value) else self._distance

    def _update_person_distance(self, footprint: np.ndarray | None = None) -> None:
        # The exact gap only where it could be a new minimum: the bound says no otherwise.
        if self.crowd.count and self._person_gap_bound() < self.min_person_distance:
            gap = float(self.crowd.distance_to(self.robot.footprint() if footprint is None else footprint))
            self.min_person_distance = min(self.min_person_distance, max(gap, 0.0))

    def _clear_of_obstacles(self) -> bool:
        """Whether the disc that holds the footprint is, for sure, clear of the walls and the unmapped boxes, so that
        no outline point can lie in an obstacle cell (the exact test, :func:`points_in_obstacle`, is then skipped:
        the same answer at a fraction of the cost)."""
        x, y = float(self.robot.pose[0]), float(self.robot.pose[1])
        reach = self.robot.footprint_radius + BOUND_MARGIN
        if self.world.collision_clearance.clearance_of_point(x, y) <= reach:
            return False
        return all(math.hypot(x - bx, y - by) - r > reach for bx, by, r in self._box_discs)

    def _person_gap_bound(self) -> float:
        """A lower bound on the footprint's distance to the nearest person's disc, m (:meth:`Crowd.distance_to`): the
        nearest centre's distance less the person's radius, the footprint's and a rounding margin."""
        pose = self.robot.pose
        return (self.crowd.centre_distance(float(pose[0]), float(pose[1])) - self.crowd.radius
                - self.robot.footprint_radius - BOUND_MARGIN)

    def _errors(self) -> tuple[float, float]:
        """True ``(position error m, heading error rad)`` of the robot against the goal."""
        return pose_errors(self.robot.pose, self.goal)

    def _observe(self) -> dict[str, np.ndarray]:
        return {**self.sensing.observe(self.time, self.np_random), "goal": self._goal_f32.copy(),
                "start_prior": self._prior_f32.copy()}

    def _info(self, errors: tuple[float, float] | None = None) -> dict[str, Any]:
        pos_err, head_err = self._errors() if errors is None else errors
        pose = self.robot.pose
        shortest = self.shortest_path_length
        spl = shortest / max(self.path_length, shortest) if self._success and shortest > 0 else float(self._success)
        return {
            "is_success": bool(self._success),
            "collision": self._collision,
            "path_length": self.path_length,
            "shortest_path_length": shortest,
            "spl": float(spl),
            "time_to_goal": self.time,
            "min_person_distance": self.min_person_distance,
            "true_pose": (float(pose[0]), float(pose[1]), float(pose[2])),
            "position_error": pos_err,
            "heading_error": head_err,
            "time": self.time,
        }


document_kwargs(ApproachEnv, KWARGS)
