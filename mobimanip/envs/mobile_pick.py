"""``mobimanip/MobilePick-v0``: the paper's whole task (Sec. 4.3.4, Table 4): from the corridor to the desk, dock,
find the named object, grasp it and lift it.

The env composes the two stage worlds it is made of rather than copying them: the lobby of
:class:`~mobimanip.envs.approach.ApproachEnv` (people, unmapped boxes, the lidar and reflector returns, the kinematic
base) while the robot drives, and the desk of :class:`~mobimanip.envs.track_grasp.TrackGraspEnv` (the arm's
physics, the wrist camera and the detector) once it has parked. Both worlds are the same scenario in the same world
frame; parking hands the lobby robot's true pose to the desk world (its ``base_pose`` reset option), as the real
robot's arm starts from wherever the base stopped.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.envs.registration import EnvSpec

from mobimanip.envs.approach import ApproachEnv
from mobimanip.envs.base import validate_action
from mobimanip.envs.base_sensing import pose_errors
from mobimanip.envs.config import KwargTable, RenderCamera, check_number, document_kwargs, fail
from mobimanip.envs.track_grasp import BASE_POSE_TOLERANCE, TrackGraspEnv
from mobimanip.geometry import compose

#: The stages of the task, in order: each has a boolean outcome and a time in ``info``.
STAGES = ("navigation", "localization", "detection", "grasp")

#: The observation entry that says which world acts: 0 while the base drives, 1 while it is parked.
PARKED_KEY = "parked"

#: Where the stage policies' envs come from: the stage, the env id's name (the version is this env's) and which
#: inner world it runs in.
STAGE_ENVS: dict[str, tuple[str, str]] = {
    "navigation": ("Approach", "base"),
    "docking": ("Localization", "base"),
    "grasp": ("TrackGrasp", "arm"),
}

#: ``render()``'s view while driving: from 7 m, 70 degrees down onto the robot (a chase camera behind it would stand
#: inside the corridor's walls).
OVERVIEW_CAMERA = RenderCamera(distance=7.0, yaw=0.0, pitch=-70.0, target=(1.0, 0.0, 0.0), fov=60.0)

#: Reward on the first accepted park (the base has docked where the arm reaches the desk).
PARK_BONUS = 5.0


@dataclass(frozen=True)
class MobilePickTaskConfig:
    """The integrated task of MobilePick-v0.

    Attributes:
        target: the object the operator names (one of the scenario's) or None: one drawn at every reset
            (``reset(options={"target_object": name})`` names it for one episode).
        time_limit: the episode is truncated after this long, s (the paper gives none; 4 minutes is about three
            times a successful run's time: Approach-v0's 41 s, docking's 17 s, the grasp's 5 s).
        pre_dock_distance: the navigation goal stands this far (m) before the docking target, facing the desk:
            far enough from the desk for the navigator's turning circle, inside the work area.
    """

    target: str | None = None
    time_limit: float = 240.0
    pre_dock_distance: float = 0.5

    def __post_init__(self) -> None:
        if self.target is not None and not (isinstance(self.target, str) and self.target):
            fail(self, "target", "an object name (a string) or None")
        check_number(self, "time_limit", low=1.0, high=3600.0, unit="s")
        check_number(self, "pre_dock_distance", low=0.0, high=5.0, unit="m")


@dataclass(frozen=True)
class StageWorldsConfig:
    """Keyword arguments handed by name to the two stage worlds (each validates its own, naming itself).

    Attributes:
        base: :class:`~mobimanip.envs.approach.ApproachEnv` keywords (``num_people``, ``lidar_beams``, ...);
            ``start``, ``goal`` and ``render_*`` are this env's.
        arm: :class:`~mobimanip.envs.track_grasp.TrackGraspEnv` keywords (``object_speed``, ``lighting``,
            ``detector``, ...); ``target`` and ``render_*`` are this env's.
    """

    base: Mapping[str, Any] = field(default_factory=dict)
    arm: Mapping[str, Any] = field(default_factory=lambda: {"obs_mode": "detection", "object_speed": 0.0})

    def __post_init__(self) -> None:
        for name, own in (("base", ("goal", "render_size", "render_camera")),
                          ("arm", ("target", "render_size", "render_camera"))):
            value = getattr(self, name)
            if not isinstance(value, Mapping):
                fail(self, name, "a mapping of keyword arguments")
            taken = sorted(set(value) & set(own))
            if taken:
                fail(self, name, f"a mapping without {taken} (this env sets them)")


@dataclass(frozen=True)
class MobilePickConfig:
    """Every setting of MobilePick-v0, one part per dataclass; the defaults are the env's."""

    task: MobilePickTaskConfig = field(default_factory=MobilePickTaskConfig)
    worlds: StageWorldsConfig = field(default_factory=StageWorldsConfig)


#: The env's own keywords; the ``worlds`` part forwards the rest by name (see :meth:`MobilePickEnv.__init__`).
KWARGS = KwargTable("MobilePickEnv", MobilePickConfig, {
    "target": ("task", "target"),
    "time_limit": ("task", "time_limit"),
    "pre_dock_distance": ("task", "pre_dock_distance"),
    "base_world": ("worlds", "base"),
    "arm_world": ("worlds", "arm"),
})

#: Shortcuts: keywords of a stage world that may be given to this env directly (they go into that world's
#: mapping, over its defaults).
WORLD_SHORTCUTS: dict[str, str] = {
    "num_people": "base", "num_obstacles": "base", "base_model": "base",
    "object_speed": "arm", "motion": "arm", "lighting": "arm", "detector": "arm", "detector_weights": "arm",
    "obs_mode": "arm", "camera_size": "arm",
}


def stage_observation(space: spaces.Dict, observation: Mapping[str, np.ndarray],
                      initial_pose: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """The part of a MobilePick ``observation`` that a stage policy sees, in its stage env's format.

    Args:
        space: the stage's observation space (``MobilePickEnv.stage_env(stage).observation_space``).
        observation: a MobilePick observation.
        initial_pose: for the docking stage (a space with ``initial_pose``): the pose guess its localizer starts
            from, map frame, as Localization-v0's ``initial_pose`` (the navigator's estimate where it stopped).

    Raises:
        ValueError: when the docking stage gets no ``initial_pose``.
    """
    if "initial_pose" not in space.spaces:
        return {k: observation[k] for k in space.spaces}
    if initial_pose is None:
        raise ValueError("the docking stage needs initial_pose: the pose estimate it starts from")
    box = space["initial_pose"]
    guess = np.clip(np.asarray(initial_pose, np.float32), box.low, box.high)
    return {**{k: observation[k] for k in space.spaces if k != "initial_pose"}, "initial_pose": guess}


class StageView(gym.Env):
    """What a stage policy is built from: one stage env's spaces, id, control settings and published files, without
    a simulator.

    ``mobimanip.policies.make(name, view)`` builds a navigator, a docking localizer or a grasp policy for one stage
    of MobilePick as it builds it for the stage's own env; :func:`stage_observation` gives it its observations.

    Args:
        env_id: the stage env's id (``mobimanip/Approach-v0``, ...), which the policy registry checks.
        observation_space: the stage's observation space.
        action_space: the stage's action space.
        control_dt: the stage's control period, s.
        prior: the files its policies load (map, landmarks, lidar, camera_info, robot_urdf).
        control: the arm's control mode (the grasp stage), else None.
        obs_mode: the arm's observation mode (the grasp stage), else None.
    """

    def __init__(self, env_id: str, observation_space: spaces.Dict, action_space: spaces.Box, control_dt: float,
                 prior: Mapping[str, Path], control: str | None = None, obs_mode: str | None = None) -> None:
        self.spec = EnvSpec(env_id)
        self.observation_space = observation_space
        self.action_space = action_space
        self.control_dt = float(control_dt)
        self.control = control
        self.obs_mode = obs_mode
        self._prior = dict(prior)

    def prior_knowledge(self) -> dict[str, Path]:
        """The files the stage's policies load."""
        return dict(self._prior)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
        raise TypeError("a StageView only builds policies; step MobilePickEnv itself")

    def step(self, action: Any) -> Any:
        raise TypeError("a StageView only builds policies; step MobilePickEnv itself")


@dataclass(frozen=True)
class StageLayout:
    """Where each stage's part lies in MobilePick's observation and action, and its control settings.

    Attributes:
        version: ``"v0"`` or ``"v1"``: the stage env ids' version.
        base_keys: the lobby's observation entries (Approach's, ``goal`` and ``start_prior`` included).
        arm_keys: the desk's observation entries (TrackGrasp's of its ``obs_mode``).
        base_dt: the lobby's control period, s.
        arm_dt: the arm's control period, s.
        arm_control: TrackGrasp's ``control``.
        arm_obs_mode: TrackGrasp's ``obs_mode``.
    """

    version: str
    base_keys: tuple[str, ...]
    arm_keys: tuple[str, ...]
    base_dt: float
    arm_dt: float
    arm_control: str
    arm_obs_mode: str


#: The action's layout: the base twist ``[0:2]``, the arm's commands and gripper ``[2:-1]``, ``park`` ``[-1]``.
BASE_ACTION, ARM_ACTION = slice(0, 2), slice(2, -1)


def stage_view(layout: StageLayout, stage: str, observation_space: spaces.Dict, action_space: spaces.Box,
               prior: Mapping[str, Path]) -> StageView:
    """The :class:`StageView` of ``stage`` (``"navigation"``, ``"docking"`` or ``"grasp"``) of a MobilePick env
    whose spaces and layout are given, with ``prior``'s files (the simulator's, or a robot profile's).

    Raises:
        ValueError: for an unknown stage.
    """
    if stage not in STAGE_ENVS:
        raise ValueError(f"stage must be one of {list(STAGE_ENVS)}, got {stage!r}")
    name, world = STAGE_ENVS[stage]
    env_id = f"mobimanip/{name}-{layout.version}"
    part = ARM_ACTION if world == "arm" else BASE_ACTION
    actions = spaces.Box(action_space.low[part], action_space.high[part], dtype=np.float32)
    if world == "arm":
        entries = spaces.Dict({k: observation_space[k] for k in layout.arm_keys})
        return StageView(env_id, entries, actions, layout.arm_dt, prior, layout.arm_control, layout.arm_obs_mode)
    base = {k: observation_space[k] for k in layout.base_keys if k not in ("goal", "start_prior")}
    pose = observation_space["goal"]
    if stage == "navigation":
        base.update(goal=pose, start_prior=observation_space["start_prior"])
    else:
        base.update(initial_pose=pose, target=pose)
    return StageView(env_id, spaces.Dict(base), actions, layout.base_dt, prior)


class MobilePickEnv(gym.Env):
    """Mobile pick (paper Sec. 4.3.4, Table 4): navigate, dock on the reflectors, detect the named object, grasp it.

    ## Description
    The robot starts at an unknown pose in the corridor (Approach-v0's start region and coarse prior) and must
    reach the desk among walking people and unmapped boxes, dock on the reflectors in front of it, find the object
    the operator named among the others on the desk, grasp it and lift it. The env runs two worlds of the same
    scenario (module docstring): the lobby while the base drives, one step per scan (``control_dt`` 0.125 s), and
    the desk once the base has parked, one step per arm command (0.05 s). While parked the lobby stands still.

    ## Action Space
    ``Box(10,)`` float32: the base twist ``(v m/s, omega rad/s)`` (Approach-v0's bounds), the arm's six commands
    and the gripper (TrackGrasp-v0's ``control``, TCP twist by default), and ``park``. Actions outside the box are
    clipped; NaN or infinite actions raise ``ValueError``. While driving only the twist moves the robot; ``park``
    above 0.5 asks to park where the base stands: accepted within ``BASE_POSE_TOLERANCE`` (5 cm, 5 degrees) of the
    docking target, where the desk view is calibrated, else refused (``info["park_refused"]``) and the base stays
    in charge. While parked only the arm and gripper act; ``park`` below -0.5 unparks (the arm stows, the object is
    put back where it stood: the operator's retry) and the base drives again.

    ## Observation Space
    A ``Dict``, Approach-v0's entries (``lidar``, ``reflectors``, ``reflector_mask``, ``odometry``, ``goal``,
    ``start_prior``), ``target`` (the docking target, map frame, ``(x m, y m, theta rad)``), TrackGrasp-v0's
    entries of its ``obs_mode`` (``joint_pos``, ``joint_vel``, ``gripper``, ``detection`` by default), and
    ``parked`` (1,): 1 while parked. ``goal`` is the navigation goal, ``pre_dock_distance`` before ``target``. The
    entries of the world that is not acting hold their last reading (the lobby's last scan while parked; the
    stowed arm, its joint readings and no detection, while driving).

    ## Rewards
    While driving, Approach-v0's progress along the geodesic distance to ``goal`` and its collision penalty (not its
    success bonus); ``+5`` on the first accepted park; while parked, TrackGrasp-v0's reward (its ``+10`` on success).

    ## Starting State
    Approach-v0's start (corridor, coarse prior), people and boxes; the desk's objects as in TrackGrasp-v0, the
    target standing still (``object_speed`` 0, as in the paper's Table 4) where the camera sees it from the docking
    target. ``reset(options={"target_object": name})`` names the object (else ``target``, else one drawn).

    ## Episode End
    Terminated on success (the target lifted and held, TrackGrasp-v0's test), on a collision of the base (static or
    person) or when the target falls off the desk. Truncated after ``time_limit`` seconds.

    ## Arguments
    ``render_mode``, ``scenario`` (a scenario YAML path; None for the paper's lobby) and ``realism`` (``"ideal"``
    or ``"paper"``, for both worlds), then :class:`MobilePickTaskConfig`'s keywords, ``base_world`` and
    ``arm_world`` (keyword mappings for the two stage worlds, :class:`StageWorldsConfig`) and the shortcuts
    ``num_people``, ``num_obstacles``, ``base_model`` (lobby) and ``object_speed``, ``motion``, ``lighting``,
    ``detector``, ``detector_weights``, ``obs_mode``, ``camera_size`` (desk). ``render_size`` sets both worlds'
    frames; the lobby is seen from above (``OVERVIEW_CAMERA``), the desk as TrackGrasp-v0 shows it.

    {kwargs_table}

    ## Info
    ``is_success``; per stage of ``STAGES`` its outcome and the episode time it was reached (s; the time so far
    while it is not): ``navigation`` (the base stood still within 10 cm and 5 degrees of ``goal``, Approach-v0's
    test, or parked), ``localization`` (a park was accepted: docked where the arm reaches the desk),
    ``detection`` (after parking the detector reported the named object; in ``obs_mode="state"`` or ``"rgbd"``:
    the target's centre was in the camera's view), ``grasp`` (success); ``navigation_time`` ...; ``target``;
    ``collision`` (``"none"``, ``"static"``, ``"person"``); ``parked``; ``park_attempts``; ``park_refused``
    (this step's request was refused); ``docking_position_error`` (m) and ``docking_heading_error`` (rad) of the
    last accepted park against ``target`` (the lobby's error so far while none is); ``path_length`` (m);
    ``min_person_distance`` (m); ``true_pose`` (map frame); ``position_error``, ``heading_error`` (to the docking
    target); ``time`` (s). Every value is finite. For evaluation only.

    ## Version History
    * v0: initial release.
    * v1: ``realism="paper"``, the paper's world of docs/realism.md (its desk with TrackGrasp-v1's solver shortcuts).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array", "human"], "render_fps": 8}

    #: The keyword table of the env's own settings.
    kwargs_table: ClassVar[KwargTable] = KWARGS
    #: Further keywords: the stage worlds' shortcuts and ``render_size``.
    extra_kwargs: ClassVar[tuple[str, ...]] = (*WORLD_SHORTCUTS, "render_size")

    def __init__(self, render_mode: str | None = None, scenario: str | Path | None = None, realism: str = "ideal",
                 **kwargs: Any) -> None:
        """
        Args:
            render_mode: ``"rgb_array"``, ``"human"`` or None.
            scenario: scenario YAML path; None for the paper's lobby.
            realism: ``"ideal"`` (v0) or ``"paper"`` (v1), for both worlds.
            **kwargs: the keywords of the class docstring's list.

        Raises:
            ValueError: for an unknown keyword, a bad value (here or in a stage world, which names itself), or a
                ``target`` that is not one of the scenario's objects.
        """
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.render_mode = render_mode
        self.realism = realism
        own, shortcuts, render = {}, {"base": {}, "arm": {}}, {}
        for key, value in kwargs.items():
            if key in WORLD_SHORTCUTS:
                shortcuts[WORLD_SHORTCUTS[key]][key] = value
            elif key == "render_size":
                render[key] = value
            else:
                own[key] = value
        KWARGS.check_names(own, extra=self.extra_kwargs)
        self.config: MobilePickConfig = KWARGS.build(own)
        worlds = self.config.worlds
        base_kwargs = {**worlds.base, **shortcuts["base"]}
        arm_kwargs = {**StageWorldsConfig().arm, **worlds.arm, **shortcuts["arm"]}
        self.base_world: ApproachEnv | None = None
        self.arm_world: TrackGraspEnv | None = None
        try:
            self.arm_world = TrackGraspEnv(render_mode=render_mode, scenario=scenario, realism=realism,
                                           **arm_kwargs, **render)
            self.dock_target = self.arm_world.nominal_base_pose.copy()  # world frame: the desk view's calibration
            behind = np.array([-self.config.task.pre_dock_distance, 0.0, 0.0])
            self.pre_dock = compose(self.dock_target, behind)
            self.base_world = ApproachEnv(render_mode=render_mode if render_mode == "rgb_array" else None,
                                          scenario=scenario, realism=realism, **base_kwargs,
                                          goal=tuple(float(v) for v in self.pre_dock), render_camera=OVERVIEW_CAMERA,
                                          **render)
            self._configure()
        except BaseException:
            self.close()
            raise

    def _configure(self) -> None:
        base, arm, task = self.base_world, self.arm_world, self.config.task
        names = arm.world.object_names
        if task.target is not None and task.target not in names:
            raise ValueError(f"MobilePickEnv: target must be one of {list(names)} or None, got {task.target!r}")
        self.object_names = tuple(names)
        self.scenario = base.scenario
        self.base_action_space: spaces.Box = base.action_space
        self.arm_action_space: spaces.Box = arm.action_space
        low = np.r_[self.base_action_space.low, self.arm_action_space.low, -1.0].astype(np.float32)
        high = np.r_[self.base_action_space.high, self.arm_action_space.high, 1.0].astype(np.float32)
        self.action_space = spaces.Box(low, high, dtype=np.float32)
        base_entries = dict(base.observation_space.spaces)
        arm_entries = dict(arm.observation_space.spaces)
        shared = sorted(set(base_entries) & set(arm_entries))
        if shared:
            raise RuntimeError(f"MobilePickEnv: the stage worlds share observation keys {shared}")
        self.base_keys, self.arm_keys = tuple(base_entries), tuple(arm_entries)
        #: Where each stage's part lies in the observation and the action (what a robot backend needs too).
        self.layout = StageLayout("v1" if self.realism == "paper" else "v0", self.base_keys, self.arm_keys,
                                  float(base.control_dt), float(arm.control_dt), arm.control, arm.obs_mode)
        self.observation_space = spaces.Dict({**base_entries, "target": base_entries["goal"], **arm_entries,
                                              PARKED_KEY: spaces.Box(0.0, 1.0, (1,), np.float32)})
        self._target_map = base.to_map(self.dock_target, taught=True).astype(np.float32)
        # The stowed arm's readings while driving: the desk view's joints, open gripper, no detection.
        stowed, _ = arm.reset(seed=0)
        self._stowed = {key: np.zeros_like(value) if key not in ("joint_pos", "gripper") else value.copy()
                        for key, value in stowed.items()}
        if "target_cam" in self._stowed:  # state mode: the target is "unseen" (behind the camera) while driving
            self._stowed["target_cam"][:] = 0.0
        self.time = 0.0
        self.parked = False
        self._fresh: str | None = None  # which world's readings are this step's own arrays (see _observe)
        self._base_obs: dict[str, np.ndarray] = {}
        self._arm_obs: dict[str, np.ndarray] = dict(self._stowed)
        self._base_info: dict[str, Any] = {}
        self._arm_info: dict[str, Any] = {}
        self._views: dict[str, StageView] = {}

    # -- stage views for the stage policies -----------------------------------------------------------
    def stage_env(self, stage: str) -> StageView:
        """The env a stage policy is built for (``"navigation"``, ``"docking"`` or ``"grasp"``): its stage env id,
        spaces, settings and files (:func:`stage_view`); :meth:`stage_observation` gives it its observations.

        Raises:
            ValueError: for an unknown stage.
        """
        if stage not in self._views:
            self._views[stage] = stage_view(self.layout, stage, self.observation_space, self.action_space,
                                            self.prior_knowledge())
        return self._views[stage]

    def stage_observation(self, stage: str, observation: Mapping[str, np.ndarray],
                          initial_pose: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """The part of a MobilePick ``observation`` that a stage's policy sees (see :func:`stage_observation`)."""
        return stage_observation(self.stage_env(stage).observation_space, observation, initial_pose)


    def prior_knowledge(self) -> dict[str, Path]:
        """Both worlds' files: the lobby's (``map_yaml``, ``landmarks``, ``lidar``) and the desk's (``camera_info``,
        ``robot_urdf``: in v1 with the believed camera mounting, as TrackGrasp-v1 gives it)."""
        arm = self.arm_world.prior_knowledge()  # its robot_urdf: the believed camera mounting, in v1
        return {**self.base_world.prior_knowledge(), "camera_info": arm["camera_info"], "robot_urdf": arm["robot_urdf"]}

    # -- gym API --------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        options = dict(options or {})
        chosen = options.pop("target_object", None)
        if options:
            raise ValueError(f"MobilePickEnv.reset: unknown options {sorted(options)}; valid: ['target_object']")
        if chosen is not None and chosen not in self.object_names:
            raise ValueError(f"options['target_object'] must be one of the scene's objects {list(self.object_names)},"
                             f" got {chosen!r}")
        base_seed, self._arm_seed = (int(s) for s in self.np_random.integers(0, 2**31 - 1, 2))
        drawn = self.object_names[int(self.np_random.integers(len(self.object_names)))]
        self.target_name = chosen or self.config.task.target or drawn
        self._base_obs, self._base_info = self.base_world.reset(seed=base_seed)
        self._arm_obs = {k: v.copy() for k, v in self._stowed.items()}
        self._arm_info = {}
        self.time = 0.0
        self.parked = False
        self.park_attempts = 0
        self._park_refused = False
        self._outcome = dict.fromkeys(STAGES, False)
        self._stage_time = dict.fromkeys(STAGES, 0.0)
        self._docking_errors = self._base_errors()
        self._collision = "none"
        self._fell = False
        return self._observe(), self._info()

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        command = validate_action(action, self.action_space)
        twist, arm_command, park = command[BASE_ACTION], command[ARM_ACTION], float(command[-1])
        self._park_refused = False
        reward = 0.0
        if not self.parked and park > 0.5:
            reward += self._park()
        elif self.parked and park < -0.5:
            self.parked = False
            self._arm_obs = {k: v.copy() for k, v in self._stowed.items()}
        elif self.parked:
            self._arm_obs, reward, terminated, _, self._arm_info = self.arm_world.step(arm_command)
            self._fresh = "arm"
            self.time += self.arm_world.control_dt
            self._fell = terminated and not self._arm_info["is_success"]
            self._note_arm_outcomes()
        else:
            # the twist is in the lobby's action space already: MobilePick's bounds are its bounds
            self._base_obs, base_reward, _, _, self._base_info = self.base_world.step_checked(twist)
            self._fresh = "base"
            self.time += self.base_world.control_dt
            if self._base_info["is_success"]:
                base_reward -= self.base_world.task.success_bonus  # the stage's bonus, not the task's
                self._reach("navigation")
            self._collision = self._base_info["collision"]
            reward = base_reward
            if not self._outcome["localization"]:  # no park accepted yet: the lobby's error so far
                self._docking_errors = self._base_errors()
        success = self._outcome["grasp"]
        terminated = success or self._collision != "none" or self._fell
        truncated = not terminated and self.time >= self.config.task.time_limit - 1e-9
        return self._observe(), float(reward), bool(terminated), bool(truncated), self._info()

    def _park(self) -> float:
        """Park where the lobby's robot stands, if the desk view is calibrated there; returns the park's reward."""
        self.park_attempts += 1
        pose = np.asarray(self.base_world.robot.pose, float)
        offset, turn = pose_errors(pose, self.dock_target)
        if offset > BASE_POSE_TOLERANCE[0] or turn > BASE_POSE_TOLERANCE[1]:
            self._park_refused = True
            return 0.0
        self._arm_obs, self._arm_info = self.arm_world.reset(
            seed=self._arm_seed, options={"base_pose": pose, "target": self.target_name})
        self.parked = True
        self._docking_errors = (offset, turn)
        first = not self._outcome["localization"]
        self._reach("navigation")
        self._reach("localization")
        self._note_arm_outcomes()
        return PARK_BONUS if first else 0.0

    def _note_arm_outcomes(self) -> None:
        if self._arm_sees_target():
            self._reach("detection")
        if self._arm_info.get("is_success", False):
            self._reach("grasp")

    def _arm_sees_target(self) -> bool:
        if "detection" in self._arm_obs:
            return bool(self._arm_obs["detection"][5] > 0.5)
        return bool(self._arm_info.get("target_visible", False))

    def _reach(self, stage: str) -> None:
        if not self._outcome[stage]:
            self._outcome[stage] = True
            self._stage_time[stage] = self.time

    def _base_errors(self) -> tuple[float, float]:
        return pose_errors(np.asarray(self.base_world.robot.pose, float), self.dock_target)

    # -- observations and info ------------------------------------------------------------------------
    def _observe(self) -> dict[str, np.ndarray]:
        # The acting world's readings are fresh arrays of this step; the other world's are held over steps, so the
        # caller gets copies of them (an observation is the caller's to change).
        fresh, self._fresh = self._fresh, None
        base = dict(self._base_obs) if fresh == "base" else {k: v.copy() for k, v in self._base_obs.items()}
        arm = dict(self._arm_obs) if fresh == "arm" else {k: v.copy() for k, v in self._arm_obs.items()}
        return {**base, "target": self._target_map.copy(), **arm,
                PARKED_KEY: np.array([1.0 if self.parked else 0.0], np.float32)}

    def _info(self) -> dict[str, Any]:
        base = self._base_info
        pose = self.base_world.robot.pose
        position_error, heading_error = self._base_errors()
        info: dict[str, Any] = {"is_success": bool(self._outcome["grasp"]), "target": self.target_name}
        for stage in STAGES:
            info[stage] = bool(self._outcome[stage])
            info[f"{stage}_time"] = float(self._stage_time[stage] if self._outcome[stage] else self.time)
        info.update({
            "collision": self._collision,
            "parked": bool(self.parked),
            "park_attempts": int(self.park_attempts),
            "park_refused": bool(self._park_refused),
            "docking_position_error": float(self._docking_errors[0]),
            "docking_heading_error": float(self._docking_errors[1]),
            "path_length": float(base.get("path_length", 0.0)),
            "min_person_distance": float(base.get("min_person_distance", self.base_world.sensing.lidar.range_max)),
            "true_pose": (float(pose[0]), float(pose[1]), float(pose[2])),
            "position_error": float(position_error),
            "heading_error": float(heading_error),
            "time": float(self.time),
        })
        return info

    # -- rendering and lifetime -----------------------------------------------------------------------
    @property
    def control_dt(self) -> float:
        """The period of the acting world's steps, s: the lobby's scan (0.125 s) while driving, the arm's 0.05 s
        while parked."""
        return float(self.arm_world.control_dt if self.parked else self.base_world.control_dt)

    def lidar_info(self) -> Any:
        """The scanner's geometry as a real robot's driver publishes it (the lobby's, Approach-v0's)."""
        return self.base_world.lidar_info()

    def command_rate_limits(self) -> tuple[float, ...]:
        """The base twist's rate limits (the lobby's accelerations), none for the arm, the gripper and ``park``."""
        return self.base_world.command_rate_limits() + (math.inf,) * (self.action_space.shape[0] - 2)

    def camera_frame(self) -> Any:
        """The wrist camera's frame behind the latest observation's ``detection`` (``CameraFrame``: ``rgb``, ``depth``
        m) while parked, else None (the arm is stowed and its view unused): what a robot's camera sends, for
        ``mobimanip record`` to log."""
        return self.arm_world.latest_frame if self.parked else None

    @property
    def robot(self) -> Any:
        """The lobby's robot (its ``pose`` is the base's, map frame)."""
        return self.base_world.robot

    def raw_step_calls(self, poses: np.ndarray | None = None) -> Callable[[], Any]:
        """The simulator calls one step of the acting world makes (see Approach-v0's and TrackGrasp-v0's): the
        lobby's while driving (``poses`` ``(k, 3)``, map frame, cycled through), the desk's while parked.
        ``mobimanip bench`` times it for the simulator's limit on this env's step rate."""
        return self.arm_world.raw_step_calls() if self.parked else self.base_world.raw_step_calls(poses)

    def render(self) -> np.ndarray | None:
        """The acting world's frame: the lobby's chase view while driving, the desk view while parked."""
        world = self.arm_world if self.parked else self.base_world
        return None if world is None else world.render()

    def close(self) -> None:
        """Close both worlds; safe to call twice."""
        for name in ("base_world", "arm_world"):
            world = getattr(self, name, None)
            if world is not None:
                world.close()
                setattr(self, name, None)
        super().close()


document_kwargs(MobilePickEnv, KWARGS)

__all__ = ["STAGES", "MobilePickConfig", "MobilePickEnv", "MobilePickTaskConfig", "StageLayout", "StageView",
           "StageWorldsConfig", "stage_observation", "stage_view"]
