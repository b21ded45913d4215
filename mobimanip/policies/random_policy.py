"""``random``: uniform actions from the env's action space, the floor of every leaderboard table.

Seeded like the other policies: each episode's generator comes from the policy's ``seed`` and the episode's first
observation (:func:`~mobimanip.policies.base.episode_rng`), so that the same env seed gives the same actions in any
process.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from mobimanip.policies.base import Policy, episode_rng


@dataclass
class RandomState:
    """Per-episode state: the episode's generator (None until its first observation)."""

    rng: np.random.Generator | None = None


def _first_values(observation: Any) -> np.ndarray:
    """Up to 16 float values of an observation, to seed the episode's generator."""
    parts = observation.values() if isinstance(observation, dict) else [observation]
    flat = np.concatenate([np.asarray(p, np.float32).reshape(-1)[:16] for p in parts])
    return flat[:16]


class RandomPolicy(Policy):
    """Uniform random actions in a ``Box`` action space (each component uniform between its bounds).

    Args:
        observation_space, action_space: the env's spaces (the action space must be a bounded ``Box``).
        seed: with each episode's first observation, seeds the episode's generator.
    """

    name = "random"

    def __init__(self, observation_space: gym.Space, action_space: gym.Space, seed: int = 0) -> None:
        super().__init__(observation_space, action_space)
        if not (isinstance(action_space, gym.spaces.Box) and np.isfinite(action_space.low).all()
                and np.isfinite(action_space.high).all()):
            raise ValueError(f"the random policy needs a bounded Box action space, got {action_space}")
        self.seed = int(seed)

    def new_state(self) -> RandomState:
        return RandomState()

    def act(self, observation: Any, state: RandomState) -> np.ndarray:
        if state.rng is None:
            state.rng = episode_rng(self.seed, _first_values(observation))
        space = self.action_space
        return state.rng.uniform(space.low, space.high).astype(space.dtype)


def make_random(env: gym.Env, seed: int = 0) -> RandomPolicy:
    """The random policy for ``env``."""
    return RandomPolicy(env.observation_space, env.action_space, seed=seed)


__all__ = ["RandomPolicy", "make_random"]
