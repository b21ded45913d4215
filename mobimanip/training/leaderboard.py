"""``mobimanip leaderboard``: every policy on every stage env, on the same test seeds, through the same code.

For each stage env (:data:`STAGES`) the leaderboard evaluates, or reuses valid results files of, every registered
policy that fits it (the classical references and ``random``) and every learned row, and writes ``LEADERBOARD.md``
(one table per stage) and one PNG per stage. A results file is reused when it is complete and has the env id, the
test seeds and the episode count that the board asks for (:func:`check_results`); anything else is run again.

Learned rows (``learned={"name": [run_dir, ...]}``, one training run per training seed, each with ``model.zip`` and
``train.json``) are evaluated per training seed; across the seeds the success rate is reported as the
interquartile mean with a stratified-bootstrap interval (``rliable``, Agarwal et al., *Deep RL at the Edge of the
Statistical Precipice*, NeurIPS 2021), and a performance profile is drawn. Their training steps and wall time come
from the runs' ``train.json``, which each seed's results file keeps a copy of (``training``), so that
``run=False`` (``--no-run``) rebuilds every learned row filed under the results folder from the files alone, on a
clone that has none of the training runs.

Outside results files (another lab's policy) come in with ``add``: the file is checked (:func:`check_results`:
env id and version, test seeds, episode count, a commit) and refused with a message otherwise.
"""

from __future__ import annotations

import json
import math
import platform
import re
import shutil
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

import mobimanip
from mobimanip.policies.registry import is_model_path
from mobimanip.policies.sb3 import parse_env_wrapper
from mobimanip.policies.shipped import teacher_text
from mobimanip.protocol import test_seeds
from mobimanip.training.evaluate import DISPLAY_UNITS, evaluate, model_digest
from mobimanip.training.results import bootstrap_ci, git_commit, wilson_interval, write_json_atomic

#: Episodes per policy on the committed board, and with ``quick``.
EPISODES, QUICK_EPISODES = 100, 5

#: Bootstrap resamples of rliable's stratified bootstrap.
RLIABLE_REPS = 2000


@dataclass(frozen=True)
class Stage:
    """One table of the board.

    Attributes:
        env_id: the stage env.
        metrics: the per-episode metrics shown (``DISPLAY_UNITS`` gives their units).
        variants: env ids whose learned rows belong in this table (a goal-conditioned variant of the same task,
            evaluated on the same seeds).
        successes_only: metrics averaged over successful episodes only (``time_to_goal``).
        counts: ``(column label, collision kind)``: columns counting the episodes that ended in that collision.
        observation_modes: the env's default ``obs_mode`` where rows may see different observations (a column
            "observation" then says which each row saw, from its results' env kwargs); None: no such column.
    """

    env_id: str
    metrics: tuple[str, ...]
    variants: tuple[str, ...] = ()
    successes_only: tuple[str, ...] = ()
    counts: tuple[tuple[str, str], ...] = field(default=())
    observation_modes: str | None = None


#: The stage envs and what their tables show. TrackGrasp-v0's per-episode tracking errors are those of the last
#: step, when the lifted target is usually out of view (the error then reads the image's half-diagonal): time to
#: success and the return say more.
STAGES: dict[str, Stage] = {
    "mobimanip/Localization-v0": Stage("mobimanip/Localization-v0", ("position_error", "heading_error", "time")),
    "mobimanip/Approach-v0": Stage("mobimanip/Approach-v0", ("spl", "time_to_goal", "min_person_distance"),
                                   successes_only=("time_to_goal",),
                                   counts=(("static collisions", "static"), ("person collisions", "person"))),
    "mobimanip/TrackGrasp-v0": Stage("mobimanip/TrackGrasp-v0", ("time", "return"),
                                     variants=("mobimanip/TrackGraspGoal-v0",), observation_modes="state"),
    # The whole task: each stage's rate over all episodes (Table 4's conditional rates: `reproduce pick`).
    "mobimanip/MobilePick-v0": Stage("mobimanip/MobilePick-v0",
                                     ("navigation", "localization", "detection", "time", "docking_position_error"),
                                     successes_only=("time",),
                                     counts=(("static collisions", "static"), ("person collisions", "person"))),
}
# The paper's world (realism="paper"): the same tables, a version apart (results of one never count for the other).
STAGES.update({
    "mobimanip/Localization-v1": replace(STAGES["mobimanip/Localization-v0"], env_id="mobimanip/Localization-v1"),
    "mobimanip/Approach-v1": replace(STAGES["mobimanip/Approach-v0"], env_id="mobimanip/Approach-v1"),
    "mobimanip/TrackGrasp-v1": replace(STAGES["mobimanip/TrackGrasp-v0"], env_id="mobimanip/TrackGrasp-v1",
                                       variants=()),
    "mobimanip/MobilePick-v1": replace(STAGES["mobimanip/MobilePick-v0"], env_id="mobimanip/MobilePick-v1"),
})

_VERSION = re.compile(r"-v(\d+)$")
_COMMIT = re.compile(r"^[0-9a-f]{40}$")


def env_version(env_id: str) -> int:
    """The version number of an env id (``mobimanip/Approach-v0`` -> 0)."""
    match = _VERSION.search(env_id)
    if match is None:
        raise ValueError(f"env id {env_id!r} has no -v<N> version")
    return int(match.group(1))


def table_env(stage: Stage, env_id: str) -> str:
    """The env a learned row of ``env_id`` must name to sit in ``stage``'s table: ``env_id`` where it is one of
    the stage's ``variants`` (TQC+HER trains and is evaluated on TrackGraspGoal-v0), else the stage's env."""
    return env_id if env_id in stage.variants else stage.env_id


def board_seeds(episodes: int) -> list[int]:
    """The board's test seeds: the first ``episodes`` of the documented test seeds (100, 101, ...)."""
    return [int(s) for s in test_seeds(episodes)]


def check_results(doc: Mapping[str, Any], env_id: str, episodes: int, source: str = "results file") -> None:
    """Refuse a results document that is not a board entry for ``env_id``: another env id or version, other seeds
    than the board's test seeds, another episode count, an incomplete run, or no commit.

    Raises:
        ValueError: one line naming ``source``, what it has and what the board needs.
    """
    missing = [k for k in ("env_id", "policy", "seeds", "episodes", "complete", "commit") if k not in doc]
    if missing:
        raise ValueError(f"{source}: not a mobimanip results file (missing {', '.join(missing)})")
    given = str(doc["env_id"])
    if given != env_id:
        base = _VERSION.sub("", given) == _VERSION.sub("", env_id)
        what = f"version v{env_version(given)}, the board has v{env_version(env_id)}" if base else "another env"
        raise ValueError(f"{source}: results of {given!r} ({what}); the board's table is {env_id!r}")
    seeds = [int(s) for s in doc["seeds"]]
    if len(seeds) != episodes or len(doc["episodes"]) != episodes:
        raise ValueError(f"{source}: {len(doc['episodes'])} episodes on {len(seeds)} seeds; the board needs "
                         f"{episodes} on test seeds {board_seeds(episodes)[0]}-{board_seeds(episodes)[-1]}")
    if seeds != board_seeds(episodes):
        raise ValueError(f"{source}: seeds {seeds[0]}-{seeds[-1]} are not the board's test seeds "
                         f"{board_seeds(episodes)[0]}-{board_seeds(episodes)[-1]} (docs/protocol.md)")
    if not doc["complete"]:
        raise ValueError(f"{source}: the run is incomplete (complete: false); finish it with mobimanip eval --resume")
    if not _COMMIT.match(str(doc["commit"])):
        raise ValueError(f"{source}: commit {doc['commit']!r} is not a 40-digit git commit; results must say "
                         f"which code made them")


def _same_model(doc: Mapping[str, Any], policy: str) -> bool:
    """A registered policy's results are its own; a saved model's only if they name its file's digest."""
    if not is_model_path(policy):
        return True
    digest = model_digest(policy)
    return digest is not None and doc.get("model_sha256") == digest


def reuse_or_run(path: Path, env_id: str, policy: str, episodes: int, progress: bool = True,
                 log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """The results file at ``path`` when it is a valid board entry, else a fresh evaluation written there."""
    if path.is_file():
        try:
            doc = json.loads(path.read_text())
            check_results(doc, env_id, episodes, str(path))
            if doc["policy"] == policy and _same_model(doc, policy):
                return doc
            if log is not None and doc["policy"] == policy:
                log(f"not reused: {path} evaluated another version of {policy} (model_sha256 differs)")
        except (ValueError, json.JSONDecodeError) as err:
            if log is not None:
                log(f"not reused: {err}")
    path.parent.mkdir(parents=True, exist_ok=True)
    resume = path.is_file() and _resumable(path, env_id, policy, episodes)
    return evaluate(env_id, policy, episodes, board_seeds(episodes)[0], out=path, progress=progress, resume=resume)


def _resumable(path: Path, env_id: str, policy: str, episodes: int) -> bool:
    try:
        doc = json.loads(path.read_text())
    except json.JSONDecodeError:
        return False
    return (doc.get("env_id") == env_id and doc.get("policy") == policy
            and [int(s) for s in doc.get("seeds", [])] == board_seeds(episodes))


def classical_rows(env_id: str) -> list[str]:
    """The registered policies that fit ``env_id`` (the references and ``random``), by name; shipped learned models
    are not among them (a learned row is its training seeds', ``learned=``)."""
    from mobimanip.policies import list_policies
    from mobimanip.policies.shipped import shipped_models

    shipped = shipped_models()
    return [spec.name for spec in list_policies() if env_id in spec.env_ids and spec.name not in shipped]


# ------------------------------------------------------------------------------------------------ rows
def _metric_text(values: Sequence[float], key: str) -> str:
    values = [float(v) for v in values if math.isfinite(float(v))]
    if not values:
        return "-"
    factor = DISPLAY_UNITS.get(key, ("", 1.0))[1]
    mean, ci = float(np.mean(values)) * factor, bootstrap_ci(values)
    digits = 2 if abs(mean) < 10 else 1
    text = f"{mean:.{digits}f}"
    if ci:
        text += f" [{ci[0] * factor:.{digits}f}, {ci[1] * factor:.{digits}f}]"
    return text


def _metric_columns(stage: Stage, episodes: Sequence[Mapping[str, Any]]) -> dict[str, str]:
    columns = {}
    for key in stage.metrics:
        pool = [e for e in episodes if e.get("is_success")] if key in stage.successes_only else episodes
        columns[key] = _metric_text([e[key] for e in pool if key in e], key)
    for label, value in stage.counts:
        columns[label] = str(sum(e.get("collision") == value for e in episodes))
    return columns


def _observation(stage: Stage, docs: Sequence[Mapping[str, Any]]) -> str:
    """The observation mode(s) the results were made in (``stage.observation_modes`` when not set)."""
    modes = sorted({str((d.get("env_kwargs") or {}).get("obs_mode", stage.observation_modes)) for d in docs})
    return ", ".join(modes)


def _localizer_seen(training: Mapping[str, Any]) -> str:
    """``" on `reflector-amcl`'s estimate"`` for a model trained inside ``LocalizerObservation``, else ``""``."""
    for path, kwargs in parse_env_wrapper(training.get("env_wrapper")):
        if path.rpartition(".")[2] == "LocalizerObservation":
            return f" on `{kwargs.get('localizer', 'reflector-amcl')}`'s estimate"
    return ""


def _span(counts: Sequence[int]) -> str:
    """``"8"`` when every training seed ran as many, else ``"6-8"``."""
    return f"{min(counts)}" if min(counts) == max(counts) else f"{min(counts)}-{max(counts)}"


def classical_row(stage: Stage, doc: Mapping[str, Any], kind: str) -> dict[str, Any]:
    """A table row from one results document: success with its Wilson interval and the stage's metrics."""
    episodes = doc["episodes"]
    wins = sum(bool(e["is_success"]) for e in episodes)
    low, high = wilson_interval(wins, len(episodes))
    return {"policy": doc["policy"], "kind": kind, "success": wins / len(episodes), "success_ci": [low, high],
            "success_text": f"{wins / len(episodes):.2f} [{low:.2f}, {high:.2f}]", "episodes": len(episodes),
            "training": "-", "commit": str(doc["commit"])[:7], "observation": _observation(stage, [doc]),
            **_metric_columns(stage, episodes)}


def iqm_interval(success_rates: Sequence[float], seed: int = 0) -> tuple[float, list[float]]:
    """Interquartile mean of per-training-seed success rates and its 95 % stratified-bootstrap interval (rliable)."""
    from rliable import library as rly
    from rliable import metrics

    scores = np.asarray(success_rates, float).reshape(-1, 1)  # (runs, tasks=1)
    np.random.seed(seed)  # rliable's bootstrap draws from numpy's global generator
    point, interval = rly.get_interval_estimates({"row": scores}, lambda x: np.array([metrics.aggregate_iqm(x)]),
                                                 reps=RLIABLE_REPS)
    return float(point["row"][0]), [float(interval["row"][0][0]), float(interval["row"][1][0])]


def learned_row(stage: Stage, name: str, docs: Sequence[Mapping[str, Any]],
                trainings: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """A learned row: the success IQM across training seeds (rliable), the metrics over all their episodes, and the
    training steps and wall time per seed."""
    rates = [float(np.mean([bool(e["is_success"]) for e in d["episodes"]])) for d in docs]
    iqm, ci = iqm_interval(rates)
    episodes = [e for d in docs for e in d["episodes"]]
    steps = [int(t.get("timesteps", 0)) for t in trainings]
    minutes = [float(t.get("wall_seconds", 0.0)) / 60 for t in trainings]
    count = f"{len(docs)} seed{'s' if len(docs) != 1 else ''}" + (_localizer_seen(trainings[0]) if trainings else "")
    if not trainings:
        training = count
    elif all(t.get("init") == "behaviour cloning" for t in trainings):
        training = (f"{count}, behaviour cloning: {trainings[0].get('epochs')} epochs on "
                    f"{trainings[0].get('dataset_transitions')} transitions of `{trainings[0].get('dataset_policy')}`, "
                    f"{np.mean(minutes):.1f} min each")
    elif all(t.get("init") == "DAgger" for t in trainings):
        transitions = [int(t.get("dataset_transitions", 0)) for t in trainings]
        training = (f"{count}, DAgger from {teacher_text(trainings[0])}: the best on development seeds "
                    f"of {_span([int(t.get('dagger_iterations', 0)) for t in trainings])} iterations, "
                    f"{np.mean(transitions) / 1e3:.0f}k "
                    f"labelled transitions and {np.mean(minutes):.0f} min each")
    else:
        # the seeds' own step counts: under one wall-clock budget a busier machine gives a seed fewer
        training = (f"{count}, {_algorithm_text(trainings[0])}{_span([round(s / 1e3) for s in steps])}k steps and "
                    f"{_span([round(m) for m in minutes])} min each")
    return {"policy": name, "kind": "learned", "success": iqm, "success_ci": ci,
            "success_text": f"{iqm:.2f} [{ci[0]:.2f}, {ci[1]:.2f}] (IQM)", "episodes": len(episodes),
            "training": training, "commit": ", ".join(sorted({str(d["commit"])[:7] for d in docs})),
            "per_seed_success": rates, "observation": _observation(stage, docs), **_metric_columns(stage, episodes)}


def _algorithm_text(training: Mapping[str, Any]) -> str:
    """``"PPO from scratch, "`` (``"TQC with HER from scratch, "``, ``"SAC from demonstrations, "``) for an SB3
    training record; empty for a record that names no algorithm."""
    algo = str(training.get("algo") or "").upper()
    if not algo:
        return ""
    start = ("from a cloned policy" if training.get("init_from") else "from demonstrations" if training.get("demos")
             else "from scratch")
    return f"{algo}{' with HER' if training.get('her') else ''} {start}, "


# ----------------------------------------------------------------------------------------------- output
def stage_table(stage: Stage, rows: Sequence[Mapping[str, Any]]) -> str:
    """The Markdown table of one stage, best success first."""
    extra = [label for label, _ in stage.counts]
    observed = ["observation"] if stage.observation_modes else []
    heads = ["policy", "kind", *observed, "success [95 % CI]"]
    heads += [f"{k} ({DISPLAY_UNITS.get(k, ('', 1))[0]})" if DISPLAY_UNITS.get(k, ("",))[0] else k
              for k in stage.metrics]
    heads += [*extra, "episodes", "training", "commit"]
    lines = ["| " + " | ".join(heads) + " |", "|" + " --- |" * len(heads)]
    for r in sorted(rows, key=lambda r: (-r["success"], r["policy"])):
        cells = [f"`{r['policy']}`", r["kind"], *(r.get(k, "-") for k in observed), r["success_text"],
                 *(r[k] for k in stage.metrics), *(r[label] for label in extra), str(r["episodes"]), r["training"],
                 r["commit"]]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot_stage(stage: Stage, rows: Sequence[Mapping[str, Any]], path: Path) -> Path:
    """Success with its interval per policy (horizontal bars), learned rows' per-seed rates as dots."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ordered = sorted(rows, key=lambda r: r["success"])
    fig, ax = plt.subplots(figsize=(7, 0.45 * len(ordered) + 1.3))
    colours = {"classical": "tab:blue", "learned": "tab:orange", "random": "tab:gray", "added": "tab:green",
               "learned (archived)": "navajowhite"}
    for i, r in enumerate(ordered):
        low, high = r["success_ci"]
        ax.barh(i, r["success"], color=colours.get(r["kind"], "tab:purple"), alpha=0.8)
        ax.plot([low, high], [i, i], color="k", lw=1.5)
        for rate in r.get("per_seed_success", []):
            ax.plot(rate, i, "o", color="k", ms=3)
    ax.set_yticks(range(len(ordered)), [r["policy"] for r in ordered])
    ax.set_xlim(0, 1.02)
    ax.set_xlabel("success on the test seeds (95 % interval; learned: IQM, a dot per training seed)", fontsize=9)
    ax.set_title(stage.env_id)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_profiles(stage: Stage, rows: Sequence[Mapping[str, Any]], path: Path) -> Path | None:
    """rliable's performance profile of the learned rows: the fraction of training seeds above each success."""
    learned = [r for r in rows if r.get("per_seed_success")]
    if not learned:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from rliable import library as rly
    from rliable import plot_utils

    taus = np.linspace(0.0, 1.0, 101)
    scores = {r["policy"]: np.asarray(r["per_seed_success"], float).reshape(-1, 1) for r in learned}
    np.random.seed(0)
    profiles, cis = rly.create_performance_profile(scores, taus, reps=RLIABLE_REPS)
    fig, ax = plt.subplots(figsize=(6, 3.6))
    plot_utils.plot_performance_profiles(profiles, taus, performance_profile_cis=cis, xlabel=r"success rate $\tau$",
                                         ax=ax)
    ax.legend(list(scores), loc="best", fontsize=8)
    ax.set_title(f"{stage.env_id}: learned rows across training seeds")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def machine() -> str:
    """One line on the machine the board ran on."""
    import os

    return f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"


# ---------------------------------------------------------------------------------------------- the board
def build_leaderboard(out: str | Path = ".", results: str | Path = "leaderboard_results", episodes: int = EPISODES,
                      env_ids: Sequence[str] | None = None, learned: Mapping[str, Sequence[str | Path]] | None = None,
                      run: bool = True, progress: bool = True, log: Callable[[str], None] | None = None,
                      name: str = "LEADERBOARD.md") -> str:
    """Evaluate (or reuse) every row of every stage and write ``out/LEADERBOARD.md`` and one PNG per stage.

    Args:
        out: where the board and its figures go.
        results: where the results files live (``<results>/<EnvName-vN>/<policy>.json``; learned rows
            ``<results>/<EnvName-vN>/<row>/seed<k>.json``; added rows ``<results>/<EnvName-vN>/added/*.json``).
        episodes: test seeds per policy (the first ``episodes`` test seeds).
        env_ids: the stages (default: all of :data:`STAGES`).
        learned: learned rows, ``{name: [training run directory, ...]}`` (one per training seed).
        run: evaluate what has no valid results file (False: build from the files alone, skipping the rest).
        name: the board's file name.

    Returns:
        The Markdown text.
    """
    from mobimanip.policies.sb3 import read_training_record

    out, results = Path(out), Path(results)
    stages = [STAGES[e] for e in (env_ids or STAGES)]
    seeds = board_seeds(episodes)
    sections = []
    for stage in stages:
        folder = results / stage.env_id.split("/")[-1]
        rows, missing = [], []
        for policy in classical_rows(stage.env_id):
            path = folder / f"{policy}.json"
            if not run and not path.is_file():
                missing.append(policy)
                continue
            doc = reuse_or_run(path, stage.env_id, policy, episodes, progress, log) if run else _read(path)
            check_results(doc, stage.env_id, episodes, str(path))
            rows.append(classical_row(stage, doc, "random" if policy == "random" else "classical"))
        for row_name, run_dirs in (learned or {}).items():
            docs, trainings = [], []
            for k, run_dir in enumerate(run_dirs):
                zip_path = Path(run_dir) / "model.zip"
                training = read_training_record(zip_path)
                env_id = training.get("env_id", stage.env_id)
                if table_env(stage, env_id) != env_id:
                    break  # a row of another stage
                path = folder / row_name / f"seed{training.get('seed', k)}.json"  # as the sweep names it
                doc = reuse_or_run(path, env_id, str(zip_path), episodes, progress, log) if run else _read(path)
                if run and doc.get("training") != training:  # the row can be rebuilt from its results alone
                    doc = {**doc, "training": training}
                    write_results(doc, path)
                docs.append(doc)
                trainings.append(training)
            if docs:
                rows.append(learned_row(stage, row_name, docs, trainings))
        if not run:  # learned rows not named: rebuilt from their results files and the training they embed
            for row_name, paths in saved_learned_rows(folder, set(learned or {})).items():
                docs = [_read(path) for path in paths]
                for path, doc in zip(paths, docs, strict=True):
                    check_results(doc, table_env(stage, str(doc.get("env_id", ""))), episodes, str(path))
                rows.append(learned_row(stage, row_name, docs, [d.get("training", {}) for d in docs]))
        for path in sorted((folder / "added").glob("*.json")):
            doc = _read(path)
            check_results(doc, stage.env_id, episodes, str(path))
            rows.append(classical_row(stage, doc, "added"))
        named = {r["policy"] for r in rows}
        archived = [row for row in archived_rows(folder) if row["policy"] not in named]
        rows += archived
        if not rows:
            continue
        figure = plot_stage(stage, rows, out / "docs" / "leaderboard" / f"{folder.name}.png")
        profile = plot_profiles(stage, rows, out / "docs" / "leaderboard" / f"{folder.name}_profiles.png")
        section = [f"## {stage.env_id}", "", stage_table(stage, rows), ""]
        if missing:
            names = ", ".join(f"`{name}`" for name in missing)
            section += [f"Not evaluated yet (no results file; `mobimanip leaderboard --env {stage.env_id}` runs them): "
                        f"{names}.", ""]
        if archived:
            names = ", ".join(f"`{r['policy']}`" for r in archived)
            boards = ", ".join(sorted({r["archived_from"] for r in archived}))
            section += [f"Archived rows ({names}): their per-seed results files were lost with a machine, so these "
                        f"rows are carried over as the board of commit {boards} printed them "
                        f"(`{folder.as_posix()}/archived/`), not rebuilt; retraining their seeds restores them.", ""]
        section += [f"![{folder.name}]({figure.relative_to(out).as_posix()})"]
        if profile is not None:
            section += ["", f"![{folder.name} profiles]({profile.relative_to(out).as_posix()})"]
        sections.append("\n".join(section))
    header = [
        "# mobimanip leaderboard", "",
        "Every row: the same evaluation (`mobimanip eval`, deterministic actions) on test seeds "
        f"{seeds[0]}-{seeds[-1]} "
        f"({episodes} episodes per policy; learned rows: that many per training seed). Success with its 95 % Wilson "
        "interval (learned rows: the interquartile mean across training seeds with rliable's 95 % stratified-bootstrap "
        "interval); each metric's mean over the episodes with its 95 % bootstrap interval (`time_to_goal` over the "
        "successful episodes). \"observation\" says what a row saw: TrackGrasp-v0's `state` holds the target's true "
        "position, `detection` the detected box the paper's grasp servos on. Built by `mobimanip leaderboard` from "
        "the results files only.", "",
        f"mobimanip {mobimanip.__version__}, commit {git_commit()[:7]}; machine: {machine()}.", ""]
    if env_ids:  # a board of some stages: the other stages' sections of the board there stay as they are
        sections = merged_sections(out / name, sections, list(STAGES))
    text = "\n".join(header) + "\n" + "\n\n".join(sections) + "\n"
    out.mkdir(parents=True, exist_ok=True)
    (out / name).write_text(text)
    return text


def merged_sections(board: Path, sections: Sequence[str], order: Sequence[str]) -> list[str]:
    """``sections`` (each starting ``## <env id>``) with those of the existing ``board`` whose stage they do not
    rebuild, in the order of ``order``'s env ids (sections of unknown headings last, as they were)."""
    if not board.is_file():
        return list(sections)
    old = board.read_text().split("\n## ")[1:]
    kept = {("## " + part).split("\n", 1)[0][3:]: ("## " + part).rstrip("\n") for part in old}
    kept.update({section.split("\n", 1)[0][3:]: section for section in sections})
    rank = {env_id: k for k, env_id in enumerate(order)}
    return [kept[env_id] for env_id in sorted(kept, key=lambda e: rank.get(e, len(rank)))]


def saved_learned_rows(folder: Path, skip: set[str]) -> dict[str, list[Path]]:
    """``{row: [seed results file, ...]}`` of the learned rows filed under ``folder`` (``<row>/seed<k>.json``),
    except those in ``skip``."""
    if not folder.is_dir():
        return {}
    rows = {}
    for sub in sorted(p for p in folder.iterdir() if p.is_dir() and p.name != "added" and p.name not in skip):
        files = sorted(sub.glob("seed*.json"))
        if files:
            rows[sub.name] = files
    return rows


def archived_rows(folder: Path) -> list[dict[str, Any]]:
    """The rows filed under ``folder/archived/`` (:func:`archive_board_rows`): table rows kept as a board printed
    them, for learned rows whose results files are gone. Their kind reads ``learned (archived)``."""
    rows = []
    for path in sorted((folder / "archived").glob("*.json")):
        doc = _read(path)
        for key in ("row", "archived_from"):
            if key not in doc:
                raise ValueError(f"{path}: an archived row needs {key!r}")
        rows.append({**doc["row"], "kind": f"{doc['row'].get('kind', 'learned')} (archived)",
                     "archived_from": str(doc["archived_from"])})
    return rows


def archive_board_rows(board: str | Path, env_id: str, policies: Sequence[str],
                       results: str | Path = "leaderboard_results") -> list[Path]:
    """File ``policies``' rows of ``env_id``'s table in ``board`` (a LEADERBOARD.md) under
    ``<results>/<Env-vN>/archived/``, cell by cell, with the commit the board names; returns the files.

    For learned rows whose per-seed results files were lost: the board keeps them, marked, instead of dropping them
    when the stage is rebuilt.

    Raises:
        ValueError: when the board has no such table or row.
    """
    text = Path(board).read_text()
    commit = re.search(r"commit ([0-9a-f]{7,40});", text)
    section = next((part for part in text.split("\n## ")[1:] if part.split("\n", 1)[0].strip() == env_id), None)
    if section is None or commit is None:
        raise ValueError(f"{board} has no table of {env_id} (or names no commit)")
    lines = [line for line in section.splitlines() if line.startswith("|")]
    heads = [cell.strip() for cell in lines[0].strip("|").split("|")]
    stage = STAGES[env_id]
    keys = {f"{k} ({DISPLAY_UNITS[k][0]})" if DISPLAY_UNITS.get(k, ("",))[0] else k: k for k in stage.metrics}
    folder = Path(results) / env_id.split("/")[-1] / "archived"
    written = []
    for name in policies:
        line = next((line for line in lines[2:] if line.split("|")[1].strip() == f"`{name}`"), None)
        if line is None:
            raise ValueError(f"{board}: no row `{name}` in the table of {env_id}")
        cells = dict(zip(heads, (cell.strip() for cell in line.strip("|").split("|")), strict=True))
        success = re.match(r"([0-9.]+) \[([0-9.]+), ([0-9.]+)\]", cells["success [95 % CI]"])
        row = {"policy": name, "kind": cells["kind"], "success": float(success.group(1)),
               "success_ci": [float(success.group(2)), float(success.group(3))],
               "success_text": cells["success [95 % CI]"], "episodes": int(cells["episodes"]),
               "training": cells["training"], "commit": cells["commit"],
               **{key: cells[head] for head, key in keys.items()},
               **{label: cells[label] for label, _ in stage.counts}}
        if "observation" in cells:
            row["observation"] = cells["observation"]
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / f"{name}.json"
        path.write_text(json.dumps({"row": row, "archived_from": commit.group(1)}, indent=2) + "\n")
        written.append(path)
    return written


def _read(path: Path) -> dict[str, Any]:
    try:
        return json.loads(Path(path).read_text())
    except json.JSONDecodeError as err:
        raise ValueError(f"{path} is not valid JSON: {err}") from err


def add_results(file: str | Path, results: str | Path = "leaderboard_results", episodes: int = EPISODES) -> Path:
    """Check an outside results file against its stage's board entry and file it under ``added/``.

    Raises:
        ValueError: for a file of an env the board has no table for, or one :func:`check_results` refuses.
    """
    file = Path(file)
    if not file.is_file():
        raise FileNotFoundError(f"results file not found: {file}")
    doc = _read(file)
    env_id = str(doc.get("env_id", ""))
    stage = next((s for s in STAGES.values() if _VERSION.sub("", s.env_id) == _VERSION.sub("", env_id)), None)
    if stage is None:
        raise ValueError(f"{file}: the board has no table for env id {env_id!r} (tables: {', '.join(STAGES)})")
    check_results(doc, stage.env_id, episodes, str(file))
    target = Path(results) / stage.env_id.split("/")[-1] / "added" / file.name
    target.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(file, target)
    return target


def write_results(doc: Mapping[str, Any], path: Path) -> Path:
    """Write a results document (fixtures and tools)."""
    return write_json_atomic(dict(doc), path)


__all__ = ["EPISODES", "QUICK_EPISODES", "STAGES", "Stage", "add_results", "archive_board_rows", "archived_rows",
           "board_seeds", "build_leaderboard",
           "check_results", "classical_rows", "env_version", "iqm_interval", "learned_row", "reuse_or_run",
           "stage_table", "table_env"]
