"""The results file every evaluation writes (design.md, "Results")."""

from __future__ import annotations

import json
import math
import subprocess
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

import mobimanip


def git_commit() -> str:
    """The commit of the source tree mobimanip is imported from, or ``"unknown"`` outside a checkout."""
    root = Path(mobimanip.__file__).resolve().parent.parent
    try:
        out = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=5, check=True)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return out.stdout.strip() or "unknown"


def summarize(episodes: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """``success_rate`` plus ``{"mean", "std"}`` of every numeric per-episode metric."""
    summary: dict[str, Any] = {"success_rate": float(np.mean([e["is_success"] for e in episodes])) if episodes
                               else 0.0}
    keys = [k for k, v in (episodes[0].items() if episodes else ())
            if isinstance(v, int | float) and not isinstance(v, bool)]
    for key in keys:
        values = np.array([e[key] for e in episodes], dtype=float)
        summary[key] = {"mean": float(values.mean()), "std": float(values.std())}
    return summary


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, Path):
        return str(value)
    return value


def results_document(env_id: str, env_kwargs: dict[str, Any], policy: str, policy_kwargs: dict[str, Any],
                     seeds: Sequence[int], episodes: Sequence[dict[str, Any]]) -> dict[str, Any]:
    return _jsonable({
        "env_id": env_id, "env_kwargs": env_kwargs, "policy": policy, "policy_kwargs": policy_kwargs,
        "seeds": list(seeds), "episodes": list(episodes), "summary": summarize(episodes),
        "version": mobimanip.__version__, "commit": git_commit(),
    })


def write_results(document: dict[str, Any], path: str | Path) -> Path:
    """Write the results JSON (creating parent directories); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(document, indent=2) + "\n")
    return path
