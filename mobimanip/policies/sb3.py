"""Adapter that puts a saved Stable-Baselines3 model behind the :class:`~mobimanip.policies.base.Policy` API."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

#: The SB3 algorithms the adapter loads.
_ALGORITHMS = ("a2c", "ddpg", "dqn", "ppo", "sac", "td3")


def detect_algorithm(path: str | Path) -> str:
    """Tell which SB3 algorithm saved a model zip from the hyper-parameters in its ``data`` member."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"model file not found: {path}")
    try:
        with zipfile.ZipFile(path) as archive:
            data = json.loads(archive.read("data"))
    except (zipfile.BadZipFile, KeyError, json.JSONDecodeError) as err:
        raise ValueError(f"{path} is not a Stable-Baselines3 model zip: {err}") from err
    # Keys that only one algorithm saves (PPO/A2C share their policy classes, so the class cannot tell).
    if "clip_range" in data:
        return "ppo"
    if "exploration_fraction" in data:
        return "dqn"
    if "target_entropy" in data:
        return "sac"
    if "target_policy_noise" in data:
        return "ddpg" if data.get("policy_delay") == 1 and data.get("target_policy_noise") == 0 else "td3"
    if "gae_lambda" in data:
        return "a2c"
    raise ValueError(f"{path}: cannot tell the SB3 algorithm from its policy class; pass algo=...")


def read_training_record(path: Path) -> dict[str, Any]:
    """The ``train.json`` that ``mobimanip train`` writes beside a model zip, or ``{}`` when there is none."""
    record = path.with_name("train.json")
    if not record.is_file():
        return {}
    try:
        doc = json.loads(record.read_text())
    except json.JSONDecodeError as err:
        raise ValueError(f"{record} is not valid JSON: {err}") from err
    return doc if isinstance(doc, dict) else {}


class SB3Policy:
    """A saved SB3 model (``.zip``) with the same ``predict`` signature as the classical policies.

    When a ``train.json`` from ``mobimanip train`` lies beside the zip and names an observation wrapper,
    the same wrapper's mapping is applied to the raw env observations first (it needs ``observation_space``,
    the env's own).

    Args:
        path: the model zip.
        algo: ``"ppo"``, ``"sac"``, ... or None to read it from the zip.
        device: torch device for inference.
        observation_space: the unwrapped env's observation space (for the observation wrapper).
    """

    def __init__(self, path: str | Path, algo: str | None = None, device: str = "cpu",
                 observation_space: Any = None) -> None:
        import stable_baselines3

        self.path = Path(path)
        self.training = read_training_record(self.path) if self.path.is_file() else {}
        self.wrapper = self.training.get("observation_wrapper")
        if self.wrapper not in (None, "ScaledObservation"):
            raise ValueError(f"{self.path}: unknown observation_wrapper {self.wrapper!r} in train.json")
        if self.wrapper and observation_space is None:
            raise ValueError(f"{self.path} was trained on {self.wrapper}; pass the env's observation_space")
        self.observation_space = observation_space
        self.algo = (algo or detect_algorithm(self.path)).lower()
        if self.algo not in _ALGORITHMS:
            raise ValueError(f"unknown SB3 algorithm {self.algo!r}; expected one of {_ALGORITHMS}")
        cls = getattr(stable_baselines3, self.algo.upper())
        self.model = cls.load(str(self.path), device=device)
        self.name = f"sb3:{self.algo}:{self.path.name}"

    def predict(self, observation: Any, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        if self.wrapper == "ScaledObservation":
            from mobimanip.envs.wrappers import scale_observation

            observation = scale_observation(observation, self.observation_space)
        return self.model.predict(observation, state=state, episode_start=episode_start,
                                  deterministic=deterministic)

    def reset(self) -> None:
        """SB3 feed-forward policies keep no state between calls."""

    def pose_estimate(self, env_index: int = 0) -> None:
        return None
