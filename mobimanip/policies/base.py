"""The policy interface shared by classical and learned policies (SB3's ``PolicyPredictor`` shape).

``predict(observation, state=None, episode_start=None, deterministic=True) -> (action, state)`` so that
``stable_baselines3.common.evaluation.evaluate_policy`` takes classical policies as it takes SB3 models.
Observations may be single or batched (a leading env dimension, as a VecEnv gives them).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import Any

import gymnasium as gym
import numpy as np


class Policy(ABC):
    """Base class of the reference policies.

    A policy gets its prior knowledge (map, landmarks, intrinsics) at construction, from files, and never
    reads ``info`` or the simulator. Per-env internal state (particles, controller phase) lives in
    :meth:`new_state` objects and is reset whenever ``episode_start`` is true.

    Args:
        observation_space: the env's observation space (to tell single from batched observations).
        action_space: the env's action space.
    """

    #: The name it is registered under.
    name: str = "policy"

    def __init__(self, observation_space: gym.Space, action_space: gym.Space) -> None:
        self.observation_space = observation_space
        self.action_space = action_space
        self._states: list[Any] = []

    @abstractmethod
    def new_state(self) -> Any:
        """Fresh internal state for one env at the start of an episode."""

    @abstractmethod
    def act(self, observation: dict[str, np.ndarray] | np.ndarray, state: Any) -> np.ndarray:
        """Action for ONE env's observation, updating its internal ``state`` in place."""

    def reset(self) -> None:
        """Forget every env's internal state."""
        self._states = []

    def _batch_size(self, observation: Any) -> int | None:
        sample = observation
        space = self.observation_space
        if isinstance(space, gym.spaces.Dict):
            key = next(iter(space.spaces))
            sample, space = observation[key], space.spaces[key]
        shape = np.shape(sample)
        if shape == space.shape:
            return None
        if shape[1:] == space.shape:
            return shape[0]
        raise ValueError(f"observation has shape {shape}, expected {space.shape} or (n_envs, *{space.shape})")

    def predict(self, observation: Any, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """Act on a single or batched observation.

        Args:
            observation: an observation of the env, or a batch of them.
            state: ignored (internal state is kept by the policy); returned unchanged, as SB3 does.
            episode_start: per-env flags; true resets that env's internal state.
            deterministic: classical policies are deterministic; kept for SB3 compatibility.

        Returns:
            ``(action, state)``, the action batched like the observation.
        """
        batch = self._batch_size(observation)
        n = 1 if batch is None else batch
        starts = np.ones(n, bool) if episode_start is None and not self._states else (
            np.zeros(n, bool) if episode_start is None else np.asarray(episode_start, bool).reshape(n))
        while len(self._states) < n:
            self._states.append(self.new_state())
        actions = []
        for i in range(n):
            if starts[i]:
                self._states[i] = self.new_state()
            obs_i = observation if batch is None else _index(observation, i)
            actions.append(np.asarray(self.act(obs_i, self._states[i]), dtype=self.action_space.dtype))
        return (actions[0] if batch is None else np.stack(actions)), state

    def pose_estimate(self, env_index: int = 0) -> np.ndarray | None:
        """The policy's current map-frame pose estimate ``(x, y, theta)`` for an env, if it has one."""
        if env_index < len(self._states):
            return getattr(self._states[env_index], "pose", None)
        return None


def episode_rng(seed: int, observed: np.ndarray) -> np.random.Generator:
    """A generator seeded from a policy's ``seed`` and the bits of an episode's first observed values (float32), so
    that the same env seed gives the same run in any process and another episode another stream."""
    return np.random.default_rng([int(seed), *np.frombuffer(np.asarray(observed, np.float32).tobytes(),
                                                            np.uint32).tolist()])


def _index(observation: Any, i: int) -> Any:
    if isinstance(observation, dict):
        return {k: v[i] for k, v in observation.items()}
    return observation[i]


def check_arm_policy_setup(what: str, observation_space: gym.Space, obs_mode: str, key: str, control: str,
                           control_dt: float) -> None:
    """The checks every TrackGrasp arm policy makes of its construction arguments.

    Args:
        what: the policy, as the error names it (``"the IBVS policy"``).
        observation_space: must be a Dict with ``key``, the entry of TrackGrasp-v0's ``obs_mode``.
        obs_mode: the observation mode the policy needs.
        key: the observation entry that mode brings (``"detection"``, ``"target_cam"``).
        control: ``"joint_velocity"`` or ``"ee_twist"``.
        control_dt: the env's control period, > 0 s.

    Raises:
        ValueError: naming the value and what was expected.
    """
    if not isinstance(observation_space, gym.spaces.Dict) or key not in observation_space.spaces:
        raise ValueError(f"{what} needs TrackGrasp-v0's obs_mode={obs_mode!r} (a {key!r} entry), "
                         f"got {observation_space}")
    if control not in ("joint_velocity", "ee_twist"):
        raise ValueError(f"control must be 'joint_velocity' or 'ee_twist', got {control!r}")
    if not (math.isfinite(control_dt) and control_dt > 0):
        raise ValueError(f"control_dt must be > 0 s, got {control_dt!r}")
