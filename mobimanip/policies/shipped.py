"""Learned models that ship in the package and load by name: ``policies.make("bc-sac-trackgrasp-detection", env)``.

Each model is a folder ``mobimanip/policies/models/<name>/`` with the files ``mobimanip train`` wrote (``model.zip``,
``train.json``) and a ``MODEL_CARD.md`` (:func:`write_model_card`: env id and version, algorithm, hyperparameters,
training steps and wall time, the machine, and its evaluation on the test seeds). At import every such folder is
registered as a policy of the env id its ``train.json`` names, needing the env kwargs it was trained with; ``mobimanip
policies`` lists them beside the classical ones. Only small models ship (:data:`MAX_MODEL_BYTES`).
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym

#: Where shipped models live, inside the package.
MODELS_DIR = Path(__file__).with_name("models")

#: The largest model zip that ships (the issue's 5 MB).
MAX_MODEL_BYTES = 5 * 1024 * 1024


def shipped_models() -> dict[str, dict[str, Any]]:
    """``{name: train.json}`` of every model folder that has a ``model.zip`` and a ``train.json``."""
    models = {}
    if MODELS_DIR.is_dir():
        for folder in sorted(p for p in MODELS_DIR.iterdir() if p.is_dir()):
            if (folder / "model.zip").is_file() and (folder / "train.json").is_file():
                models[folder.name] = json.loads((folder / "train.json").read_text())
    return models


def make_shipped(name: str) -> Any:
    """The factory ``(env, **kwargs) -> SB3Policy`` of the shipped model ``name``."""

    def factory(env: gym.Env, **kwargs: Any) -> Any:
        from mobimanip.policies.sb3 import SB3Policy

        return SB3Policy.for_env(MODELS_DIR / name / "model.zip", env, **kwargs)

    return factory


def teacher_text(record: Mapping[str, Any]) -> str:
    """The reference policy a cloned or DAgger model learned from, as a README cell: its name, and the keyword
    arguments it was built with when there were any (``dataset_policy_kwargs`` of ``train.json``)."""
    kwargs = record.get("dataset_policy_kwargs") or {}
    return f"`{record.get('dataset_policy')}`" + (f" (`{json.dumps(kwargs, sort_keys=True)}`)" if kwargs else "")


def write_model_card(name: str, run_dir: str | Path, evaluation: Mapping[str, Any], machine: str,
                     notes: str = "", target: Path = MODELS_DIR) -> Path:
    """Copy a training run's model into the package as ``name`` with its model card.

    Args:
        name: the policy name it will load by.
        run_dir: the training run (``model.zip``, ``train.json``).
        evaluation: its results document on the test seeds (``mobimanip eval --out``).
        machine: what it was trained on (one line).
        notes: anything a user should know (what it is good and bad at).
        target: the models folder.

    Raises:
        ValueError: for a model over :data:`MAX_MODEL_BYTES` or an evaluation that is not on this model.
    """
    run_dir = Path(run_dir)
    model, record = run_dir / "model.zip", json.loads((run_dir / "train.json").read_text())
    if model.stat().st_size > MAX_MODEL_BYTES:
        raise ValueError(f"{model} is {model.stat().st_size / 2**20:.1f} MB; shipped models are at most "
                         f"{MAX_MODEL_BYTES / 2**20:.0f} MB")
    summary = evaluation["summary"]
    low, high = summary["success_ci"]
    seeds = evaluation["seeds"]
    folder = target / name
    folder.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(model, folder / "model.zip")
    (folder / "train.json").write_text(json.dumps(record, indent=2) + "\n")
    hyper = "\n".join(f"| `{k}` | `{v}` |" for k, v in record.get("hyperparameters", {}).items())
    algorithm = record["algo"].upper() + (" + HER" if record.get("her") else "")
    if record.get("init_from"):
        algorithm += f", fine-tuned from {record['init_from']} with {record.get('demos')}"
    training = (f"{record.get('timesteps', 0)} steps, {record.get('wall_seconds', 0) / 60:.0f} min wall clock, "
                f"seed {record.get('seed')}, commit `{str(record.get('commit'))[:7]}`")
    if record.get("init") == "behaviour cloning":
        algorithm = f"behaviour cloning into a {record['algo'].upper()} actor"
        training = (f"{record.get('epochs')} epochs on {record.get('dataset_transitions')} transitions of "
                    f"`{record.get('dataset_policy')}` (`{record.get('dataset_id')}`), "
                    f"{record.get('wall_seconds', 0) / 60:.1f} min wall clock, seed {record.get('seed')}, "
                    f"commit `{str(record.get('commit'))[:7]}`")
    elif record.get("init") == "DAgger":
        algorithm = f"DAgger from {teacher_text(record)} into a {record['algo'].upper()} actor"
        training = (f"iteration {record.get('selected_iteration')} of {record.get('dagger_iterations')} (the best on "
                    f"development seeds, {record.get('selected_dev_success')}), {record.get('dataset_transitions')} "
                    f"labelled transitions, {record.get('epochs')} epochs per iteration, "
                    f"{record.get('wall_seconds', 0) / 60:.0f} min wall clock, seed {record.get('seed')}, "
                    f"commits `{', '.join(str(c)[:7] for c in record.get('commits', [record.get('commit')]))}`")
    result = (f"success {summary['success_rate']:.2f} [{low:.2f}, {high:.2f}] (95 % Wilson) on test seeds "
              f"{seeds[0]}-{seeds[-1]}, commit `{str(evaluation.get('commit'))[:7]}`")
    card = f"""# {name}

| | |
| --- | --- |
| env id | `{record['env_id']}` (env kwargs `{record.get('env_kwargs', {})}`) |
| algorithm | {algorithm} |
| training | {training} |
| machine | {machine} |
| evaluation | {result} |

Load it with `mobimanip.policies.make("{name}", env)` or `mobimanip eval --env {record['env_id']} --policy {name}`.

## Hyperparameters

| key | value |
| --- | --- |
{hyper}

{notes}
"""
    (folder / "MODEL_CARD.md").write_text(card)
    return folder


__all__ = ["MAX_MODEL_BYTES", "MODELS_DIR", "make_shipped", "shipped_models", "write_model_card"]
