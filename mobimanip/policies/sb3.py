"""Adapter that puts a saved Stable-Baselines3 model behind the :class:`~mobimanip.policies.base.Policy` API."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

#: SB3 algorithm classes by the module their saved policy class lives in.
_ALGORITHMS = ("a2c", "ddpg", "dqn", "ppo", "sac", "td3")


def detect_algorithm(path: str | Path) -> str:
    """Read which SB3 algorithm saved a model zip (from its ``data`` member's policy class module)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"model file not found: {path}")
    try:
        with zipfile.ZipFile(path) as archive:
            data = json.loads(archive.read("data"))
    except (zipfile.BadZipFile, KeyError, json.JSONDecodeError) as err:
        raise ValueError(f"{path} is not a Stable-Baselines3 model zip: {err}") from err
    module = str(data.get("policy_class", {}).get(":serialized:", "")) + json.dumps(data.get("policy_class", {}))
    for algo in _ALGORITHMS:
        if f"stable_baselines3.{algo}." in module:
            return algo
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
