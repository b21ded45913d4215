"""Train a Stable-Baselines3 agent on a mobimanip env from a training config (rl-baselines3-zoo style).

The shipped configs are ``mobimanip/configs/<algo>.yml``, keyed by env id; ``config=`` takes another file.
Algorithms: PPO, SAC, TD3 (stable-baselines3) and TQC (sb3-contrib); ``her=True`` trains on the env's
goal-conditioned variant with SB3's ``HerReplayBuffer``. ``n_envs`` > 1 steps that many envs in subprocesses.
Every ``eval_freq`` steps the deterministic policy is evaluated on the first ``eval_episodes`` development seeds
(never test seeds) and the best model is kept.

The run directory (:mod:`mobimanip.training.run_dir`) holds ``model.zip`` (the last checkpoint's model),
``best_model.zip``, ``train.json`` (what was trained, on which env id and observation mode, how long, how fast,
from which commit; the SB3 adapter reads it for the algorithm, to refuse another env and to re-apply the
observation wrapper), ``evaluations.json``, ``checkpoint/`` (model, replay buffer and step count, from which
``resume_training`` continues a stopped run), ``*monitor.csv`` (one row per episode), ``tb/`` (tensorboard) and
``learning_curve.png``.
"""

from __future__ import annotations

import contextlib
import copy
import difflib
import inspect
import json
import math
import signal
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm.auto import tqdm as _tqdm

import mobimanip
from mobimanip.configs import SUFFIX, config_path, resolve_config
from mobimanip.envs.wrappers import ScaledObservation
from mobimanip.policies.sb3 import observation_mode, wrapper_specs
from mobimanip.protocol import DEV_SEEDS
from mobimanip.training.progress import progress_bar
from mobimanip.training.results import Interrupted, git_commit, uncommitted_changes, write_json_atomic
from mobimanip.training.run_dir import checkpoint_dir, read_state, save_checkpoint
from mobimanip.yaml_files import read_yaml_mapping

#: The algorithms ``train`` knows: stable-baselines3's, and TQC from sb3-contrib.
ALGORITHMS = ("sac", "td3", "ppo", "tqc")

#: The off-policy ones: they keep a replay buffer (checkpointed) and can use HER.
OFF_POLICY = ("sac", "td3", "tqc")

#: Keys of a config entry that ``train`` handles itself (rl-baselines3-zoo names: ``n_envs``, ``env_wrapper``,
#: ``normalize``, ``frame_stack``; plus ``max_minutes``, ``eval_freq`` and ``eval_episodes``); every other key is
#: a constructor argument of the algorithm (``policy_kwargs``, ``replay_buffer_kwargs`` ... as the zoo names them).
RUN_KEYS = ("env_kwargs", "n_timesteps", "max_minutes", "policy", "noise_type", "noise_std", "n_envs",
            "env_wrapper", "normalize", "frame_stack", "eval_freq", "eval_episodes", "critic_warmup_steps")

#: Critic-only gradient steps on the demonstrations before fine-tuning a cloned actor (``critic_warmup_steps``):
#: the cloned actor would otherwise follow the gradients of random critics first.
CRITIC_WARMUP_STEPS = 2000

#: The goal-conditioned variant of an env id (``observation`` / ``achieved_goal`` / ``desired_goal`` and a
#: vectorised ``compute_reward``), which ``her=True`` trains on.
GOAL_VARIANTS = {"mobimanip/TrackGrasp-v0": "mobimanip/TrackGraspGoal-v0"}

#: Defaults of the periodic evaluation on development seeds (steps between evaluations, episodes).
EVAL_FREQ, EVAL_EPISODES = 10_000, 10

#: A checkpoint is also written after this many wall-clock seconds without one (a slow run loses at most that).
CHECKPOINT_SECONDS = 600.0

#: SB3 constructor arguments that ``train`` sets itself, so a config may not.
_SET_BY_TRAIN = ("self", "policy", "env", "seed", "verbose", "device", "action_noise", "_init_setup_model",
                 "tensorboard_log")

#: The zoo's exploration-noise types (``noise_type``) for the off-policy algorithms.
NOISE_TYPES = ("normal", "ornstein-uhlenbeck")


def _unknown(what: str, value: str, valid: list[str] | tuple[str, ...]) -> str:
    """The message for a bad key: the value, the valid choices and a close match when there is one."""
    close = difflib.get_close_matches(value, list(valid), n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    return f"unknown {what} {value!r}; valid: {', '.join(sorted(valid))}{hint}"


def algorithm_class(algo: str) -> type:
    """The class of ``algo`` (``"sac"``, ``"td3"``, ``"ppo"``: stable-baselines3; ``"tqc"``: sb3-contrib)."""
    if algo not in ALGORITHMS:
        raise ValueError(f"algo must be one of {ALGORITHMS}, got {algo!r}")
    if algo == "tqc":
        import sb3_contrib

        return sb3_contrib.TQC
    import stable_baselines3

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
    for key in ("n_envs", "frame_stack", "eval_freq", "eval_episodes", "critic_warmup_steps"):
        value, low = entry.get(key, 1), 0 if key in ("eval_freq", "critic_warmup_steps") else 1
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise ValueError(f"{where}: {key} must be an integer >= {low}, got {value!r}")
    normalize = entry.get("normalize", False)
    if not isinstance(normalize, bool | dict):
        raise ValueError(f"{where}: normalize must be true/false or a mapping of VecNormalize arguments (norm_obs, "
                         f"norm_reward, clip_obs, ...), got {normalize!r}")
    wrapper_specs(entry.get("env_wrapper"), where)
    buffer = entry.get("replay_buffer_class")
    if buffer is not None and buffer != "HerReplayBuffer":
        raise ValueError(f"{where}: replay_buffer_class may only be HerReplayBuffer (or left out), got {buffer!r}")


def algorithm_kwargs(entry: Mapping[str, Any]) -> dict[str, Any]:
    """The keys of a config entry that go to the algorithm's constructor: all but :data:`RUN_KEYS` (which
    include ``policy`` and ``env_wrapper``)."""
    return {k: v for k, v in entry.items() if k not in RUN_KEYS}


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


def _budget_callback(total: int, max_seconds: float, save: Callable[[], None], checkpoint_every: int,
                     progress: bool, previous_seconds: float = 0.0, off_policy: bool = True) -> Any:
    """An SB3 callback: a tqdm bar, a wall-clock budget and a checkpoint every ``checkpoint_every`` steps or
    :data:`CHECKPOINT_SECONDS`, whichever comes first.

    ``total`` and ``max_seconds`` are the whole run's; a resumed run starts its bar at the model's step count
    and counts ``previous_seconds`` (the earlier parts' wall time) against the budget.
    """
    from stable_baselines3.common.callbacks import BaseCallback

    class Budget(BaseCallback):
        def _on_training_start(self) -> None:
            self.start = time.perf_counter() - previous_seconds
            self.first_steps = self.num_timesteps
            self.last_checkpoint = self.num_timesteps
            self.last_checkpoint_time = time.perf_counter()
            self.bar = progress_bar(total=total, initial=self.num_timesteps, unit="step", desc="train",
                                    disable=not progress, mininterval=2.0, bar_format=_BAR_FORMAT)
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
                done_here = self.num_timesteps - self.first_steps
                seconds, limit = time_left(done_here, total - self.first_steps, elapsed - previous_seconds,
                                           max_seconds - previous_seconds)
                self.bar.set_postfix(self.stats, left=f"{_clock(seconds)} ({limit})", refresh=False)
            self.bar.update(self.num_timesteps - self.bar.n)
            now = time.perf_counter()
            if (self.num_timesteps - self.last_checkpoint >= checkpoint_every
                    or now - self.last_checkpoint_time >= CHECKPOINT_SECONDS):
                self.last_checkpoint, self.last_checkpoint_time = self.num_timesteps, now
                save()
            # Off-policy: the step limit is learn()'s own (stopping here would drop the step's transition from the
            # buffer); the budget stops mid-step, losing that one transition. PPO would finish its rollout of
            # n_steps past the limit: it stops here.
            return elapsed < max_seconds and (off_policy or self.num_timesteps < total)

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


def goal_variant(env_id: str) -> str:
    """The goal-conditioned env id that ``her=True`` trains on instead of ``env_id``.

    Raises:
        ValueError: for an env id without one, naming those that have one.
    """
    if env_id in GOAL_VARIANTS.values():
        return env_id
    if env_id not in GOAL_VARIANTS:
        raise ValueError(f"--her needs a goal-conditioned env; {env_id!r} has no goal-conditioned variant "
                         f"(those with one: {', '.join(sorted(GOAL_VARIANTS))})")
    return GOAL_VARIANTS[env_id]


def _probe(env_id: str, env_kwargs: dict[str, Any]) -> tuple[bool, str | None]:
    """``(goal-conditioned?, observation mode)`` of the env the config builds."""
    env = gym.make(env_id, **env_kwargs)
    try:
        goal = hasattr(env.unwrapped, "compute_reward") and isinstance(env.observation_space, gym.spaces.Dict) \
            and {"observation", "achieved_goal", "desired_goal"} <= set(env.observation_space.spaces)
        return goal, observation_mode(env)
    finally:
        env.close()


def _env_factory(env_id: str, env_kwargs: dict[str, Any], wrappers: list[tuple[type, dict[str, Any]]],
                 scale: bool, monitor_file: Path | None) -> Callable[[], gym.Env]:
    """A picklable-enough constructor of one training env: Monitor (raw rewards), the config's wrappers, then
    ScaledObservation."""

    def make() -> gym.Env:
        import torch
        from stable_baselines3.common.monitor import Monitor

        torch.set_num_threads(1)  # in subprocess envs too
        env: gym.Env = gym.make(env_id, **env_kwargs)
        if monitor_file is not None:
            # A resumed run appends to its episodes (SB3 writes the header only when it overrides).
            env = Monitor(env, str(monitor_file), info_keywords=("is_success",),
                          override_existing=not monitor_file.is_file())
        for cls, kwargs in wrappers:
            env = cls(env, **kwargs)
        return ScaledObservation(env) if scale else env

    return make


def make_training_env(env_id: str, entry: dict[str, Any], n_envs: int, out: Path | None,
                      scale: bool = True) -> Any:
    """The vectorised training env of a config entry: ``n_envs`` envs (subprocesses when more than one), then the
    zoo's ``frame_stack`` (``VecFrameStack``); ``normalize`` is applied by the caller (it is saved apart)."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecFrameStack

    env_kwargs = dict(entry.get("env_kwargs") or {})
    wrappers = wrapper_specs(entry.get("env_wrapper"), env_id)
    files = [None] * n_envs if out is None else (
        [out / "monitor.csv"] if n_envs == 1 else [out / f"{i}.monitor.csv" for i in range(n_envs)])
    factories = [_env_factory(env_id, env_kwargs, wrappers, scale, f) for f in files]
    venv = DummyVecEnv(factories) if n_envs == 1 else SubprocVecEnv(factories)
    if int(entry.get("frame_stack", 1)) > 1:
        venv = VecFrameStack(venv, int(entry["frame_stack"]))
    return venv


def _normalizer(entry: dict[str, Any], venv: Any, checkpoint: Path | None) -> Any:
    """The zoo's ``normalize``: VecNormalize around ``venv`` (its statistics from ``checkpoint`` when resuming),
    or None."""
    from stable_baselines3.common.vec_env import VecNormalize

    normalize = entry.get("normalize", False)
    if not normalize:
        return None
    if checkpoint is not None and (checkpoint / "vecnormalize.pkl").is_file():
        return VecNormalize.load(str(checkpoint / "vecnormalize.pkl"), venv)
    return VecNormalize(venv, **(normalize if isinstance(normalize, dict) else {}))


def evaluate_on_dev_seeds(model: Any, eval_env: Any, seeds: list[int], normalizer: Any = None) -> dict[str, Any]:
    """The deterministic policy on ``seeds`` (development seeds) in a one-env VecEnv built like the training env.

    Returns:
        ``{"seeds", "success_rate", "mean_return", "successes", "returns"}``.
    """
    successes, returns = [], []
    for seed in seeds:
        eval_env.seed(int(seed))
        obs = eval_env.reset()
        total = 0.0
        while True:
            observed = normalizer.normalize_obs(obs) if normalizer is not None else obs
            action, _ = model.predict(observed, deterministic=True)
            obs, reward, done, infos = eval_env.step(action)
            total += float(reward[0])
            if done[0]:
                successes.append(bool(infos[0].get("is_success", False)))
                returns.append(total)
                break
    return {"seeds": [int(s) for s in seeds], "success_rate": float(np.mean(successes)),
            "mean_return": float(np.mean(returns)), "successes": successes, "returns": returns}


def _dev_evaluation_callback(eval_env: Any, seeds: list[int], every: int, out: Path, normalizer: Any,
                             history: list[dict[str, Any]], log: Callable[[str], None] | None) -> Any:
    """An SB3 callback: every ``every`` steps, :func:`evaluate_on_dev_seeds`; the best model (success rate, then
    mean return) is saved as ``best_model.zip``; each result goes to ``evaluations.json`` and tensorboard."""
    from stable_baselines3.common.callbacks import BaseCallback

    class DevEvaluation(BaseCallback):
        def _on_training_start(self) -> None:
            self.next_at = (self.num_timesteps // every + 1) * every

        def _on_step(self) -> bool:
            if self.num_timesteps >= self.next_at:
                self.next_at = (self.num_timesteps // every + 1) * every
                self.run()
            return True

        def run(self) -> None:
            result = {"timesteps": int(self.num_timesteps),
                      **evaluate_on_dev_seeds(self.model, eval_env, seeds, normalizer)}
            best = max(((h["success_rate"], h["mean_return"]) for h in history), default=None)
            history.append(result)
            write_json_atomic(history, out / "evaluations.json")
            self.logger.record("eval/success_rate", result["success_rate"])
            self.logger.record("eval/mean_return", result["mean_return"])
            if best is None or (result["success_rate"], result["mean_return"]) > best:
                self.model.save(str(out / "best_model.zip"))
            if log is not None:
                log(f"eval at {result['timesteps']} steps on {len(seeds)} dev seeds: success "
                    f"{result['success_rate']:.2f}, mean return {result['mean_return']:.1f}")

    return DevEvaluation()


def train(algo: str, env_id: str, config: str | Path | None, out: str | Path, variant: str | None = None,
          seed: int = 0, n_timesteps: int | None = None, max_minutes: float | None = None,
          checkpoint_every: int = 20_000, progress: bool = True, her: bool = False, n_envs: int | None = None,
          eval_freq: int | None = None, eval_episodes: int | None = None, init_from: str | Path | None = None,
          demos: str | Path | None = None, log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Train ``algo`` on ``env_id`` with the hyper-parameters of ``config``; returns the ``train.json`` record.

    ``config`` is a YAML path, a shipped config's name, or None for the shipped ``mobimanip/configs/<algo>.yml``.
    ``n_timesteps`` / ``max_minutes`` override the config's; training ends at whichever comes first. Every
    ``checkpoint_every`` steps (and on Ctrl-C) the model, its replay buffer and the step count are checkpointed
    together, so that :func:`resume_training` continues a stopped or killed run. ``her`` trains on the env's
    goal-conditioned variant (:data:`GOAL_VARIANTS`) with ``HerReplayBuffer`` (off-policy algorithms only).
    ``n_envs``, ``eval_freq`` (0: no evaluation) and ``eval_episodes`` override the config's.

    Fine-tuning a cloned policy (``mobimanip bc``): ``init_from`` (a model zip or its run directory, of the same
    algorithm and network shape) gives the actor's weights; ``demos`` (a dataset from ``mobimanip record``) is
    added to the replay buffer first (the clone acts from the first step: no random warm-up actions), and the
    critics are fitted on it for ``critic_warmup_steps`` gradient steps with the actor kept as cloned
    (:data:`CRITIC_WARMUP_STEPS`) before training proper starts.

    Raises:
        ValueError: for a bad algorithm, env id, config, an existing run in ``out`` (resume it instead), or
            ``her`` with PPO or an env without a goal-conditioned variant.
        Interrupted: on Ctrl-C, after the checkpoint is written; its message says how to resume.
    """
    algo = algo.lower()
    if algo not in ALGORITHMS:
        raise ValueError(f"algo must be one of {ALGORITHMS}, got {algo!r}")
    if env_id not in gym.registry:
        raise KeyError(f"unknown env id {env_id!r}; registered: {', '.join(mobimanip.ENV_IDS)}")
    if her:
        if algo not in OFF_POLICY:
            raise ValueError(f"--her needs an off-policy algorithm ({', '.join(OFF_POLICY)}), got {algo!r}")
        env_id = goal_variant(env_id)
    entry = load_train_config(config, env_id, variant, algo)
    for key, value in (("n_envs", n_envs), ("eval_freq", eval_freq), ("eval_episodes", eval_episodes)):
        if value is not None:
            entry[key] = value
    if her:
        entry["replay_buffer_class"] = "HerReplayBuffer"
    validate_train_entry(algo, entry, f"{config or algo}: {env_id}")
    total = int(n_timesteps if n_timesteps is not None else entry.get("n_timesteps", 100_000))
    minutes = float(max_minutes if max_minutes is not None else entry.get("max_minutes", float("inf")))
    if total < 1 or not minutes > 0:
        raise ValueError(f"need n_timesteps >= 1 and max_minutes > 0, got {total} and {minutes}")
    out = Path(out)
    if checkpoint_dir(out) is not None or (out / "train.json").is_file():
        raise ValueError(f"{out} already holds a training run; continue it with --resume {out} or pick another --out")
    out.mkdir(parents=True, exist_ok=True)
    hyper = algorithm_kwargs(entry)
    goal_env, obs_mode = _probe(env_id, dict(entry.get("env_kwargs") or {}))
    if (init_from is not None or demos is not None) and (algo not in OFF_POLICY or her):
        raise ValueError(f"--init-from/--demos fine-tune an off-policy agent without HER ({', '.join(OFF_POLICY)}), "
                         f"got {algo!r}{' with --her' if her else ''}")
    if entry.get("replay_buffer_class") == "HerReplayBuffer" and not goal_env:
        raise ValueError(f"{env_id} is not goal-conditioned: HerReplayBuffer needs observation/achieved_goal/"
                         f"desired_goal and compute_reward")
    record: dict[str, Any] = {
        "algo": algo, "env_id": env_id, "obs_mode": obs_mode, "variant": variant,
        "env_kwargs": dict(entry.get("env_kwargs") or {}), "config": str(config if config is not None
                                                                         else f"{algo}{SUFFIX}"),
        # Goal-conditioned observations stay unscaled: HER recomputes rewards from the stored goals.
        "observation_wrapper": None if goal_env else "ScaledObservation",
        "env_wrapper": entry.get("env_wrapper"), "normalize": entry.get("normalize", False),
        "frame_stack": int(entry.get("frame_stack", 1)), "n_envs": int(entry.get("n_envs", 1)),
        "her": entry.get("replay_buffer_class") == "HerReplayBuffer",
        "hyperparameters": copy.deepcopy(hyper), "policy": entry["policy"],
        **{k: entry[k] for k in ("noise_type", "noise_std") if k in entry},
        "seed": seed, "requested_timesteps": total, "max_minutes": minutes, "entry": copy.deepcopy(entry),
        "init_from": None if init_from is None else str(_model_zip(init_from)),
        "demos": None if demos is None else str(demos),
        "version": mobimanip.__version__, "commit": git_commit(), "uncommitted_changes": uncommitted_changes(),
        "timesteps": 0, "wall_seconds": 0.0, "parts": 0,
    }
    return _learn(record, out, None, checkpoint_every, progress, log)


def _model_zip(path: str | Path) -> Path:
    """A model zip given as itself or as the run directory that holds ``model.zip``."""
    path = Path(path)
    zip_path = path / "model.zip" if path.is_dir() else path
    if not zip_path.is_file():
        raise FileNotFoundError(f"no model to start from: {zip_path} does not exist")
    return zip_path


def _start_from_clone(model: Any, cls: type, record: dict[str, Any], entry: dict[str, Any], train_env: Any,
                      log: Callable[[str], None] | None) -> None:
    """Copy the cloned actor into ``model``, add the demonstrations to its buffer and fit the critics on them."""
    from stable_baselines3.common.logger import configure

    from mobimanip.training.imitation import demonstrations_to_buffer

    clone = cls.load(record["init_from"], device="cpu")
    model.learning_starts = 0  # act with the clone from the first step, not with learning_starts random actions
    try:
        model.policy.actor.load_state_dict(clone.policy.actor.state_dict())
    except RuntimeError as err:
        raise ValueError(f"{record['init_from']}: its actor does not fit this config's network "
                         f"(policy_kwargs must match the cloning's): {err}") from err
    if not record.get("demos"):
        return
    added = demonstrations_to_buffer(record["demos"], model.replay_buffer, train_env)
    warmup = int(entry.get("critic_warmup_steps", CRITIC_WARMUP_STEPS))
    if warmup:
        # SB3's train() steps the actor too: keep the clone's weights and optimiser state, restore them after.
        actor_state = copy.deepcopy(model.policy.actor.state_dict())
        optimizer_state = copy.deepcopy(model.policy.actor.optimizer.state_dict())
        model.set_logger(configure(None, []))
        model.train(gradient_steps=warmup, batch_size=model.batch_size)
        model.policy.actor.load_state_dict(actor_state)
        model.policy.actor.optimizer.load_state_dict(optimizer_state)
        model._custom_logger = False  # learn() sets up the tensorboard logger
    record.update(demo_transitions=added, critic_warmup_steps=warmup)
    if log is not None:
        log(f"started from the cloned actor of {record['init_from']}; {added} demonstration transitions in the "
            f"buffer, {warmup} critic warm-up steps")


def resume_training(run_dir: str | Path, n_timesteps: int | None = None, max_minutes: float | None = None,
                    checkpoint_every: int = 20_000, progress: bool = True,
                    log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Continue the run in ``run_dir`` from its last checkpoint: the model, its replay buffer and step count, the
    VecNormalize statistics, the evaluations so far and the wall time already spent (which counts against the
    budget). ``n_timesteps`` / ``max_minutes`` raise (or lower) the run's totals.

    A resumed run is not bitwise the run it would have been uninterrupted: the envs restart their episodes.

    Raises:
        ValueError: when ``run_dir`` holds no whole checkpoint or no ``train.json``.
    """
    run_dir = Path(run_dir)
    checkpoint = checkpoint_dir(run_dir)
    if checkpoint is None or not (run_dir / "train.json").is_file():
        raise ValueError(f"{run_dir} holds no checkpoint to resume (expected {run_dir}/train.json and "
                         f"{run_dir}/checkpoint/state.json from mobimanip train)")
    record = json.loads((run_dir / "train.json").read_text())
    if "entry" not in record:
        raise ValueError(f"{run_dir}/train.json was written before runs could be resumed (no 'entry'); train anew")
    record.update(read_state(checkpoint))
    if n_timesteps is not None:
        record["requested_timesteps"] = int(n_timesteps)
    if max_minutes is not None:
        record["max_minutes"] = float(max_minutes)
    return _learn(record, run_dir, checkpoint, checkpoint_every, progress, log)


@contextlib.contextmanager
def terminate_as_interrupt() -> Iterator[None]:
    """Within the block SIGTERM (``kill PID``, a scheduler's stop) raises KeyboardInterrupt, so that the run
    checkpoints as on Ctrl-C; and SIGINT does so too where a shell started the run in the background with SIGINT
    ignored. Only in the main thread (signal handlers can be set nowhere else)."""
    def interrupt(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt(f"signal {signum}")

    with stop_signals_handled_by(interrupt):
        yield


@contextlib.contextmanager
def stop_signals_handled_by(handler: Callable[[int, Any], None]) -> Iterator[None]:
    """Within the block SIGTERM and SIGINT go to ``handler(signum, frame)``; the previous handlers come back after
    it. Only in the main thread (signal handlers can be set nowhere else); elsewhere nothing changes."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def _learn(record: dict[str, Any], out: Path, checkpoint: Path | None, checkpoint_every: int, progress: bool,
           log: Callable[[str], None] | None) -> dict[str, Any]:
    """Build (or load) the model and train it until the record's step count or budget; checkpoint throughout."""
    import torch
    from stable_baselines3 import HerReplayBuffer

    torch.set_num_threads(1)  # faster on small machines (and deterministic given the seed)
    algo, env_id, entry = record["algo"], record["env_id"], record["entry"]
    scale = record["observation_wrapper"] == "ScaledObservation"
    n_envs = int(entry.get("n_envs", 1))
    venv = make_training_env(env_id, entry, n_envs, out, scale)
    normalizer = _normalizer(entry, venv, checkpoint)
    train_env = normalizer if normalizer is not None else venv
    eval_freq, eval_episodes = int(entry.get("eval_freq", EVAL_FREQ)), int(entry.get("eval_episodes", EVAL_EPISODES))
    eval_env = make_training_env(env_id, entry, 1, None, scale) if eval_freq else None
    history: list[dict[str, Any]] = json.loads((out / "evaluations.json").read_text()) \
        if checkpoint is not None and (out / "evaluations.json").is_file() else []
    cls = algorithm_class(algo)
    hyper = copy.deepcopy(record["hyperparameters"])
    if hyper.get("replay_buffer_class") == "HerReplayBuffer":
        hyper["replay_buffer_class"] = HerReplayBuffer
    noise = action_noise(entry, venv.action_space)
    try:
        if checkpoint is None:
            model = cls(entry["policy"], train_env, seed=record["seed"], verbose=0, tensorboard_log=str(out / "tb"),
                        **hyper, **({"action_noise": noise} if noise is not None else {}))
            if record.get("init_from"):
                _start_from_clone(model, cls, record, entry, train_env, log)
        else:
            model = cls.load(str(checkpoint / "model.zip"), env=train_env, device="cpu",
                             tensorboard_log=str(out / "tb"))
            if noise is not None:
                model.action_noise = noise
            if algo in OFF_POLICY and (checkpoint / "replay_buffer.pkl").is_file():
                model.load_replay_buffer(str(checkpoint / "replay_buffer.pkl"))
            if log is not None:
                log(f"resuming {out} at {model.num_timesteps} steps ({record['wall_seconds']:.0f} s trained so far)")
        total, budget = int(record["requested_timesteps"]), float(record["max_minutes"]) * 60.0
        previous = float(record["wall_seconds"])
        start = time.perf_counter()
        record["parts"] = int(record.get("parts", 0)) + 1

        def save() -> None:
            elapsed = previous + time.perf_counter() - start
            record.update(timesteps=int(model.num_timesteps), wall_seconds=round(elapsed, 1),
                          steps_per_s=round(model.num_timesteps / max(elapsed, 1e-9), 1))
            save_checkpoint(out, model, {k: record[k] for k in ("timesteps", "wall_seconds", "parts")}, normalizer)
            write_json_atomic(record, out / "train.json")

        from stable_baselines3.common.callbacks import CallbackList

        callbacks = [_budget_callback(total, budget, save, checkpoint_every, progress, previous, algo in OFF_POLICY)]
        if eval_env is not None:
            callbacks.append(_dev_evaluation_callback(eval_env, list(DEV_SEEDS[:eval_episodes]), eval_freq, out,
                                                      normalizer, history, log))
        remaining = max(total - int(model.num_timesteps), 0)
        try:
            with terminate_as_interrupt():
                if remaining and previous < budget:
                    model.learn(total_timesteps=remaining, callback=CallbackList(callbacks),
                                reset_num_timesteps=False, tb_log_name=algo)
        except KeyboardInterrupt as stop:
            save()
            raise Interrupted(f"stopped at {model.num_timesteps} of {total} steps; checkpoint kept in {out}; "
                              f"continue with: mobimanip train --resume {out}") from stop
        save()
    finally:
        train_env.close()
        if eval_env is not None:
            eval_env.close()
    plot_learning_curve(out, out / "learning_curve.png",
                        f"{algo.upper()} on {env_id} ({record['variant'] or 'default'})",
                        steps_trained=record["timesteps"])
    return record
