"""``mobimanip/Localization-v0``: drive to a target pose in the work area and stop there, precisely."""

from __future__ import annotations

import math
from collections.abc import Callable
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
from mobimanip.envs.realism import LOCALIZATION_REALISM, with_realism
from mobimanip.geometry import wrap_angle
from mobimanip.lidar_info import LidarInfo, write_lidar_info
from mobimanip.maps.clearance import ClearanceMap
from mobimanip.sim.crowd import PEOPLE_KEEP_CLEAR, Crowd
from mobimanip.sim.world import rasterize


@dataclass(frozen=True)
class LocalizationTaskConfig:
    """The docking task of Localization-v0.

    Attributes:
        control_dt: seconds per env step (0.125 s = one NAV350 scan at 8 Hz).
        initial_pose_std: std of the ``initial_pose`` guess ``(m, m, rad)``.
        position_tolerance: success bound on the true position error, m (Table 2: 1.1 cm).
        heading_tolerance: success bound on the true heading error, rad (1 degree).
        settle_steps: consecutive still steps that end the episode.
        start: fixed start pose ``(x, y, theta)`` (map frame, m and rad) or None for random.
        target: fixed target pose ``(x, y, theta)`` or None for random.
        distance_range: ``(min, max)`` start-target distance of random starts, m.
        kidnap: ``(time_s, x, y, theta)``: at that episode time the robot is carried to that map-frame pose;
            odometry does not see it (the kidnapped-robot problem). None: never.
    """

    control_dt: float = 0.125
    initial_pose_std: tuple[float, float, float] = (0.10, 0.10, 0.05)
    position_tolerance: float = 0.011
    heading_tolerance: float = math.radians(1.0)
    settle_steps: int = 4
    start: tuple[float, float, float] | None = None
    target: tuple[float, float, float] | None = None
    distance_range: tuple[float, float] = (1.5, 8.0)
    kidnap: tuple[float, float, float, float] | None = None

    def __post_init__(self) -> None:
        check_number(self, "control_dt", low=0.0, low_open=True, high=10.0, unit="s")
        check_numbers(self, "initial_pose_std", 3, low=0.0, what="non-negative numbers (m, m, rad)")
        check_number(self, "position_tolerance", low=0.0, low_open=True, unit="m")
        check_number(self, "heading_tolerance", low=0.0, low_open=True, unit="rad")
        check_integer(self, "settle_steps", low=1, high=100_000)
        for name in ("start", "target"):
            if getattr(self, name) is not None:
                check_numbers(self, name, 3, what="finite numbers: a pose (x, y, theta) or None", unit="m, m, rad")
        check_numbers(self, "distance_range", 2, low=0.0, what="numbers (min, max) with 0 <= min < max", unit="m")
        if not self.distance_range[0] < self.distance_range[1]:
            fail(self, "distance_range", "(min, max) with 0 <= min < max (m)")
        if self.kidnap is not None:
            check_numbers(self, "kidnap", 4, what="finite numbers (time_s, x, y, theta) or None")
            if self.kidnap[0] < 0:
                fail(self, "kidnap", "(time_s, x, y, theta) with time_s >= 0, or None")


@dataclass(frozen=True)
class LocalizationConfig:
    """Every setting of Localization-v0, one part per dataclass; the defaults are the env's."""

    task: LocalizationTaskConfig = field(default_factory=LocalizationTaskConfig)
    base: BaseConfig = field(default_factory=BaseConfig)
    lidar: LidarConfig = field(default_factory=LidarConfig)
    reflectors: ReflectorSensorConfig = field(default_factory=ReflectorSensorConfig)
    odometry: OdometryConfig = field(default_factory=OdometryConfig)
    people: PeopleConfig = field(default_factory=lambda: PeopleConfig(count=0))
    map: MapConfig = field(default_factory=MapConfig)
    render: RenderConfig = field(default_factory=RenderConfig)


#: The env's keyword arguments: each names one field of one part of :class:`LocalizationConfig`.
KWARGS = KwargTable("LocalizationEnv", LocalizationConfig, {
    **BASE_SENSING_KWARGS,
    "control_dt": ("task", "control_dt"),
    "reflector_blackouts": ("reflectors", "blackouts"),
    "initial_pose_std": ("task", "initial_pose_std"),
    "position_tolerance": ("task", "position_tolerance"),
    "heading_tolerance": ("task", "heading_tolerance"),
    "settle_steps": ("task", "settle_steps"),
    "start": ("task", "start"),
    "target": ("task", "target"),
    "distance_range": ("task", "distance_range"),
    "kidnap": ("task", "kidnap"),
    "map_source": ("map", "source"),
    "map_seed": ("map", "seed"),
    "landmark_survey_std": ("map", "landmark_survey_std"),
    "num_people": ("people", "count"),
    "people_speed_range": ("people", "speed_range"),
    "render_size": ("render", "size"),
    "render_camera": ("render", "camera"),
})

#: Clearance kept around the chassis' turning circle at the start and the target of random tasks, metres.
TURN_MARGIN = 0.10


class LocalizationEnv(MobimanipEnv):
    """Precise navigation to a target pose on onboard sensing (paper Sec. 3.1 and 4.3.1).

    ## Description
    The robot starts at a random pose in the lobby and must drive to a target pose in the work area and
    stop there. Success is the paper's criterion (Sec. 4.3.1, Table 2): the TRUE final position error is
    below 1.1 cm and the heading error below 1 degree. The robot declares arrival by stopping.

    ## Action Space
    ``Box([-v_max, -w_max], [v_max, w_max], float32)``: the base twist ``(v, omega)`` in m/s and rad/s
    (base frame). Actions outside the box are clipped to it; NaN or infinite actions raise ``ValueError``.
    The executed twist is ramped under the acceleration limits and perturbed by wheel slip.

    ## Observation Space
    A ``Dict``:

    * ``lidar`` ``(lidar_beams,)`` float32: NAV350-like ranges in metres, beam ``k`` at bearing
      ``-pi + k * 2pi/lidar_beams`` in the base frame; no return reads ``lidar_range_max``. The scanner's
      geometry is published in ``prior_knowledge()["lidar"]`` (:mod:`mobimanip.lidar_info`).
    * ``reflectors`` ``(16, 2)`` float32: ``(range m, bearing rad)`` of the visible reflector posts,
      sorted by bearing, without ids; rows beyond ``reflector_mask`` are zero.
    * ``reflector_mask`` ``(16,)`` MultiBinary: which rows of ``reflectors`` are valid.
    * ``odometry`` ``(3,)`` float32: wheel-odometry pose ``(x, y, theta)`` in the odom frame (zero at reset).
    * ``initial_pose`` ``(3,)`` float32: a noisy guess of the start pose in the map frame (what an operator
      gives AMCL), constant through the episode.
    * ``target`` ``(3,)`` float32: the target pose in the map frame.

    ## Rewards
    Progress: the decrease of the true position error (m) plus 0.1 x the decrease of the heading error
    (rad), minus 0.001 per step; +1 when the episode ends in success; -1 on a collision.

    ## Starting State
    Target uniform in the scenario's ``work_area`` with uniform heading; start uniform in its
    ``start_region`` with uniform heading, 1.5-8 m from the target, with room to turn on the spot at both
    ends (the chassis' circumscribed circle plus 0.1 m free of obstacles) and a straight corridor of the
    chassis' width between. Both can be fixed with ``start`` / ``target``.

    ## Episode End
    Terminated when the robot has been still (commanded ``|v| <= 0.002`` m/s and ``|omega| <= 0.005``
    rad/s) for ``settle_steps`` consecutive steps, or on a collision. Truncated by the ``TimeLimit`` of the
    registration (800 steps = 100 s).

    ## Arguments
    ``render_mode`` (``"rgb_array"``, ``"human"`` or None) and ``scenario`` (a scenario YAML path; None for the
    paper's lobby), then keywords that map by name onto the fields of :class:`LocalizationConfig`'s parts:
    :class:`LocalizationTaskConfig` (``task``), :class:`~mobimanip.envs.config.BaseConfig` (``base``),
    :class:`~mobimanip.envs.config.LidarConfig` (``lidar``), :class:`~mobimanip.envs.config.ReflectorSensorConfig`
    (``reflectors``), :class:`~mobimanip.envs.config.OdometryConfig` (``odometry``) and
    :class:`~mobimanip.envs.config.RenderConfig` (``render``), whose docstrings give the meaning and units. A
    part's name takes a whole dataclass or a mapping of its fields (``lidar={"range_max": 8.0}``). Noise
    parameters default to the sensors' data sheets. An unknown keyword raises ``ValueError``.

    {kwargs_table}

    ## Info
    ``is_success``, ``true_pose`` (x, y, theta) map frame, ``position_error`` (m), ``heading_error``
    (rad), ``collision``, ``reflectors_visible``, ``time`` (s). For evaluation only.

    ## Version History
    * v0: initial release.
    * v1: ``realism="paper"``, the paper's world of docs/realism.md.
    """

    #: The keyword table: every flat kwarg and config part this env takes, by name.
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
            **kwargs: the keywords of the class docstring's table, or whole parts (``lidar=LidarConfig(...)``).

        Raises:
            ValueError: for an unknown keyword (naming the closest valid one) or a bad value (naming the keyword,
                its config field, the value and what was expected).
        """
        self.realism = realism
        self.config: LocalizationConfig = self.kwargs_table.build(with_realism(LOCALIZATION_REALISM, realism, kwargs))
        super().__init__(render_mode, scenario, self.config.base, self.config.render)
        try:
            self._configure(self.config)
        except BaseException:
            self.close()
            raise

    def _configure(self, config: LocalizationConfig) -> None:
        task = config.task
        self._configure_map(config.map)
        self.control_dt = task.control_dt
        self.sensing = BaseSensing(self.sim, self.scenario, self.robot, self.world.reflector_positions, config.lidar,
                                   config.reflectors, config.odometry, task.control_dt)
        self.lidar, self.reflector_sensor, self.odometry = (self.sensing.lidar, self.sensing.reflector_sensor,
                                                            self.sensing.odometry)
        self.initial_pose_std = np.asarray(task.initial_pose_std, dtype=float)
        self.position_tolerance, self.heading_tolerance = task.position_tolerance, task.heading_tolerance
        self.settle_steps = task.settle_steps
        self.fixed_start = self._pose_or_none(task.start)
        self.fixed_target = self._pose_or_none(task.target)
        self.distance_range = task.distance_range
        self.kidnap = task.kidnap
        # Passers-by (none in v0): they block the scan, occlude the posts and end the episode if touched.
        self.crowd = Crowd(self.sim, rasterize(self.scenario, MAP_RESOLUTION), config.people.count,
                           regions=self.scenario.people_regions, speed_range=config.people.speed_range) \
            if config.people.count else None
        self.radius = robot_model.CHASSIS_RADIUS

        v_max, w_max = self.robot.max_linear_speed, self.robot.max_angular_speed
        self.action_space = spaces.Box(np.array([-v_max, -w_max], np.float32),
                                       np.array([v_max, w_max], np.float32), dtype=np.float32)
        sensors, pose_box = self.sensing.observation_spaces(self.scenario)
        self.observation_space = spaces.Dict({**sensors, "initial_pose": pose_box, "target": pose_box})
        self._snapshot()
        self.target = np.zeros(3)
        self._target_map = np.zeros(3)
        self.initial_pose_guess = np.zeros(3)
        self.time = 0.0
        self._still_steps = 0
        self._last_obs: dict[str, np.ndarray] | None = None

    @staticmethod
    def _pose_or_none(pose: tuple[float, float, float] | None) -> np.ndarray | None:
        return None if pose is None else np.asarray(pose, dtype=float)

    def lidar_info(self) -> LidarInfo:
        """The scanner's geometry as a real robot's driver publishes it (beams, range, mounting in base_link)."""
        return self.sensing.lidar_info()

    def prior_knowledge(self) -> dict[str, Path]:
        """The base class's files plus ``lidar``: the scanner's published geometry (:mod:`mobimanip.lidar_info`)."""
        files = super().prior_knowledge()
        path = self._files_dir() / "lidar.yaml"
        if not path.is_file():
            write_lidar_info(self.lidar_info(), path)
        files["lidar"] = path
        return files

    # -- sampling -------------------------------------------------------------------------------
    @property
    def _world_clearance(self) -> ClearanceMap:
        """Clearance on the ground-truth collision grid (the one that decides ``info["collision"]``)."""
        return self.world.collision_clearance

    def _path_is_clear(self, start: np.ndarray, target: np.ndarray) -> bool:
        """Room to turn on the spot at both ends and a straight corridor of the robot's width between.

        Turning on the spot sweeps the disc of the chassis' circumscribed radius (not its footprint), kept
        with a margin of :data:`TURN_MARGIN`; driving straight sweeps a corridor of its half width.
        """
        radius, half_width = robot_model.CHASSIS_RADIUS, robot_model.CHASSIS_HALF_WIDTH
        turn_radius = radius + TURN_MARGIN
        clearance = self._world_clearance
        if not (clear_disc(clearance, start[:2], turn_radius) and clear_disc(clearance, target[:2], turn_radius)):
            return False
        return self._world_clearance.segment_clearance(start[:2], target[:2]) >= half_width

    def _sample_task(self) -> tuple[np.ndarray, np.ndarray]:
        sc = self.scenario
        for _ in range(2000):
            target = self.fixed_target if self.fixed_target is not None else uniform_pose(sc.work_area, self.np_random)
            start = self.fixed_start if self.fixed_start is not None else uniform_pose(sc.start_region, self.np_random)
            distance = float(np.hypot(*(target[:2] - start[:2])))
            fixed = self.fixed_start is not None and self.fixed_target is not None
            if fixed or (self.distance_range[0] <= distance <= self.distance_range[1]
                         and self._path_is_clear(start, target)):
                return start.copy(), target.copy()
        raise RuntimeError(f"{sc.source}: found no collision-free start/target pair in 2000 draws; check "
                           f"start_region, work_area and distance_range={self.distance_range}")

    # -- gym API --------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        self._restore()
        start, self.target = self._sample_task()
        self.robot.set_pose(start)
        self.robot.calibrate_wheels(self.np_random)
        self.sensing.reset()
        noise = self.np_random.normal(0.0, 1.0, 3) * self.initial_pose_std
        start_map = self.to_map(start)  # the map frame: the world's, or a built map's
        guess = np.r_[start_map[:2] + noise[:2], wrap_angle(start_map[2] + noise[2])]
        self._target_map = self.to_map(self.target, taught=True)
        box = self.observation_space["initial_pose"]
        self.initial_pose_guess = np.clip(guess, box.low, box.high)
        self.time = 0.0
        self._still_steps = 0
        self._collided = False
        if self.crowd is not None:
            clear = PEOPLE_KEEP_CLEAR + self.radius
            self.crowd.reset(self.np_random, keep_clear=[(tuple(start[:2]), clear), (tuple(self.target[:2]), clear)])
        obs = self._observe()
        self._last_errors = self._errors()
        return obs, self._info(success=False)

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        command = validate_action(action, self.action_space)
        before = self.robot.pose.copy()
        encoder_before = self.robot.encoder_pose
        err_before = self._last_errors
        self.robot.drive(command, self.control_dt, self.np_random)
        footprint = self.robot.footprint()
        collided = self.world.footprint_collides(footprint) or (self.crowd is not None
                                                                 and self.crowd.touches(footprint))
        if collided:  # the bumper stops the robot where it touched
            self.robot.bump_back(before)
        self.odometry.update(encoder_before, self.robot.encoder_pose, self.np_random)
        if self.crowd is not None:
            self.crowd.step(self.control_dt, self.np_random, self.robot.pose[:2], self.robot.ground_velocity,
                            self.radius)
        self.time += self.control_dt
        if self.kidnap is not None and self.time - self.control_dt < self.kidnap[0] <= self.time:
            self.robot.set_pose(self.kidnap[1:])  # carried away: the wheels (odometry) see nothing
        still = is_still(command)
        self._still_steps = self._still_steps + 1 if still else 0
        obs = self._observe()
        pos_err, head_err = self._last_errors = self._errors()
        settled = self._still_steps >= self.settle_steps
        success = settled and pos_err < self.position_tolerance and head_err < self.heading_tolerance
        reward = (err_before[0] - pos_err) + 0.1 * (err_before[1] - head_err) - 0.001
        reward += 1.0 if success else 0.0
        reward -= 1.0 if collided else 0.0
        terminated = settled or collided
        return obs, float(reward), terminated, False, self._info(success, collided)

    def raw_step_calls(self, poses: np.ndarray | None = None) -> Callable[[], None]:
        """The simulator calls one step makes (place the base, one batched scan), with precomputed inputs.

        ``mobimanip bench`` times it to get the simulator's limit on this env's step rate. ``poses``
        ``(k, 3)`` (map frame) are cycled through so that the rays meet the scene as the env's do (one fixed
        pose would keep the same BVH nodes in cache); the default is the current pose.
        """
        from mobimanip.sim.client import RAY_GROUP

        next_inputs = self.sensing.scan_replay(self.robot.pose if poses is None else poses)

        rng = np.random.default_rng(0)

        def call() -> None:
            position, quaternion, ray_from, ray_to = next_inputs()
            self.sim.set_base_pose("robot", position, quaternion)
            if self.crowd is not None:  # people are simulated (kinematically), as in Approach-v0
                self.crowd.step(self.control_dt, rng, position[:2], (0.0, 0.0), self.radius)
            self.sim.raw_ray_test(ray_from, ray_to, RAY_GROUP, self.lidar.num_threads)

        return call

    # -- helpers ----------------------------------------------------------------------------------
    def _errors(self) -> tuple[float, float]:
        """True ``(position error m, heading error rad)`` of the robot against the target."""
        return pose_errors(self.robot.pose, self.target)

    def _observe(self) -> dict[str, np.ndarray]:
        obs = {**self.sensing.observe(self.time, self.np_random),
               "initial_pose": self.initial_pose_guess.astype(np.float32),
               "target": self._target_map.astype(np.float32)}
        self._last_obs = obs
        return obs

    def _info(self, success: bool, collided: bool = False) -> dict[str, Any]:
        pos_err, head_err = self._last_errors
        pose = self.robot.pose
        return {
            "is_success": bool(success),
            "true_pose": (float(pose[0]), float(pose[1]), float(pose[2])),
            "position_error": pos_err,
            "heading_error": head_err,
            "collision": bool(collided),
            "reflectors_visible": int(self._last_obs["reflector_mask"].sum()) if self._last_obs else 0,
            "time": self.time,
        }


document_kwargs(LocalizationEnv, KWARGS)
