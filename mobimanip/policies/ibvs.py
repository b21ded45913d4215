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

import math
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from mobimanip.camera_info import read_camera_info
from mobimanip.classical.ibvs import IBVSController, IBVSParams, pointing_down, rotation_vector, scale_to_velocity_limit
from mobimanip.classical.kinematics import ArmKinematics
from mobimanip.classical.prediction import ConstantVelocityKalman
from mobimanip.geometry import back_project, parse_detection, project
from mobimanip.policies.base import Policy

#: Phases of one grasp attempt, in order (after a missed grasp ``retreat`` leads back to ``track``, through
#: ``search`` when the target is out of view by then).
PHASES = ("track", "approach", "plunge", "close", "lift", "hold", "retreat", "search")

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
    history: dict[str, list] = field(default_factory=lambda: {"phase": [], "error_px": [], "manipulability": []})


class IBVSGraspPolicy(Policy):
    """Track the detected target with IBVS, approach along the optical axis, close, lift (Sec. 3.2.2).

    Observations: TrackGrasp-v0's ``detection`` mode (``joint_pos``, ``gripper`` and the ``detection`` row
    ``u, v, w, h, depth, valid``). Actions: ``joint_velocity`` (rad/s) or ``ee_twist`` (the TCP twist that
    the joint velocities give, base_link), then the gripper command.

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
        if not isinstance(observation_space, gym.spaces.Dict) or "detection" not in observation_space.spaces:
            raise ValueError("the IBVS policy needs TrackGrasp-v0's obs_mode='detection' "
                             f"(a 'detection' entry), got {observation_space}")
        if control not in ("joint_velocity", "ee_twist"):
            raise ValueError(f"control must be 'joint_velocity' or 'ee_twist', got {control!r}")
        if not (math.isfinite(control_dt) and control_dt > 0):
            raise ValueError(f"control_dt must be > 0 s, got {control_dt!r}")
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

    def new_state(self) -> GraspState:
        p = self.params
        tracker = ConstantVelocityKalman(dim=3, accel_std=p.accel_std, measurement_std=p.measurement_std,
                                         max_coast=p.max_coast) if p.predictive else None
        return GraspState(desired_depth=p.track_depth, tracker=tracker)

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

    def _set_phase(self, state: GraspState, phase: str) -> None:
        state.phase, state.phase_time, state.aligned_steps = phase, 0.0, 0

    # -- the policy --------------------------------------------------------------------------------
    def _usable(self, detection: tuple[np.ndarray, float] | None, row: np.ndarray) -> bool:
        """A detection whose box lies inside the image (a box cut by the border has a biased centre)."""
        if detection is None:
            return False
        u, v, w, h = row[:4]
        W, H = self.camera.width, self.camera.height
        return u - w / 2 > 0.5 and v - h / 2 > 0.5 and u + w / 2 < W - 0.5 and v + h / 2 < H - 0.5

    def act(self, observation: dict[str, np.ndarray], state: GraspState) -> np.ndarray:
        p = self.params
        q = np.asarray(observation["joint_pos"], float)
        gap = float(np.asarray(observation["gripper"]).reshape(-1)[0])
        detection = self._detection(observation)
        measured = detection  # what the camera sees now, whole or cut by the border
        # A box cut by the image border still shows where the target went, but its centre is biased: it may
        # steer the tracking, not start the approach or the plunge, nor feed the tracker.
        trusted = self._usable(detection, np.asarray(observation["detection"], float).reshape(-1))
        T_bc = self.kinematics.forward(q, self.camera.frame_id)
        if state.R_down is None:
            state.R_down = pointing_down(T_bc[:3, :3])
            state.q_home = q.copy()
        target_velocity = np.zeros(3)  # base_link, m/s: the feed-forward (ours) or nothing (the paper)
        if state.tracker is not None:
            # Measure only while the target is seen from the standoff: closer in, the seen surface point slides
            # down and towards the camera (a 4 cm bias at the grasp depth, measured), so the tracker predicts.
            seen = trusted and state.phase in ("track", "approach")
            z = self._target_in_base(T_bc, *detection) if seen else None
            state.tracker.step(self.dt, z)
            tracked = self._tracked(state.tracker)
            if tracked is not None:
                target_velocity = tracked[1]
                if not trusted:  # ours: servo on where the prediction puts it while it is missing or cut
                    predicted = self._predicted_detection(T_bc, tracked[0])
                    if predicted is not None:
                        detection, trusted = predicted, True
        state.phase_time += self.dt
        state.clock += self.dt
        state.history["phase"].append(state.phase)
        axis = T_bc[:3, :3][:, 2]  # the optical axis in base_link (pointing down)

        if state.phase in ("track", "approach"):
            if detection is None:  # the paper: stop and wait for the target to reappear
                state.aligned_steps = 0
                return self._action(q, np.zeros(6), OPEN)
            pixel, depth = detection
            desired = self._desired_point(q, T_bc, pixel, depth)
            error = float(np.linalg.norm(pixel - desired))
            if state.phase == "track":
                state.aligned_steps = state.aligned_steps + 1 if trusted and error < p.align_px else 0
                if state.aligned_steps >= p.align_steps:
                    self._set_phase(state, "approach")
            elif not trusted:  # cut by the border: follow it, but neither descend nor count as aligned
                state.aligned_steps = 0
            elif error < 2.0 * p.align_px:  # descend while aligned, pause otherwise
                floor = self._lowest_depth(np.asarray(observation["detection"], float), desired, depth)
                state.desired_depth = max(floor, state.desired_depth - p.approach_speed * self.dt)
                at_depth = state.desired_depth <= floor + 1e-9 and depth < floor + 0.02
                state.aligned_steps = state.aligned_steps + 1 if at_depth and error < p.plunge_px else 0
                if state.aligned_steps >= p.align_steps:  # settled over the target: the final approach
                    travel = depth + p.grasp_below_top - self.tcp_in_camera[2]
                    state.grasp_height = self.kinematics.forward(q, "tcp")[2, 3] - travel
                    state.travel = travel
                    self._start_blind(state, q, T_bc, pixel, desired, depth)
                    self._set_phase(state, "plunge")
            feed_forward = self._camera_twist_for(T_bc, target_velocity, state)
            command = self.controller.step(q, pixel[None], np.array([depth]), desired[None], self.dt,
                                           velocity_ff_cam=feed_forward, desired_depth=state.desired_depth)
            if trusted and error < p.align_px:  # remember how the target moves while the law keeps up with it
                self._remember_motion(state, T_bc, pixel, depth, target_velocity)
            else:
                state.sightings.clear()
            state.history["error_px"].append(error)
            state.history["manipulability"].append(command.manipulability)
            return self._action(q, command.q_dot, OPEN)

        if state.phase in ("plunge", "close"):
            descent = 0.0
            if state.phase == "plunge":
                # Steer by the measured TCP height: an arm that lags its command must not stop short.
                # It also ends where the hand stalls (a finger on the object or the desk: pushing on would
                # topple the object).
                remaining = self.kinematics.forward(q, "tcp")[2, 3] - state.grasp_height
                descent = float(np.clip(remaining / (2.0 * self.dt), 0.0, p.plunge_speed))
                stalled = state.phase_time > 2 * self.dt and state.travel - remaining < PLUNGE_STALL * self.dt
                state.travel = remaining
                if remaining < HEIGHT_TOLERANCE or stalled:
                    self._set_phase(state, "close")
            elif state.phase_time >= p.close_time:
                missed = gap < p.min_grip_gap
                state.travel = p.retreat_distance if missed else p.lift_distance
                state.attempts += int(missed)
                state.grasp_height = self.kinematics.forward(q, "tcp")[2, 3]  # the lift is measured from here
                self._set_phase(state, "retreat" if missed else "lift")
            q_dot = self._follow(q, T_bc, state, axis * descent)
            return self._action(q, q_dot, OPEN if state.phase == "plunge" else CLOSE)
        if state.phase == "lift":  # by the measured TCP height, like the plunge (a loaded arm lags more)
            state.travel = state.grasp_height + p.lift_distance - self.kinematics.forward(q, "tcp")[2, 3]
            rise = float(np.clip(state.travel / (2.0 * self.dt), 0.0, p.lift_speed))
            if state.travel < HEIGHT_TOLERANCE:
                self._set_phase(state, "hold")
            twist = self._camera_twist_for(T_bc, np.array([0.0, 0.0, rise]), state)
            return self._action(q, self._joint_velocities(q, twist), CLOSE)
        if state.phase == "hold":
            if gap < p.min_grip_gap or state.phase_time > p.hold_timeout:  # dropped it: back off, try again
                state.travel = p.retreat_distance
                state.attempts += 1
                self._set_phase(state, "retreat")
            return self._action(q, np.zeros(6), CLOSE)
        if state.phase == "search":  # back to the first view, wide over the desk, until the target is seen
            to_home = state.q_home - q
            if measured is not None or np.max(np.abs(to_home)) < SEARCH_TOLERANCE:
                state.desired_depth = p.track_depth
                self._set_phase(state, "track")
            q_dot = scale_to_velocity_limit(SEARCH_GAIN * to_home, 0.5 * self.kinematics.v_max)
            return self._action(q, q_dot, OPEN)
        # retreat: open, back off along the optical axis, then track again (as soon as the target is seen from
        # half-way up: it may be leaving the view), or search for it
        step = min(state.travel, p.approach_speed * self.dt)
        state.travel -= step
        if measured is not None and state.travel <= p.retreat_distance / 2:
            state.desired_depth = p.track_depth
            self._set_phase(state, "track")
        elif state.travel <= 1e-6:
            self._set_phase(state, "search")
        twist = self._camera_twist_for(T_bc, -axis * step / self.dt, state)
        return self._action(q, self._joint_velocities(q, twist), OPEN)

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
    def _tracked(tracker: ConstantVelocityKalman | None) -> tuple[np.ndarray, np.ndarray] | None:
        """The Kalman estimate: position and horizontal velocity (base_link, m and m/s; the target moves on the
        desk), or None without a tracker, before its first fix or once it has coasted too long."""
        if tracker is None or not tracker.initialized or tracker.lost:
            return None
        velocity = tracker.velocity.copy()
        velocity[2] = 0.0
        return tracker.position.copy(), velocity

    def _target_estimate(self, state: GraspState) -> tuple[np.ndarray, np.ndarray]:
        """Position and velocity (base_link, m and m/s) of the target that the blind part steers along."""
        tracked = self._tracked(state.tracker)  # ours; the paper's law has no tracker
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


def _make(env: gym.Env, predictive: bool, **kwargs: Any) -> IBVSGraspPolicy:
    unwrapped = env.unwrapped
    files = unwrapped.prior_knowledge()
    params = GraspParams(predictive=predictive, **kwargs)
    return IBVSGraspPolicy(env.observation_space, env.action_space, files["camera_info"], files["robot_urdf"],
                           unwrapped.control_dt, unwrapped.control, params)


def make_ibvs(env: gym.Env, **kwargs: Any) -> IBVSGraspPolicy:
    """The paper's IBVS grasp for a TrackGrasp-v0 env (``obs_mode="detection"``); kwargs: :class:`GraspParams`."""
    return _make(env, False, **kwargs)


def make_ibvs_predictive(env: gym.Env, **kwargs: Any) -> IBVSGraspPolicy:
    """IBVS grasp with the constant-velocity Kalman feed-forward (ours); kwargs: :class:`GraspParams`."""
    return _make(env, True, **kwargs)


__all__ = ["PHASES", "GraspParams", "GraspState", "IBVSGraspPolicy", "make_ibvs", "make_ibvs_predictive"]
