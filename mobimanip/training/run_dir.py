"""A training run's directory: the checkpoint that ``mobimanip train --resume`` continues from.

Layout of a run directory::

    train.json              what is trained, how far (timesteps, cumulative wall seconds), from which commit
    model.zip               the last model (a copy of the checkpoint's; what ``mobimanip eval`` loads)
    best_model.zip          the model of the best periodic evaluation on development seeds
    evaluations.json        every periodic evaluation: steps, success rate, mean return
    checkpoint/             model.zip, replay_buffer.pkl (off-policy), vecnormalize.pkl (``normalize``),
                            state.json: one consistent snapshot
    *monitor.csv            one row per training episode (one file per env with ``n_envs`` > 1)
    tb/                     tensorboard logs
    learning_curve.png

The checkpoint is written into ``checkpoint.tmp/`` and swapped in by renames (the previous one kept as
``checkpoint.old/`` until the swap is done), so a run killed at any moment leaves one whole checkpoint: the
model, its replay buffer and its step count always belong together. Episodes that a killed run logged after its
last checkpoint stay in the monitor files.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

#: The checkpoint folder's name inside a run directory, and its two transient siblings.
CHECKPOINT, _TMP, _OLD = "checkpoint", "checkpoint.tmp", "checkpoint.old"


def checkpoint_dir(run_dir: str | Path) -> Path | None:
    """The run's whole checkpoint folder, or None when it has none (a swap cut short is completed first)."""
    run_dir = Path(run_dir)
    current, old, tmp = run_dir / CHECKPOINT, run_dir / _OLD, run_dir / _TMP
    if not current.is_dir() and old.is_dir():  # killed between the two renames: the old one is whole
        old.rename(current)
    if tmp.is_dir():  # killed while writing: never whole
        shutil.rmtree(tmp)
    if current.is_dir() and (current / "state.json").is_file():
        return current
    return None


def save_checkpoint(run_dir: str | Path, model: Any, state: dict[str, Any], vecnormalize: Any = None) -> Path:
    """Write the model, its replay buffer (off-policy), the VecNormalize statistics and ``state`` as one checkpoint.

    Returns:
        The checkpoint folder.
    """
    run_dir = Path(run_dir)
    tmp, current, old = run_dir / _TMP, run_dir / CHECKPOINT, run_dir / _OLD
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    model.save(str(tmp / "model.zip"))
    if getattr(model, "replay_buffer", None) is not None:
        model.save_replay_buffer(str(tmp / "replay_buffer.pkl"))
    if vecnormalize is not None:
        vecnormalize.save(str(tmp / "vecnormalize.pkl"))
    (tmp / "state.json").write_text(json.dumps(state, indent=2) + "\n")  # last: marks the folder whole
    if old.exists():
        shutil.rmtree(old)
    if current.exists():
        current.rename(old)
    tmp.rename(current)
    if old.exists():
        shutil.rmtree(old)
    shutil.copyfile(current / "model.zip", run_dir / "model.zip.tmp")
    (run_dir / "model.zip.tmp").replace(run_dir / "model.zip")
    if vecnormalize is not None:
        shutil.copyfile(current / "vecnormalize.pkl", run_dir / "vecnormalize.pkl")
    return current


def read_state(checkpoint: Path) -> dict[str, Any]:
    """The ``state.json`` of a checkpoint folder."""
    return json.loads((checkpoint / "state.json").read_text())


__all__ = ["CHECKPOINT", "checkpoint_dir", "read_state", "save_checkpoint"]
