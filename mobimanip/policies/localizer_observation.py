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

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from mobimanip.envs.wrappers import ObservationTransformWrapper
from mobimanip.geometry import compose, inverse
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


#: The scales of :class:`GoalInEstimatedFrame`'s features: each offset is shown divided by every scale and clipped to
#: ``[-1, 1]``, so that one entry resolves the metres of the approach and another the millimetres of the docking
#: (decades from the largest start distance, 8 m, to below Localization-v0's 1.1 cm and 1 degree tolerances).
POSITION_SCALES = (4.0, 0.4, 0.04, 0.004)  # m
HEADING_SCALES = (math.pi, 0.3, 0.03, 0.003)  # rad


class GoalFeatures:
    """The goal pose as seen from the estimated robot pose, at several scales: what :class:`GoalInEstimatedFrame`
    adds to each observation (and the SB3 adapter adds for a model trained inside it).

    Args:
        space: a Dict observation space with ``pose_estimate`` (from :class:`LocalizerObservation`) and the goal
            (``target`` or ``goal``), both map-frame poses.

    Raises:
        ValueError: for a space without them.
    """

    #: The added entry's name.
    KEY = "goal_in_estimate"

    def __init__(self, space: spaces.Dict) -> None:
        goal_keys = [key for key in _POSE_KEYS if key in space.spaces]
        if "pose_estimate" not in space.spaces or not goal_keys:
            raise ValueError(f"GoalInEstimatedFrame needs 'pose_estimate' (wrap in LocalizerObservation first) and "
                             f"one of {_POSE_KEYS} in the observation, which has {list(space.spaces)}")
        self.goal_key = goal_keys[0]
        size = 2 * len(POSITION_SCALES) + len(HEADING_SCALES) + 2
        self.observation_space = spaces.Dict({**space.spaces,
                                              self.KEY: spaces.Box(-1.0, 1.0, (size,), np.float32)})

    def start(self) -> None:
        """Nothing to forget: the features are a function of one observation."""

    @staticmethod
    def features(estimate: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """``(dx, dy)`` (m) of the goal in the estimated base frame divided by each of :data:`POSITION_SCALES`, the
        heading offset (rad, goal minus estimate, wrapped) by each of :data:`HEADING_SCALES`, all clipped to
        ``[-1, 1]``, then the cosine and sine of the goal's bearing (1, 0 when it lies on the estimate)."""
        dx, dy, dtheta = compose(inverse(np.asarray(estimate, float)), np.asarray(goal, float))
        position = np.concatenate([np.array([dx, dy]) / scale for scale in POSITION_SCALES])
        heading = np.array([dtheta / scale for scale in HEADING_SCALES])
        distance = math.hypot(dx, dy)
        bearing = np.array([dx, dy]) / distance if distance > 0 else np.array([1.0, 0.0])
        return np.clip(np.concatenate([position, heading, bearing]), -1.0, 1.0).astype(np.float32)

    def add(self, observation: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The observation with :attr:`KEY`."""
        return {**observation,
                self.KEY: self.features(observation["pose_estimate"], observation[self.goal_key])}


class GoalInEstimatedFrame(ObservationTransformWrapper):
    """Add ``goal_in_estimate``: the goal pose relative to the localizer's estimate, at scales from metres to
    millimetres (:class:`GoalFeatures`), on top of :class:`LocalizerObservation`.

    The map-frame poses themselves span the whole building, so that, scaled to unit range, a centimetre is a few
    thousandths of it: too fine for a network to dock on. Relative and multi-scale, the same information resolves
    the docking tolerance.

    Raises:
        ValueError: for an observation without ``pose_estimate`` and a goal pose.
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)

    @staticmethod
    def observation_transform(env: gym.Env, space: spaces.Dict) -> GoalFeatures:
        """What the SB3 adapter re-applies to raw observations for a model trained inside this wrapper."""
        return GoalFeatures(space)


class LocalizerObservation(ObservationTransformWrapper):
    """Add ``pose_estimate`` (``(x, y, theta)``, map frame, m and rad, float32) to a Dict observation.

    Args:
        env: a Localization-v0 or Approach-v0 env (made with ``gym.make``, so its id is known).
        localizer: one of :data:`LOCALIZERS` for that env.
        seed: seeds the localizer's random generator (with each episode's first observation).

    Raises:
        ValueError: for another env, or a localizer name the env does not take (naming the valid ones).
    """

    def __init__(self, env: gym.Env, localizer: str = "reflector-amcl", seed: int = 0) -> None:
        super().__init__(env, localizer=localizer, seed=seed)
        self.localizer = localizer

    @staticmethod
    def observation_transform(env: gym.Env, space: spaces.Dict, localizer: str = "reflector-amcl",
                              seed: int = 0) -> LocalizerEstimate:
        """What the SB3 adapter re-applies to raw observations for a model trained inside this wrapper."""
        return LocalizerEstimate(env, localizer, seed)


__all__ = ["HEADING_SCALES", "LOCALIZERS", "POSITION_SCALES", "GoalFeatures", "GoalInEstimatedFrame",
           "LocalizerEstimate", "LocalizerObservation"]
