"""``mobimanip bench --training``: training throughput beside the env's own step rate, measured in one run.

* **PPO with K subprocess envs** against the raw rate of the same K-env ``SubprocVecEnv`` under random actions:
  the share of the env's speed that on-policy training keeps (rollout collection, the policy's forward passes,
  the gradient epochs).
* **SAC and TQC** (one env): steps per second and the share of the wall time spent in gradient steps
  (``model.train``), the rest being env steps, action selection and the replay buffer.

Each row is measured after a warm-up, on the same env and observation wrapper as ``mobimanip train``
(``ScaledObservation``), with one torch thread per process.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

#: The env the training bench uses by default: the one most learned rows train on.
TRAINING_ENV = ("mobimanip/TrackGrasp-v0", {"obs_mode": "state"})


def _vec_env(env_id: str, env_kwargs: dict[str, Any], n_envs: int) -> Any:
    from mobimanip.training.train import make_training_env

    return make_training_env(env_id, {"env_kwargs": env_kwargs}, n_envs, None)


def raw_vec_rate(env_id: str, env_kwargs: dict[str, Any], n_envs: int, steps: int, seed: int = 0) -> float:
    """Env steps per second (summed over the envs) of a ``n_envs`` subprocess VecEnv under random actions."""
    venv = _vec_env(env_id, env_kwargs, n_envs)
    try:
        venv.seed(seed)
        venv.reset()
        rng = np.random.default_rng(seed)
        space = venv.action_space

        def act() -> np.ndarray:
            return rng.uniform(space.low, space.high, (n_envs, *space.shape)).astype(space.dtype)

        for _ in range(20):
            venv.step(act())
        start, done = time.perf_counter(), 0
        while done < steps:
            venv.step(act())
            done += n_envs
        return done / (time.perf_counter() - start)
    finally:
        venv.close()


def ppo_rate(env_id: str, env_kwargs: dict[str, Any], n_envs: int, steps: int, seed: int = 0) -> float:
    """Env steps per second of PPO learning with ``n_envs`` subprocess envs (rollouts of 256 steps per env, 10
    epochs of 64-sample minibatches: SB3's defaults but for the rollout length)."""
    import torch
    from stable_baselines3 import PPO

    torch.set_num_threads(1)
    venv = _vec_env(env_id, env_kwargs, n_envs)
    try:
        model = PPO("MultiInputPolicy", venv, n_steps=256, seed=seed, verbose=0, device="cpu")
        model.learn(256 * n_envs)  # warm-up: one rollout and update
        start = time.perf_counter()
        model.learn(steps, reset_num_timesteps=False)
        return steps / (time.perf_counter() - start)
    finally:
        venv.close()


def off_policy_rate(algo: str, env_id: str, env_kwargs: dict[str, Any], steps: int, seed: int = 0) -> dict[str, float]:
    """Steps per second of ``algo`` ("sac" or "tqc", SB3 defaults, one env) and the share of time in ``model.train``
    (the gradient steps), after ``learning_starts`` random steps."""
    import torch

    from mobimanip.training.train import algorithm_class

    torch.set_num_threads(1)
    venv = _vec_env(env_id, env_kwargs, 1)
    try:
        model = algorithm_class(algo)("MultiInputPolicy", venv, learning_starts=200, seed=seed, verbose=0,
                                      device="cpu")
        spent = [0.0]
        train = model.train

        def timed_train(*args: Any, **kwargs: Any) -> Any:
            start = time.perf_counter()
            try:
                return train(*args, **kwargs)
            finally:
                spent[0] += time.perf_counter() - start

        model.learn(300)  # warm-up past learning_starts
        model.train = timed_train  # type: ignore[method-assign]
        start = time.perf_counter()
        model.learn(steps, reset_num_timesteps=False)
        wall = time.perf_counter() - start
        return {"steps_per_s": steps / wall, "gradient_share": spent[0] / wall}
    finally:
        venv.close()


def bench_training(env_id: str = TRAINING_ENV[0], env_kwargs: dict[str, Any] | None = None, n_envs: int = 2,
                   ppo_steps: int = 4096, off_policy_steps: int = 1000, seed: int = 0) -> dict[str, Any]:
    """The training rows (module docstring), measured in one run."""
    env_kwargs = dict(TRAINING_ENV[1] if env_kwargs is None else env_kwargs)
    raw = raw_vec_rate(env_id, env_kwargs, n_envs, ppo_steps, seed)
    ppo = ppo_rate(env_id, env_kwargs, n_envs, ppo_steps, seed)
    report: dict[str, Any] = {"env_id": env_id, "env_kwargs": env_kwargs, "n_envs": n_envs,
                              "raw_vec_env_steps_per_s": raw, "ppo_steps_per_s": ppo, "ppo_fraction_of_raw": ppo / raw}
    for algo in ("sac", "tqc"):
        report[algo] = off_policy_rate(algo, env_id, env_kwargs, off_policy_steps, seed)
    return report


def format_training(report: dict[str, Any]) -> str:
    """The training rows as text."""
    kwargs = " ".join(f"{k}={v}" for k, v in report["env_kwargs"].items())
    lines = [f"training on {report['env_id']} {kwargs}:",
             f"  {report['n_envs']} subprocess envs, random actions  {report['raw_vec_env_steps_per_s']:9.1f} steps/s",
             f"  PPO, {report['n_envs']} subprocess envs              {report['ppo_steps_per_s']:9.1f} steps/s "
             f"({100 * report['ppo_fraction_of_raw']:.0f} % of the raw rate)"]
    for algo in ("sac", "tqc"):
        r = report[algo]
        lines.append(f"  {algo.upper()}, 1 env                          {r['steps_per_s']:9.1f} steps/s "
                     f"({100 * r['gradient_share']:.0f} % of the time in gradient steps)")
    return "\n".join(lines)


__all__ = ["TRAINING_ENV", "bench_training", "format_training", "off_policy_rate", "ppo_rate", "raw_vec_rate"]
