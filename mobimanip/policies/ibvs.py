"""The dynamic tracking grasp of paper Sec. 3.2.2 as reference policies for ``mobimanip/TrackGrasp-v0``.

``ibvs`` (the paper): image-based visual servoing of the detected box centre with the wrist camera, then an
approach along the optical axis, close, lift; when the target is lost the arm stops and waits for it.
``ibvs-predictive`` (ours): the same, plus a constant-velocity Kalman filter on the target's position in the
(parked) base frame whose velocity is fed forward into the servo law, so that the lag of the proportional law
(``v / lambda``) vanishes, and which stands in for the detection while the target is missing.

What both add around the paper's law, for our camera mount (7 cm beside the tool axis, so the last 0.1 m of
the approach cannot see the target's top): the *plunge* to the grasp is blind and steers onto a target
estimate (the Kalman filter's, or for ``ibvs`` the velocity fitted to the last second of sightings), by the
measured TCP height; a missed or dropped grasp backs off and, if the target is out of sight by then,
*searches* for it from the first view before tracking again.

The servo law is :class:`~mobimanip.classical.ibvs.IBVSController` (Eq. 10-14): the point feature and its
log-depth drive the camera's translation, the feed-forward holds the camera pointing straight down (the
gripper vertical), and the roll about the optical axis is left free so that the null-space term of Eq. 13
climbs the manipulability gradient (Eq. 14).

Frames: ``base_link`` (x forward, z up) for positions and velocities; the camera optical frame (x right,
y down, z forward) for image quantities and camera twists.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from mobimanip.camera_info import read_camera_info
from mobimanip.classical.ibvs import IBVSController, IBVSParams, pointing_down, rotation_vector, scale_to_velocity_limit
from mobimanip.classical.kinematics import ArmKinematics
from mobimanip.classical.prediction import ConstantVelocityKalman
from mobimanip.geometry import back_project, parse_detection, project
from mobimanip.policies.base import Policy, check_arm_policy_setup

#: Phases of one grasp attempt, in order (after a missed grasp ``retreat`` leads back to ``track``, through
#: ``search`` when the target is out of view by then).
PHASES = ("track", "approach", "plunge", "close", "lift", "hold", "retreat", "search")

#: The phase table's transitions: the phases each phase may hand over to. Each phase has one handler
#: (``IBVSGraspPolicy._track`` for ``track``, ...) that returns the step's action and the next phase.
TRANSITIONS: dict[str, tuple[str, ...]] = {
    "track": ("approach",),  # aligned for ``align_steps`` steps
    "approach": ("plunge",),  # settled at the lowest depth over the target
    "plunge": ("close",),  # at the grasp height, or stalled
    "close": ("lift", "retreat"),  # closed on the target, or missed it
    "lift": ("hold",),  # lifted by ``lift_distance``
    "hold": ("retreat",),  # dropped, or held past ``hold_timeout``
    "retreat": ("track", "search"),  # backed off: the target in view, or not
    "search": ("track",),  # the target seen, or back at the first view
}

#: The plunge (lift) ends when the TCP is this close above (below) the height it goes to [m].
HEIGHT_TOLERANCE = 0.005

#: The plunge also ends when the TCP descends slower than this [m/s] (blocked by the object or the desk).
PLUNGE_STALL = 0.03

#: ``search`` moves the joints back to the first view with this gain [1/s] ...
SEARCH_GAIN = 2.0

#: ... until they are this close to it [rad].
SEARCH_TOLERANCE = 0.02

#: Gripper commands of the env's action (``-1`` closes, ``1`` opens).
OPEN, CLOSE = 1.0, -1.0


@dataclass
class GraspParams:
    """Settings of the grasp sequence around the servo law.

    Attributes:
        gain: ``lambda`` of Eq. 11 [1/s]; None picks 12 for the paper's law and 8 with the feed-forward. The
            plain law trails a moving target by ``v / lambda``, so it needs the higher gain; with the
            feed-forward the lower gain passes less box jitter on (each chosen on 40 seeded episodes at 0.1
            and 0.2 m/s, seeds 0-39; the reproduction runs other seeds).
        nullspace_gain: ``k0`` of Eq. 13 (manipulability ascent in the free roll).
        orientation_gain: gain of the feed-forward that keeps the optical axis vertical [1/s].
        track_depth: camera-to-target depth kept while tracking [m].
        approach_depth: depth down to which the approach is still servoed (the target still in view) [m].
        approach_speed: speed of the servoed descent along the optical axis [m/s].
        plunge_speed: speed of the final, partly blind, descent to the grasp [m/s] (the faster, the less the
            target moves while the camera cannot see it).
        align_px: image error under which the approach starts (and above which it pauses) [px].
        align_steps: consecutive aligned steps needed to start the approach (and, within ``plunge_px``
            at the approach depth, the final plunge).
        plunge_px: image error under which the final, partly blind, plunge starts [px].
        border_px: the approach stops descending where the target's box would come closer than this to the
            image border (a box cut by the border has a biased centre; large objects reach it above
            ``approach_depth``) [px].
        hold_time_constant: the plain law holds, through the blind part, the target's velocity fitted to where
            it saw the target over this long while aligned [s].
        grasp_below_top: how far below the seen top surface the TCP (between the fingertips) goes [m].
        close_time: time the fingers get to close before the lift [s].
        min_grip_gap: a finger gap below this after closing means the grasp missed [m].
        lift_speed: speed of the lift, straight up [m/s].
        lift_distance: how far to lift [m].
        retreat_distance: how far to back off along the optical axis after a missed grasp [m].
        hold_timeout: a grasp still held after this long is taken as failed and tried again [s]. TrackGrasp-v0
            ends the episode once the target has been held up for its ``hold_time`` (1 s); a hold that lasts
            longer holds something else, or the target too low (a fallen stick caught by its end, seen).
        predictive: feed the Kalman velocity forward (``ibvs-predictive``); False is the paper's law.
        accel_std: the Kalman filter's process noise [m/s^2] (the target bounces off the desk edges).
        measurement_std: its measurement noise [m] (box jitter and depth noise at about 0.3 m).
        max_coast: seconds the predictive policy follows the prediction without a detection [s].
        compensate_latency: (ours, with ``predictive``) where observations carry ``frame_age`` (late frames), the
            detection is back-projected from the camera pose at the frame's time (the joints then) and updates
            the tracker as of that time (so the tracker runs that far behind), and the servo steers on the tracker's
            estimate carried to now, projected into the current view, rather than on the late box. (Not the
            measurement shifted by the estimated velocity: fed back, that would reinforce a velocity error.)
    """

    gain: float | None = None
    nullspace_gain: float = 0.5
    orientation_gain: float = 2.0
    track_depth: float = 0.30
    approach_depth: float = 0.20
    approach_speed: float = 0.15
    plunge_speed: float = 0.30
    align_px: float = 10.0
    align_steps: int = 5
    plunge_px: float = 8.0
    border_px: float = 4.0
    hold_time_constant: float = 1.0
    grasp_below_top: float = 0.04
    close_time: float = 0.6
    min_grip_gap: float = 0.004
    lift_speed: float = 0.10
    lift_distance: float = 0.12
    retreat_distance: float = 0.15
    hold_timeout: float = 2.5
    predictive: bool = False
    accel_std: float = 1.0
    measurement_std: float = 0.006
    max_coast: float = 1.0
    compensate_latency: bool = True

    def __post_init__(self) -> None:
        if self.gain is None:
            self.gain = 8.0 if self.predictive else 12.0
        for name in ("gain", "orientation_gain", "track_depth", "approach_depth", "approach_speed", "plunge_speed",
                     "align_px", "close_time", "lift_speed", "lift_distance", "measurement_std"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        if self.approach_depth > self.track_depth:
            raise ValueError(f"approach_depth ({self.approach_depth}) must not exceed track_depth "
                             f"({self.track_depth})")
        if self.align_steps < 1:
            raise ValueError(f"align_steps must be >= 1, got {self.align_steps}")


@dataclass
class GraspState:
    """Per-env state of :class:`IBVSGraspPolicy`."""

    phase: str = "track"
    phase_time: float = 0.0
    aligned_steps: int = 0
    desired_depth: float = 0.30
    travel: float = 0.0  # distance still to go in plunge / lift / retreat [m]
    grasp_height: float = 0.0  # the TCP height (base_link z) the plunge goes down to [m]
    hold_velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))  # base_link [m/s]
    clock: float = 0.0  # time since the episode began [s]
    sightings: list[tuple[float, np.ndarray]] = field(default_factory=list)  # (time, target xy) while aligned
    grasp_offset: np.ndarray = field(default_factory=lambda: np.zeros(3))  # target estimate - grasp point [m]
    blind_start: np.ndarray = field(default_factory=lambda: np.zeros(3))  # the target seen at the plunge [m]
    blind_clock: float = 0.0  # when the plunge began [s]
    R_down: np.ndarray | None = None  # the camera orientation to hold (base_link), set at the first step
    q_home: np.ndarray | None = None  # the arm joints at the first step: the view ``search`` returns to [rad]
    tracker: ConstantVelocityKalman | None = None
    attempts: int = 0  # grasps that missed or dropped the target (for diagnostics)
    joint_track: list[tuple[float, np.ndarray]] = field(default_factory=list)  # (clock, q) of recent steps
    frame_age: float = 0.0  # how far behind now the tracker runs: the age of the latest frame [s]
    history: dict[str, list] = field(default_factory=lambda: {"phase": [], "error_px": [], "manipulability": []})


@dataclass(frozen=True)
class Sensed:
    """What one observation gives the phase handlers (base_link for positions, the optical frame for pixels).

    Attributes:
        q: the arm joints [rad], shape (6,).
        gap: the finger gap [m].
        row: the detection row ``u, v, w, h, depth, valid`` [px, m].
        measured: the target's top centre [px] and depth [m] as the camera sees it now, whole or cut by the
            image border; None when it is not detected.
        detection: what the servo steers on: ``measured``, or (ours) the tracker's prediction while the target
            is missing or cut by the border; None when there is neither.
        trusted: ``detection`` may start the approach or the plunge (a box inside the image, or predicted).
        T_bc: the camera (optical) frame's pose in base_link, 4x4.
        target_velocity: the feed-forward target velocity [m/s] (ours; zero for the paper's law).
    """

    q: np.ndarray
    gap: float
    row: np.ndarray
    measured: tuple[np.ndarray, float] | None
    detection: tuple[np.ndarray, float] | None
    trusted: bool
    T_bc: np.ndarray
    target_velocity: np.ndarray

    @property
    def axis(self) -> np.ndarray:
        """The optical axis in base_link (pointing down while the policy holds the camera vertical)."""
        return self.T_bc[:3, :3][:, 2]


@dataclass(frozen=True)
class Aim:
    """The servo's image quantities for one step: the seen point ``pixel`` [px] at ``depth`` [m], the point
    ``desired`` [px] where it would appear straight below the TCP, and the error ``|pixel - desired|`` [px]."""

    pixel: np.ndarray
    depth: float
    desired: np.ndarray
    error: float


@dataclass(frozen=True)
class Transition:
    """A phase handler's decision for one step.

    Attributes:
        action: the env action (joint velocities or TCP twist, then the gripper command).
        next_phase: the phase the next step runs in (one of ``TRANSITIONS[phase]``), or None to stay.
    """

    action: np.ndarray
    next_phase: str | None = None


class IBVSGraspPolicy(Policy):
    """Track the detected target with IBVS, approach along the optical axis, close, lift (Sec. 3.2.2).

    Observations: TrackGrasp-v0's ``detection`` mode (``joint_pos``, ``gripper`` and the ``detection`` row
    ``u, v, w, h, depth, valid``). Actions: ``joint_velocity`` (rad/s) or ``ee_twist`` (the TCP twist that
    the joint velocities give, base_link), then the gripper command.

    A phase table: each step perceives (:class:`Sensed`), then the handler of the current phase (one per
    phase of :data:`PHASES`) returns the action and the phase the next step runs in (a :class:`Transition`
    along :data:`TRANSITIONS`). :meth:`phase` and :meth:`tracking_history` show where an episode stands.

    Args:
        observation_space: the env's observation space.
        action_space: the env's action space.
        camera_info: path of the wrist camera's ROS camera_info YAML.
        robot_urdf: path of the robot URDF (kinematics by pinocchio).
        control_dt: the env's control period [s].
        control: ``"joint_velocity"`` or ``"ee_twist"``.
        params: the grasp sequence's settings.
    """

    name = "ibvs"

    def __init__(self, observation_space: gym.Space, action_space: gym.Space, camera_info: Any, robot_urdf: Any,
                 control_dt: float, control: str = "joint_velocity", params: GraspParams | None = None) -> None:
        super().__init__(observation_space, action_space)
        check_arm_policy_setup("the IBVS policy", observation_space, "detection", "detection", control, control_dt)
        self.params = params or GraspParams()
        self.camera = read_camera_info(camera_info)
        self.kinematics = ArmKinematics(robot_urdf)
        self.control, self.dt = control, float(control_dt)
        self.controller = IBVSController(
            self.kinematics, self.camera.K,
            IBVSParams(gain=self.params.gain, nullspace_gain=self.params.nullspace_gain, damping=1e-2,
                       max_joint_speed_fraction=0.5, task_dofs=(0, 1, 2, 3, 4), feature_dofs=(0, 1, 2)),
            camera_frame=self.camera.frame_id)
        #: The lateral servo of the final approach and the blind moves (plunge, close, lift): the point feature
        #: by camera translation in its image plane, with the roll held. The TCP sits 7 cm off the optical
        #: axis, so a roll left to the null space would swing it round while the camera cannot see the target
        #: (3.4 cm of drift in one plunge, measured); only the tracking phase leaves the roll free.
        self.lateral = IBVSController(
            self.kinematics, self.camera.K,
            IBVSParams(gain=self.params.gain, nullspace_gain=0.0, damping=1e-2, max_joint_speed_fraction=0.5,
                       task_dofs=(0, 1, 2, 3, 4, 5), feature_dofs=(0, 1)),
            camera_frame=self.camera.frame_id)
        T_ct = np.linalg.inv(self.kinematics.forward(np.zeros(6), self.camera.frame_id)) @ \
            self.kinematics.forward(np.zeros(6), "tcp")
        #: The TCP's position in the camera frame [m]: lateral offset and distance along the optical axis.
        self.tcp_in_camera = T_ct[:3, 3].copy()
        self.name = "ibvs-predictive" if self.params.predictive else "ibvs"
        #: The phase table: one handler per phase of :data:`PHASES`, ``(sensed, state) -> Transition``.
        self._handlers: dict[str, Callable[[Sensed, GraspState], Transition]] = {
            "track": self._track, "approach": self._approach, "plunge": self._plunge, "close": self._close,
            "lift": self._lift, "hold": self._hold, "retreat": self._retreat, "search": self._search}

    def new_state(self) -> GraspState:
        """A fresh grasp for one env; the servo controller's own log (:attr:`IBVSController.history`) starts
        afresh with it, so that it covers the episode under way."""
        p = self.params
        tracker = ConstantVelocityKalman(dim=3, accel_std=p.accel_std, measurement_std=p.measurement_std,
                                         max_coast=p.max_coast) if p.predictive else None
        self.controller.reset()
        return GraspState(desired_depth=p.track_depth, tracker=tracker)

    def _state(self, env_index: int) -> GraspState | None:
        """The grasp state of env ``env_index``, or None before the policy's first step."""
        if not self._states:
            return None
        if int(env_index) != env_index or not 0 <= env_index < len(self._states):
            raise ValueError(f"env_index must be an integer in 0..{len(self._states) - 1} (the envs this policy "
                             f"acts for), got {env_index!r}")
        return self._states[int(env_index)]

    def phase(self, env_index: int = 0) -> str:
        """The phase (one of :data:`PHASES`) that the next step of env ``env_index`` runs in."""
        state = self._state(env_index)
        return PHASES[0] if state is None else state.phase

    def tracking_history(self, env_index: int = 0) -> dict[str, list]:
        """The per-step log of env ``env_index``'s current (or last) episode, copied.

        Returns:
            ``{"phase": [...], "error_px": [...], "manipulability": [...]}``: the phase of every step, and for
            the servoed steps (``track`` and ``approach`` with a detection or prediction) the image error [px]
            and the manipulability ``Omega`` of Eq. 14. Empty lists before the first step.
        """
        state = self._state(env_index)
        history = GraspState().history if state is None else state.history
        return {key: list(values) for key, values in history.items()}

    # -- helpers ---------------------------------------------------------------------------------
    def _detection(self, observation: dict[str, np.ndarray]) -> tuple[np.ndarray, float] | None:
        row = parse_detection(observation["detection"])
        return None if row is None else (self.top_centre(row), float(row[4]))

    def top_centre(self, row: np.ndarray) -> np.ndarray:
        """The image point of the target's top face centre [px], from its box ``u, v, w, h``.

        Seen from above by a camera off the object's axis (the wrist camera sits 7 cm beside the TCP), an
        upright object shows its top face and part of its side; vertical edges point away from the principal
        point (their vanishing point when the optical axis is vertical). The top face therefore lies at the
        box's end farthest from the principal point: the box centre is shifted outwards by half the side's
        projected length, ``|h - w| / 2`` along the dominant image axis. For a 20 cm stick at 0.2 m this
        removes a 1.7 cm bias of the grasp point, more than a thin object tolerates between 2 cm wide pads.
        """
        u, v, w, h = (float(x) for x in row[:4])
        cx, cy = self.camera.K[0, 2], self.camera.K[1, 2]
        if abs(v - cy) >= abs(u - cx):
            v += math.copysign(max(h - w, 0.0) / 2.0, v - cy)
        else:
            u += math.copysign(max(w - h, 0.0) / 2.0, u - cx)
        return np.array([u, v])

    def _desired_point(self, q: np.ndarray, T_bc: np.ndarray, pixel: np.ndarray, depth: float) -> np.ndarray:
        """Where the seen target point would appear if it lay straight below the TCP, at its height [px].

        The point seen at ``pixel`` and ``depth`` fixes the height of the target's top (base_link z); the
        desired image point is the projection of the point at that height under the TCP. With the optical
        axis vertical this is ``K t / depth`` (``t`` the TCP in the camera frame); the projection also holds
        while the axis is still tilted (0.6 deg of tilt is 2 mm at the grasp, measured).
        """
        K = self.camera.K
        seen = self._target_in_base(T_bc, pixel, depth)
        below_tcp = self.kinematics.forward(q, "tcp")[:3, 3].copy()
        below_tcp[2] = seen[2]
        in_cam = T_bc[:3, :3].T @ (below_tcp - T_bc[:3, 3])
        return project(np.array([in_cam[0], in_cam[1], max(float(in_cam[2]), 1e-3)]), K)

    def _camera_twist_for(self, T_bc: np.ndarray, velocity_base: np.ndarray, state: GraspState) -> np.ndarray:
        """Camera twist (camera axes) translating at ``velocity_base`` and turning the optical axis down."""
        R = T_bc[:3, :3]
        omega = -self.params.orientation_gain * rotation_vector(state.R_down.T @ R)
        return np.r_[R.T @ velocity_base, omega]

    def _joint_velocities(self, q: np.ndarray, twist_cam: np.ndarray) -> np.ndarray:
        """Joint velocities realising a camera twist (Eq. 13 with manipulability ascent, no image feature)."""
        q_dot, _, _ = self.lateral.realise(q, twist_cam, self.dt)
        return np.zeros(6) if q_dot is None else q_dot

    def _action(self, q: np.ndarray, q_dot: np.ndarray, gripper: float) -> np.ndarray:
        """The env action: joint velocities or the TCP twist they give, scaled as a whole into the action box
        (clipping component by component would bend the motion), then the gripper command."""
        command = self.kinematics.jacobian(q, "tcp") @ q_dot if self.control == "ee_twist" else q_dot
        high = self.action_space.high[:6].astype(float)
        command = command / max(1.0, float(np.max(np.abs(command) / high)))
        return np.r_[command, gripper].astype(self.action_space.dtype)

    def _target_in_base(self, T_bc: np.ndarray, pixel: np.ndarray, depth: float) -> np.ndarray:
        return back_project(pixel, depth, self.camera.K, T_bc)

    def _usable(self, detection: tuple[np.ndarray, float] | None, row: np.ndarray) -> bool:
        """A detection whose box lies inside the image (a box cut by the border has a biased centre)."""
        if detection is None:
            return False
        u, v, w, h = row[:4]
        W, H = self.camera.width, self.camera.height
        return u - w / 2 > 0.5 and v - h / 2 > 0.5 and u + w / 2 < W - 0.5 and v + h / 2 < H - 0.5

    # -- the policy: one step is perception, then the current phase's handler ------------------------
    def act(self, observation: dict[str, np.ndarray], state: GraspState) -> np.ndarray:
        """One step: perceive, run the handler of ``state.phase``, enter the phase it hands over to."""
        sensed = self._perceive(observation, state)
        state.phase_time += self.dt
        state.clock += self.dt
        state.history["phase"].append(state.phase)
        transition = self._handlers[state.phase](sensed, state)
        if transition.next_phase is not None:
            self._enter(state, transition.next_phase)
        return transition.action

    def _perceive(self, observation: dict[str, np.ndarray], state: GraspState) -> Sensed:
        """What every phase handler needs of one observation; steps the tracker (ours) on the way.

        The first step of an episode also fixes the orientation to hold and the first view (``search``'s).
        """
        q = np.asarray(observation["joint_pos"], float)
        gap = float(np.asarray(observation["gripper"]).reshape(-1)[0])
        detection = self._detection(observation)
        measured = detection  # what the camera sees now, whole or cut by the border
        row = np.asarray(observation["detection"], float).reshape(-1)
        # A box cut by the image border still shows where the target went, but its centre is biased: it may
        # steer the tracking, not start the approach or the plunge, nor feed the tracker.
        trusted = self._usable(detection, row)
        T_bc = self.kinematics.forward(q, self.camera.frame_id)
        if state.R_down is None:
            state.R_down = pointing_down(T_bc[:3, :3])
            state.q_home = q.copy()
        target_velocity = np.zeros(3)  # base_link, m/s: the feed-forward (ours) or nothing (the paper)
        age = self._frame_age(observation)
        if age > 0:
            state.joint_track.append((state.clock, q.copy()))
            del state.joint_track[:-16]
        if state.tracker is not None:
            # Measure only while the target is seen from the standoff: closer in, the seen surface point slides
            # down and towards the camera (a 4 cm bias at the grasp depth, measured), so the tracker predicts.
            seen = trusted and state.phase in ("track", "approach")
            # A late frame was seen from where the camera was then; the tracker runs that far behind (it is updated
            # with what was seen, at the time it was seen) and its estimate is carried to now for the servo.
            z = self._target_in_base(self._camera_at(state, q, age), *detection) if seen else None
            state.tracker.step(self.dt, z)
            state.frame_age = age
            tracked = self._tracked(state)
            if tracked is not None:
                target_velocity = tracked[1]
                if age > 0 and detection is not None:  # ours: steer on the estimate now, not the late box
                    predicted = self._predicted_detection(T_bc, tracked[0])
                    if predicted is not None:
                        detection = predicted
                if not trusted:  # ours: servo on where the prediction puts it while it is missing or cut
                    predicted = self._predicted_detection(T_bc, tracked[0])
                    if predicted is not None:
                        detection, trusted = predicted, True
        return Sensed(q, gap, row, measured, detection, trusted, T_bc, target_velocity)

    def _frame_age(self, observation: dict[str, np.ndarray]) -> float:
        """How old the observation's frame is [s]: its ``frame_age`` where compensated, else 0 (taken now)."""
        if not (self.params.predictive and self.params.compensate_latency) or "frame_age" not in observation:
            return 0.0
        return float(np.asarray(observation["frame_age"]).reshape(-1)[0])

    def _camera_at(self, state: GraspState, q: np.ndarray, age: float) -> np.ndarray:
        """The camera pose (base_link, 4x4) ``age`` seconds ago: the joints of the steps around that time,
        interpolated (the arm moves smoothly within a step); now for ``age`` 0."""
        if age <= 0:
            return self.kinematics.forward(q, self.camera.frame_id)
        when = state.clock - age
        track = state.joint_track
        joints = track[0][1]
        for (t0, q0), (t1, q1) in itertools.pairwise(track):
            if t0 <= when <= t1:
                joints = q0 + (when - t0) / max(t1 - t0, 1e-9) * (q1 - q0)
                break
        else:
            if when >= track[-1][0]:
                joints = track[-1][1]
        return self.kinematics.forward(joints, self.camera.frame_id)

    def _enter(self, state: GraspState, phase: str) -> None:
        """Hand over from ``state.phase`` to ``phase`` (one of :data:`TRANSITIONS`); tracking starts afresh
        at ``track_depth``."""
        if phase not in TRANSITIONS[state.phase]:
            raise RuntimeError(f"no transition {state.phase!r} -> {phase!r}; {state.phase!r} leads to "
                               f"{TRANSITIONS[state.phase]}")
        state.phase, state.phase_time, state.aligned_steps = phase, 0.0, 0
        if phase == "track":
            state.desired_depth = self.params.track_depth

    # -- phase handlers: (sensed, state) -> Transition ------------------------------------------------
    def _track(self, sensed: Sensed, state: GraspState) -> Transition:
        """Servo the target under the TCP at ``track_depth``; approach once aligned ``align_steps`` steps."""
        if sensed.detection is None:
            return self._wait(sensed, state)
        p = self.params
        aim = self._aim(sensed)
        state.aligned_steps = state.aligned_steps + 1 if sensed.trusted and aim.error < p.align_px else 0
        next_phase = "approach" if state.aligned_steps >= p.align_steps else None
        return Transition(self._servo(sensed, state, aim), next_phase)

    def _approach(self, sensed: Sensed, state: GraspState) -> Transition:
        """Descend along the optical axis while aligned, to the lowest depth that keeps the box whole in view;
        settled there for ``align_steps`` steps within ``plunge_px``: the plunge."""
        if sensed.detection is None:
            return self._wait(sensed, state)
        p = self.params
        aim = self._aim(sensed)
        next_phase = None
        if not sensed.trusted:  # cut by the border: follow it, but neither descend nor count as aligned
            state.aligned_steps = 0
        elif aim.error < 2.0 * p.align_px:  # descend while aligned, pause otherwise
            floor = self._lowest_depth(sensed.row, aim.desired, aim.depth)
            state.desired_depth = max(floor, state.desired_depth - p.approach_speed * self.dt)
            at_depth = state.desired_depth <= floor + 1e-9 and aim.depth < floor + 0.02
            state.aligned_steps = state.aligned_steps + 1 if at_depth and aim.error < p.plunge_px else 0
            if state.aligned_steps >= p.align_steps:  # settled over the target: the final approach
                self._aim_the_plunge(sensed, state, aim)
                next_phase = "plunge"
        return Transition(self._servo(sensed, state, aim), next_phase)

    def _plunge(self, sensed: Sensed, state: GraspState) -> Transition:
        """The partly blind descent to the grasp height, steering over the target estimate; close at the
        height, or where the hand stalls."""
        # Steer by the measured TCP height: an arm that lags its command must not stop short. It also ends
        # where the hand stalls (a finger on the object or the desk: pushing on would topple the object).
        p = self.params
        remaining = self._tcp_height(sensed.q) - state.grasp_height
        descent = float(np.clip(remaining / (2.0 * self.dt), 0.0, p.plunge_speed))
        stalled = state.phase_time > 2 * self.dt and state.travel - remaining < PLUNGE_STALL * self.dt
        state.travel = remaining
        there = remaining < HEIGHT_TOLERANCE or stalled
        action = self._action(sensed.q, self._follow_down(sensed, state, descent), CLOSE if there else OPEN)
        return Transition(action, "close" if there else None)

    def _close(self, sensed: Sensed, state: GraspState) -> Transition:
        """Close the fingers for ``close_time`` while following the target; then lift, or retreat from a miss
        (a finger gap below ``min_grip_gap``)."""
        p = self.params
        next_phase = None
        if state.phase_time >= p.close_time:
            missed = sensed.gap < p.min_grip_gap
            state.travel = p.retreat_distance if missed else p.lift_distance
            state.attempts += int(missed)
            state.grasp_height = self._tcp_height(sensed.q)  # the lift is measured from here
            next_phase = "retreat" if missed else "lift"
        return Transition(self._action(sensed.q, self._follow_down(sensed, state, 0.0), CLOSE), next_phase)

    def _lift(self, sensed: Sensed, state: GraspState) -> Transition:
        """Lift straight up by ``lift_distance``, by the measured TCP height like the plunge (a loaded arm
        lags more); then hold."""
        p = self.params
        state.travel = state.grasp_height + p.lift_distance - self._tcp_height(sensed.q)
        rise = float(np.clip(state.travel / (2.0 * self.dt), 0.0, p.lift_speed))
        twist = self._camera_twist_for(sensed.T_bc, np.array([0.0, 0.0, rise]), state)
        action = self._action(sensed.q, self._joint_velocities(sensed.q, twist), CLOSE)
        return Transition(action, "hold" if state.travel < HEIGHT_TOLERANCE else None)

    def _hold(self, sensed: Sensed, state: GraspState) -> Transition:
        """Hold still with the fingers closed; dropped (the gap below ``min_grip_gap``) or held past
        ``hold_timeout``: back off and try again."""
        p = self.params
        next_phase = None
        if sensed.gap < p.min_grip_gap or state.phase_time > p.hold_timeout:
            state.travel = p.retreat_distance
            state.attempts += 1
            next_phase = "retreat"
        return Transition(self._action(sensed.q, np.zeros(6), CLOSE), next_phase)

    def _retreat(self, sensed: Sensed, state: GraspState) -> Transition:
        """Open and back off along the optical axis by ``retreat_distance``; track again as soon as the target
        is seen from half-way up (it may be leaving the view), or search for it."""
        p = self.params
        back = min(state.travel, p.approach_speed * self.dt)
        state.travel -= back
        next_phase = None
        if sensed.measured is not None and state.travel <= p.retreat_distance / 2:
            next_phase = "track"
        elif state.travel <= 1e-6:
            next_phase = "search"
        twist = self._camera_twist_for(sensed.T_bc, -sensed.axis * back / self.dt, state)
        return Transition(self._action(sensed.q, self._joint_velocities(sensed.q, twist), OPEN), next_phase)

    def _search(self, sensed: Sensed, state: GraspState) -> Transition:
        """Move the joints back to the first view, wide over the desk, until the target is seen or it is there;
        then track."""
        to_home = state.q_home - sensed.q
        done = sensed.measured is not None or np.max(np.abs(to_home)) < SEARCH_TOLERANCE
        q_dot = scale_to_velocity_limit(SEARCH_GAIN * to_home, 0.5 * self.kinematics.v_max)
        return Transition(self._action(sensed.q, q_dot, OPEN), "track" if done else None)

    # -- what the handlers share --------------------------------------------------------------------
    def _wait(self, sensed: Sensed, state: GraspState) -> Transition:
        """The paper: with the target lost, stop and wait for it to reappear."""
        state.aligned_steps = 0
        return Transition(self._action(sensed.q, np.zeros(6), OPEN))

    def _aim(self, sensed: Sensed) -> Aim:
        """The servoed point, its depth, the desired point below the TCP and the image error between them."""
        pixel, depth = sensed.detection
        desired = self._desired_point(sensed.q, sensed.T_bc, pixel, depth)
        return Aim(pixel, depth, desired, float(np.linalg.norm(pixel - desired)))

    def _servo(self, sensed: Sensed, state: GraspState, aim: Aim) -> np.ndarray:
        """The tracking law's action (Eq. 10-14, point and log-depth to ``desired_depth``, the target's velocity
        fed forward); remembers the target's motion while aligned, and logs the step."""
        feed_forward = self._camera_twist_for(sensed.T_bc, sensed.target_velocity, state)
        command = self.controller.step(sensed.q, aim.pixel[None], np.array([aim.depth]), aim.desired[None],
                                       self.dt, velocity_ff_cam=feed_forward, desired_depth=state.desired_depth)
        if sensed.trusted and aim.error < self.params.align_px:  # how the target moves while the law keeps up
            self._remember_motion(state, sensed.T_bc, aim.pixel, aim.depth, sensed.target_velocity)
        else:
            state.sightings.clear()
        state.history["error_px"].append(aim.error)
        state.history["manipulability"].append(command.manipulability)
        return self._action(sensed.q, command.q_dot, OPEN)

    def _aim_the_plunge(self, sensed: Sensed, state: GraspState, aim: Aim) -> None:
        """The grasp height (``grasp_below_top`` below the seen top) and the blind part's target offset."""
        travel = aim.depth + self.params.grasp_below_top - self.tcp_in_camera[2]
        state.grasp_height = self._tcp_height(sensed.q) - travel
        state.travel = travel
        self._start_blind(state, sensed.q, sensed.T_bc, aim.pixel, aim.desired, aim.depth)

    def _follow_down(self, sensed: Sensed, state: GraspState, descent: float) -> np.ndarray:
        """Joint velocities that follow the target estimate while descending at ``descent`` [m/s] along the
        optical axis (:meth:`_follow`)."""
        return self._follow(sensed.q, sensed.T_bc, state, sensed.axis * descent)

    def _tcp_height(self, q: np.ndarray) -> float:
        """The TCP's height (base_link z) at the joints ``q`` [m]."""
        return self.kinematics.forward(q, "tcp")[2, 3]

    def _lowest_depth(self, row: np.ndarray, desired: np.ndarray, depth: float) -> float:
        """The depth the approach may descend to [m]: ``approach_depth``, or higher where the target's box,
        centred on the desired point, would reach within ``border_px`` of the image border.

        Both the desired point's offset from the principal point and the box size scale as ``1 / depth``, so
        the box seen now at ``depth`` fixes the depth at which its outer edge meets the border.
        """
        K, margin = self.camera.K, self.params.border_px
        if row[5] < 0.5:  # predicted, not seen: no box to measure
            return self.params.approach_depth
        extent_u = abs(desired[0] - K[0, 2]) + row[2] / 2.0
        extent_v = abs(desired[1] - K[1, 2]) + row[3] / 2.0
        room_u = min(K[0, 2], self.camera.width - K[0, 2]) - margin
        room_v = min(K[1, 2], self.camera.height - K[1, 2]) - margin
        return max(self.params.approach_depth, depth * max(extent_u / room_u, extent_v / room_v))

    def _predicted_detection(self, T_bc: np.ndarray, position: np.ndarray) -> tuple[np.ndarray, float] | None:
        """The image point and depth where the tracker's predicted position lies, if it is in front of the camera."""
        in_cam = T_bc[:3, :3].T @ (position - T_bc[:3, 3])
        if in_cam[2] <= 0.05:
            return None
        return project(in_cam, self.camera.K), float(in_cam[2])

    def _remember_motion(self, state: GraspState, T_bc: np.ndarray, pixel: np.ndarray, depth: float,
                         target_velocity: np.ndarray) -> None:
        """The lateral velocity to hold through the blind part of the grasp (base_link, m/s).

        Ours holds the tracker's velocity estimate. The paper's law has no model of the target; it holds the
        target's horizontal velocity fitted (least squares) to where it saw it over the last
        ``hold_time_constant`` seconds of aligned tracking. (Its own averaged command is no substitute: while
        the error still converges, the proportional command includes the correction, 2 cm/s for a target
        standing still, which the blind plunge would carry 2 cm sideways; measured.)
        """
        if self.params.predictive:
            state.hold_velocity = target_velocity.copy()
            return
        state.sightings.append((state.clock, self._target_in_base(T_bc, pixel, depth)[:2]))
        state.sightings = [(t, xy) for t, xy in state.sightings if t > state.clock - self.params.hold_time_constant]
        times = np.array([t for t, _ in state.sightings])
        if len(times) < 3 or times[-1] - times[0] < 0.2:
            state.hold_velocity = np.zeros(3)
            return
        xy = np.array([xy for _, xy in state.sightings])
        dt = times - times.mean()
        slope = dt @ (xy - xy.mean(axis=0)) / float(dt @ dt)
        state.hold_velocity = np.array([slope[0], slope[1], 0.0])

    def _start_blind(self, state: GraspState, q: np.ndarray, T_bc: np.ndarray, pixel: np.ndarray,
                     desired: np.ndarray, depth: float) -> None:
        """Fix, at the start of the plunge, where the grasp point lies relative to the target estimate.

        The grasp point is where the image says the target is now: the TCP plus the residual image error
        (the lag of the proportional law, back-projected at ``depth``). The estimate that the blind part
        steers along is the tracker's (ours) or the target seen now, moving at the held velocity (the paper's
        law); keeping their offset fixed brings the TCP over the target on the way down.
        """
        seen = self._target_in_base(T_bc, pixel, depth)
        residual = seen - self._target_in_base(T_bc, desired, depth)
        grasp_point = self.kinematics.forward(q, "tcp")[:3, 3] + residual
        state.blind_start, state.blind_clock = seen, state.clock
        state.grasp_offset = self._target_estimate(state)[0] - grasp_point

    @staticmethod
    def _tracked(state: GraspState) -> tuple[np.ndarray, np.ndarray] | None:
        """The Kalman estimate now: position and horizontal velocity (base_link, m and m/s; the target moves on the
        desk), the position carried forward by the age of the frames the tracker runs on (0 for prompt frames);
        None without a tracker, before its first fix or once it has coasted too long."""
        tracker = state.tracker
        if tracker is None or not tracker.initialized or tracker.lost:
            return None
        velocity = tracker.velocity.copy()
        velocity[2] = 0.0
        if state.frame_age > 0:
            return tracker.position + velocity * state.frame_age, velocity
        return tracker.position.copy(), velocity

    def _target_estimate(self, state: GraspState) -> tuple[np.ndarray, np.ndarray]:
        """Position and velocity (base_link, m and m/s) of the target that the blind part steers along."""
        tracked = self._tracked(state)  # ours; the paper's law has no tracker
        if tracked is not None:
            return tracked
        return state.blind_start + state.hold_velocity * (state.clock - state.blind_clock), state.hold_velocity

    def _follow(self, q: np.ndarray, T_bc: np.ndarray, state: GraspState, extra_velocity: np.ndarray
                ) -> np.ndarray:
        """Move along ``extra_velocity`` (base_link, m/s) while steering the TCP over the target, the roll held.

        No image servo here: at the grasp depth the target's top leaves the bottom of the view (the camera
        sits 7 cm beside the TCP) and its clipped box misplaces the grasp point by more than a centimetre.
        The TCP follows the target estimate (:meth:`_target_estimate`) with the offset fixed at the plunge.
        """
        estimate, velocity = self._target_estimate(state)
        tcp = self.kinematics.forward(q, "tcp")[:3, 3]
        offset = estimate - state.grasp_offset - tcp
        lateral = velocity + self.params.gain * np.array([offset[0], offset[1], 0.0])
        twist = self._camera_twist_for(T_bc, lateral + extra_velocity, state)
        return self._joint_velocities(q, twist)


def make_grasp_policy(observation_space: gym.Space, action_space: gym.Space, prior_knowledge: Mapping[str, Any],
                      control_dt: float, control: str, predictive: bool = False, **kwargs: Any) -> IBVSGraspPolicy:
    """The IBVS grasp for anything that gives TrackGrasp's arm observation and takes its action: a
    TrackGrasp-v0 env (:func:`make_ibvs` reads these from it), or ``base_arm_v0``'s ``arm`` agent.

    Args:
        observation_space: the arm's observation space (``obs_mode="detection"``).
        action_space: the arm's action space.
        prior_knowledge: the env's ``prior_knowledge()`` (``camera_info`` and ``robot_urdf`` are read).
        control_dt: the env's control period [s].
        control: the env's arm control, ``"joint_velocity"`` or ``"ee_twist"``.
        predictive: ``ibvs-predictive`` (ours) rather than the paper's ``ibvs``.
        **kwargs: :class:`GraspParams`.
    """
    params = GraspParams(predictive=predictive, **kwargs)
    return IBVSGraspPolicy(observation_space, action_space, prior_knowledge["camera_info"],
                           prior_knowledge["robot_urdf"], control_dt, control, params)


def _make(env: gym.Env, predictive: bool, **kwargs: Any) -> IBVSGraspPolicy:
    unwrapped = env.unwrapped
    return make_grasp_policy(env.observation_space, env.action_space, unwrapped.prior_knowledge(),
                             unwrapped.control_dt, unwrapped.control, predictive, **kwargs)


def make_ibvs(env: gym.Env, **kwargs: Any) -> IBVSGraspPolicy:
    """The paper's IBVS grasp for a TrackGrasp-v0 env (``obs_mode="detection"``); kwargs: :class:`GraspParams`."""
    return _make(env, False, **kwargs)


def make_ibvs_predictive(env: gym.Env, **kwargs: Any) -> IBVSGraspPolicy:
    """IBVS grasp with the constant-velocity Kalman feed-forward (ours); kwargs: :class:`GraspParams`."""
    return _make(env, True, **kwargs)


__all__ = ["PHASES", "TRANSITIONS", "Aim", "GraspParams", "GraspState", "IBVSGraspPolicy", "Sensed", "Transition",
           "make_grasp_policy", "make_ibvs", "make_ibvs_predictive"]
