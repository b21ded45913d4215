"""Train a Stable-Baselines3 agent on a mobimanip env from a training config (rl-baselines3-zoo style).

The shipped configs are ``mobimanip/configs/<algo>.yml``, keyed by env id; ``config=`` takes another file.

A run directory holds ``model.zip`` (checkpointed while training), ``train.json`` (what was trained, on which env id
and observation mode, how long, how fast, from which commit; the SB3 adapter reads it for the algorithm, to
refuse another env and to re-apply the observation wrapper),
``monitor.csv`` (one row per episode) and ``learning_curve.png``.
"""

from __future__ import annotations

import copy
import difflib
import inspect
import json
import math
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm.auto import tqdm as _tqdm

import mobimanip
from mobimanip.configs import SUFFIX, config_path, resolve_config
from mobimanip.envs.wrappers import ScaledObservation
from mobimanip.policies.sb3 import observation_mode
from mobimanip.training.progress import progress_bar
from mobimanip.training.results import git_commit
from mobimanip.yaml_files import read_yaml_mapping

#: The SB3 algorithms ``train`` knows (the off-policy ones suit these continuous-control stages).
ALGORITHMS = ("sac", "td3", "ppo")

#: Keys of a config entry that ``train`` handles itself (rl-baselines3-zoo names, plus ``max_minutes``);
#: every other key is a constructor argument of the SB3 algorithm.
RUN_KEYS = ("env_kwargs", "n_timesteps", "max_minutes", "policy", "noise_type", "noise_std")

#: SB3 constructor arguments that ``train`` sets itself, so a config may not.
_SET_BY_TRAIN = ("self", "policy", "env", "seed", "verbose", "device", "action_noise", "_init_setup_model")

#: The zoo's exploration-noise types (``noise_type``) for the off-policy algorithms.
NOISE_TYPES = ("normal", "ornstein-uhlenbeck")


def _unknown(what: str, value: str, valid: list[str] | tuple[str, ...]) -> str:
    """The message for a bad key: the value, the valid choices and a close match when there is one."""
    close = difflib.get_close_matches(value, list(valid), n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    return f"unknown {what} {value!r}; valid: {', '.join(sorted(valid))}{hint}"


def algorithm_class(algo: str) -> type:
    """The SB3 class of ``algo`` (``"sac"``, ``"td3"``, ``"ppo"``)."""
    import stable_baselines3

    if algo not in ALGORITHMS:
        raise ValueError(f"algo must be one of {ALGORITHMS}, got {algo!r}")
    return getattr(stable_baselines3, algo.upper())


def hyperparameter_names(algo: str) -> tuple[str, ...]:
    """The SB3 constructor arguments of ``algo`` that a config may set."""
    parameters = inspect.signature(algorithm_class(algo).__init__).parameters
    return tuple(name for name in parameters if name not in _SET_BY_TRAIN)


def validate_train_entry(algo: str, entry: dict[str, Any], where: str) -> None:
    """Check a config entry's keys against what ``train`` handles and ``algo``'s SB3 constructor.

    Checks every key (run keys or SB3 arguments), the ``policy`` alias, the ``policy_kwargs`` keys
    against that policy class's constructor, and ``noise_type`` (off-policy algorithms only).

    Raises:
        ValueError: naming ``where`` (file and env id), the key, and the valid choices.
    """
    cls = algorithm_class(algo)
    valid = (*RUN_KEYS, *hyperparameter_names(algo))
    for key in entry:
        if key not in valid:
            raise ValueError(f"{where}: {_unknown(f'{algo} config key', key, valid)}")
    policy = entry.get("policy")
    if policy not in cls.policy_aliases:
        raise ValueError(f"{where}: policy must be one of {sorted(cls.policy_aliases)}, got {policy!r}")
    policy_kwargs = entry.get("policy_kwargs") or {}
    if not isinstance(policy_kwargs, dict):
        raise ValueError(f"{where}: policy_kwargs must be a mapping, got {policy_kwargs!r}")
    accepted = [n for n in inspect.signature(cls.policy_aliases[policy].__init__).parameters
                if n not in ("self", "observation_space", "action_space", "lr_schedule")]
    for key in policy_kwargs:
        if key not in accepted:
            raise ValueError(f"{where}: {_unknown(f'policy_kwargs key of {policy}', key, accepted)}")
    if "noise_type" in entry or "noise_std" in entry:
        if algo == "ppo":
            raise ValueError(f"{where}: noise_type/noise_std are for the off-policy algorithms (sac, td3), not ppo")
        if entry.get("noise_type") not in NOISE_TYPES:
            raise ValueError(f"{where}: noise_type must be one of {NOISE_TYPES}, got {entry.get('noise_type')!r}")
        std = entry.get("noise_std", 0.1)
        if isinstance(std, bool) or not isinstance(std, int | float) or not 0 < std < math.inf:
            raise ValueError(f"{where}: noise_std must be a positive number, got {std!r}")
    if not isinstance(entry.get("env_kwargs") or {}, dict):
        raise ValueError(f"{where}: env_kwargs must be a mapping, got {entry['env_kwargs']!r}")


def load_train_config(path: str | Path | None, env_id: str, variant: str | None,
                      algo: str | None = None) -> dict[str, Any]:
    """The config entry for ``env_id`` (and ``variant`` when the entry has several); errors name what is missing.

    Args:
        path: a YAML file, the name of a shipped config (``"sac"``), or None for the shipped ``<algo>.yml``.
        env_id: the top-level key.
        variant: the key under the env id when the entry has variants (e.g. ``"state"``), else None.
        algo: when given, the entry's keys are checked against it (:func:`validate_train_entry`).
    """
    if path is None:
        if algo is None:
            raise ValueError("load_train_config needs a config path or an algo for the shipped <algo>.yml")
        path = config_path(algo)
    path = resolve_config(path)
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
    if algo is not None:
        validate_train_entry(algo, entry, f"{path}: {env_id}" + (f"/{variant}" if variant else ""))
    return dict(entry)


def action_noise(entry: dict[str, Any], action_space: gym.spaces.Box) -> Any:
    """The zoo's ``noise_type`` / ``noise_std`` as an SB3 action-noise object (None without ``noise_type``).

    The standard deviation is in SB3's rescaled action units (the action bounds map onto ``[-1, 1]``).
    """
    from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise

    if "noise_type" not in entry:
        return None
    dim = int(np.prod(action_space.shape))
    mean, sigma = np.zeros(dim), float(entry.get("noise_std", 0.1)) * np.ones(dim)
    if entry["noise_type"] == "normal":
        return NormalActionNoise(mean, sigma)
    return OrnsteinUhlenbeckActionNoise(mean, sigma)


def time_left(steps_done: int, total_steps: int, elapsed_s: float, budget_s: float) -> tuple[float, str]:
    """Seconds until training ends and which limit ends it: ``"steps"`` or ``"time budget"``.

    The step limit is extrapolated at the mean rate so far; the wall-clock budget ends training at
    ``budget_s`` whatever the rate.
    """
    by_budget = max(budget_s - elapsed_s, 0.0)
    by_steps = math.inf if steps_done <= 0 else max(total_steps - steps_done, 0) * elapsed_s / steps_done
    return (by_steps, "steps") if by_steps < by_budget else (by_budget, "time budget")


def _clock(seconds: float) -> str:
    """``H:MM:SS`` (or ``MM:SS``) for the progress bar; ``?`` while unknown."""
    return "?" if not math.isfinite(seconds) else _tqdm.format_interval(seconds)


#: The training bar: steps done, and the time left by whichever limit ends training first (tqdm's own
#: estimate extrapolates the step count only, hours for a one-minute budget).
_BAR_FORMAT = "{desc}: {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} steps [{elapsed}, {rate_fmt}{postfix}]"


def _budget_callback(total: int, max_seconds: float, save: Any, checkpoint_every: int, progress: bool) -> Any:
    """An SB3 callback: a tqdm bar, a wall-clock budget and a checkpoint every ``checkpoint_every`` steps."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Budget(BaseCallback):
        def _on_training_start(self) -> None:
            self.start = time.perf_counter()
            self.bar = progress_bar(total=total, unit="step", desc="train", disable=not progress, mininterval=2.0,
                                    bar_format=_BAR_FORMAT)
            self.successes: list[float] = []
            self.stats: dict[str, str] = {}

        def _on_step(self) -> bool:
            elapsed = time.perf_counter() - self.start
            for info in self.locals.get("infos", []):
                if "episode" in info:
                    self.successes.append(float(info.get("is_success", False)))
                    self.stats = {"ep_return": f"{info['episode']['r']:.1f}",
                                  "success20": f"{np.mean(self.successes[-20:]):.2f}"}
            if progress:  # a few microseconds a step; tqdm draws it every mininterval
                seconds, limit = time_left(self.num_timesteps, total, elapsed, max_seconds)
                self.bar.set_postfix(self.stats, left=f"{_clock(seconds)} ({limit})", refresh=False)
            self.bar.update(1)
            if self.num_timesteps % checkpoint_every == 0:
                save()
            return elapsed < max_seconds and self.num_timesteps < total  # PPO would finish its rollout

        def _on_training_end(self) -> None:
            self.bar.close()

    return Budget()


def learning_curve(run_dir: str | Path, window: int = 20) -> Any:
    """Episodes of a run's ``monitor.csv`` as a ``pandas.DataFrame``, read by SB3's ``load_results``.

    Columns: ``r`` (return), ``l`` (length, steps), ``t`` (wall seconds), ``is_success`` (0/1; 0 when the
    log has no such column), ``steps`` (environment steps at the episode's end) and the rolling means
    ``r_mean`` / ``success_mean`` over the last ``window`` episodes (fewer at the start, so that the first
    episodes have a value too).
    """
    from stable_baselines3.common.monitor import load_results

    frame = load_results(str(run_dir))
    if frame.empty:
        return frame
    frame["is_success"] = (frame["is_success"].astype(str).str.strip() == "True").astype(float) \
        if "is_success" in frame else 0.0
    frame["steps"] = frame["l"].cumsum()
    rolling = frame[["r", "is_success"]].rolling(window, min_periods=1).mean()
    frame["r_mean"], frame["success_mean"] = rolling["r"], rolling["is_success"]
    return frame


def plot_learning_curve(run_dir: str | Path, out: Path, title: str, window: int = 20,
                        steps_trained: int | None = None) -> Path:
    """Episode return and success (each episode, and the mean over the last ``window``) against steps.

    ``steps_trained`` extends the step axis to the end of training (past the last finished episode). With
    no finished episode yet the figure says so instead of showing empty axes.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    frame = learning_curve(run_dir, window)
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.6))
    a.set(xlabel="environment steps", ylabel="episode return", title=title)
    b.set(xlabel="environment steps", ylabel="success", ylim=(-0.05, 1.05))
    if frame.empty:
        for axis in (a, b):
            axis.text(0.5, 0.5, "no episode finished", ha="center", va="center", transform=axis.transAxes)
    else:
        a.plot(frame["steps"], frame["r"], ".", ms=3, alpha=0.5, color="tab:blue", label="episode")
        a.plot(frame["steps"], frame["r_mean"], "-o", ms=2, color="tab:blue", label=f"mean of last {window}")
        b.plot(frame["steps"], frame["is_success"], "|", ms=8, color="tab:gray", label="episode (0 / 1)")
        b.plot(frame["steps"], frame["success_mean"], "-o", ms=2, color="tab:green", label=f"rate, last {window}")
        b.set_title(f"{int(frame['is_success'].sum())} of {len(frame)} episodes succeeded")
        for axis in (a, b):
            axis.legend(loc="best", fontsize=8)
    if steps_trained:
        for axis in (a, b):
            axis.set_xlim(0, steps_trained)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def train(algo: str, env_id: str, config: str | Path | None, out: str | Path, variant: str | None = None,
          seed: int = 0, n_timesteps: int | None = None, max_minutes: float | None = None,
          checkpoint_every: int = 20_000, progress: bool = True) -> dict[str, Any]:
    """Train ``algo`` on ``env_id`` with the hyper-parameters of ``config``; returns the ``train.json`` record.

    ``config`` is a YAML path, a shipped config's name, or None for the shipped ``mobimanip/configs/<algo>.yml``.
    ``n_timesteps`` / ``max_minutes`` override the config's; training ends at whichever comes first, and
    the model is checkpointed every ``checkpoint_every`` steps so that an interrupted run still leaves one.
    """
    import torch
    from stable_baselines3.common.monitor import Monitor

    algo = algo.lower()
    if algo not in ALGORITHMS:
        raise ValueError(f"algo must be one of {ALGORITHMS}, got {algo!r}")
    if env_id not in gym.registry:
        raise KeyError(f"unknown env id {env_id!r}; registered: {', '.join(mobimanip.ENV_IDS)}")
    entry = load_train_config(config, env_id, variant, algo)
    total = int(n_timesteps if n_timesteps is not None else entry.get("n_timesteps", 100_000))
    minutes = float(max_minutes if max_minutes is not None else entry.get("max_minutes", float("inf")))
    if total < 1 or not minutes > 0:
        raise ValueError(f"need n_timesteps >= 1 and max_minutes > 0, got {total} and {minutes}")
    env_kwargs = dict(entry.get("env_kwargs") or {})
    hyper = {k: v for k, v in entry.items() if k not in RUN_KEYS}
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)

    torch.set_num_threads(1)  # faster on small machines (and deterministic given the seed)
    env = Monitor(ScaledObservation(gym.make(env_id, **env_kwargs)), str(out / "monitor.csv"),
                  info_keywords=("is_success",))
    noise = action_noise(entry, env.action_space)
    model = algorithm_class(algo)(entry["policy"], env, seed=seed, verbose=0, **copy.deepcopy(hyper),
                                  **({"action_noise": noise} if noise is not None else {}))
    record: dict[str, Any] = {
        "algo": algo, "env_id": env_id, "obs_mode": observation_mode(env), "variant": variant,
        "env_kwargs": env_kwargs, "config": str(config if config is not None else f"{algo}{SUFFIX}"),
        "observation_wrapper": "ScaledObservation", "hyperparameters": copy.deepcopy(hyper), "policy": entry["policy"],
        **{k: entry[k] for k in ("noise_type", "noise_std") if k in entry},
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
    plot_learning_curve(out, out / "learning_curve.png", f"{algo.upper()} on {env_id} ({variant or 'default'})",
                        steps_trained=record["timesteps"])
    return record
