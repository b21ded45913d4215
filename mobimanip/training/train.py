"""Train a Stable-Baselines3 agent on a mobimanip env from a configs/ YAML (rl-baselines3-zoo style).

A run directory holds ``model.zip`` (checkpointed while training), ``train.json`` (what was trained, how
long, how fast, from which commit; the SB3 adapter reads it to re-apply the observation wrapper),
``monitor.csv`` (one row per episode) and ``learning_curve.png``.
"""

from __future__ import annotations

import copy
import json
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import mobimanip
from mobimanip.envs.wrappers import ScaledObservation
from mobimanip.training.progress import progress_bar
from mobimanip.training.results import git_commit
from mobimanip.yaml_files import read_yaml_mapping

#: The SB3 algorithms ``train`` knows (the off-policy ones suit these continuous-control stages).
ALGORITHMS = ("sac", "td3", "ppo")

#: Keys of a config entry that are not SB3 constructor arguments.
_RUN_KEYS = ("env_kwargs", "n_timesteps", "max_minutes", "policy")


def load_train_config(path: str | Path, env_id: str, variant: str | None) -> dict[str, Any]:
    """The config entry for ``env_id`` (and ``variant`` when the entry has several); errors name what is missing."""
    path = Path(path)
    doc = read_yaml_mapping(path, "training config", empty_ok=True)
    if env_id not in doc or not isinstance(doc[env_id], dict):
        raise ValueError(f"{path}: no mapping for env id {env_id!r} (has {list(doc)})")
    entry = doc[env_id]
    if "policy" not in entry:  # keyed by variant
        if variant is None or variant not in entry:
            raise ValueError(f"{path}: {env_id!r} has variants {list(entry)}; pick one with variant=, got {variant!r}")
        entry = entry[variant]
    elif variant is not None:
        raise ValueError(f"{path}: {env_id!r} has no variants, got variant={variant!r}")
    if not isinstance(entry, dict) or "policy" not in entry:
        raise ValueError(f"{path}: the entry for {env_id!r}/{variant!r} must be a mapping with a 'policy' key")
    return dict(entry)


def _budget_callback(total: int, max_seconds: float, save: Any, checkpoint_every: int, progress: bool) -> Any:
    """An SB3 callback: a tqdm bar, a wall-clock budget and a checkpoint every ``checkpoint_every`` steps."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Budget(BaseCallback):
        def _on_training_start(self) -> None:
            self.start = time.perf_counter()
            self.bar = progress_bar(total=total, unit="step", desc="train", disable=not progress, mininterval=2.0)
            self.successes: list[float] = []

        def _on_step(self) -> bool:
            self.bar.update(1)
            for info in self.locals.get("infos", []):
                if "episode" in info:
                    self.successes.append(float(info.get("is_success", False)))
                    self.bar.set_postfix(ep_return=f"{info['episode']['r']:.1f}",
                                         success20=f"{np.mean(self.successes[-20:]):.2f}", refresh=False)
            if self.num_timesteps % checkpoint_every == 0:
                save()
            return time.perf_counter() - self.start < max_seconds

        def _on_training_end(self) -> None:
            self.bar.close()

    return Budget()


def plot_learning_curve(monitor_csv: Path, out: Path, title: str) -> Path | None:
    """Episode return and success rate (rolling over 20 episodes) against environment steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [line.split(",") for line in monitor_csv.read_text().splitlines()[2:] if line]
    if not rows:
        return None
    returns = np.array([float(r[0]) for r in rows])
    lengths = np.array([int(float(r[1])) for r in rows])
    success = np.array([r[3].strip() == "True" for r in rows], float) if len(rows[0]) > 3 else np.zeros(len(rows))
    steps = np.cumsum(lengths)
    window = min(20, len(rows))
    kernel = np.ones(window) / window
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.6))
    a.plot(steps, returns, ".", ms=2, alpha=0.4, color="tab:blue")
    a.plot(steps[window - 1:], np.convolve(returns, kernel, "valid"), color="tab:blue")
    a.set(xlabel="environment steps", ylabel="episode return", title=title)
    b.plot(steps[window - 1:], np.convolve(success, kernel, "valid"), color="tab:green")
    b.set(xlabel="environment steps", ylabel=f"success rate (last {window} episodes)", ylim=(-0.02, 1.02))
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def train(algo: str, env_id: str, config: str | Path, out: str | Path, variant: str | None = None,
          seed: int = 0, n_timesteps: int | None = None, max_minutes: float | None = None,
          checkpoint_every: int = 20_000, progress: bool = True) -> dict[str, Any]:
    """Train ``algo`` on ``env_id`` with the hyper-parameters of ``config``; returns the ``train.json`` record.

    ``n_timesteps`` / ``max_minutes`` override the config's; training ends at whichever comes first, and
    the model is checkpointed every ``checkpoint_every`` steps so that an interrupted run still leaves one.
    """
    import stable_baselines3
    import torch
    from stable_baselines3.common.monitor import Monitor

    algo = algo.lower()
    if algo not in ALGORITHMS:
        raise ValueError(f"algo must be one of {ALGORITHMS}, got {algo!r}")
    if env_id not in gym.registry:
        raise KeyError(f"unknown env id {env_id!r}; registered: {', '.join(mobimanip.ENV_IDS)}")
    entry = load_train_config(config, env_id, variant)
    total = int(n_timesteps if n_timesteps is not None else entry.get("n_timesteps", 100_000))
    minutes = float(max_minutes if max_minutes is not None else entry.get("max_minutes", float("inf")))
    if total < 1 or not minutes > 0:
        raise ValueError(f"need n_timesteps >= 1 and max_minutes > 0, got {total} and {minutes}")
    env_kwargs = dict(entry.get("env_kwargs") or {})
    hyper = {k: v for k, v in entry.items() if k not in _RUN_KEYS}
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)

    torch.set_num_threads(1)  # faster on small machines (and deterministic given the seed)
    env = Monitor(ScaledObservation(gym.make(env_id, **env_kwargs)), str(out / "monitor.csv"),
                  info_keywords=("is_success",))
    model = getattr(stable_baselines3, algo.upper())(entry["policy"], env, seed=seed, verbose=0,
                                                     **copy.deepcopy(hyper))
    record: dict[str, Any] = {
        "algo": algo, "env_id": env_id, "variant": variant, "env_kwargs": env_kwargs,
        "observation_wrapper": "ScaledObservation", "hyperparameters": copy.deepcopy(hyper), "policy": entry["policy"],
        "seed": seed, "requested_timesteps": total, "max_minutes": minutes,
        "version": mobimanip.__version__, "commit": git_commit(),
    }
    start = time.perf_counter()

    def save() -> None:
        model.save(str(out / "model.zip"))
        elapsed = time.perf_counter() - start
        record.update(timesteps=int(model.num_timesteps), wall_seconds=round(elapsed, 1),
                      steps_per_s=round(model.num_timesteps / max(elapsed, 1e-9), 1))
        (out / "train.json").write_text(json.dumps(record, indent=2) + "\n")

    callback = _budget_callback(total, minutes * 60.0, save, checkpoint_every, progress)
    try:
        model.learn(total_timesteps=total, callback=callback)
    finally:
        save()
        env.close()
    plot_learning_curve(out / "monitor.csv", out / "learning_curve.png",
                        f"{algo.upper()} on {env_id} ({variant or 'default'})")
    return record
