"""A joint reference policy for ``base_arm_v0``: the arm servoes on the target, the base keeps the arm in reach.

Paper Sec. 3.2.2: "the mobile base can improve the manipulator's maneuverability by moving closer to the target,
when the arm extends to the edge of its workspace". :class:`ManipulabilityBasePolicy` does that: while the arm is
comfortable it stands still; when the manipulability ``Omega = sqrt(det(J J^T))`` of the TCP Jacobian (Eq. 14)
falls below a threshold, or the target's horizontal distance from the arm's base axis leaves a band of its reach,
it drives the base (unicycle twist) so that the target comes back ahead of the arm at a comfortable distance.
The target is estimated from the wrist camera's detection and the arm's forward kinematics (pinocchio), carried
along by wheel odometry while it is not detected; never from ``info``.

The arm part is pluggable: any object with ``predict(observation, episode_start=...) -> (action, state)`` (a
:class:`~mobimanip.policies.base.Policy`, an SB3 model). :func:`make_base_arm` plugs in the paper's IBVS grasp
(:func:`mobimanip.policies.ibvs.make_ibvs`) by default, or :class:`CentringArmPolicy`, a proportional stand-in that
only keeps the detected box centred.

Frames: ``base_link`` (x forward, y left, z up; on the ground at the drive axle) for positions and twists, the
camera optical frame (x right, y down, z forward) for image quantities.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from mobimanip.camera_info import read_camera_info
from mobimanip.classical.kinematics import ArmKinematics
from mobimanip.geometry import back_project, parse_detection, unicycle_step
from mobimanip.policies.base import Policy

BASE_AGENT = "base"
ARM_AGENT = "arm"

#: The UR5e's reach (m, from the shoulder axis), paper Sec. 4.1.1: "a workspace of 850 mm".
UR5E_REACH = 0.85

ARM_CHOICES = ("ibvs", "ibvs-predictive", "centring")


def _detection(observation: dict[str, np.ndarray]) -> tuple[np.ndarray, float] | None:
    """``(pixel (u, v) px, depth m)`` of a valid detection row ``(u, v, w, h, depth, valid)``, else None.

    Raises:
        ValueError: if the row has the wrong size or a NaN/inf.
    """
    row = parse_detection(observation["detection"])
    return None if row is None else (row[:2].copy(), float(row[4]))


def carry_by_odometry(point: np.ndarray, twist: np.ndarray, dt: float) -> np.ndarray:
    """A world-fixed point's coordinates in base_link after the base moved with ``twist`` for ``dt``.

    Args:
        point: the point in the old base_link, m, shape (3,).
        twist: ``(v m/s, omega rad/s)`` of the base over the step.
        dt: duration, s.

    Returns:
        The point in the new base_link (exact for a constant twist along the unicycle arc), m.
    """
    dx, dy, _ = unicycle_step((0.0, 0.0, 0.0), twist, dt)  # the base's motion, in the old base_link
    dth = float(twist[1]) * dt
    c, s = math.cos(dth), math.sin(dth)
    x, y = point[0] - dx, point[1] - dy
    return np.array([c * x + s * y, -s * x + c * y, point[2]])


# -------------------------------------------------------------------------------------------- the base
@dataclass
class BaseParams:
    """Settings of :class:`ManipulabilityBasePolicy`.

    Attributes:
        manipulability_low: the base engages when ``Omega`` (Eq. 14) falls below this (measured on the desk: 0.03
            with the arm in its start pose, below 0.015 once it folds over a target 0.4 m from its base axis) ...
        reach_high: ... or when the TCP lies farther than this fraction of :data:`UR5E_REACH` from the arm's base
            axis (horizontally).
        comfort: the base drives the target's horizontal distance from the arm's base axis to this fraction of the
            reach (on the desk ``Omega`` is highest, 0.05-0.1, for 0.55-0.8 m).
        distance_tolerance: the base disengages within this of the comfortable distance (m) ...
        bearing_tolerance: ... with the target's bearing from base_link within this (rad) ...
        manipulability_high: ... and ``Omega`` above this (hysteresis).
        linear_gain: forward speed per metre of distance error [1/s].
        angular_gain: yaw rate per radian of bearing [1/s].
        max_speed: bound of the commanded forward speed, m/s.
        max_angular_speed: bound of the commanded yaw rate, rad/s.
        max_age: a target estimate older than this (s, carried by odometry) is dropped.
    """

    manipulability_low: float = 0.015
    reach_high: float = 0.9
    comfort: float = 0.75
    distance_tolerance: float = 0.04
    bearing_tolerance: float = 0.10
    manipulability_high: float = 0.03
    linear_gain: float = 1.0
    angular_gain: float = 1.0
    max_speed: float = 0.2
    max_angular_speed: float = 0.4
    max_age: float = 3.0

    def __post_init__(self) -> None:
        for name in ("manipulability_low", "reach_high", "comfort", "distance_tolerance", "bearing_tolerance",
                     "linear_gain", "angular_gain", "max_speed", "max_angular_speed", "max_age"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        if not self.comfort < self.reach_high:
            raise ValueError(f"comfort ({self.comfort}) must be below reach_high ({self.reach_high})")
        if self.manipulability_high < self.manipulability_low:
            raise ValueError(f"manipulability_high ({self.manipulability_high}) must not be below "
                             f"manipulability_low ({self.manipulability_low})")


@dataclass
class BaseState:
    """Per-env state of :class:`ManipulabilityBasePolicy`."""

    target: np.ndarray | None = None  # the target estimate in base_link, m
    age: float = 0.0  # seconds since it was last detected
    engaged: bool = False
    history: dict[str, list] = field(default_factory=lambda: {"engaged": [], "manipulability": [], "distance": []})


@dataclass(frozen=True)
class Workspace:
    """Where the arm stands in its workspace (base_link, horizontal distances from the arm's base axis).

    Attributes:
        manipulability: ``Omega = sqrt(det(J J^T))`` of the TCP Jacobian (Eq. 14).
        tcp_distance: the TCP's horizontal distance, m.
        target_distance: the target's horizontal distance, m.
        bearing: the target's bearing from base_link's x axis, rad.
    """

    manipulability: float
    tcp_distance: float
    target_distance: float
    bearing: float


class ManipulabilityBasePolicy(Policy):
    """Drive the base when the arm nears the edge of its workspace (Sec. 3.2.2); otherwise stand still.

    Observation: ``base_arm_v0``'s ``base`` entry (``odometry``, ``joint_pos``, ``detection``; ``Omega`` is
    recomputed from the joints by pinocchio). Action: ``(v m/s, omega rad/s)``.

    Engaged when ``Omega < manipulability_low`` or the TCP's horizontal distance from the arm's base axis exceeds
    ``reach_high * reach``; it then commands ``omega = k_w * alpha`` (``alpha`` the target's bearing from
    base_link) and ``v = k_v * (d - comfort * reach) * cos(alpha)`` (``d`` the target's horizontal distance from
    the arm's base axis), and disengages once ``|d - comfort * reach| < distance_tolerance``,
    ``|alpha| < bearing_tolerance`` and ``Omega > manipulability_high``. Without a target estimate it stands
    still.

    Args:
        observation_space: the ``base`` agent's observation space.
        action_space: the ``base`` agent's action space.
        camera_info: path of the wrist camera's ROS camera_info YAML.
        robot_urdf: path of the robot URDF.
        control_dt: the env's step, s.
        params: thresholds and gains.
    """

    name = "manipulability-base"

    def __init__(self, observation_space: gym.Space, action_space: gym.Space, camera_info: Any, robot_urdf: Any,
                 control_dt: float, params: BaseParams | None = None) -> None:
        super().__init__(observation_space, action_space)
        if not isinstance(observation_space, gym.spaces.Dict) or "detection" not in observation_space.spaces:
            raise ValueError("the base policy needs obs_mode='detection' (a 'detection' entry), "
                             f"got {observation_space}")
        if not (math.isfinite(control_dt) and control_dt > 0):
            raise ValueError(f"control_dt must be > 0 s, got {control_dt!r}")
        self.params = params or BaseParams()
        self.camera = read_camera_info(camera_info)
        self.kinematics = ArmKinematics(robot_urdf)
        self.dt = float(control_dt)
        #: Where the arm's base (shoulder) axis crosses the ground, base_link (m): it does not move with q.
        self.arm_axis = self.kinematics.forward(np.zeros(6), self.kinematics.base_frame)[:2, 3].copy()

    def new_state(self) -> BaseState:
        return BaseState()

    def workspace(self, joint_pos: np.ndarray, target: np.ndarray) -> Workspace:
        """Where the arm at joints ``joint_pos`` (rad) stands relative to a ``target`` (base_link, m)."""
        tcp = self.kinematics.forward(joint_pos)[:2, 3]
        return Workspace(self.kinematics.manipulability(joint_pos), float(np.hypot(*(tcp - self.arm_axis))),
                         float(np.hypot(*(target[:2] - self.arm_axis))), float(math.atan2(target[1], target[0])))

    def act(self, observation: dict[str, np.ndarray], state: BaseState) -> np.ndarray:
        p = self.params
        q = np.asarray(observation["joint_pos"], float)
        odometry = np.asarray(observation["odometry"], float)
        if state.target is not None:  # carry the estimate along with the base's own motion
            state.target = carry_by_odometry(state.target, odometry, self.dt)
            state.age += self.dt
            if state.age > p.max_age:
                state.target, state.engaged = None, False
        detection = _detection(observation)
        if detection is not None:
            T_bc = self.kinematics.forward(q, self.camera.frame_id)
            state.target, state.age = back_project(*detection, self.camera.K, T_bc), 0.0
        if state.target is None:
            state.history["engaged"].append(False)
            return np.zeros(2, self.action_space.dtype)
        ws = self.workspace(q, state.target)
        comfort = p.comfort * UR5E_REACH
        if not state.engaged:
            state.engaged = ws.manipulability < p.manipulability_low or ws.tcp_distance > p.reach_high * UR5E_REACH
        elif (abs(ws.target_distance - comfort) < p.distance_tolerance and abs(ws.bearing) < p.bearing_tolerance
              and ws.manipulability > p.manipulability_high):
            state.engaged = False
        state.history["engaged"].append(state.engaged)
        state.history["manipulability"].append(ws.manipulability)
        state.history["distance"].append(ws.target_distance)
        if not state.engaged:
            return np.zeros(2, self.action_space.dtype)
        v = p.linear_gain * (ws.target_distance - comfort) * math.cos(ws.bearing)
        w = p.angular_gain * ws.bearing
        command = np.clip([v, w], [-p.max_speed, -p.max_angular_speed], [p.max_speed, p.max_angular_speed])
        return np.clip(command, self.action_space.low, self.action_space.high).astype(self.action_space.dtype)


# --------------------------------------------------------------------------------------------- the arm
class CentringArmPolicy(Policy):
    """A stand-in arm: a proportional TCP twist that keeps the detected box centred at a standoff depth.

    With the box centre ``(u, v)`` px at depth ``Z`` m the camera translates (no rotation) by
    ``gain * (Z (u - cx) / fx, Z (v - cy) / fy, Z - standoff)`` (camera axes), rotated into base_link: the TCP
    twist of ``control="ee_twist"``. Gripper open; still without a detection. No grasp.

    Args:
        observation_space: the ``arm`` agent's observation space (``detection`` mode).
        action_space: the ``arm`` agent's action space (``ee_twist``).
        camera_info: path of the wrist camera's ROS camera_info YAML.
        robot_urdf: path of the robot URDF.
        gain: proportional gain, 1/s.
        standoff: depth kept to the target, m.
    """

    name = "centring"

    def __init__(self, observation_space: gym.Space, action_space: gym.Space, camera_info: Any, robot_urdf: Any,
                 gain: float = 2.0, standoff: float = 0.35) -> None:
        super().__init__(observation_space, action_space)
        if action_space.shape != (7,):
            raise ValueError(f"the centring arm needs the ee_twist action Box(7,), got {action_space}")
        self.camera = read_camera_info(camera_info)
        self.kinematics = ArmKinematics(robot_urdf)
        self.gain, self.standoff = float(gain), float(standoff)

    def new_state(self) -> None:
        return None

    def act(self, observation: dict[str, np.ndarray], state: None) -> np.ndarray:
        action = np.zeros(7)
        action[6] = 1.0
        detection = _detection(observation)
        if detection is not None:
            pixel, depth = detection
            error_cam = back_project(pixel, depth, self.camera.K) - np.array([0.0, 0.0, self.standoff])
            T_bc = self.kinematics.forward(np.asarray(observation["joint_pos"], float), self.camera.frame_id)
            action[:3] = self.gain * T_bc[:3, :3] @ error_cam
        return np.clip(action, self.action_space.low, self.action_space.high).astype(self.action_space.dtype)


# ------------------------------------------------------------------------------------------ the joint one
class BaseArmReferencePolicy:
    """Both agents of ``base_arm_v0``, behind the policy interface of :class:`~mobimanip.policies.base.Policy`.

    ``predict({"base": obs, "arm": obs}, episode_start=...) -> ({"base": action, "arm": action}, state)``: a
    PettingZoo parallel env's dict of agent observations in, its dict of actions out (one env, not a batch).
    :meth:`act` is the same without the flags, for a plain PettingZoo loop.

    Args:
        base_policy: the base part (e.g. :class:`ManipulabilityBasePolicy`).
        arm_policy: the arm part: anything with ``predict(observation, episode_start=...) -> (action, state)``.
    """

    def __init__(self, base_policy: Any, arm_policy: Any) -> None:
        for role, part in (("base_policy", base_policy), ("arm_policy", arm_policy)):
            if not callable(getattr(part, "predict", None)):
                raise TypeError(f"{role} needs a predict(observation, episode_start=...) method, got {part!r}")
        self.base_policy, self.arm_policy = base_policy, arm_policy
        self._episode_start = True

    def reset(self) -> None:
        """Start a new episode: the next step (:meth:`predict` without flags, or :meth:`act`) resets both parts'
        internal state."""
        self._episode_start = True

    def predict(self, observation: dict[str, Any], state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[dict[str, np.ndarray], Any]:
        """Actions of both agents for one step of one env.

        Args:
            observation: ``{"base": ..., "arm": ...}``, each agent's observation (as the parallel env gives them).
            state: ignored (each part keeps its own internal state); returned unchanged, as SB3 does.
            episode_start: one flag (a bool or a shape ``(1,)`` array); true resets both parts' internal state.
                None starts an episode at the first step after construction or :meth:`reset`, and continues it
                otherwise.
            deterministic: passed on to both parts.

        Returns:
            ``({"base": action, "arm": action}, state)``.

        Raises:
            KeyError: if an agent's observation is missing.
            ValueError: if ``episode_start`` is not one flag.
        """
        missing = [agent for agent in (BASE_AGENT, ARM_AGENT) if agent not in observation]
        if missing:
            raise KeyError(f"observations lack the agents {missing}; got {sorted(observation)}")
        if episode_start is None:
            start = np.array([self._episode_start])
        else:
            start = np.asarray(episode_start, bool).reshape(-1)
            if start.shape != (1,):
                raise ValueError("episode_start must be one flag (the parallel env is one env), got shape "
                                 f"{np.shape(episode_start)}")
        self._episode_start = False
        base, _ = self.base_policy.predict(observation[BASE_AGENT], episode_start=start, deterministic=deterministic)
        arm, _ = self.arm_policy.predict(observation[ARM_AGENT], episode_start=start, deterministic=deterministic)
        return {BASE_AGENT: np.asarray(base), ARM_AGENT: np.asarray(arm)}, state

    def act(self, observations: dict[str, Any]) -> dict[str, np.ndarray]:
        """Actions of both agents for one step (the first call after :meth:`reset` starts an episode):
        :meth:`predict` without flags.

        Raises:
            KeyError: if an agent's observation is missing.
        """
        return self.predict(observations)[0]


def make_base_arm(env: Any, arm: str | Any = "ibvs", base_params: BaseParams | None = None,
                  **arm_kwargs: Any) -> BaseArmReferencePolicy:
    """The joint reference policy for a ``base_arm_v0`` parallel env.

    Args:
        env: a :class:`~mobimanip.envs.multi.base_arm.BaseArmParallelEnv` (``obs_mode="detection"``); the policies
            read its prior knowledge (camera_info, URDF), spaces, ``control_dt`` and ``control``, nothing else.
        arm: ``"ibvs"`` (the paper's IBVS grasp, :func:`mobimanip.policies.ibvs.make_ibvs`), ``"ibvs-predictive"``,
            ``"centring"`` (:class:`CentringArmPolicy`), or an arm policy object with ``predict``.
        base_params: settings of :class:`ManipulabilityBasePolicy`.
        **arm_kwargs: arguments of the named arm policy's factory.
    """
    files = env.prior_knowledge()
    base = ManipulabilityBasePolicy(env.observation_space(BASE_AGENT), env.action_space(BASE_AGENT),
                                    files["camera_info"], files["robot_urdf"], env.control_dt, base_params)
    if not isinstance(arm, str):
        arm_policy = arm
    elif arm == "centring":
        arm_policy = CentringArmPolicy(env.observation_space(ARM_AGENT), env.action_space(ARM_AGENT),
                                       files["camera_info"], files["robot_urdf"], **arm_kwargs)
    elif arm in ("ibvs", "ibvs-predictive"):
        from mobimanip.policies.ibvs import make_grasp_policy

        arm_policy = make_grasp_policy(env.observation_space(ARM_AGENT), env.action_space(ARM_AGENT), files,
                                       env.control_dt, env.control, arm == "ibvs-predictive", **arm_kwargs)
    else:
        raise ValueError(f"arm must be one of {ARM_CHOICES} or a policy object, got {arm!r}")
    return BaseArmReferencePolicy(base, arm_policy)


__all__ = ["ARM_CHOICES", "UR5E_REACH", "BaseArmReferencePolicy", "BaseParams", "BaseState", "CentringArmPolicy",
           "ManipulabilityBasePolicy", "Workspace", "carry_by_odometry", "make_base_arm"]
