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


class ObservationTransformWrapper(gym.Wrapper):
    """A wrapper whose observations are those of an observation transform: an object with ``observation_space``,
    ``start()`` (an episode begins) and ``add(observation)`` (the env's observation in, the wrapper's out), built by
    the subclass's ``observation_transform(env, space, **kwargs)``. The SB3 adapter builds the same transform to
    re-apply the wrapper to raw observations for a model trained inside it, so training and evaluation share it.

    Args:
        env: the env to wrap.
        **kwargs: the transform's arguments.
    """

    def __init__(self, env: gym.Env, **kwargs: Any) -> None:
        super().__init__(env)
        self.transform = self.observation_transform(env, env.observation_space, **kwargs)
        self.observation_space = self.transform.observation_space

    @staticmethod
    def observation_transform(env: gym.Env, space: spaces.Dict, **kwargs: Any) -> Any:
        """The transform of this wrapper for ``env`` (whose observation space, as wrapped so far, is ``space``)."""
        raise NotImplementedError

    def reset(self, **kwargs: Any) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        observation, info = self.env.reset(**kwargs)
        self.transform.start()
        return self.transform.add(observation), info

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        observation, reward, terminated, truncated, info = self.env.step(action)
        return self.transform.add(observation), reward, terminated, truncated, info


#: The oldest age :class:`DetectionMemory` reports, seconds (also its value before the first detection).
DETECTION_AGE_MAX = 2.0


class DetectionTrace:
    """The last valid detection of a TrackGrasp ``detection`` observation and the arm's joints when it was made:
    what :class:`DetectionMemory` adds to each observation (and the SB3 adapter adds for a model trained inside it).

    Args:
        space: a Dict observation space with ``detection`` (6,: ``u, v, w, h`` px, depth m, validity flag) and
            ``joint_pos`` (6, rad).
        control_dt: seconds per env step (the age's unit).

    Raises:
        ValueError: for a space without them.
    """

    def __init__(self, space: spaces.Dict, control_dt: float) -> None:
        missing = [key for key in ("detection", "joint_pos") if key not in space.spaces]
        if missing:
            raise ValueError(f"DetectionMemory needs {missing} in the observation (TrackGrasp's obs_mode='detection'),"
                             f" which has {list(space.spaces)}")
        self.control_dt = float(control_dt)
        self.observation_space = spaces.Dict({
            **space.spaces,
            "last_detection": space["detection"],
            "joint_pos_at_detection": space["joint_pos"],
            "detection_age": spaces.Box(0.0, DETECTION_AGE_MAX, (1,), np.float32),
        })
        self.start()

    def start(self) -> None:
        """Forget the last episode's detections."""
        self._detection = np.zeros(6, np.float32)
        self._joints = np.zeros(6, np.float32)
        self._age = DETECTION_AGE_MAX

    def add(self, observation: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The observation with ``last_detection`` (the latest one whose validity flag is set; zeros before any),
        ``joint_pos_at_detection`` (rad) and ``detection_age`` (seconds since it, at most
        :data:`DETECTION_AGE_MAX`)."""
        if observation["detection"][5] > 0.5:
            self._detection = np.asarray(observation["detection"], np.float32).copy()
            self._joints = np.asarray(observation["joint_pos"], np.float32).copy()
            self._age = 0.0
        else:  # before the first detection the age is already at its cap
            self._age = min(self._age + self.control_dt, DETECTION_AGE_MAX)
        return {**observation, "last_detection": self._detection.copy(), "joint_pos_at_detection": self._joints.copy(),
                "detection_age": np.array([self._age], np.float32)}


class DetectionMemory(ObservationTransformWrapper):
    """Add a memory of the detection to TrackGrasp's ``detection`` observation (:class:`DetectionTrace`): the last
    valid detection, the joints it was seen from and its age.

    At close range the target leaves the wrist camera's view, and a policy of the current observation alone no
    longer knows where it was. The reference servo (``ibvs``) steers its partly blind plunge on what it last saw;
    this gives a learned policy the same to go on.
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)

    @staticmethod
    def observation_transform(env: gym.Env, space: spaces.Dict) -> DetectionTrace:
        """What the SB3 adapter re-applies to raw observations for a model trained inside this wrapper."""
        return DetectionTrace(space, env.unwrapped.control_dt)
