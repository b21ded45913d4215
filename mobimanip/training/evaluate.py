"""Run a policy on an env for N seeded episodes and write the results file."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm.auto import tqdm

import mobimanip
from mobimanip import policies
from mobimanip.training.results import results_document, write_results
from mobimanip.yaml_files import read_yaml_mapping

#: ``info`` keys copied into each episode's record when present (the stage's ground-truth metrics).
METRIC_KEYS = ("position_error", "heading_error", "collision", "reflectors_visible", "time",
               "tracking_error_px", "target_visible", "tracking_error_m", "manipulability", "grasped")


def _load_mapping(path: Path, what: str) -> dict[str, Any]:
    """A YAML file that holds one mapping; errors name the file and what it was meant to hold."""
    return read_yaml_mapping(path, what, empty_ok=True)


def load_env_kwargs(path: str | Path | None) -> dict[str, Any]:
    """Read env kwargs from a YAML mapping file (None -> ``{}``)."""
    return {} if path is None else _load_mapping(Path(path), "env kwargs")


def load_policy_kwargs(path: str | Path | None, env_id: str) -> dict[str, Any]:
    """Policy kwargs for ``env_id`` from a configs/ YAML keyed by env id (rl-baselines3-zoo style)."""
    if path is None:
        return {}
    doc = _load_mapping(Path(path), "policy kwargs")
    entry = doc.get(env_id)
    if env_id not in doc or not isinstance(entry or {}, dict):
        raise ValueError(f"{path}: expected a mapping keyed by env id with a mapping for {env_id!r}")
    return entry or {}


def run_episode(env: gym.Env, policy: Any, seed: int,
                on_step: Callable[[dict[str, Any], dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """One episode from ``reset(seed=seed)``; returns its metric record (``is_success``, return, length, ...).

    ``on_step(observation, info)`` is called after the reset and after every step (for the demo's paths).
    """
    obs, info = env.reset(seed=seed)
    if on_step:
        on_step(obs, info)
    episode_start = np.array([True])
    total, length = 0.0, 0
    while True:
        action, _ = policy.predict(obs, episode_start=episode_start, deterministic=True)
        episode_start = np.array([False])
        obs, reward, terminated, truncated, info = env.step(action)
        total += float(reward)
        length += 1
        if on_step:
            on_step(obs, info)
        if terminated or truncated:
            break
    record = {"seed": seed, "is_success": bool(info.get("is_success", False)), "return": total, "length": length,
              "truncated": bool(truncated and not terminated)}
    record.update({k: info[k] for k in METRIC_KEYS if k in info})
    if "true_pose" in info:
        record["final_true_pose"] = list(info["true_pose"])
    return record


def evaluate(env_id: str, policy_name: str, episodes: int = 10, seed: int = 0,
             env_kwargs: dict[str, Any] | None = None, policy_kwargs: dict[str, Any] | None = None,
             out: str | Path | None = None, progress: bool = True) -> dict[str, Any]:
    """Evaluate ``policy_name`` (registered name or SB3 ``.zip``) on ``episodes`` episodes seeded
    ``seed, seed + 1, ...``; writes the results JSON to ``out`` when given and returns the document.

    A model zip from ``mobimanip train`` is evaluated on the env kwargs it was trained with (its
    ``train.json``) unless ``env_kwargs`` are given."""
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if env_id not in gym.registry:
        raise KeyError(f"unknown env id {env_id!r}; registered: {', '.join(mobimanip.ENV_IDS)}")
    env_kwargs, policy_kwargs = dict(env_kwargs or {}), dict(policy_kwargs or {})
    if not env_kwargs and Path(policy_name).suffix == ".zip" and Path(policy_name).is_file():
        from mobimanip.policies.sb3 import read_training_record

        env_kwargs = dict(read_training_record(Path(policy_name)).get("env_kwargs") or {})  # as it was trained
    env = gym.make(env_id, **env_kwargs)
    try:
        policy = policies.make(policy_name, env, **policy_kwargs)
        seeds = [seed + i for i in range(episodes)]
        records = []
        bar = tqdm(seeds, desc=f"eval {policy_name} on {env_id}", unit="ep", disable=not progress, mininterval=0.5)
        for s in bar:
            records.append(run_episode(env, policy, s))
            bar.set_postfix(success=f"{np.mean([r['is_success'] for r in records]):.2f}")
    finally:
        env.close()
    document = results_document(env_id, env_kwargs, policy_name, policy_kwargs, seeds, records)
    if out is not None:
        write_results(document, out)
    return document
