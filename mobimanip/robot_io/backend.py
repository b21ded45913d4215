"""The backend protocol: where a stage's observations come from and where its commands go.

A backend is "the robot" of one stage env: the simulator (:class:`~mobimanip.robot_io.sim.SimBackend`), a real
robot over rosbridge, or a recorded bag. :class:`~mobimanip.robot_io.env.BackendEnv` puts a gymnasium env with the
stage's own observation and action spaces over any of them, so that classical policies and saved SB3 models run
unchanged on each.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from mobimanip.robot_io.safety import CommandLimits


@dataclass
class StepOutcome:
    """What a backend knows of a step besides the observation. A real robot knows no reward and no success:
    ``reward`` 0, never ``terminated``, ``info`` with what its sensors report."""

    reward: float = 0.0
    terminated: bool = False
    truncated: bool = False
    info: dict[str, Any] = field(default_factory=dict)


class Backend(ABC):
    """One stage's observations and commands.

    Attributes:
        env_id: the stage env whose observations and actions this backend speaks (``mobimanip/Localization-v0``).
        observation_space: that env's observation space.
        action_space: that env's action space.
        control_dt: the control period, s (one :meth:`apply` per period).
        limits: the command limits the backend enforces (:class:`~mobimanip.robot_io.safety.CommandLimits`).
        settings: the stage's settings a policy may read besides ``control_dt`` (TrackGrasp's ``control``).
    """

    env_id: str
    observation_space: gym.spaces.Space
    action_space: gym.spaces.Box
    control_dt: float
    limits: CommandLimits
    settings: Mapping[str, Any]

    @abstractmethod
    def start_episode(self, seed: int | None = None, options: dict[str, Any] | None = None
                      ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Begin an episode (the simulator resets; a robot is where the operator left it) and return the first
        observation and info."""

    @abstractmethod
    def apply(self, command: np.ndarray) -> None:
        """Send one command (already checked and limited by :class:`~mobimanip.robot_io.safety.CommandFilter`)."""

    @abstractmethod
    def observe(self) -> dict[str, np.ndarray]:
        """The observation after the latest command, in the stage env's format."""

    def outcome(self) -> StepOutcome:
        """Reward, termination and info of the latest step (a robot: none of them)."""
        return StepOutcome()

    @abstractmethod
    def stop(self) -> None:
        """Zero commands to every actuator, now. Must be safe to call at any time, more than once."""

    @abstractmethod
    def prior_knowledge(self) -> dict[str, Path]:
        """The files a policy loads (map, landmarks, URDF, camera_info, lidar), as ``env.prior_knowledge()``."""

    def close(self) -> None:  # noqa: B027  (a backend with nothing to release need not override it)
        """Release connections and files (after :meth:`stop`)."""


__all__ = ["Backend", "StepOutcome"]
