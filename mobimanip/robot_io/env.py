"""``BackendEnv``: a gymnasium env over any backend, with the stage env's observation and action spaces.

Policies are built for it as for the stage env (``mobimanip.policies.make(name, BackendEnv(...))``): it carries the
stage's env spec, its ``control_dt`` and settings, and ``prior_knowledge()`` from the backend. Every command goes
through the backend's :class:`~mobimanip.robot_io.safety.CommandFilter`; a refused command, an exception on the
way, :meth:`close` and interpreter exit each stop the robot first.
"""

from __future__ import annotations

import atexit
import weakref
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from mobimanip.robot_io.backend import Backend
from mobimanip.robot_io.safety import CommandFilter, CommandLimits, UnsafeCommandError


def _stop_at_exit(ref: weakref.ref) -> None:
    env = ref()
    if env is not None:
        env.stop()


class BackendEnv(gym.Env):
    """The stage env ``backend.env_id`` played through ``backend``.

    Args:
        backend: where observations come from and commands go.
        limits: tighter command limits than the backend's own (default: the backend's).

    ``step`` returns the backend's reward, termination and info: the env's on the simulator; 0, False and the
    sensors' report on a robot, where an operator (or the policy's own success test) ends the episode.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    def __init__(self, backend: Backend, limits: CommandLimits | None = None) -> None:
        self.backend = backend
        self.observation_space = backend.observation_space
        self.action_space = backend.action_space
        self.spec = gym.spec(backend.env_id)  # policies check that they fit the stage by its id
        self.control_dt = backend.control_dt
        self.limits = limits or backend.limits
        if len(self.limits.max_abs) != int(np.prod(self.action_space.shape)):
            raise ValueError(f"BackendEnv: {len(self.limits.max_abs)} command limits for an action of shape "
                             f"{self.action_space.shape}")
        self.filter = CommandFilter(self.limits, self.control_dt)
        self.commands_sent = 0
        self._closed = False
        atexit.register(_stop_at_exit, weakref.ref(self))

    def __getattr__(self, name: str) -> Any:
        settings = self.__dict__.get("backend").settings if "backend" in self.__dict__ else {}
        if name in settings:
            return settings[name]
        raise AttributeError(f"{type(self).__name__} has no attribute {name!r}")

    def prior_knowledge(self) -> dict[str, Path]:
        return self.backend.prior_knowledge()

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        self.stop()
        self.filter.reset()
        return self.backend.start_episode(seed, options)

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        try:
            command = self.filter(action)
        except (UnsafeCommandError, TypeError, ValueError) as err:  # not even a number array
            self.stop()
            raise UnsafeCommandError(f"{err} (the robot was stopped)") from err
        try:
            self.backend.apply(command)
            self.commands_sent += 1
            observation = self.backend.observe()
        except BaseException:
            self.stop()
            raise
        outcome = self.backend.outcome()
        return observation, outcome.reward, outcome.terminated, outcome.truncated, outcome.info

    def stop(self) -> None:
        """Zero commands now; the next command ramps up from standstill."""
        if not self._closed:
            self.backend.stop()
        self.filter.reset()

    def close(self) -> None:
        if self._closed:
            return
        try:
            self.stop()
        finally:
            self._closed = True
            self.backend.close()


__all__ = ["BackendEnv"]
