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


class SB3Policy:
    """A saved SB3 model (``.zip``) with the same ``predict`` signature as the classical policies.

    Args:
        path: the model zip.
        algo: ``"ppo"``, ``"sac"``, ... or None to read it from the zip.
        device: torch device for inference.
    """

    def __init__(self, path: str | Path, algo: str | None = None, device: str = "cpu") -> None:
        import stable_baselines3

        self.path = Path(path)
        self.algo = (algo or detect_algorithm(self.path)).lower()
        if self.algo not in _ALGORITHMS:
            raise ValueError(f"unknown SB3 algorithm {self.algo!r}; expected one of {_ALGORITHMS}")
        cls = getattr(stable_baselines3, self.algo.upper())
        self.model = cls.load(str(self.path), device=device)
        self.name = f"sb3:{self.algo}:{self.path.name}"

    def predict(self, observation: Any, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        return self.model.predict(observation, state=state, episode_start=episode_start,
                                  deterministic=deterministic)

    def reset(self) -> None:
        """SB3 feed-forward policies keep no state between calls."""

    def pose_estimate(self, env_index: int = 0) -> None:
        return None
