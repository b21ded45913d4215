"""``LocalizerObservation``: a localizer's pose estimate added to a navigation env's observation.

Learned agents can then be trained on top of a localizer (``obs["pose_estimate"]``, the map-frame pose the
reference policies dock on) instead of from raw sensing, and compared with both. The localizer is the one a
reference policy runs, built from the files the env publishes, so the estimate is what a real robot's would be:

* Localization-v0: ``"reflector-amcl"`` (the paper's), ``"amcl"``, ``"t-amcl"``, ``"trilateration"``,
  ``"scan-matching"`` or ``"dead-reckoning"``, started from the observation's ``initial_pose``;
* Approach-v0: ``"reflector-amcl"`` (global localization from the box prior, then the paper's filter: the
  navigator's) or ``"dead-reckoning"`` (the same global fix, then odometry).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from mobimanip.policies import registry

#: Per env: the localizer names the wrapper takes and the reference policy whose estimate each one is.
LOCALIZERS: dict[str, dict[str, str]] = {
    "mobimanip/Localization-v0": {name: name for name in ("reflector-amcl", "amcl", "t-amcl", "trilateration",
                                                           "scan-matching", "dead-reckoning")},
    "mobimanip/Approach-v0": {"reflector-amcl": "navigator", "dead-reckoning": "navigator-dead-reckoning"},
}
#: The observation entries that bound the map frame (the target or goal pose).
_POSE_KEYS = ("target", "goal")


class LocalizerEstimate:
    """A localizer's estimate added to raw observations, one episode at a time, without holding the env: what
    :class:`LocalizerObservation` does inside a training env and the SB3 adapter does for a model trained on it.

    Args:
        env: a Localization-v0 or Approach-v0 env (made with ``gym.make``, so its id is known): its spaces and
            published files build the localizer.
        localizer: one of :data:`LOCALIZERS` for that env.
        seed: seeds the localizer's random generator (with each episode's first observation).

    Attributes:
        observation_space: the env's observation space plus ``pose_estimate``.

    Raises:
        ValueError: for another env, or a localizer name the env does not take (naming the valid ones).
    """

    def __init__(self, env: gym.Env, localizer: str = "reflector-amcl", seed: int = 0) -> None:
        env_id = env.spec.id if env.spec is not None else None
        if env_id not in LOCALIZERS:
            raise ValueError(f"LocalizerObservation wraps {', '.join(LOCALIZERS)}, got {env_id!r}")
        names = LOCALIZERS[env_id]
        if localizer not in names:
            raise ValueError(f"localizer {localizer!r} is not one of {', '.join(names)} (for {env_id})")
        self.localizer = localizer
        self._policy = registry.make(names[localizer], env, seed=seed)
        source = env.observation_space
        self._box = next(source[key] for key in _POSE_KEYS if key in source.spaces)
        self.observation_space = spaces.Dict({**source.spaces, "pose_estimate": self._box})
        self._state: Any = None

    def start(self) -> None:
        """Forget the last episode: the next observation is an episode's first."""
        self._state = self._policy.new_state()

    def add(self, observation: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The observation with ``pose_estimate`` (map frame, m and rad, float32) after the localizer's update."""
        if self._state is None:
            self.start()
        pose = self._policy.estimate(observation, self._state)
        estimate = np.clip(np.asarray(pose, np.float32), self._box.low, self._box.high)
        return {**observation, "pose_estimate": estimate}


class LocalizerObservation(gym.Wrapper):
    """Add ``pose_estimate`` (``(x, y, theta)``, map frame, m and rad, float32) to a Dict observation.

    Args:
        env: a Localization-v0 or Approach-v0 env (made with ``gym.make``, so its id is known).
        localizer: one of :data:`LOCALIZERS` for that env.
        seed: seeds the localizer's random generator (with each episode's first observation).

    Raises:
        ValueError: for another env, or a localizer name the env does not take (naming the valid ones).
    """

    def __init__(self, env: gym.Env, localizer: str = "reflector-amcl", seed: int = 0) -> None:
        super().__init__(env)
        self._estimate = LocalizerEstimate(env, localizer, seed)
        self.localizer = localizer
        self.observation_space = self._estimate.observation_space

    def reset(self, **kwargs: Any) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        observation, info = self.env.reset(**kwargs)
        self._estimate.start()
        return self._estimate.add(observation), info

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        observation, reward, terminated, truncated, info = self.env.step(action)
        return self._estimate.add(observation), reward, terminated, truncated, info


__all__ = ["LOCALIZERS", "LocalizerEstimate", "LocalizerObservation"]
