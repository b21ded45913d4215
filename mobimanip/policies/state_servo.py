"""``state-servo``: position-based servoing on TrackGrasp-v0's ``state`` observation (the target's true position).

Not the paper's method: the paper sees the target through a detector and servos in the image (``ibvs``). In
``obs_mode="state"`` the observation holds the target's centre in the camera frame (``target_cam``, exact), and
the classical answer is position-based: put the tool centre point on the target and close. This is the
reference of the ``state`` table and the teacher of the learned state agents (``mobimanip dagger``): its action
is a function of the observations alone (the target's velocity is differenced from its observed positions), so
it labels the states a learner visits as it would act there itself.

Each step (all positions in base_link, m; velocities m/s):

* the target's centre ``p = R_bc target_cam + t_bc`` (camera pose ``T_bc`` from the joints, pinocchio) and its
  velocity ``v``, the observed positions differenced and low-pass filtered;
* ``approach``: drive the TCP to ``p`` plus a hover height that shrinks with the horizontal error (a funnel:
  ``min(max_hover, funnel_slope x horizontal error)``), at ``v + gain x error`` within the TCP speed bound, the
  tool's orientation held as at the first step; once the TCP is within ``close_radius`` of ``p``, or centred
  over it and no longer coming down (it rests on a tall object's top): ``close``;
* ``close``: keep tracking with the gripper closing for ``close_time``; then ``lift``;
* ``lift``: rise at ``lift_speed`` with the gripper closed; if the fingers close on nothing (gap below
  ``empty_gap``), open and approach again.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from mobimanip.classical.ibvs import rotation_vector
from mobimanip.classical.kinematics import ArmKinematics
from mobimanip.policies.base import Policy, check_arm_policy_setup


@dataclass(frozen=True)
class StateServoParams:
    """Settings of :class:`StateServoPolicy` (tuned on development seeds 0-19).

    Attributes:
        gain: proportional gain of the TCP position error, 1/s.
        orientation_gain: of the tool orientation error, 1/s.
        max_hover: the highest the TCP hovers above the target's centre while far off, m.
        funnel_slope: hover height per metre of horizontal error.
        close_radius: the TCP within this distance of the target's centre starts the closing, m.
        close_time: how long the gripper closes before the lift, s.
        lift_speed: m/s.
        empty_gap: a finger gap below this after closing means the grasp missed, m.
        velocity_smoothing: weight of the newest differenced velocity in the low-pass filter, in (0, 1].
        stall_steps: within ``stall_radius`` of the target's vertical axis, a TCP that has come down less than
            ``stall_drop`` in this many steps rests on the target's top (a tall object: its centre is out of the
            fingers' reach): close there.
        stall_drop: m.
        stall_radius: m (the fingers open 85 mm: a tall object this far off centre is still between them).
    """

    gain: float = 4.0
    orientation_gain: float = 2.0
    max_hover: float = 0.12
    funnel_slope: float = 3.0
    close_radius: float = 0.012
    close_time: float = 0.5
    lift_speed: float = 0.08
    empty_gap: float = 0.004
    velocity_smoothing: float = 0.3
    stall_steps: int = 6
    stall_drop: float = 0.002
    stall_radius: float = 0.025

    def __post_init__(self) -> None:
        for name in ("gain", "orientation_gain", "max_hover", "funnel_slope", "close_radius", "close_time",
                     "lift_speed", "empty_gap", "stall_steps", "stall_drop", "stall_radius"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"StateServoParams.{name} must be a positive number, got {value!r}")
        if not 0 < self.velocity_smoothing <= 1:
            raise ValueError(f"StateServoParams.velocity_smoothing must lie in (0, 1], got {self.velocity_smoothing!r}")


@dataclass
class StateServoState:
    """Per-env state: the phase, the time in it, the last target position and velocity, the held orientation."""

    phase: str = "approach"
    phase_time: float = 0.0
    last_target: np.ndarray | None = None
    heights: list[float] = field(default_factory=list)  # the TCP's height at each step of the approach, m
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    R_hold: np.ndarray | None = None


class StateServoPolicy(Policy):
    """Position-based servoing onto the target's observed centre, then close and lift (see the module docstring).

    Args:
        observation_space: TrackGrasp-v0's ``state`` observation space (``joint_pos``, ``gripper``, ``target_cam``).
        action_space: its action space (``ee_twist`` or ``joint_velocity``, then the gripper command).
        robot_urdf: path of the robot URDF (kinematics by pinocchio).
        camera_frame: the optical frame's name in the URDF.
        control_dt: the env's control period, s.
        control: ``"ee_twist"`` or ``"joint_velocity"``.
        params: the settings.
    """

    name = "state-servo"

    def __init__(self, observation_space: gym.Space, action_space: gym.Space, robot_urdf: Any, camera_frame: str,
                 control_dt: float, control: str = "ee_twist", params: StateServoParams | None = None) -> None:
        super().__init__(observation_space, action_space)
        check_arm_policy_setup("the state-servo policy", observation_space, "state", "target_cam", control,
                               control_dt)
        self.params = params or StateServoParams()
        self.kinematics = ArmKinematics(robot_urdf)
        self.camera_frame, self.control, self.dt = camera_frame, control, float(control_dt)

    def new_state(self) -> StateServoState:
        return StateServoState()

    def _target(self, q: np.ndarray, target_cam: np.ndarray) -> np.ndarray:
        """The target's centre in base_link, m."""
        T_bc = self.kinematics.forward(q, self.camera_frame)
        return T_bc[:3, :3] @ target_cam + T_bc[:3, 3]

    def _enter(self, state: StateServoState, phase: str) -> None:
        state.phase, state.phase_time = phase, 0.0
        state.heights.clear()

    def act(self, observation: dict[str, np.ndarray], state: StateServoState) -> np.ndarray:
        p = self.params
        q = np.asarray(observation["joint_pos"], float)
        gap = float(np.asarray(observation["gripper"]).reshape(-1)[0])
        target = self._target(q, np.asarray(observation["target_cam"], float))
        if state.last_target is not None:
            measured = (target - state.last_target) / self.dt
            state.velocity = (1 - p.velocity_smoothing) * state.velocity + p.velocity_smoothing * measured
        state.last_target = target
        T_bt = self.kinematics.forward(q, "tcp")
        tcp, R = T_bt[:3, 3], T_bt[:3, :3]
        if state.R_hold is None:
            state.R_hold = R.copy()
        state.phase_time += self.dt

        if state.phase == "lift":
            if gap < p.empty_gap:  # closed on nothing: open and try again
                self._enter(state, "approach")
            else:
                return self._action(q, np.array([0.0, 0.0, p.lift_speed]), R, state, gripper=-1.0)
        error = target - tcp
        if state.phase == "close":
            if state.phase_time >= p.close_time:
                self._enter(state, "lift")
            return self._action(q, state.velocity + p.gain * error, R, state, gripper=-1.0)
        horizontal = float(np.hypot(error[0], error[1]))
        hover = min(p.max_hover, p.funnel_slope * horizontal)
        desired = target + np.array([0.0, 0.0, hover])
        state.heights.append(float(tcp[2]))
        stalled = (horizontal < p.stall_radius and len(state.heights) > p.stall_steps
                   and state.heights[-p.stall_steps - 1] - state.heights[-1] < p.stall_drop)
        if float(np.linalg.norm(error)) < p.close_radius or stalled:
            self._enter(state, "close")
        return self._action(q, state.velocity + p.gain * (desired - tcp), R, state, gripper=1.0)

    def _action(self, q: np.ndarray, velocity: np.ndarray, R: np.ndarray, state: StateServoState,
                gripper: float) -> np.ndarray:
        """The env action for a TCP velocity (base_link) with the held orientation, scaled as a whole into the
        action box, then the gripper command."""
        omega = self.params.orientation_gain * rotation_vector(state.R_hold @ R.T)
        twist = np.r_[velocity, omega]
        if self.control == "joint_velocity":
            jac = self.kinematics.jacobian(q, "tcp")
            twist = jac.T @ np.linalg.solve(jac @ jac.T + 1e-4 * np.eye(6), twist)
        high = self.action_space.high[:6].astype(float)
        twist = twist / max(1.0, float(np.max(np.abs(twist) / high)))
        return np.r_[twist, gripper].astype(self.action_space.dtype)


def make_state_servo(env: gym.Env, **kwargs: Any) -> StateServoPolicy:
    """The state-servo grasp for a TrackGrasp-v0 env in ``obs_mode="state"``; kwargs: :class:`StateServoParams`."""
    from mobimanip import robot_model

    unwrapped = env.unwrapped
    return StateServoPolicy(env.observation_space, env.action_space, unwrapped.prior_knowledge()["robot_urdf"],
                            robot_model.CAMERA_LINK, unwrapped.control_dt, unwrapped.control,
                            StateServoParams(**kwargs))


__all__ = ["StateServoParams", "StateServoPolicy", "StateServoState", "make_state_servo"]
