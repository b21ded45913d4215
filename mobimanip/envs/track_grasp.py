"""``mobimanip/TrackGrasp-v0``: track a moving object on the desk with the wrist camera, grasp it, lift it."""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces

from mobimanip import robot_model
from mobimanip.camera_info import CameraInfo, write_camera_info
from mobimanip.classical.detection.output import detection_vector
from mobimanip.envs.base import MobimanipEnv, validate_action
from mobimanip.envs.calibration import draw_calibration, write_believed_urdf
from mobimanip.envs.config import (
    BaseConfig,
    CalibrationConfig,
    CameraConfig,
    DetectionConfig,
    KwargTable,
    RenderCamera,
    RenderConfig,
    check_choice,
    check_flag,
    check_number,
    document_kwargs,
    fail,
)
from mobimanip.envs.realism import TRACK_GRASP_REALISM, with_realism
from mobimanip.geometry import project, wrap_angle, yaw_quaternion
from mobimanip.sim.robot import ARM_DESK_VIEW
from mobimanip.sim.sensors import LIGHTING, WristCamera, detect_from_mask


def make_detector(name: str, weights: str | Path | None, scenario: Any) -> Any:
    """The ``"color"`` or ``"learned"`` detector for ``scenario``'s objects (see :class:`DetectionConfig`).

    Raises:
        ValueError: when the learned detector does not know every object of the scenario.
    """
    from mobimanip.classical.detection.color import ColorContourDetector
    from mobimanip.classical.detection.detector import load_detector

    if name == "color":
        return ColorContourDetector.for_scenario(scenario)
    detector = load_detector(weights)
    unknown = sorted({o.name for o in scenario.objects} - set(detector.classes))
    if unknown:
        raise ValueError(f"the detector weights {weights or 'shipped with the package'} know {list(detector.classes)}, "
                         f"not the scenario's {unknown}: train a detector on this scenario "
                         f"(`mobimanip detector dataset` and `mobimanip detector train`) and pass detector_weights=")
    return detector

def detect_target(detector: Any, rgb: np.ndarray, depth: np.ndarray, target: str) -> np.ndarray:
    """The ``detection`` observation row of ``target`` in a camera frame: the detector's box of it (the highest
    scoring), the depth at the box centre from the depth image (m), and the validity flag; zeros when it is not
    detected. What the env computes from its own frames, and a robot backend from the camera's."""
    return detection_vector(detector(rgb), target, depth).astype(np.float32)


def finger_gap_for(command: float) -> float:
    """The finger gap target (m) of the action's gripper command ``g`` in ``[-1, 1]``: ``(g + 1) / 2`` of the
    2F-85's 85 mm stroke (-1 closes, 1 opens)."""
    return (float(command) + 1.0) / 2.0 * 2 * robot_model.FINGER_STROKE


def gripper_command_for(gap: float) -> float:
    """The gripper command ``g`` whose finger gap target is ``gap`` (m): the inverse of :func:`finger_gap_for`."""
    return float(gap) / (2 * robot_model.FINGER_STROKE) * 2.0 - 1.0


OBS_MODES = ("state", "detection", "rgbd")
CONTROLS = ("ee_twist", "joint_velocity")
MOTIONS = ("linear", "random_walk", "conveyor")

#: The target starts at least this far (m, centre to centre) from every other object.
START_CLEARANCE = 0.09

#: Finger contacts are checked every this many physics steps (each check is two contact queries).
CONTACT_CHECK_EVERY = 3

#: The robot's own entries of the observation, in every mode (the sensing of the mode follows them).
PROPRIOCEPTION = ("joint_pos", "joint_vel", "gripper")

#: ``target_cam`` is clipped to this many metres per axis (the desk lies well inside it).
TARGET_CAM_RANGE = 3.0


def target_cam_space() -> spaces.Box:
    """A new space of ``target_cam``, the target's centre in the wrist camera's optical frame (m); each env gets
    its own (a space carries its own sampling generator)."""
    return spaces.Box(-TARGET_CAM_RANGE, TARGET_CAM_RANGE, (3,), np.float32)


#: The largest ``frame_age`` reported, s.
FRAME_AGE_MAX = 5.0

#: The base parks this far (m) before the desk centre, facing it: ``ARM_DESK_VIEW`` is calibrated for it.
DESK_STANDOFF = 0.75

#: How far (m, rad) a ``base_pose`` reset option may park the base from the nominal pose (``DESK_STANDOFF`` before
#: the desk centre, facing it): the desk view ``ARM_DESK_VIEW`` is calibrated there; a docked robot stands within
#: the paper's 1.1 cm and 1 degree of it, a failed docking further off (the caller re-docks).
BASE_POSE_TOLERANCE = (0.05, math.radians(5.0))

#: The parked base: the dynamic model (the arm's motors and contacts are simulated), locked by ``park()``.
PARKED_BASE = BaseConfig(model="dynamic")

#: The moving target's centre keeps at least this far inside the desk's edges, m.
TARGET_EDGE_MARGIN = 0.05

#: ``render()``'s default view: from behind the robot's right, 1 m from the hand, onto the gripper and the desk objects.
DESK_CAMERA = RenderCamera(distance=1.05, yaw=55.0, pitch=-32.0, target=(0.7, 0.0, 0.62), fov=55.0)


@dataclass(frozen=True)
class TrackGraspTaskConfig:
    """The tracking-grasp task of TrackGrasp-v0.

    Attributes:
        target: object name to grasp (one of the scenario's), or None for one drawn at every reset.
        object_speed: target speed on the desk, m/s.
        motion: ``"linear"``, ``"random_walk"`` or ``"conveyor"``.
        turn_std: heading diffusion of ``random_walk``, rad/sqrt(s).
        obs_mode: ``"state"``, ``"detection"`` or ``"rgbd"``.
        lift_height: success height of the target's bottom above the desk, m.
        hold_time: how long it must stay there, s.
    """

    target: str | None = None
    object_speed: float = 0.05
    motion: str = "linear"
    turn_std: float = 1.0
    obs_mode: str = "state"
    lift_height: float = 0.05
    hold_time: float = 1.0

    def __post_init__(self) -> None:
        if self.target is not None and not (isinstance(self.target, str) and self.target):
            fail(self, "target", "an object name (a string) or None")
        check_choice(self, "motion", MOTIONS)
        check_choice(self, "obs_mode", OBS_MODES)
        for name, unit in (("object_speed", "m/s"), ("turn_std", "rad/sqrt(s)"), ("lift_height", "m"),
                           ("hold_time", "s")):
            check_number(self, name, low=0.0, unit=unit)


@dataclass(frozen=True)
class ArmControlConfig:
    """How actions command the UR5e.

    Attributes:
        control: ``"ee_twist"`` (TCP twist) or ``"joint_velocity"``.
        control_hz: env steps per second; must divide the simulator's physics rate (``SimClient.time_step``).
        max_tcp_speed: action bound of the linear TCP twist, m/s.
        max_tcp_angular_speed: action bound of the angular TCP twist, rad/s.
        max_joint_speed: action bound of the joint velocities, rad/s (UR5e limit pi).
    """

    control: str = "ee_twist"
    control_hz: float = 20.0
    max_tcp_speed: float = 0.25
    max_tcp_angular_speed: float = 1.0
    max_joint_speed: float = 1.5

    def __post_init__(self) -> None:
        check_choice(self, "control", CONTROLS)
        check_number(self, "control_hz", low=0.0, low_open=True, unit="Hz")
        check_number(self, "max_tcp_speed", low=0.0, low_open=True, unit="m/s")
        check_number(self, "max_tcp_angular_speed", low=0.0, low_open=True, unit="rad/s")
        check_number(self, "max_joint_speed", low=0.0, low_open=True, high=math.pi, unit="rad/s, the UR5e limit")


@dataclass(frozen=True)
class DeskPhysicsConfig:
    """Three shortcuts for the physics solver of the desk scene. Each saves solver work on something that does not
    move by itself, but it changes the seeded dynamics slightly, so v0 keeps them off and v1 turns them on.

    Attributes:
        sleep_idle_objects: every episode starts with the desk objects other than the target asleep (Bullet's
            deactivation). The solver skips them until something awake touches them (the target, a finger), which
            wakes them. Awake, they solve as usual, and they fall asleep again after Bullet's 2 s at rest. Awake,
            the six resting objects cost about half of every physics step (``mobimanip bench --peers``).
        parked_wheel_contacts: the parked base's wheels and caster touch the floor. False: the base stands on
            its parking stand alone (:meth:`~mobimanip.sim.robot.Robot.lift_onto_stand`). It is locked in place
            either way; without the contacts the solver has three contacts fewer on the robot's 19-joint body.
        rigid_parked_base: the parked base is part of the world (a fixed-base multibody) rather than a floating
            base held by a weld constraint: a base on its stand, rigid against the arm's reactions, as the weld
            holds it up to the solver's compliance. The solver drops the floating base's six coordinates and the
            weld's rows. A base that drives while the arm works (``base_arm_v0``) needs it off.
    """

    sleep_idle_objects: bool = False
    parked_wheel_contacts: bool = True
    rigid_parked_base: bool = False

    def __post_init__(self) -> None:
        check_flag(self, "sleep_idle_objects")
        check_flag(self, "parked_wheel_contacts")
        check_flag(self, "rigid_parked_base")


@dataclass(frozen=True)
class TrackGraspConfig:
    """Every setting of TrackGrasp-v0, one part per dataclass; the defaults are the env's."""

    task: TrackGraspTaskConfig = field(default_factory=TrackGraspTaskConfig)
    arm: ArmControlConfig = field(default_factory=ArmControlConfig)
    physics: DeskPhysicsConfig = field(default_factory=DeskPhysicsConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    detection: DetectionConfig = field(default_factory=DetectionConfig)
    calibration: CalibrationConfig = field(default_factory=CalibrationConfig)
    render: RenderConfig = field(default_factory=lambda: RenderConfig(camera=DESK_CAMERA))


#: The env's keyword arguments: each names one field of one part of :class:`TrackGraspConfig`.
KWARGS = KwargTable("TrackGraspEnv", TrackGraspConfig, {
    "target": ("task", "target"),
    "object_speed": ("task", "object_speed"),
    "motion": ("task", "motion"),
    "turn_std": ("task", "turn_std"),
    "obs_mode": ("task", "obs_mode"),
    "control": ("arm", "control"),
    "control_hz": ("arm", "control_hz"),
    "camera_size": ("camera", "size"),
    "lighting": ("camera", "lighting"),
    "detector": ("detection", "detector"),
    "detector_weights": ("detection", "weights"),
    "detection_jitter_px": ("detection", "jitter_px"),
    "detection_miss_prob": ("detection", "miss_prob"),
    "detection_contrast_scale": ("detection", "contrast_scale"),
    "detection_latency": ("detection", "latency"),
    "calibration_seed": ("calibration", "seed"),
    "calibration_focal_std": ("calibration", "focal_std"),
    "calibration_principal_point_std": ("calibration", "principal_point_std"),
    "calibration_hand_eye_position_std": ("calibration", "hand_eye_position_std"),
    "calibration_hand_eye_rotation_std": ("calibration", "hand_eye_rotation_std"),
    "max_tcp_speed": ("arm", "max_tcp_speed"),
    "max_tcp_angular_speed": ("arm", "max_tcp_angular_speed"),
    "max_joint_speed": ("arm", "max_joint_speed"),
    "lift_height": ("task", "lift_height"),
    "hold_time": ("task", "hold_time"),
    "render_size": ("render", "size"),
    "render_camera": ("render", "camera"),
    "sleep_idle_objects": ("physics", "sleep_idle_objects"),
    "parked_wheel_contacts": ("physics", "parked_wheel_contacts"),
    "rigid_parked_base": ("physics", "rigid_parked_base"),
})


class TrackGraspEnv(MobimanipEnv):
    """Dynamic tracking grasp (paper Sec. 3.2.2 and 4.3.3).

    ## Description
    The base is parked (locked: it neither rolls nor tips) ``DESK_STANDOFF`` (0.75 m) before the desk centre; the
    objects of Fig. 11 stand on the desk and one of them, the target, moves on the desk surface (an operator pushing
    it, or a conveyor). The arm must keep it in view, grasp it with the 2F-85-like gripper and lift it.
    Physics runs at the simulator's rate (``SimClient.time_step``, 240 Hz); the env steps at the controller's rate
    (``control_hz``, 20 Hz by default).
    While the target is moved it is carried kinematically, like an operator's hand; at the first touch of
    a finger it is let go (keeping its velocity), and from then on the physics alone moves and holds it.

    ## Action Space
    ``Box(7,)`` float32, clipped to the box; NaN/inf raise ``ValueError``.

    * ``control="ee_twist"``: TCP twist ``(vx, vy, vz, wx, wy, wz)`` in the base_link frame (m/s, rad/s),
      mapped to joint velocities by the damped pseudo-inverse of the TCP Jacobian, then the gripper command.
    * ``control="joint_velocity"``: the six arm joint velocities (rad/s), then the gripper command.

    The gripper command ``g`` in ``[-1, 1]`` sets the finger gap target to ``(g + 1) / 2 * 85 mm``
    (``-1`` closes with at most 110 N, ``1`` opens).

    ## Observation Space
    A ``Dict``; every mode has ``joint_pos`` (6, rad), ``joint_vel`` (6, rad/s) and ``gripper`` (1, the
    finger gap in m). Further:

    * ``state``: ``target_cam`` (3,): the target's centre in the camera's optical frame (m; z forward).
    * ``detection``: ``detection`` (6,): bounding-box centre ``u, v`` and size ``w, h`` (px), depth at the
      centre (m) and a validity flag, from the segmentation mask with box jitter and missed frames
      (:func:`mobimanip.sim.sensors.detect_from_mask`); invalid rows are zero.
    * ``rgbd``: ``rgb`` (H, W, 3) uint8 and ``depth`` (H, W, 1) float32 m from the wrist camera.

    ## Rewards
    ``-distance(TCP, target)`` (m) per step, ``+0.5`` per step while the target is lifted by the gripper,
    ``+10`` on success, ``-5`` if the target leaves the desk.

    ## Starting State
    The arm looks down at the desk (``ARM_DESK_VIEW``), the gripper is open; the target (``target`` or one
    drawn uniformly) starts at a random place in the camera's view, at least 9 cm from the other objects
    (the scenario's place if there is none), and moves at ``object_speed`` m/s: ``linear``
    (a random direction, bouncing off the desk edges), ``random_walk`` (the heading diffuses at
    ``turn_std`` rad/sqrt(s)) or ``conveyor`` (along the desk's long side, wrapping round).
    ``reset(options={"target": name})`` names this episode's target (over ``target``; nothing is drawn for it).
    ``reset(options={"base_pose": (x, y, theta)})`` parks the base elsewhere for the episode (map frame, m and rad):
    where a docking stage left it, within ``BASE_POSE_TOLERANCE`` of the nominal parking pose, for which the desk
    view is calibrated.

    ## Episode End
    Terminated on success (the target's bottom at least ``lift_height`` above the desk, grasped, for
    ``hold_time`` s) or when the target falls off the desk. Truncated by the ``TimeLimit`` (400 steps).

    ## Arguments
    ``render_mode`` (``"rgb_array"``, ``"human"`` or None) and ``scenario`` (a scenario YAML path; None for the
    paper's lobby), then keywords that map by name onto the fields of :class:`TrackGraspConfig`'s parts:
    :class:`TrackGraspTaskConfig` (``task``), :class:`ArmControlConfig` (``arm``),
    :class:`~mobimanip.envs.config.CameraConfig` (``camera``), :class:`~mobimanip.envs.config.DetectionConfig`
    (``detection``) and :class:`~mobimanip.envs.config.RenderConfig` (``render``; by default ``DESK_CAMERA``, a
    view of the desk and the hand), whose docstrings give the meaning and units. A part's name takes a whole
    dataclass or a mapping of its fields. An unknown keyword raises ``ValueError``.

    {kwargs_table}

    ## Info
    ``is_success``, ``tracking_error_px`` (target centre to image centre, px), ``target_visible`` (the target's
    centre projects into the wrist camera's image; occlusion is not considered; while it is False,
    ``tracking_error_px`` reads the image's half-diagonal, the largest error a visible target can have: average it
    over the visible steps only), ``tracking_error_m`` (TCP to target centre, m), ``manipulability``
    (sqrt det(J J^T), Eq. 14), ``grasped``, ``lift_height`` (m), ``target`` (name), ``target_position`` (map
    frame, m), ``true_pose`` (the parked base, map frame), ``time`` (s). Every value is finite. For evaluation
    only.

    ## Version History
    * v0: initial release.
    * v1: ``realism="paper"``, the paper's world of docs/realism.md, and the desk's solver shortcuts
      (``DeskPhysicsConfig``).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array", "human"], "render_fps": 20}

    #: The keyword table (subclasses such as the PettingZoo env's check their keywords against it).
    kwargs_table: ClassVar[KwargTable] = KWARGS

    def __init__(self, render_mode: str | None = None, scenario: str | Path | None = None, realism: str = "ideal",
                 **kwargs: Any) -> None:
        """
        Args:
            render_mode: ``"rgb_array"``, ``"human"`` or None.
            scenario: scenario YAML path; None for the paper's lobby.
            realism: ``"ideal"`` (the v0 worlds) or ``"paper"`` (the v1 worlds: the imperfections of
                :mod:`mobimanip.envs.realism`, under any keyword given here).
            **kwargs: the keywords of the class docstring's list, or whole parts (``camera=CameraConfig(...)``).

        Raises:
            ValueError: for an unknown keyword (naming the closest valid one) or a bad value (naming the keyword,
                its config field, the value and what was expected).
        """
        self.realism = realism
        self.config: TrackGraspConfig = self.kwargs_table.build(with_realism(TRACK_GRASP_REALISM, realism, kwargs))
        super().__init__(render_mode, scenario, PARKED_BASE, self.config.render,
                         fixed_base=self.config.physics.rigid_parked_base)
        try:
            self._configure(self.config)
        except BaseException:
            self.close()
            raise

    def _configure(self, config: TrackGraspConfig) -> None:
        task, arm, detection = config.task, config.arm, config.detection
        names = self.world.object_names
        if task.target is not None and task.target not in names:
            raise ValueError(f"{type(self).__name__}: target must be one of {list(names)} or None, "
                             f"got {task.target!r}")
        physics_hz = 1.0 / self.sim.time_step
        substeps = physics_hz / arm.control_hz
        if not (substeps >= 1 and math.isclose(substeps, round(substeps), rel_tol=0.0, abs_tol=1e-9)):
            raise ValueError(f"{type(self).__name__}: control_hz must divide the {physics_hz:g} Hz physics rate "
                             f"(SimClient.time_step), got {arm.control_hz!r}")
        self.target_choice, self.motion, self.obs_mode = task.target, task.motion, task.obs_mode
        self.control = arm.control
        self.object_speed, self.turn_std = task.object_speed, task.turn_std
        self.control_dt = 1.0 / arm.control_hz
        self.substeps = round(substeps)
        self.lift_height, self.hold_time = task.lift_height, task.hold_time
        self.jitter_px, self.miss_prob = detection.jitter_px, detection.miss_prob
        self.contrast_scale = detection.contrast_scale
        self.calibration = config.calibration
        self.detector_name = detection.detector
        self.detector = None
        if task.obs_mode == "detection" and detection.detector != "mask":
            self.detector = make_detector(detection.detector, detection.weights, self.scenario)
        # A frame reaches the policy ``latency`` after it is taken: delivered ``frame_delay_steps`` steps after the
        # one it is taken in, at ``frame_substep`` (None: at the step's end, after the physics, as without latency).
        substeps_late = round(detection.latency / self.sim.time_step)
        self.frame_delay_steps, late_in_step = divmod(substeps_late, self.substeps)
        self.frame_substep = None if late_in_step == 0 else self.substeps - 1 - late_in_step
        if task.obs_mode == "state":  # no camera frames: the state is the simulator's, at once
            self.frame_delay_steps, self.frame_substep = 0, None
        self.detection_latency = substeps_late * self.sim.time_step
        self.camera = WristCamera(self.sim, *config.camera.size, lighting=config.camera.lighting)
        desk = self.scenario.desk
        self.desk_top = desk.size[2]
        self._desk_lo = np.array(desk.center) - np.array(desk.size[:2]) / 2
        self._desk_hi = np.array(desk.center) + np.array(desk.size[:2]) / 2
        # where the moving target's centre may go (map frame, m): (x, y) floats for _advance_target
        self._target_lo = tuple(float(v) for v in self._desk_lo + TARGET_EDGE_MARGIN)
        self._target_hi = tuple(float(v) for v in self._desk_hi - TARGET_EDGE_MARGIN)
        self.nominal_base_pose = np.array([desk.center[0] - DESK_STANDOFF, desk.center[1], 0.0])
        self.base_pose = self.nominal_base_pose.copy()  # this episode's (reset's ``base_pose`` option)
        self._parked_elsewhere = False
        self.robot.set_pose(self.base_pose)
        self.robot.park()
        if not config.physics.parked_wheel_contacts:
            self.robot.lift_onto_stand()
        self.sleep_idle_objects = config.physics.sleep_idle_objects
        self.robot.set_arm(ARM_DESK_VIEW)
        self.robot.set_gripper(2 * robot_model.FINGER_STROKE)
        self.robot.command_gripper(2 * robot_model.FINGER_STROKE)
        # Step once and put everything back before the snapshot: the first step of a new constraint (the
        # parked base) initialises solver state that restoreState does not reset, and without this the first
        # episode after construction would differ from every later one with the same seed.
        self.sim.step()
        self.robot.set_pose(self.base_pose)
        self.robot.set_arm(ARM_DESK_VIEW)
        self.robot.set_gripper(2 * robot_model.FINGER_STROKE)
        self._snapshot()
        if self.sleep_idle_objects:
            # The same scene with every object asleep in its shapes too: without it the first episode after
            # construction would start unlike later ones.
            self._settle_sleep(awake=None)
            self._snapshot()
        self._heights = {o.name: o.standing_height for o in self.scenario.objects}

        if arm.control == "ee_twist":
            high = np.r_[[arm.max_tcp_speed] * 3, [arm.max_tcp_angular_speed] * 3, 1.0].astype(np.float32)
        else:
            high = np.r_[[arm.max_joint_speed] * 6, 1.0].astype(np.float32)
        self.action_space = spaces.Box(-high, high, dtype=np.float32)
        lower, upper = self.robot.arm_lower.astype(np.float32), self.robot.arm_upper.astype(np.float32)
        vmax = self.robot.arm_max_velocity.astype(np.float32) * 2  # motors may overshoot briefly
        obs: dict[str, spaces.Space] = {
            "joint_pos": spaces.Box(lower, upper, dtype=np.float32),
            "joint_vel": spaces.Box(-vmax, vmax, dtype=np.float32),
            "gripper": spaces.Box(0.0, 2 * robot_model.FINGER_STROKE + 0.01, (1,), np.float32),
        }
        w, h = self.camera.width, self.camera.height
        if task.obs_mode == "state":
            obs["target_cam"] = target_cam_space()
        elif task.obs_mode == "detection":
            obs["detection"] = spaces.Box(np.zeros(6, np.float32),
                                          np.array([w, h, w, h, self.camera.far, 1.0], np.float32), dtype=np.float32)
        else:
            obs["rgb"] = spaces.Box(0, 255, (h, w, 3), np.uint8)
            obs["depth"] = spaces.Box(0.0, self.camera.far * 1.1, (h, w, 1), np.float32)
        #: Whether observations carry ``frame_age`` (the camera's frames arrive late: their time stamps' age).
        self.stamped = detection.latency > 0 and task.obs_mode != "state"
        if self.stamped:
            obs["frame_age"] = spaces.Box(0.0, FRAME_AGE_MAX, (1,), np.float32)
        self.observation_space = spaces.Dict(obs)
        self._sensor_space = self.observation_space  # what _observe builds and clips to (a subclass may re-present it)
        self.target_name = names[0]
        self.time = 0.0

    def prior_knowledge(self) -> dict[str, Path]:
        """The base class's files plus ``camera_info``: the wrist camera's ROS camera_info YAML.

        With a calibration error (``calibration``), ``camera_info`` holds the believed intrinsics and
        ``robot_urdf`` is a copy of the robot's URDF with the believed camera mounting
        (:mod:`mobimanip.envs.calibration`); the simulator renders with the true camera.
        """
        files = super().prior_knowledge()
        path = self._files_dir() / "wrist_camera_info.yaml"
        believed = None if self.calibration.exact else draw_calibration(self.camera.K, self.camera.width,
                                                                           self.calibration)
        if not path.is_file():
            K = self.camera.K if believed is None else believed.K
            write_camera_info(CameraInfo(self.camera.width, self.camera.height, K, robot_model.CAMERA_LINK), path)
        files["camera_info"] = path
        if believed is not None:
            urdf = self._files_dir() / "robot_believed.urdf"
            if not urdf.is_file():
                write_believed_urdf(files["robot_urdf"], urdf, believed.optical_error)
            files["robot_urdf"] = urdf
        return files

    # -- target motion ------------------------------------------------------------------------
    def _start_motion(self) -> None:
        """Put the target in the camera's view, clear of the other objects, and pick its heading."""
        if self.motion == "conveyor":
            self._heading = math.pi / 2  # along +y, the desk's long side in the paper's lobby
        else:
            self._heading = float(self.np_random.uniform(-math.pi, math.pi))
        position, rotation = self.robot.camera_pose()
        centre = position[:2] + rotation[:2, 2] * (position[2] - self.desk_top) / max(-rotation[2, 2], 1e-3)
        others = np.array([self.sim.base_pose(n)[0][:2] for n in self.world.object_names if n != self.target_name])
        half = np.array([0.10, 0.15])  # the start window, m: about the middle of a 128 px view at 0.6 m
        lo = np.maximum(centre - half, self._desk_lo + TARGET_EDGE_MARGIN)
        hi = np.minimum(centre + half, self._desk_hi - TARGET_EDGE_MARGIN)
        xy = self.sim.base_pose(self.target_name)[0][:2].copy()
        for _ in range(100):  # seeded rejection sampling; keep the scenario's place if the desk is too crowded
            candidate = self.np_random.uniform(lo, hi)
            if len(others) == 0 or np.min(np.hypot(*(others - candidate).T)) > START_CLEARANCE:
                xy = candidate
                break
        self._target_xy = (float(xy[0]), float(xy[1]))
        self._target_z = self.desk_top + self._heights[self.target_name] / 2
        self.sim.set_base_pose(self.target_name, (xy[0], xy[1], self._target_z), (0.0, 0.0, 0.0, 1.0))

    def _advance_target(self, dt: float) -> None:
        """Move the (not yet grasped) target ``dt`` seconds along its path; it stays upright and on the desk, at
        least ``TARGET_EDGE_MARGIN`` from its edges. Scalar arithmetic: this runs at every physics step, and the
        same IEEE operations on two floats cost a fraction of numpy's on two-element arrays."""
        if self.motion == "random_walk":
            self._heading += self.turn_std * math.sqrt(dt) * float(self.np_random.standard_normal())
        length = self.object_speed * dt
        x0, y0 = self._target_xy
        xy = [x0 + length * math.cos(self._heading), y0 + length * math.sin(self._heading)]
        lo, hi = self._target_lo, self._target_hi
        if self.motion == "conveyor":
            if xy[1] > hi[1]:
                xy[1] = lo[1]
        else:
            for axis in (0, 1):  # bounce off the desk edges
                if not lo[axis] <= xy[axis] <= hi[axis]:
                    xy[axis] = min(max(xy[axis], lo[axis]), hi[axis])
                    c, s = math.cos(self._heading), math.sin(self._heading)
                    self._heading = math.atan2(s if axis == 0 else -s, -c if axis == 0 else c)
        x, y = xy
        self._target_xy = (x, y)
        self.sim.set_base_pose(self.target_name, (x, y, self._target_z), (0.0, 0.0, 0.0, 1.0))
        self.sim.set_base_velocity(self.target_name, ((x - x0) / dt, (y - y0) / dt, 0.0), (0.0, 0.0, 0.0))

    # -- gym API --------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        names = self.world.object_names
        chosen = None if options is None else options.get("target")
        if chosen is not None and chosen not in names:
            raise ValueError(f"options['target'] must be one of the scene's objects {list(names)}, got {chosen!r}")
        self.target_name = chosen or self.target_choice or names[int(self.np_random.integers(len(names)))]
        self._restore()
        if self.sleep_idle_objects:
            self._settle_sleep(awake=self.target_name)
        self.base_pose = self.nominal_base_pose.copy()
        if options is not None and options.get("base_pose") is not None:
            self._park_at(options["base_pose"])
        elif self._parked_elsewhere:  # the weld keeps its last place through a state restore: bring it back
            self._park_at(self.nominal_base_pose)
        self._parked_elsewhere = not np.array_equal(self.base_pose, self.nominal_base_pose)
        self.robot.hold_arm()
        self._start_motion()
        self.time = 0.0
        self._substep: int | None = None
        self._held = 0.0
        self._grasped = False
        self._released = False
        self._frames: deque[dict[str, np.ndarray]] = deque(maxlen=self.frame_delay_steps + 1)
        #: The camera's latest frame (``CameraFrame``; None in ``obs_mode="state"``), as a robot's camera sends it:
        #: what ``mobimanip record`` logs for the detector to see again on replay.
        self.latest_frame = None
        if self.frame_substep is not None and self.obs_mode != "state":
            self._frames.append(self._perceive())  # the frame of the episode's start stands in for older ones
        obs = self._observe()
        return obs, self._info(False)

    def _settle_sleep(self, awake: str | None) -> None:
        """``sleep_idle_objects``: every desk object asleep but ``awake`` (the target; None: none), in the scene the
        snapshot holds. Bullet hands a body's sleep on to its collision shapes only at the end of a physics step, and
        those decide what the next step solves. So one step is taken with the new states and undone (the snapshot
        restored again): every episode then starts alike, whatever the one before it woke or let sleep."""
        for name in self.world.object_names:
            if name == awake:
                self.sim.keep_awake(name)
            else:
                self.sim.put_to_sleep(name)
        self.sim.step()
        self._restore()

    def _park_at(self, pose: Any) -> None:
        """Park the base at ``pose`` ``(x, y, theta)`` (map frame) for this episode: placed there, and the weld
        that holds it moved with it.

        Raises:
            ValueError: for a pose that is not 3 finite numbers, or further from the nominal pose than
                ``BASE_POSE_TOLERANCE``.
        """
        pose = np.asarray(pose, dtype=float)
        if pose.shape != (3,) or not np.isfinite(pose).all():
            raise ValueError(f"options['base_pose'] must be (x m, y m, theta rad), 3 finite numbers; got {pose!r}")
        offset = float(np.hypot(*(pose[:2] - self.nominal_base_pose[:2])))
        turn = abs(float(wrap_angle(pose[2] - self.nominal_base_pose[2])))
        if offset > BASE_POSE_TOLERANCE[0] or turn > BASE_POSE_TOLERANCE[1]:
            raise ValueError(f"options['base_pose'] {pose.tolist()} is {offset * 100:.1f} cm and "
                             f"{math.degrees(turn):.1f} deg from the parking pose {self.nominal_base_pose.tolist()}; "
                             f"expected within {BASE_POSE_TOLERANCE[0] * 100:.0f} cm and "
                             f"{math.degrees(BASE_POSE_TOLERANCE[1]):.0f} deg (the desk view is calibrated there)")
        self.base_pose = pose
        self.robot.set_pose(pose)
        if not self.robot.fixed_base:  # the weld holds the base where it was: move it along
            self.sim.move_constraint(self.sim.fixed_base_constraint("robot"), (pose[0], pose[1], 0.0),
                                     yaw_quaternion(float(pose[2])))

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        command = validate_action(action, self.action_space)
        if self.control == "ee_twist":
            jac = self.robot.tcp_jacobian()
            q_dot = jac.T @ np.linalg.solve(jac @ jac.T + 1e-4 * np.eye(6), command[:6])
        else:
            q_dot = command[:6]
        limit = self.robot.arm_max_velocity
        scale = max(1.0, float(np.max(np.abs(q_dot) / limit)))  # keep the direction, respect the limits
        self.robot.command_arm_velocities(q_dot / scale)
        self.robot.command_gripper(finger_gap_for(command[6]))
        dt = self.sim.time_step
        for k in range(self.substeps):
            if not self._released:
                self._advance_target(dt)
            self.robot.advance_arm_servo(dt)
            self._before_physics_step(dt)
            self.sim.step()
            if k == self.frame_substep:  # after the substep's physics, as the end-of-step frame is taken
                self._substep = k
                self._frames.append(self._perceive())
                self._substep = None
            if (k + 1) % CONTACT_CHECK_EVERY == 0 or k == self.substeps - 1:
                left, right = self.robot.finger_contacts(self.target_name)
                self._grasped = left > 0 and right > 0
                self._released = self._released or left > 0 or right > 0
        self.time += self.control_dt
        position = self.sim.base_pose(self.target_name)[0]
        lift = position[2] - self._heights[self.target_name] / 2 - self.desk_top
        lifted = self._grasped and lift >= self.lift_height
        self._held = self._held + self.control_dt if lifted else 0.0
        success = self._held >= self.hold_time - 1e-9
        on_desk = bool(np.all(position[:2] >= self._desk_lo - 0.02) and np.all(position[:2] <= self._desk_hi + 0.02))
        fell = position[2] < self.desk_top - 0.05 or (not on_desk and position[2] < self.desk_top + 0.02)
        obs = self._observe()
        info = self._info(success)
        reward = -info["tracking_error_m"] + (0.5 if lifted else 0.0) + (10.0 if success else 0.0)
        reward -= 5.0 if fell else 0.0
        return obs, float(reward), bool(success or fell), False, info

    def _before_physics_step(self, dt: float) -> None:
        """Hook called before each of the ``substeps`` physics steps of :meth:`step` (``dt`` s); a no-op here
        (the base stays parked). :mod:`mobimanip.envs.multi.base_arm` drives the base from it."""

    # -- observations ---------------------------------------------------------------------------
    def _observe(self) -> dict[str, np.ndarray]:
        """The observation; also keeps ``self._target_cam`` (target centre in the optical frame) for ``_info``."""
        position, rotation = self.robot.camera_pose()
        self._target_cam = rotation.T @ (self.sim.base_pose(self.target_name)[0] - position)
        q, qd = self.robot.arm_state()
        space = self._sensor_space
        # np.clip's result by its two ufuncs, without its Python wrapper (every step's path)
        joint_pos, joint_vel = space["joint_pos"], space["joint_vel"]
        obs = {"joint_pos": np.minimum(np.maximum(q, joint_pos.low), joint_pos.high).astype(np.float32),
               "joint_vel": np.minimum(np.maximum(qd, joint_vel.low), joint_vel.high).astype(np.float32),
               "gripper": np.array([min(max(self.robot.gripper_opening(), 0.0), float(space["gripper"].high[0]))],
                                   np.float32)}
        if self.obs_mode == "state":
            obs["target_cam"] = self._target_cam_observation()
            return obs
        if self.frame_substep is None:
            self._frames.append(self._perceive(position, rotation))
        # the frame taken frame_delay_steps steps ago (at the start of an episode, the first one)
        frame = {key: value.copy() for key, value in self._frames[0].items()}
        taken = float(frame.pop("time")[0])
        if self.stamped:
            frame["frame_age"] = np.array([min(self.time - taken, FRAME_AGE_MAX)], np.float32)
        return {**obs, **frame}

    def _perceive(self, position: np.ndarray | None = None, rotation: np.ndarray | None = None
                  ) -> dict[str, np.ndarray]:
        """What the camera and the detector make of the scene now: ``detection``, or ``rgb`` and ``depth``, and the
        episode ``time`` it is taken at (s; within a step, at the substep's end)."""
        if position is None or rotation is None:
            position, rotation = self.robot.camera_pose()
        frame = self.camera.capture(position, rotation, self.np_random, segmentation=self._needs_mask)
        self.latest_frame = frame
        if self.detector is not None:
            detection = detect_target(self.detector, frame.rgb, frame.depth, self.target_name)
            return {"detection": detection, "time": np.array([self._frame_time()])}
        if self.obs_mode == "detection":
            detection = detect_from_mask(frame, self.sim.bodies[self.target_name], self.np_random, self.jitter_px,
                                         self.miss_prob, contrast_scale=self.contrast_scale,
                                         noise_std=LIGHTING[self.camera.lighting]["noise_std"])
            return {"detection": detection.astype(np.float32), "time": np.array([self._frame_time()])}
        depth = np.clip(frame.depth, 0.0, self._sensor_space["depth"].high.max())[..., None]
        return {"rgb": frame.rgb, "depth": depth, "time": np.array([self._frame_time()])}

    @property
    def _needs_mask(self) -> bool:
        """Whether frames are rendered with a segmentation mask (only the mask detector reads one)."""
        return self.obs_mode == "detection" and self.detector is None

    def _frame_time(self) -> float:
        """The episode time now: at a mid-step frame, the end of its physics substep; else the step's end."""
        if self._substep is None:
            return self.time
        return self.time + (self._substep + 1) * self.sim.time_step

    def _target_cam_observation(self) -> np.ndarray:
        return np.minimum(np.maximum(self._target_cam, -TARGET_CAM_RANGE), TARGET_CAM_RANGE).astype(np.float32)

    def state_observation_space(self) -> spaces.Dict:
        """The observation space of ``obs_mode="state"``, whatever this env's mode (see :meth:`state_observation`)."""
        return spaces.Dict({**{k: self._sensor_space[k] for k in PROPRIOCEPTION}, "target_cam": target_cam_space()})

    def state_observation(self, observation: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """What ``obs_mode="state"`` would have observed at this step, given the step's ``observation`` in this
        env's mode: its joint and gripper readings plus ``target_cam`` (the simulator's ground truth).

        Privileged information for teacher-student training (a teacher that needs the detection, a student that
        sees the state; :mod:`mobimanip.training.dagger`); no policy of the env's own mode may read it.
        """
        return {**{k: observation[k] for k in PROPRIOCEPTION}, "target_cam": self._target_cam_observation()}

    def _tracking_error_px(self) -> tuple[float, bool]:
        """``(distance of the target centre's projection from the principal point in px, whether it is in the
        image)``; an unseen target reads the image's half-diagonal (finite, see the Info section)."""
        in_cam = self._target_cam
        K = self.camera.K
        if in_cam[2] > 1e-3:
            u, v = project(in_cam, K)
            if 0 <= u < self.camera.width and 0 <= v < self.camera.height:
                return float(math.hypot(u - K[0, 2], v - K[1, 2])), True
        return float(math.hypot(self.camera.width / 2, self.camera.height / 2)), False

    def _info(self, success: bool) -> dict[str, Any]:
        position = self.sim.base_pose(self.target_name)[0]
        tcp, _ = self.robot.link_pose(robot_model.TCP_LINK)
        error_px, visible = self._tracking_error_px()
        jac = self.robot.tcp_jacobian()
        base = self.robot.pose
        return {
            "is_success": bool(success),
            "true_pose": (float(base[0]), float(base[1]), float(base[2])),
            "tracking_error_px": error_px,
            "target_visible": visible,
            "tracking_error_m": float(np.linalg.norm(position - tcp)),
            "manipulability": float(math.sqrt(max(np.linalg.det(jac @ jac.T), 0.0))),
            "grasped": bool(self._grasped),
            "lift_height": float(position[2] - self._heights[self.target_name] / 2 - self.desk_top),
            "target": self.target_name,
            "target_position": tuple(float(v) for v in position),
            "time": self.time,
        }

    def raw_step_calls(self, poses: np.ndarray | None = None) -> Callable[[], None]:
        """The simulator calls one step makes: the target moves and the physics steps ``substeps`` times, plus
        one camera frame in the image modes (``poses`` is ignored: the base does not move here)."""
        position, _ = self.sim.base_pose(self.target_name)
        quaternion = (0.0, 0.0, 0.0, 1.0)
        camera_pose = self.robot.camera_pose()
        rng = np.random.default_rng(0)
        segmentation = self._needs_mask
        detector = self.detector

        def call() -> None:
            for _ in range(self.substeps):
                self.sim.set_base_pose(self.target_name, position, quaternion)
                self.sim.step()
            if self.obs_mode != "state":
                frame = self.camera.capture(*camera_pose, rng, segmentation=segmentation)
                if detector is not None:
                    detector(frame.rgb)

        return call


document_kwargs(TrackGraspEnv, KWARGS)
