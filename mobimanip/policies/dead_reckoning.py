"""The odometry-only navigator: the first reference policy for ``mobimanip/Localization-v0``.

It composes the start-pose guess with wheel odometry (dead reckoning) and docks on that estimate with
:class:`~mobimanip.classical.navigation.GoToPoseController`, routed round the obstacles of the robot's map
by :class:`~mobimanip.classical.navigation.DockingController`. Its error grows with the initial guess's
error and the odometry drift: the floor every localizer must beat.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from mobimanip.classical.navigation import DockingController, GoToPoseController, Route, RoutePlanner
from mobimanip.geometry import compose
from mobimanip.maps import OccupancyMap, load_occupancy_map
from mobimanip.maps.clearance import ClearanceMap
from mobimanip.policies.base import Policy
from mobimanip.robot_model import CHASSIS_HALF_WIDTH, CHASSIS_RADIUS


@dataclass
class NavigatorState:
    """Per-episode state: the controller, the latest map-frame pose estimate and the localizer (if any)."""

    controller: GoToPoseController | DockingController
    pose: np.ndarray = field(default_factory=lambda: np.zeros(3))
    localizer: Any = None
    clock: float = 0.0  # time since the episode began, s (for localizers that use time stamps)

    @property
    def route(self) -> Route | None:
        """The route the controller follows (``status`` ``"direct"``, ``"detour"`` or ``"refused"`` with
        its ``reason``); None before the first step, or without a map."""
        return getattr(self.controller, "route", None)


class DeadReckoningNavigator(Policy):
    """Drive to ``observation["target"]`` on ``initial_pose (+) odometry``.

    Args:
        observation_space, action_space: the env's spaces.
        control_dt: the env's step period, seconds.
        occupancy: the robot's map; with it the robot never drives into an obstacle on it (it goes round,
            or refuses and stands still: see :class:`DockingController`). None: straight to the target.
        controller_kwargs: further :class:`GoToPoseController` arguments.
    """

    name = "dead-reckoning"

    def __init__(self, observation_space: gym.Space, action_space: gym.spaces.Box, control_dt: float,
                 occupancy: OccupancyMap | None = None, **controller_kwargs: Any) -> None:
        super().__init__(observation_space, action_space)
        self.dt = float(control_dt)
        self.controller_kwargs = {"max_linear_speed": float(action_space.high[0]),
                                  "max_angular_speed": float(action_space.high[1]),
                                  "dt": control_dt, **controller_kwargs}
        GoToPoseController(**self.controller_kwargs)  # validate the kwargs now, not mid-episode
        self.planner = None if occupancy is None else RoutePlanner(ClearanceMap(occupancy), CHASSIS_RADIUS,
                                                                        CHASSIS_HALF_WIDTH)

    def new_state(self) -> NavigatorState:
        if self.planner is None:
            return NavigatorState(GoToPoseController(**self.controller_kwargs))
        return NavigatorState(DockingController(self.planner, controller_kwargs=self.controller_kwargs))

    def route(self, env_index: int = 0) -> Route | None:
        """The route of env ``env_index``'s episode (see :attr:`NavigatorState.route`): whether it drives
        straight, goes round obstacles, or refused (standing still) and why."""
        return self._states[env_index].route if env_index < len(self._states) else None

    def estimate(self, observation: dict[str, np.ndarray], state: NavigatorState) -> np.ndarray:
        """Map-frame pose estimate; subclasses (localizers) override this."""
        return compose(np.asarray(observation["initial_pose"], float), np.asarray(observation["odometry"], float))

    def act(self, observation: dict[str, np.ndarray], state: NavigatorState) -> np.ndarray:
        for key in ("odometry", "initial_pose", "target"):
            if not np.isfinite(observation[key]).all():
                raise ValueError(f"observation[{key!r}] is not finite: {observation[key]}")
        state.pose = self.estimate(observation, state)
        return state.controller.command(state.pose, np.asarray(observation["target"], float))


def make_dead_reckoning(env: gym.Env, **kwargs: Any) -> DeadReckoningNavigator:
    occupancy = load_occupancy_map(env.unwrapped.prior_knowledge()["map_yaml"])
    return DeadReckoningNavigator(env.observation_space, env.action_space, env.unwrapped.control_dt,
                                  occupancy=occupancy, **kwargs)


__all__ = ["DeadReckoningNavigator", "NavigatorState", "make_dead_reckoning"]
