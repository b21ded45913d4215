"""Observation wrappers the training scripts use and the SB3 adapter re-applies at evaluation time."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces


def scale_box(value: np.ndarray, space: spaces.Box) -> np.ndarray:
    """Map a value of a bounded float ``Box`` linearly from ``[low, high]`` onto ``[-1, 1]`` (clipped)."""
    low, high = space.low.astype(np.float64), space.high.astype(np.float64)
    scaled = 2.0 * (np.asarray(value, np.float64) - low) / (high - low) - 1.0
    return np.clip(scaled, -1.0, 1.0).astype(np.float32)


def _scalable(space: spaces.Space) -> bool:
    return (isinstance(space, spaces.Box) and np.issubdtype(space.dtype, np.floating)
            and bool(np.all(np.isfinite(space.low))) and bool(np.all(np.isfinite(space.high))))


def scale_observation(observation: dict[str, Any], space: spaces.Dict) -> dict[str, Any]:
    """Scale every bounded float entry of a Dict observation to ``[-1, 1]``; images (uint8) pass unchanged.

    Works on single and batched (leading axis) observations alike.
    """
    return {key: scale_box(value, space[key]) if _scalable(space[key]) else value
            for key, value in observation.items()}


def scaled_observation_space(space: spaces.Dict) -> spaces.Dict:
    """The observation space that :func:`scale_observation` maps ``space`` onto: its bounded float boxes become
    ``Box(-1, 1)`` of the same shape (float32); the other entries (images) are kept."""
    return spaces.Dict({key: spaces.Box(-1.0, 1.0, sub.shape, np.float32) if _scalable(sub) else sub
                        for key, sub in space.spaces.items()})


class ScaledObservation(gym.ObservationWrapper):
    """Rescale a Dict observation's bounded float boxes to ``[-1, 1]`` by their bounds.

    Neural-network policies learn faster from inputs of unit scale; the bounds are the env's own, so the
    mapping is fixed (unlike running-mean normalisation) and needs nothing saved beside the model.
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        if not isinstance(env.observation_space, spaces.Dict):
            raise TypeError(f"ScaledObservation expects a Dict observation space, got {env.observation_space}")
        self._source = env.observation_space
        self.observation_space = scaled_observation_space(env.observation_space)

    def observation(self, observation: dict[str, Any]) -> dict[str, Any]:
        return scale_observation(observation, self._source)
