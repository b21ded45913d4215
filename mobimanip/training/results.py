"""The results file every evaluation writes (design.md, "Results file"), its statistics and its safe writing.

A results file holds ``env_id``, ``env_kwargs``, ``policy``, ``policy_kwargs``, ``seeds``, ``episodes`` (one
metric dict per finished episode, in seed order), ``summary`` (``success_rate`` with its 95 % Wilson interval
``success_ci``, and ``{"mean", "std", "ci"}`` of every numeric metric, in SI units), ``complete`` (false while
episodes of ``seeds`` are missing, e.g. after Ctrl-C), ``version`` and ``commit``.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import subprocess
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

import mobimanip

#: Confidence level of every interval in a summary.
CONFIDENCE = 0.95

#: Bootstrap resamples per metric interval: enough for the 2.5 % / 97.5 % endpoints to settle to about a
#: hundredth of the interval's width, and cheap enough to rewrite the summary after every episode.
BOOTSTRAP_RESAMPLES = 2000

#: Per-episode keys that are bookkeeping, not metrics (the seed numbers are not averaged).
NOT_METRICS = ("seed",)


class Interrupted(KeyboardInterrupt):
    """Ctrl-C stopped a run after it had kept what was finished; the message says what and where.

    A :class:`KeyboardInterrupt`, so callers that do not know it stop as on any Ctrl-C; the CLI prints the
    message in one line and exits 130.

    Args:
        message: what was kept, e.g. ``"10 of 20 episodes done, written to r.json"``.
        document: the partial results document, when there is one.
    """

    def __init__(self, message: str, document: dict[str, Any] | None = None) -> None:
        super().__init__(message)
        self.document = document

    def __str__(self) -> str:
        return str(self.args[0])


def git_commit() -> str:
    """The commit of the source tree mobimanip was imported from, or ``"unknown"`` outside a checkout.

    Read once per process, when this module is imported: a long run records the commit of the code it loaded, not
    one committed while it ran.
    """
    return _SOURCE_COMMIT


def _head_commit(root: Path) -> str:
    try:
        out = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=5, check=True)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return out.stdout.strip() or "unknown"


def uncommitted_changes(root: str | Path | None = None) -> bool | None:
    """Whether tracked files of the checkout at ``root`` differ from its commit, as for a run made with edits that
    :func:`git_commit` does not hold; None outside a checkout. For mobimanip's own checkout (``root`` None) the
    answer of import time, like :func:`git_commit`'s."""
    if root is None:
        return _SOURCE_DIRTY
    return _dirty(Path(root))


def _dirty(root: Path) -> bool | None:
    try:
        out = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                             capture_output=True, text=True, timeout=5, check=True)
    except (OSError, subprocess.SubprocessError):
        return None
    return bool(out.stdout.strip())


_SOURCE_ROOT = Path(mobimanip.__file__).resolve().parent.parent
_SOURCE_COMMIT = _head_commit(_SOURCE_ROOT)
_SOURCE_DIRTY = _dirty(_SOURCE_ROOT)


def wilson_interval(successes: int, trials: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """The Wilson score interval of a success rate (scipy's ``binomtest(...).proportion_ci``).

    Sound at 0 and ``trials`` successes too, unlike the normal approximation.

    Raises:
        ValueError: unless ``0 <= successes <= trials`` and ``trials >= 1``.
    """
    if trials < 1 or not 0 <= successes <= trials:
        raise ValueError(f"need 0 <= successes <= trials and trials >= 1, got {successes} of {trials}")
    ci = stats.binomtest(int(successes), int(trials)).proportion_ci(confidence, method="wilson")
    return float(ci.low), float(ci.high)


def bootstrap_ci(values: Sequence[float], confidence: float = CONFIDENCE, seed: int = 0) -> list[float] | None:
    """The bootstrap (BCa) interval of the mean of ``values``, seeded so that a file is reproducible.

    Returns None where it is undefined: fewer than two values, or a non-finite one. Equal values give the
    degenerate interval ``[v, v]`` (every resample has that mean).
    """
    data = np.asarray(values, dtype=float)
    if data.size < 2 or not np.isfinite(data).all():
        return None
    if np.ptp(data) == 0.0:
        return [float(data[0]), float(data[0])]
    result = stats.bootstrap((data,), np.mean, confidence_level=confidence, n_resamples=BOOTSTRAP_RESAMPLES,
                             rng=np.random.default_rng(seed))
    low, high = float(result.confidence_interval.low), float(result.confidence_interval.high)
    if not (math.isfinite(low) and math.isfinite(high)):  # BCa undefined (e.g. one outlier): percentile
        result = stats.bootstrap((data,), np.mean, confidence_level=confidence, method="percentile",
                                 n_resamples=BOOTSTRAP_RESAMPLES, rng=np.random.default_rng(seed))
        low, high = float(result.confidence_interval.low), float(result.confidence_interval.high)
    return [low, high]


def metric_keys(episodes: Sequence[dict[str, Any]]) -> list[str]:
    """The numeric (non-boolean) per-episode metrics that every episode has, in the first episode's order."""
    if not episodes:
        return []
    return [k for k, v in episodes[0].items()
            if k not in NOT_METRICS and isinstance(v, int | float) and not isinstance(v, bool)
            and all(k in e for e in episodes)]


def summarize(episodes: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """``success_rate`` with its Wilson ``success_ci``, and ``{"mean", "std", "ci"}`` of every numeric metric.

    ``std`` is the population standard deviation; ``ci`` the 95 % bootstrap interval of the mean (None for
    one episode). A metric that is not finite in some episode has ``mean``, ``std`` and ``ci`` None.
    """
    successes = sum(bool(e["is_success"]) for e in episodes)
    summary: dict[str, Any] = {
        "success_rate": successes / len(episodes) if episodes else 0.0,
        "success_ci": list(wilson_interval(successes, len(episodes))) if episodes else None,
    }
    for key in metric_keys(episodes):
        values = np.array([e[key] for e in episodes], dtype=float)
        finite = bool(np.isfinite(values).all())
        summary[key] = {"mean": float(values.mean()) if finite else None,
                        "std": float(values.std()) if finite else None,
                        "ci": bootstrap_ci(values)}
    return summary


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.generic):
        return _jsonable(value.item())
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, Path):
        return str(value)
    return value


def jsonable(value: Any) -> Any:
    """``value`` as it reads back from JSON: tuples as lists, numpy scalars as Python ones, NaN as None."""
    return _jsonable(value)


def file_sha256(path: str | Path) -> str:
    """The SHA-256 of a file's bytes (hex): what a results file of a saved model says it evaluated."""
    digest = hashlib.sha256()
    with open(path, "rb") as file:
        for block in iter(lambda: file.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def results_document(env_id: str, env_kwargs: dict[str, Any], policy: str, policy_kwargs: dict[str, Any],
                     seeds: Sequence[int], episodes: Sequence[dict[str, Any]],
                     complete: bool | None = None, model_sha256: str | None = None) -> dict[str, Any]:
    """The results file's document (see the module docstring).

    ``complete`` defaults to whether every seed of ``seeds`` has its episode. ``model_sha256``: for a saved
    model, its file's digest (:func:`file_sha256`), so that results of a model since retrained at the same
    path are not mistaken for its own.
    """
    done = {e["seed"] for e in episodes}
    if complete is None:
        complete = all(s in done for s in seeds)
    document = {
        "env_id": env_id, "env_kwargs": env_kwargs, "policy": policy, "policy_kwargs": policy_kwargs,
        "seeds": list(seeds), "episodes": list(episodes), "summary": summarize(episodes),
        "complete": bool(complete), "version": mobimanip.__version__, "commit": git_commit(),
        "uncommitted_changes": uncommitted_changes(),
    }
    if model_sha256 is not None:
        document["model_sha256"] = model_sha256
    return _jsonable(document)


def write_json_atomic(document: Any, path: str | Path, indent: int | None = 2) -> Path:
    """Write JSON to ``path`` through a temporary file in the same folder and ``os.replace``.

    A reader (or a Ctrl-C in the middle) sees the old file or the new one, never half of one. Creates the
    parent folders; returns the path.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as file:
            file.write(json.dumps(document, indent=indent, default=float) + "\n")
            file.flush()
            os.fsync(file.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def write_results(document: dict[str, Any], path: str | Path) -> Path:
    """Write the results JSON atomically (creating parent directories); returns the path."""
    return write_json_atomic(document, path)
