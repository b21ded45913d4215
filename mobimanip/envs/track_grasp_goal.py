"""``mobimanip/TrackGraspGoal-v0``: TrackGrasp-v0 as a goal-conditioned env for Hindsight Experience Replay.

The observation is panda-gym's (``RobotTaskEnv``): a ``Dict`` of ``observation`` (the flat robot and sensing
vector), ``achieved_goal`` and ``desired_goal``; :meth:`TrackGraspGoalEnv.compute_reward` recomputes the reward
of any (achieved, desired) pair, one or a batch, as stable-baselines3's ``HerReplayBuffer`` needs.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces

from mobimanip.envs.config import ConfigError, KwargTable, check_choice, check_number, document_kwargs
from mobimanip.envs.track_grasp import KWARGS, PROPRIOCEPTION, TARGET_CAM_RANGE, TrackGraspConfig, TrackGraspEnv
from mobimanip.geometry import compose, inverse

REWARD_TYPES = ("sparse", "dense")

#: The observation modes with flat observations (HER stores and relabels flat vectors; ``rgbd`` gives images).
GOAL_OBS_MODES = ("state", "detection")

#: ``achieved_goal`` and ``desired_goal`` are clipped to this many metres per axis of the parked base_link frame
#: (the desk lies well inside it; an object that leaves the desk ends the episode).
GOAL_RANGE = TARGET_CAM_RANGE


def goal_distance(achieved_goal: np.ndarray, desired_goal: np.ndarray) -> np.ndarray:
    """Distance from the achieved goal to the vertical ray that rises from the desired goal, m (in float64).

    ``d = sqrt(dx^2 + dy^2 + min(dz, 0)^2)`` with ``(dx, dy, dz) = achieved - desired``: the Euclidean distance
    when the achieved point is not above the desired one, the horizontal distance when it is (lifting higher
    than asked costs nothing, as TrackGrasp-v0's success counts any lift from ``lift_height`` up).

    Args:
        achieved_goal: ``(3,)`` or ``(n, 3)`` points, m, in a frame whose z axis points up.
        desired_goal: the same shape, in the same frame.

    Returns:
        ``()`` or ``(n,)`` distances, m.
    """
    difference = np.asarray(achieved_goal, np.float64) - np.asarray(desired_goal, np.float64)
    below = np.minimum(difference[..., 2], 0.0)
    return np.sqrt(difference[..., 0] ** 2 + difference[..., 1] ** 2 + below ** 2)


def goal_reward(distance: np.ndarray, reward_type: str, distance_threshold: float) -> np.ndarray:
    """panda-gym's goal reward: ``-(distance > distance_threshold)`` (sparse: 0 or -1) or ``-distance`` (dense).

    Args:
        distance: goal distances, m, any shape.
        reward_type: ``"sparse"`` or ``"dense"``.
        distance_threshold: the sparse reward's tolerance, m.

    Returns:
        Rewards (float64) of ``distance``'s shape.
    """
    if reward_type == "sparse":
        return np.where(np.asarray(distance) > distance_threshold, -1.0, 0.0)
    return -np.asarray(distance, np.float64)


@dataclass(frozen=True)
class GoalRewardConfig:
    """The goal reward of TrackGraspGoal-v0 (see :class:`TrackGraspGoalEnv`'s Rewards).

    Attributes:
        reward_type: ``"sparse"`` (``-1`` unless the goal distance, :func:`goal_distance`, is at most
            ``distance_threshold``, else ``0``) or ``"dense"`` (minus the goal distance, m).
        distance_threshold: the sparse reward's tolerance on the goal distance, m; less than the task's
            ``lift_height``, or the object resting on the desk would already count as lifted.
    """

    reward_type: str = "sparse"
    distance_threshold: float = 0.02

    def __post_init__(self) -> None:
        check_choice(self, "reward_type", REWARD_TYPES)
        check_number(self, "distance_threshold", low=0.0, low_open=True, unit="m")


@dataclass(frozen=True)
class TrackGraspGoalConfig(TrackGraspConfig):
    """Every setting of TrackGraspGoal-v0: TrackGrasp-v0's parts plus ``goal`` (:class:`GoalRewardConfig`).

    Raises:
        ConfigError: for ``obs_mode="rgbd"`` (HER needs flat vectors) or a ``distance_threshold`` not below
            ``lift_height``.
    """

    goal: GoalRewardConfig = field(default_factory=GoalRewardConfig)

    def __post_init__(self) -> None:
        if self.task.obs_mode not in GOAL_OBS_MODES:
            raise ConfigError(type(self).__name__, "task.obs_mode", self.task.obs_mode,
                              f"one of {list(GOAL_OBS_MODES)} (HER stores flat vectors; 'rgbd' observes images: "
                              f"use mobimanip/TrackGrasp-v0 for it)")
        if not self.goal.distance_threshold < self.task.lift_height:
            raise ConfigError(type(self).__name__, "goal.distance_threshold", self.goal.distance_threshold,
                              f"a number < lift_height = {self.task.lift_height:g} (m): the object resting on the "
                              f"desk lies lift_height below the desired goal and must not reach it")


#: The env's keyword arguments: TrackGrasp-v0's, plus ``reward_type`` and ``distance_threshold``.
GOAL_KWARGS = KwargTable("TrackGraspGoalEnv", TrackGraspGoalConfig, {
    **KWARGS.flat,
    "reward_type": ("goal", "reward_type"),
    "distance_threshold": ("goal", "distance_threshold"),
})


class TrackGraspGoalEnv(TrackGraspEnv):
    """TrackGrasp-v0 (paper Sec. 3.2.2 and 4.3.3) as a goal-conditioned env, for Hindsight Experience Replay.

    ## Description
    The scene, the moving target, the physics, the actions and the episode end are
    :class:`~mobimanip.envs.track_grasp.TrackGraspEnv`'s (grasp the object moving on the desk and lift it); the
    observation and the reward follow panda-gym's ``RobotTaskEnv`` (``PickAndPlace``): a ``Dict`` of
    ``observation``, ``achieved_goal`` and ``desired_goal``, and a vectorised :meth:`compute_reward`, so that
    stable-baselines3's ``HerReplayBuffer`` can relabel stored transitions with goals achieved later.

    **The goal.** Frame: the parked ``base_link`` frame (x forward, y left, z up; its origin on the floor under the
    base, which stays parked at ``base_pose`` for the whole episode), metres.

    * ``achieved_goal``: the target object's centre.
    * ``desired_goal``: the point ``lift_height`` above where the object would rest, upright on the desk, at its
      current place: the object's current ``x, y``, and ``z`` = desk top + half the object's standing height +
      ``lift_height``.

    The goal distance ``d`` (:func:`goal_distance`) is the distance from the achieved goal to the vertical ray
    that rises from the desired goal: the Euclidean distance, except that being higher than the desired goal costs
    nothing, since TrackGrasp-v0's success counts any lift from ``lift_height`` up (the reference ``ibvs`` grasp
    lifts some 12 cm; with the plain distance its successes would end on a reward of -1).

    The desired goal follows the object across the desk (and in the hand), so the goal says "lift it where it is"
    rather than "carry it somewhere": for the env's own goal ``d = max(lift_height - lift, 0)``, ``lift`` being
    ``info["lift_height"]`` (the centre's height above its resting height), and the resting object is
    ``lift_height`` (5 cm) from its goal. A fixed point above the start, as in ``PickAndPlace``, would ask for a
    carry that the task does not ask for, as the target moves. Relabelled goals (later positions of the object)
    teach where the object goes when pushed, grasped or lifted. Unlike panda-gym's, the desired goal thus moves
    within an episode; a relabelled goal is a fixed point, and the reward of a stored step is that of the
    observation after it (``desired_goal`` included), as ``step`` computes it.

    ## Action Space
    TrackGrasp-v0's: ``Box(7,)`` float32, a TCP twist (``control="ee_twist"``, base_link frame, m/s and rad/s) or
    joint velocities (``"joint_velocity"``, rad/s), then the gripper command in ``[-1, 1]``; clipped to the box,
    NaN/inf raise ``ValueError``.

    ## Observation Space
    A ``Dict`` (float32):

    * ``observation``: TrackGrasp-v0's observation of the same ``obs_mode`` as one flat vector, with its
      bounds: ``joint_pos`` (6, rad), ``joint_vel`` (6, rad/s), ``gripper`` (1, the finger gap, m), then for
      ``state`` ``target_cam`` (3, the target's centre in the camera's optical frame, m): shape (16,); for
      ``detection`` ``detection`` (6: box centre ``u, v`` and size ``w, h`` in px, depth at the centre in m, a
      validity flag; zero when invalid): shape (19,). ``observation_parts`` gives each entry's slice.
    * ``achieved_goal`` (3,) and ``desired_goal`` (3,): the goal above, m, clipped to ``GOAL_RANGE`` (3 m) per
      axis.

    ``obs_mode="rgbd"`` is refused (``ValueError``): HER stores and relabels flat vectors.

    **What it reveals.** ``observation`` is exactly the base env's observation, flattened: nothing more. The
    achieved goal adds the object's position (ground truth, as panda-gym's achieved goal does): in ``state`` the
    base env already gives it (``target_cam`` with the joint angles), in ``detection`` it is new, which HER needs
    in any case. The desired goal adds nothing beyond it: its ``x, y`` are the achieved goal's, and its ``z`` is a
    constant of the episode, the resting height that the achieved goal shows at reset plus ``lift_height``.

    ## Rewards
    ``compute_reward(achieved_goal, desired_goal, info)`` of the observation that ``step`` returns, with ``d`` the
    goal distance (m, above): ``reward_type="sparse"`` (default) ``-(d > distance_threshold)``, i.e. ``0`` within
    ``distance_threshold`` (2 cm) of the goal and ``-1`` elsewhere; ``"dense"``: ``-d``. It depends on the goals
    alone (``info`` is ignored), so relabelled rewards are exact; TrackGrasp-v0's shaped reward is not used.

    **Sparse reward and success.** ``info["is_success"]`` keeps TrackGrasp-v0's meaning (the object grasped, lifted
    at least ``lift_height``, held so for ``hold_time`` s), which depends on contacts and on history and so is not
    a function of the goals. A sparse reward of 0 (panda-gym's success, ``d <= distance_threshold``) means, for the
    env's own goal, ``lift >= lift_height - distance_threshold`` at that step, grasped or not. So every step with
    ``is_success`` has reward 0, but not the converse: the reward does not ask for the grasp, the hold time nor the
    last ``distance_threshold`` of the lift (a tossed or pushed-up object reaches the goal too). The episode ends
    on TrackGrasp-v0's success, as before.

    ## Starting State
    TrackGrasp-v0's: the arm looks down at the desk, the gripper is open, the target starts in the camera's view and
    moves at ``object_speed``.

    ## Episode End
    TrackGrasp-v0's: terminated on success or when the target falls off the desk; truncated by the ``TimeLimit``
    (400 steps).

    ## Arguments
    TrackGrasp-v0's (``render_mode``, ``scenario`` and the keywords of its config parts), except that ``obs_mode``
    is ``"state"`` or ``"detection"``, plus the part ``goal`` (:class:`GoalRewardConfig`: ``reward_type``,
    ``distance_threshold``, which must be less than ``lift_height``). An unknown keyword or a bad value raises
    ``ValueError``.

    {kwargs_table}

    ## Info
    TrackGrasp-v0's: ``is_success``, ``tracking_error_px``, ``target_visible``, ``tracking_error_m``,
    ``manipulability``, ``grasped``, ``lift_height``, ``target``, ``target_position`` (map frame), ``true_pose``,
    ``time``. For evaluation only; :meth:`compute_reward` does not read it.

    ## Version History
    * v0: initial release.
    """

    kwargs_table: ClassVar[KwargTable] = GOAL_KWARGS

    def __init__(self, render_mode: str | None = None, scenario: str | Path | None = None, **kwargs: Any) -> None:
        """
        Args:
            render_mode: ``"rgb_array"``, ``"human"`` or None.
            scenario: scenario YAML path; None for the paper's lobby.
            **kwargs: the keywords of the class docstring's list, or whole parts (``goal=GoalRewardConfig(...)``).

        Raises:
            ValueError: for an unknown keyword, a bad value (naming it and what was expected), ``obs_mode="rgbd"``
                or ``distance_threshold >= lift_height``.
        """
        try:
            super().__init__(render_mode, scenario, **kwargs)
        except ConfigError as err:  # a check across parts (TrackGraspGoalConfig's): name the keyword too
            if err.owner != TrackGraspGoalConfig.__name__:
                raise
            raise ValueError(f"{type(self).__name__}: {err.field.rsplit('.', 1)[-1]} ({err.owner}.{err.field}) must "
                             f"be {err.expected}, got {err.value!r}") from err

    def _configure(self, config: TrackGraspConfig) -> None:
        super()._configure(config)
        if not isinstance(config, TrackGraspGoalConfig):
            raise TypeError(f"{type(self).__name__} needs a TrackGraspGoalConfig (from GOAL_KWARGS), got {config!r}")
        self.reward_type = config.goal.reward_type
        self.distance_threshold = config.goal.distance_threshold
        base = self._sensor_space  # TrackGrasp-v0's Dict, which _observe of the base class still builds
        # The robot's own entries first in the flat ``observation``; the sensing follows.
        keys = (*PROPRIOCEPTION, *(key for key in base.spaces if key not in PROPRIOCEPTION))
        sizes = [int(np.prod(base[key].shape)) for key in keys]
        starts = [sum(sizes[:i]) for i in range(len(keys))]
        #: ``(key, slice)`` of each entry of TrackGrasp-v0's observation in the flat ``observation`` vector.
        self.observation_parts: tuple[tuple[str, slice], ...] = tuple(
            (key, slice(start, start + size)) for key, start, size in zip(keys, starts, sizes, strict=True))
        low = np.concatenate([base[key].low.ravel() for key in keys]).astype(np.float32)
        high = np.concatenate([base[key].high.ravel() for key in keys]).astype(np.float32)
        goal = spaces.Box(-GOAL_RANGE, GOAL_RANGE, (3,), np.float32)
        self.observation_space = spaces.Dict({
            "observation": spaces.Box(low, high, dtype=np.float32),
            "achieved_goal": goal,
            "desired_goal": goal,
        })

    # -- the goal -------------------------------------------------------------------------------------
    def _to_base(self, point_map: Sequence[float]) -> np.ndarray:
        """A map-frame point (m) in the parked base_link frame: the base stands upright, ``base_link`` on the floor
        (z = 0), so heights carry over."""
        x, y, _ = compose(inverse(self.base_pose), np.array([point_map[0], point_map[1], 0.0]))
        return np.array([x, y, float(point_map[2])])

    def _goals(self) -> tuple[np.ndarray, np.ndarray]:
        """``(achieved_goal, desired_goal)`` now: float32, parked base_link frame, m, clipped to ``GOAL_RANGE``."""
        centre = self.sim.base_pose(self.target_name)[0]
        rest = (centre[0], centre[1], self.desk_top + self._heights[self.target_name] / 2 + self.lift_height)
        achieved, desired = self._to_base(centre), self._to_base(rest)
        return (np.clip(achieved, -GOAL_RANGE, GOAL_RANGE).astype(np.float32),
                np.clip(desired, -GOAL_RANGE, GOAL_RANGE).astype(np.float32))

    def compute_reward(self, achieved_goal: np.ndarray, desired_goal: np.ndarray,
                       info: dict[str, Any] | Sequence[dict[str, Any]] | np.ndarray | None) -> np.ndarray | float:
        """The reward of reaching ``achieved_goal`` when ``desired_goal`` is asked (the class docstring's Rewards).

        Args:
            achieved_goal: ``(3,)`` or ``(n, 3)`` points in the parked base_link frame, m.
            desired_goal: the same shape and frame.
            info: the step's ``info`` dict, or ``n`` of them (a list or an object array, as SB3 passes them);
                ignored: the reward depends on the goals alone.

        Returns:
            A float for one pair (what ``step`` returned for it), else an ``(n,)`` float64 array.
        """
        rewards = goal_reward(goal_distance(achieved_goal, desired_goal), self.reward_type, self.distance_threshold)
        return rewards if rewards.ndim else float(rewards)

    # -- gym API --------------------------------------------------------------------------------------
    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        obs, _, terminated, truncated, info = super().step(action)
        reward = self.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
        return obs, float(reward), terminated, truncated, info

    def _observe(self) -> dict[str, np.ndarray]:
        parts = super()._observe()
        achieved, desired = self._goals()
        observation = np.concatenate([parts[key].ravel() for key, _ in self.observation_parts]).astype(np.float32)
        return {"observation": observation, "achieved_goal": achieved, "desired_goal": desired}


document_kwargs(TrackGraspGoalEnv, GOAL_KWARGS)
