"""``base_arm_v0``: the TrackGrasp scene as a PettingZoo ``ParallelEnv`` with a ``base`` and an ``arm`` agent.

The scene, the target's motion, the reward and the success test are :class:`~mobimanip.envs.track_grasp.TrackGraspEnv`'s
(composed, not copied): :class:`MobileTrackGraspEnv` adds a base that drives. It stays welded to the floor (an
unwelded base with the arm reaching out tips over, see ``MobileManipulator.park``), and the weld's world-side frame
is moved before every 240 Hz physics step along the unicycle model, so the base is kinematically driven but rigid,
and the arm's motors and contacts see it move.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections.abc import Sequence
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from mobimanip import robot_model
from mobimanip.envs.base import validate_action
from mobimanip.envs.track_grasp import KWARGS as TRACK_GRASP_KWARGS
from mobimanip.envs.track_grasp import TrackGraspEnv
from mobimanip.geometry import unicycle_step, yaw_from_quaternion, yaw_quaternion
from mobimanip.sim.robot import WHEEL_TORQUE

BASE_AGENT = "base"
ARM_AGENT = "arm"
AGENTS = (BASE_AGENT, ARM_AGENT)

#: Force limit of the weld that drives the base, N (pybullet's default for a constraint; the base weighs 98 kg).
BASE_WELD_FORCE = 500.0

#: Bounds of the ``odometry`` observation, as multiples of the robot's speed limits.
ODOMETRY_MARGIN = 2.0

#: Upper bound of the ``manipulability`` observation (the UR5e's sqrt(det(J J^T)) stays below 0.1).
MANIPULABILITY_HIGH = 1.0

#: The keywords of :class:`BaseArmParallelEnv`'s signature and ``scenario``; every other one is in TrackGraspEnv's
#: keyword table.
OWN_KWARGS = ("render_mode", "scenario", "max_cycles", "max_base_speed", "max_base_angular_speed")

#: TrackGraspEnv's keyword table, naming this env in its errors.
KWARGS = dataclasses.replace(TRACK_GRASP_KWARGS, env_name="base_arm_v0")


def wheel_odometry(wheel_rates: Sequence[float], radius: float = robot_model.WHEEL_RADIUS,
                   separation: float = robot_model.WHEEL_SEPARATION) -> np.ndarray:
    """Base twist of a differential drive from its wheel rates.

    Args:
        wheel_rates: ``(left, right)`` wheel angular velocities, rad/s (positive drives forward).
        radius: wheel radius, m.
        separation: distance between the wheel centres, m.

    Returns:
        ``(v m/s, omega rad/s)`` in the base frame.
    """
    left, right = float(wheel_rates[0]), float(wheel_rates[1])
    return np.array([radius * (left + right) / 2.0, radius * (right - left) / separation])


#: Clearance (m) the safety stop keeps between the chassis outline and obstacles; the collision grid's cells
#: alone let the bumper come to rest touching the desk.
BASE_SAFETY_MARGIN = 0.02


def _inflated(outline_xy: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """The chassis outline points ``(n, 2)`` pushed ``BASE_SAFETY_MARGIN`` outwards from the base centre."""
    offsets = outline_xy - np.asarray(pose[:2])
    return outline_xy + BASE_SAFETY_MARGIN * offsets / np.linalg.norm(offsets, axis=1, keepdims=True)

class MobileTrackGraspEnv(TrackGraspEnv):
    """TrackGrasp-v0 with a base that drives: :meth:`set_base_command` sets the twist the next steps execute.

    Before every physics step the commanded twist ``(v, omega)`` is clipped to the robot's speed limits and ramped
    under its acceleration limits (``MobileManipulator.limit_twist``), the pose is integrated along the unicycle
    model and the weld that holds the base (``park()``) is moved there; the drive wheels turn at the matching rates,
    and (ideal) wheel odometry reads the executed twist. A motion that would put the chassis footprint into an
    occupied cell of the scene (the desk, a wall) is not executed: the base then tries the turn alone, then the
    translation alone, else it stops (a safety field, as a mobile robot's safety scanner gives it);
    ``info["base_blocked"]`` says so. Everything else (spaces, reward, episode end) is TrackGraspEnv's; ``info``
    adds ``base_pose`` (map frame, m and rad) and ``base_twist`` (the executed ``(v, omega)``).

    Args:
        **kwargs: :class:`~mobimanip.envs.track_grasp.TrackGraspEnv` arguments.
    """

    def __init__(self, **kwargs: Any) -> None:
        if kwargs.get("rigid_parked_base"):
            raise ValueError("rigid_parked_base=True fixes the base to the world, and this env drives it; "
                             "expected rigid_parked_base=False (the weld that the base's motion moves)")
        super().__init__(**{**kwargs, "rigid_parked_base": False})  # whatever a realism preset says
        try:
            self._weld = self.sim.fixed_base_constraint("robot")
        except BaseException:
            self.close()
            raise
        self.base_command = np.zeros(2)
        self.base_blocked = False
        self._wheel_rates = np.zeros(2)  # rad/s, (left, right)

    def set_base_command(self, twist: Sequence[float]) -> None:
        """Set the base twist ``(v m/s, omega rad/s)`` (base frame) executed from the next step on."""
        twist = np.asarray(twist, dtype=float)
        if twist.shape != (2,) or not np.isfinite(twist).all():
            raise ValueError(f"base twist must be 2 finite numbers (v m/s, omega rad/s), got {twist!r}")
        self.base_command = twist.copy()

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        self.base_command = np.zeros(2)
        self.base_blocked = False
        self._wheel_rates = np.zeros(2)
        self.robot.set_base_state(self.base_pose)
        x, y, th = self.base_pose
        self.sim.move_constraint(self._weld, (x, y, 0.0), yaw_quaternion(th), BASE_WELD_FORCE)
        return super().reset(seed=seed, options=options)

    def _before_physics_step(self, dt: float) -> None:
        robot = self.robot
        twist = robot.limit_twist(self.base_command, dt)
        executed, pose = np.zeros(2), robot.pose.copy()
        v, w = twist
        for candidate in (twist, np.array([0.0, w]), np.array([v, 0.0])):  # the full twist, the turn, the drive
            if not candidate.any():
                continue
            candidate_pose = unicycle_step(robot.pose, candidate, dt)
            if not self.world.footprint_collides(_inflated(robot.footprint(candidate_pose), candidate_pose)):
                executed, pose = candidate, candidate_pose
                break
            self.base_blocked = True
        robot.set_base_state(pose, executed)
        self.sim.move_constraint(self._weld, (pose[0], pose[1], 0.0), yaw_quaternion(pose[2]), BASE_WELD_FORCE)
        half = robot_model.WHEEL_SEPARATION / 2
        rates = (np.array([executed[0] - executed[1] * half, executed[0] + executed[1] * half])
                 / robot_model.WHEEL_RADIUS)
        self.sim.velocity_control("robot", robot.wheel_joints, rates, [WHEEL_TORQUE] * 2)
        self._wheel_rates = rates

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        self.base_blocked = False
        return super().step(action)

    def odometry(self) -> np.ndarray:
        """Wheel odometry ``(v m/s, omega rad/s)``: the twist the wheels executed in the last physics step.

        The base is driven kinematically, so its wheels neither slip nor skid: ideal encoders read exactly the
        executed (rate-limited, possibly safety-stopped) twist. The simulated wheel joints' own rates are not
        used: the contact solver lets them lag the motors by up to ~15 % while the welded base turns.
        """
        return wheel_odometry(self._wheel_rates)

    def _info(self, success: bool) -> dict[str, Any]:
        info = super()._info(success)
        position, quaternion = self.sim.base_pose("robot")  # the welded base lags its reference by ~v * 20 ms
        info["true_pose"] = info["base_pose"] = (float(position[0]), float(position[1]),
                                                 yaw_from_quaternion(quaternion))
        info["base_twist"] = (float(self.robot.twist[0]), float(self.robot.twist[1]))
        info["base_blocked"] = bool(self.base_blocked)
        return info


class BaseArmParallelEnv(ParallelEnv):
    """Dynamic tracking grasp with a driving base (paper Sec. 3.2.2) as two cooperating agents.

    ## Description
    The scene of ``mobimanip/TrackGrasp-v0``: the robot stands 0.75 m before the desk, one object of Fig. 11 moves
    on the desk, and the arm must keep it in view, grasp it and lift it. Here the base drives too: the ``base``
    agent commands its twist, the ``arm`` agent the TCP twist and the gripper, and both get the same reward. As the
    paper puts it, the base can "improve the manipulator's maneuverability by moving closer to the target, when
    the arm extends to the edge of its workspace". The base is welded to the floor and the weld is moved along the
    unicycle model before every 240 Hz physics step (:class:`MobileTrackGraspEnv`): kinematically driven, rigid,
    deterministic; motions that would put the chassis into the desk or a wall are not executed. Both agents act at
    ``control_hz`` (20 Hz).

    ## Action Space
    * ``base``: ``Box(2,)`` float32 ``(v, omega)`` in the base frame, ``|v| <= max_base_speed`` m/s,
      ``|omega| <= max_base_angular_speed`` rad/s; executed under the robot's acceleration limits (1 m/s^2,
      2.5 rad/s^2).
    * ``arm``: TrackGrasp's ``Box(7,)``: with ``control="ee_twist"`` the TCP twist ``(vx, vy, vz, wx, wy, wz)``
      relative to the base, in base_link axes (m/s, rad/s), then the gripper command in ``[-1, 1]``
      (-1 closes, 1 opens); with ``control="joint_velocity"`` six joint rates (rad/s), then the gripper.

    Actions are clipped into their boxes; NaN or inf raise ``ValueError`` naming the agent and the index, a missing
    or unknown agent key raises ``ValueError``; a rejected action never reaches the physics.

    ## Observation Space
    * ``arm``: TrackGrasp's ``Dict`` for ``obs_mode`` (default ``"detection"``): ``joint_pos`` (6, rad),
      ``joint_vel`` (6, rad/s), ``gripper`` (1, finger gap, m) and ``detection`` (6: box centre ``u, v`` and size
      ``w, h`` in px, depth at the centre in m, validity flag; zeros when not detected).
    * ``base``: ``Dict`` with ``odometry`` (2: wheel-encoder ``v`` m/s and ``omega`` rad/s; the base does not
      slip), ``joint_pos`` (6, rad), ``manipulability`` (1: ``sqrt(det(J J^T))`` of the TCP Jacobian, Eq. 14, a
      function of the joints) and the arm's target entries for ``obs_mode`` (``detection``; ``target_cam``; or
      ``rgb`` and ``depth``).

    ## Rewards
    Both agents get TrackGrasp's reward: ``-distance(TCP, target)`` (m) per step, ``+0.5`` per step while the target
    is lifted by the gripper, ``+10`` on success, ``-5`` if the target leaves the desk.

    ## Starting State
    TrackGrasp's: the base at rest 0.75 m before the desk centre facing it, the arm looking down at the desk, the
    gripper open, the target somewhere in the camera's view, moving at ``object_speed``.

    ## Episode End
    Both agents terminate together on success (the target lifted ``lift_height`` for ``hold_time``) or when the
    target leaves the desk, and are truncated together after ``max_cycles`` steps (400, as TrackGrasp-v0's
    ``TimeLimit``). ``agents`` is then empty until the next ``reset``.

    ## Info
    Each agent gets (its own copy of) TrackGrasp's info: ``is_success``, ``tracking_error_px``, ``tracking_error_m``,
    ``manipulability``, ``grasped``, ``lift_height``, ``target``, ``target_position``, ``true_pose`` (the base, map
    frame), ``time``; plus ``base_pose`` ``(x, y, theta)`` (map frame, m, rad), ``base_twist`` (executed
    ``(v, omega)``) and ``base_blocked`` (a motion was refused this step). Ground truth: for evaluation only.

    ## Arguments
    * ``render_mode``: ``"rgb_array"`` (TrackGrasp's view of the desk and the hand, following the base; see
      ``render_size`` and ``render_camera``), ``"human"`` (PyBullet GUI) or None.
    * ``max_cycles``: steps until truncation (PettingZoo's name; ``parallel_api_test`` sets it).
    * ``max_base_speed``: bound of ``v``, m/s. ``max_base_angular_speed``: bound of ``omega``, rad/s.
    * ``obs_mode`` (here ``"detection"`` by default) and every other keyword of
      :class:`~mobimanip.envs.track_grasp.TrackGraspEnv` (``scenario``, ``target``, ``object_speed``, ``motion``,
      ``control``, ``control_hz``, ``camera_size``, ``lighting``, ...), mapped by name onto its config dataclasses.
      An unknown keyword raises ``ValueError`` naming it and the closest valid one.

    Seeding: only ``reset(seed=...)``; same seed and same actions give bitwise-identical observations.

    ## Version History
    * v0: initial release.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array", "human"], "name": "base_arm_v0",
                                          "render_fps": 20, "is_parallelizable": True}

    def __init__(self, render_mode: str | None = None, max_cycles: int = 400, max_base_speed: float = 0.3,
                 max_base_angular_speed: float = 0.5, obs_mode: str = "detection", **track_grasp_kwargs: Any) -> None:
        """
        Args:
            render_mode: ``"rgb_array"``, ``"human"`` or None.
            max_cycles: steps per episode before truncation.
            max_base_speed: action bound of the base's forward speed, m/s (at most the robot's 0.5 m/s).
            max_base_angular_speed: action bound of the base's yaw rate, rad/s (at most the robot's 1 rad/s).
            obs_mode: TrackGrasp's observation mode of the arm (``"detection"``, ``"state"`` or ``"rgbd"``).
            **track_grasp_kwargs: further :class:`~mobimanip.envs.track_grasp.TrackGraspEnv` keywords, by name.

        Raises:
            ValueError: for an unknown keyword (naming it and the closest valid one) or a bad value.
        """
        KWARGS.check_names(track_grasp_kwargs, extra=OWN_KWARGS)
        if int(max_cycles) != max_cycles or max_cycles < 1:
            raise ValueError(f"max_cycles must be a positive integer, got {max_cycles!r}")
        self.track_env = MobileTrackGraspEnv(render_mode=render_mode, obs_mode=obs_mode, **track_grasp_kwargs)
        try:
            robot = self.track_env.robot
            for name, value, limit in (("max_base_speed", max_base_speed, robot.max_linear_speed),
                                       ("max_base_angular_speed", max_base_angular_speed, robot.max_angular_speed)):
                if not (math.isfinite(value) and 0 < value <= limit):
                    raise ValueError(f"{name} must lie in (0, {limit}] (the robot's limit), got {value!r}")
        except BaseException:
            self.track_env.close()
            raise
        self.render_mode = render_mode
        self.max_cycles = int(max_cycles)
        self.possible_agents = list(AGENTS)
        self.agents: list[str] = []
        self.num_moves = 0
        high = np.array([max_base_speed, max_base_angular_speed], np.float32)
        arm_obs = self.track_env.observation_space
        odometry = ODOMETRY_MARGIN * np.array([robot.max_linear_speed, robot.max_angular_speed], np.float32)
        base_obs: dict[str, spaces.Space] = {
            "odometry": spaces.Box(-odometry, odometry, dtype=np.float32),
            "joint_pos": copy.deepcopy(arm_obs["joint_pos"]),  # own copies: each agent's space seeds on its own
            "manipulability": spaces.Box(0.0, MANIPULABILITY_HIGH, (1,), np.float32),
        }
        self._target_keys = [k for k in arm_obs.spaces if k not in ("joint_pos", "joint_vel", "gripper")]
        base_obs.update({k: copy.deepcopy(arm_obs[k]) for k in self._target_keys})
        self._observation_spaces: dict[str, gym.Space] = {BASE_AGENT: spaces.Dict(base_obs), ARM_AGENT: arm_obs}
        self._action_spaces: dict[str, gym.Space] = {BASE_AGENT: spaces.Box(-high, high, dtype=np.float32),
                                                     ARM_AGENT: self.track_env.action_space}

    # -- spaces ---------------------------------------------------------------------------------
    def observation_space(self, agent: str) -> gym.Space:
        """The observation space of ``agent`` (the same object at every call)."""
        return self._observation_spaces[self._check_agent(agent)]

    def action_space(self, agent: str) -> gym.Space:
        """The action space of ``agent`` (the same object at every call)."""
        return self._action_spaces[self._check_agent(agent)]

    def _check_agent(self, agent: str) -> str:
        if agent not in AGENTS:
            raise KeyError(f"unknown agent {agent!r}; the agents are {list(AGENTS)}")
        return agent

    # -- prior knowledge ------------------------------------------------------------------------
    def prior_knowledge(self) -> dict[str, Any]:
        """The files a real robot would load (``robot_urdf``, ``camera_info``, ...), as TrackGrasp gives them."""
        return self.track_env.prior_knowledge()

    @property
    def control_dt(self) -> float:
        """Duration of one step, s."""
        return self.track_env.control_dt

    @property
    def control(self) -> str:
        """The arm agent's control mode, ``"ee_twist"`` or ``"joint_velocity"`` (the ``control`` argument)."""
        return self.track_env.control

    # -- PettingZoo API -------------------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, dict[str, np.ndarray]], dict[str, dict[str, Any]]]:
        """Start an episode; ``seed`` seeds the env's one RNG (as Gymnasium's ``reset``).

        Returns:
            ``(observations, infos)``, one entry per agent.
        """
        obs, info = self.track_env.reset(seed=seed, options=options)
        self.agents = list(self.possible_agents)
        self.num_moves = 0
        return self._observations(obs, info), {agent: dict(info) for agent in self.agents}

    def step(self, actions: dict[str, Any]) -> tuple[dict[str, Any], dict[str, float], dict[str, bool],
                                                     dict[str, bool], dict[str, dict[str, Any]]]:
        """Apply both agents' actions for one control period.

        Raises:
            RuntimeError: if the episode has ended (call ``reset``).
            ValueError: for a missing or unknown agent key, or an action of the wrong shape or with NaN/inf.
        """
        if not self.agents:
            raise RuntimeError("step() called with no live agents: the episode has ended; call reset()")
        if not isinstance(actions, dict):
            raise ValueError(f"actions must be a dict keyed by agent {self.agents}, got {type(actions).__name__}")
        missing = [agent for agent in self.agents if agent not in actions]
        unknown = [agent for agent in actions if agent not in self.agents]
        if missing or unknown:
            raise ValueError(f"actions must have exactly the keys {self.agents}; missing {missing}, unknown {unknown}")
        checked = {}
        for agent in self.agents:  # check everything before anything moves
            try:
                checked[agent] = validate_action(actions[agent], self._action_spaces[agent])
            except ValueError as err:
                raise ValueError(f"agent {agent!r}: {err}") from err
        self.track_env.set_base_command(checked[BASE_AGENT])
        obs, reward, terminated, truncated, info = self.track_env.step(checked[ARM_AGENT])
        self.num_moves += 1
        truncated = truncated or self.num_moves >= self.max_cycles
        agents = self.agents
        observations = self._observations(obs, info)
        rewards = {agent: float(reward) for agent in agents}
        terminations = {agent: bool(terminated) for agent in agents}
        truncations = {agent: bool(truncated) for agent in agents}
        infos = {agent: dict(info) for agent in agents}
        if terminated or truncated:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def _observations(self, obs: dict[str, np.ndarray], info: dict[str, Any]) -> dict[str, dict[str, np.ndarray]]:
        space = self._observation_spaces[BASE_AGENT]
        odometry = np.clip(self.track_env.odometry(), space["odometry"].low, space["odometry"].high)
        base = {"odometry": odometry.astype(np.float32), "joint_pos": obs["joint_pos"].copy(),
                "manipulability": np.array([min(info["manipulability"], MANIPULABILITY_HIGH)], np.float32)}
        base.update({k: obs[k].copy() for k in self._target_keys})
        return {BASE_AGENT: base, ARM_AGENT: obs}

    def render(self) -> np.ndarray | None:
        """``rgb_array``: a ``(240, 320, 3)`` uint8 view from behind and above the robot; None otherwise."""
        return self.track_env.render()

    def close(self) -> None:
        """Release the simulator; safe to call twice."""
        self.track_env.close()


def parallel_env(**kwargs: Any) -> BaseArmParallelEnv:
    """The ``ParallelEnv`` (PettingZoo's module convention); kwargs: :class:`BaseArmParallelEnv`'s."""
    return BaseArmParallelEnv(**kwargs)


def env(**kwargs: Any) -> Any:
    """The same env as an AEC env (PettingZoo's ``parallel_to_aec``); kwargs: :class:`BaseArmParallelEnv`'s."""
    from pettingzoo.utils.conversions import parallel_to_aec

    return parallel_to_aec(parallel_env(**kwargs))


raw_env = BaseArmParallelEnv

__all__ = ["AGENTS", "ARM_AGENT", "BASE_AGENT", "BaseArmParallelEnv", "MobileTrackGraspEnv", "env", "parallel_env",
           "raw_env", "wheel_odometry"]
