"""``mobimanip sweep``: an env x algorithm x seed grid of training runs, each followed by its test-seed evaluation.

The sweep file (YAML)::

    out: runs/sweep                 # training runs: <out>/<EnvName-vN>[-<variant>]/<algo>/seed<k>/
    results: leaderboard_results    # evaluations, where the leaderboard reads learned rows
    envs:
      - {env: mobimanip/TrackGrasp-v0, variant: state}
      - {env: mobimanip/TrackGrasp-v0, variant: state, her: true}
    algos: [sac, tqc]
    seeds: [0, 1, 2]
    timesteps: 1000000              # each run's cap; max_minutes usually ends it first
    max_minutes: 60
    episodes: 100                   # test seeds per trained model (the leaderboard's)
    cpus_per_trial: 1

Every trial is resumable: a run that has a checkpoint continues from it (``resume_training``), a finished one is
not trained again, and an evaluation that is a valid leaderboard entry is reused. Without ``ray`` the trials run
here, one after the other; with ``ray=ADDRESS`` (or ``"local"``) each is a Ray Tune trial asking for
``cpus_per_trial`` CPUs, on a laptop or a cluster, with the same code. The results files land in the layout the
leaderboard reads (``<results>/<EnvName-vN>/<row>/seed<k>.json``; the row is ``<algo>[-her][-<variant>]``).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mobimanip.yaml_files import read_yaml_mapping

#: Keys a sweep file may have.
SWEEP_KEYS = ("out", "results", "envs", "algos", "seeds", "timesteps", "max_minutes", "episodes", "cpus_per_trial",
              "config")


@dataclass(frozen=True)
class Trial:
    """One training run and its evaluation."""

    env_id: str
    variant: str | None
    her: bool
    algo: str
    seed: int
    timesteps: int
    max_minutes: float
    episodes: int
    run_dir: str
    results_file: str
    config: str | None = None

    @property
    def row(self) -> str:
        """The leaderboard row it belongs to."""
        return row_name(self.algo, self.her, self.variant)


def row_name(algo: str, her: bool, variant: str | None) -> str:
    """A learned row's name: ``<algo>[-her][-<variant>]`` (``tqc-her-state``)."""
    return "-".join([algo, *(["her"] if her else []), *([variant] if variant else [])])


def load_sweep(path: str | Path) -> list[Trial]:
    """The trials of a sweep file (module docstring).

    Raises:
        ValueError: naming the file and the key for an unknown key, an unknown env id or algorithm, or a bad value.
    """
    import gymnasium as gym

    from mobimanip.training.leaderboard import EPISODES, STAGES
    from mobimanip.training.train import ALGORITHMS

    doc = read_yaml_mapping(Path(path), "sweep file")
    for key in doc:
        if key not in SWEEP_KEYS:
            raise ValueError(f"{path}: unknown key {key!r}; a sweep file has {', '.join(SWEEP_KEYS)}")
    for key in ("envs", "seeds"):
        if not isinstance(doc.get(key), list) or not doc[key]:
            raise ValueError(f"{path}: {key} must be a non-empty list, got {doc.get(key)!r}")
    out, results = Path(doc.get("out", "runs/sweep")), Path(doc.get("results", "leaderboard_results"))
    grid = []
    for env_entry in doc["envs"]:
        env_entry = {"env": env_entry} if isinstance(env_entry, str) else env_entry
        if not isinstance(env_entry, dict) or "env" not in env_entry:
            raise ValueError(f"{path}: an envs item must be an env id or {{env: ID, variant: V, her: bool, algos: "
                             f"[...]}}, got {env_entry!r}")
        algos = env_entry.get("algos", doc.get("algos"))
        if not isinstance(algos, list) or not algos:
            raise ValueError(f"{path}: algos must be a non-empty list (at the top or in the envs item), got {algos!r}")
        grid += [(env_entry, algo, seed) for algo, seed in itertools.product(algos, doc["seeds"])]
    trials = []
    for env_entry, algo, seed in grid:
        env_id, variant, her = env_entry["env"], env_entry.get("variant"), bool(env_entry.get("her", False))
        if env_id not in gym.registry:
            raise ValueError(f"{path}: unknown env id {env_id!r}")
        if algo not in ALGORITHMS:
            raise ValueError(f"{path}: unknown algorithm {algo!r}; one of {', '.join(ALGORITHMS)}")
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ValueError(f"{path}: seeds must be integers >= 0, got {seed!r}")
        stage = env_id if env_id in STAGES else next((s for s, st in STAGES.items() if env_id in st.variants), env_id)
        name = env_id.split("/")[-1] + (f"-{variant}" if variant else "")
        run_dir = out / name / (algo + ("-her" if her else "")) / f"seed{seed}"
        results_file = results / stage.split("/")[-1] / row_name(algo, her, variant) / f"seed{seed}.json"
        trials.append(Trial(env_id, variant, her, algo, int(seed), int(doc.get("timesteps", 1_000_000)),
                            float(doc.get("max_minutes", 60.0)), int(doc.get("episodes", EPISODES)), str(run_dir),
                            str(results_file), doc.get("config")))
    return trials


def run_trial(trial: Trial, progress: bool = False, log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Train (or resume, or skip when done) and evaluate one trial; returns ``{"row", "seed", "success_rate"}``."""
    import json

    from mobimanip.training.leaderboard import reuse_or_run
    from mobimanip.training.run_dir import checkpoint_dir
    from mobimanip.training.train import resume_training, train

    run_dir = Path(trial.run_dir)
    if checkpoint_dir(run_dir) is None:
        record = train(trial.algo, trial.env_id, trial.config, run_dir, trial.variant, trial.seed, trial.timesteps,
                       trial.max_minutes, progress=progress, her=trial.her, log=log)
    else:
        record = json.loads((run_dir / "train.json").read_text())
        if record["timesteps"] < record["requested_timesteps"] and record["wall_seconds"] < 60 * record["max_minutes"]:
            record = resume_training(run_dir, progress=progress, log=log)
    doc = reuse_or_run(Path(trial.results_file), record["env_id"], str(run_dir / "model.zip"), trial.episodes,
                       progress, log)
    return {"row": trial.row, "seed": trial.seed, "success_rate": float(doc["summary"]["success_rate"]),
            "timesteps": int(record["timesteps"]), "results_file": trial.results_file}


def _tune_trial(config: Mapping[str, Any]) -> None:
    """A Ray Tune function trainable: one trial, its metrics reported once at the end."""
    import torch
    from ray import tune

    torch.set_num_threads(1)
    tune.report(run_trial(Trial(**config["trial"])))


def run_sweep(path: str | Path, ray: str | None = None, progress: bool = True,
              log: Callable[[str], None] | None = None, num_cpus: int | None = None) -> list[dict[str, Any]]:
    """Run every trial of the sweep file: in order here, or as Ray Tune trials (``ray``: an address, or ``"local"``
    for a Ray started here with ``num_cpus``).

    Returns:
        One ``{"row", "seed", "success_rate", "timesteps", "results_file"}`` per trial.
    """
    trials = load_sweep(path)
    if ray is None:
        return [run_trial(t, progress, log) for t in trials]
    try:
        import ray as ray_module
        from ray import tune
    except ImportError as err:
        raise ValueError("--ray needs Ray Tune: pip install -e '.[distributed]'") from err
    cpus = int(read_yaml_mapping(Path(path), "sweep file").get("cpus_per_trial", 1))
    started = not ray_module.is_initialized()
    if started:
        ray_module.init(address=None if ray == "local" else ray, num_cpus=num_cpus if ray == "local" else None,
                        include_dashboard=False, log_to_driver=False)
    try:
        storage = Path(trials[0].run_dir).resolve().parents[2] / "ray"
        tuner = tune.Tuner(tune.with_resources(_tune_trial, {"cpu": cpus}),
                           param_space={"trial": tune.grid_search([t.__dict__ for t in trials])},
                           run_config=tune.RunConfig(name="sweep", storage_path=str(storage), verbose=0))
        grid = tuner.fit()
        errors = [str(r.error) for r in grid if r.error is not None]
        if errors:
            raise RuntimeError(f"{len(errors)} of {len(trials)} trials failed; the first: {errors[0]}")
        return [{k: r.metrics[k] for k in ("row", "seed", "success_rate", "timesteps", "results_file")}
                for r in grid]
    finally:
        if started:
            ray_module.shutdown()


def learned_rows(trials: Sequence[Trial]) -> dict[str, list[str]]:
    """``{row: [run_dir, ...]}`` of a sweep's trials, for ``build_leaderboard(learned=...)``."""
    rows: dict[str, list[str]] = {}
    for trial in trials:
        rows.setdefault(trial.row, []).append(trial.run_dir)
    return rows


__all__ = ["SWEEP_KEYS", "Trial", "learned_rows", "load_sweep", "row_name", "run_sweep", "run_trial"]
