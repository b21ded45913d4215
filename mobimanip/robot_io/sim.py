"""``SimBackend``: a stage env as the robot (``mobimanip run --backend sim``)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from mobimanip.robot_io.backend import Backend, StepOutcome
from mobimanip.robot_io.safety import CommandLimits


def stage_limits(env: gym.Env) -> CommandLimits:
    """The command limits of ``env``'s actuators: each action component's bound as its speed limit, the env's
    ``command_rate_limits()`` as its rate limit (the base's accelerations for a base twist; none where an env does
    not say)."""
    space = env.action_space
    high = tuple(float(h) for h in np.asarray(space.high, float).ravel())
    rates = getattr(env.unwrapped, "command_rate_limits", None)
    return CommandLimits(high, tuple(float(r) for r in rates()) if rates is not None else (math.inf,) * len(high))


class SimBackend(Backend):
    """The simulator as the robot: :meth:`apply` steps the env one control period, :meth:`observe` returns that
    step's observation, and :meth:`outcome` its reward, termination and ``info`` (ground truth, for evaluation).

    Args:
        env: a stage env (``gym.make("mobimanip/...")``); closed with the backend.
    """

    def __init__(self, env: gym.Env) -> None:
        if env.spec is None:
            raise ValueError("SimBackend needs an env made by gym.make (one with a spec naming its env id)")
        self.env = env
        self.env_id = env.spec.id
        self.observation_space, self.action_space = env.observation_space, env.action_space
        unwrapped = env.unwrapped
        self.control_dt = float(unwrapped.control_dt)
        self.settings = {"control": unwrapped.control} if hasattr(unwrapped, "control") else {}
        if hasattr(unwrapped, "stage_env"):  # MobilePick: its stage policies are built from its stage views
            self.settings["stage_env"] = unwrapped.stage_env
        self.limits = stage_limits(env)
        self.stops = 0
        self._observation: dict[str, np.ndarray] | None = None
        self._outcome = StepOutcome()

    @classmethod
    def make(cls, env_id: str, **env_kwargs: Any) -> SimBackend:
        return cls(gym.make(env_id, **env_kwargs))

    def start_episode(self, seed: int | None = None, options: dict[str, Any] | None = None
                      ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        self._observation, info = self.env.reset(seed=seed, options=options)
        self._outcome = StepOutcome(info=info)
        return self._observation, info

    def apply(self, command: np.ndarray) -> None:
        if self._observation is None:
            raise RuntimeError("SimBackend.apply before start_episode")
        obs, reward, terminated, truncated, info = self.env.step(np.asarray(command, np.float32))
        self._observation, self._outcome = obs, StepOutcome(float(reward), bool(terminated), bool(truncated), info)

    def observe(self) -> dict[str, np.ndarray]:
        if self._observation is None:
            raise RuntimeError("SimBackend.observe before start_episode")
        return self._observation

    def outcome(self) -> StepOutcome:
        return self._outcome

    def stop(self) -> None:
        """The simulated robot moves only when stepped: a stop is counted (``stops``), nothing else to do."""
        self.stops += 1

    def prior_knowledge(self) -> dict[str, Path]:
        return self.env.unwrapped.prior_knowledge()

    def close(self) -> None:
        self.env.close()


__all__ = ["SimBackend", "stage_limits"]
