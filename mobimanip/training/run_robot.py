"""``mobimanip run``: a policy driving a stage through a backend (``--backend sim`` today), episode by episode.

The same policy object and the same :class:`~mobimanip.robot_io.env.BackendEnv` serve the simulator and, with the
other backends, the robot: the policy is built from the backend's prior knowledge and sees only observations.
Ctrl-C stops the robot before the command returns.
"""

from __future__ import annotations

import signal
import time
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from typing import Any

import numpy as np

from mobimanip import policies
from mobimanip.robot_io import BackendEnv, SimBackend
from mobimanip.training.evaluate import resolve_env_kwargs
from mobimanip.training.progress import progress_bar

#: The backends ``mobimanip run`` can drive.
BACKENDS = ("sim",)


def make_backend_env(env_id: str, backend: str = "sim", env_kwargs: Mapping[str, Any] | None = None) -> BackendEnv:
    """A :class:`BackendEnv` for ``env_id`` on ``backend``.

    Raises:
        ValueError: for a backend that is not one of :data:`BACKENDS`.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend {backend!r} is not available; expected one of {', '.join(BACKENDS)}")
    return BackendEnv(SimBackend.make(env_id, **dict(env_kwargs or {})))


@contextmanager
def _stop_on_sigint(env: BackendEnv) -> Iterator[None]:
    """On Ctrl-C the robot is stopped at once, then the KeyboardInterrupt goes on as usual."""
    previous = signal.getsignal(signal.SIGINT)

    def handler(signum: int, frame: Any) -> None:
        env.stop()
        raise KeyboardInterrupt

    try:
        signal.signal(signal.SIGINT, handler)
    except ValueError:  # not the main thread: Python delivers no signal here anyway
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def run_policy(env_id: str, policy_name: str, backend: str = "sim", episodes: int = 1, seed: int = 0,
               env_kwargs: Mapping[str, Any] | None = None, policy_kwargs: Mapping[str, Any] | None = None,
               max_steps: int | None = None, progress: bool = True,
               log: Callable[[str], None] | None = None) -> list[dict[str, Any]]:
    """Run ``policy_name`` on ``env_id`` through ``backend`` for ``episodes`` episodes (seeds ``seed, seed + 1,
    ...`` where the backend can be seeded); returns one record per episode (``seed``, ``steps``, ``seconds`` of
    control time, ``wall_seconds``, and ``is_success`` where the backend knows it).

    ``max_steps`` ends an episode the backend would not end (a robot: default the stage's time limit).
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    kwargs, note = resolve_env_kwargs(env_id, policy_name, env_kwargs)
    if note and log:
        log(note)
    env = make_backend_env(env_id, backend, kwargs)
    records = []
    try:
        policy = policies.make(policy_name, env, **dict(policy_kwargs or {}))
        limit = max_steps or (env.spec.max_episode_steps if env.spec is not None else None) or 10_000
        with _stop_on_sigint(env):
            for k in progress_bar(range(episodes), desc=f"run {policy_name} on {env_id} ({backend})", unit="ep",
                                  disable=not progress):
                records.append(_episode(env, policy, seed + k, limit))
    finally:
        env.close()
    return records


def _episode(env: BackendEnv, policy: Any, seed: int, limit: int) -> dict[str, Any]:
    started = time.perf_counter()
    observation, info = env.reset(seed=seed)
    state, start, steps = None, True, 0
    terminated = truncated = False
    while not (terminated or truncated) and steps < limit:
        action, state = policy.predict(observation, state, np.array([start]), deterministic=True)
        start = False
        observation, _, terminated, truncated, info = env.step(action)
        steps += 1
    env.stop()
    record = {"seed": seed, "steps": steps, "seconds": round(steps * env.control_dt, 3),
              "wall_seconds": round(time.perf_counter() - started, 3)}
    if "is_success" in info:
        record["is_success"] = bool(info["is_success"])
    return record


def format_runs(records: list[dict[str, Any]]) -> str:
    """One line per episode and, where the backend knows success, the count."""
    lines = [f"seed {r['seed']}: {r['steps']} steps ({r['seconds']:.1f} s of control, {r['wall_seconds']:.1f} s wall)"
             + (f", success {r['is_success']}" if "is_success" in r else "") for r in records]
    known = [r["is_success"] for r in records if "is_success" in r]
    if known:
        lines.append(f"success {sum(known)} of {len(known)}")
    return "\n".join(lines)


__all__ = ["BACKENDS", "format_runs", "make_backend_env", "run_policy"]
