"""``mobimanip reproduce pick``: the paper's integrated experiment (Sec. 4.3.4, Table 4) in MobilePick-v0.

The paper starts its robot at a random place in the corridor 20 times per object (the yida bottle, the tennis ball,
the paper cup), names the object, and reports per object the success of navigation, detection and grasping. Its
detection and grasping rates are not multiples of 1/20 (0.88, 0.89, 0.93, 0.94): they are rates among the runs that
reached the stage (yida: 17 of 20 navigated, 15 of those 17 detected, 14 of those 15 grasped gives 0.85, 0.88,
0.93), which is how this command reports them too, with the overall success beside them.

Every object runs ``mobile-pick`` through :func:`mobimanip.training.evaluate.evaluate` on the same seeds (``seed,
seed + 1, ...``; the documented test seeds start at 100), the object named by the env kwarg ``target``. Outputs in
``--out``: one results file per object (resumable), ``pick.md`` (per object and stage: the rate with its 95 %
Wilson interval beside the paper's, the overall success and the mean time of the successful runs with its bootstrap
interval) and ``pick_stages.png`` (the same as bars). The docking on the reflectors gets a column of its own, which
Table 4 has not.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from mobimanip.training.evaluate import evaluate
from mobimanip.training.figures import save_figure
from mobimanip.training.results import bootstrap_ci, wilson_interval

ENV_ID = "mobimanip/MobilePick-v0"
POLICY = "mobile-pick"

#: Table 4's objects, in the paper's order.
OBJECTS = ("yida_bottle", "tennis_ball", "paper_cup")

#: The stages of the table and the ``info`` outcome each is read from: Table 4's three, with the docking on the
#: reflectors between navigation and detection (the paper's robot docks there too, Fig. 15 d-e, but Table 4 has no
#: column for it).
TABLE_STAGES = (("navigation", "navigation"), ("docking", "localization"), ("detection", "detection"),
                ("grasping", "grasp"))

#: The paper's Table 4 (20 runs per object): each rate among the runs that reached the stage (module docstring).
PAPER_TABLE4: dict[str, dict[str, float]] = {
    "yida_bottle": {"navigation": 0.85, "detection": 0.88, "grasping": 0.93},
    "tennis_ball": {"navigation": 0.95, "detection": 0.95, "grasping": 0.94},
    "paper_cup": {"navigation": 0.90, "detection": 0.89, "grasping": 0.88},
}


def stage_rates(episodes: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Per stage of Table 4: ``(successes, attempts)`` among the episodes that reached it, the rate and its Wilson
    interval; the overall success likewise; the mean time of the successful episodes with its bootstrap interval."""
    row: dict[str, Any] = {"episodes": len(episodes)}
    reached = list(episodes)
    for label, key in TABLE_STAGES:
        passed = [e for e in reached if e[key]]
        row[label] = _rate(len(passed), len(reached))
        reached = passed
    row["overall"] = _rate(sum(bool(e["is_success"]) for e in episodes), len(episodes))
    times = [float(e["time"]) for e in episodes if e["is_success"]]
    row["time"] = float(np.mean(times)) if times else None
    row["time_ci"] = bootstrap_ci(times) if len(times) > 1 else None
    row["docking_position_error"] = float(np.mean([e["docking_position_error"] for e in episodes
                                                   if e["localization"]] or [np.nan]))
    row["failures"] = {reason: sum(_failure(e) == reason for e in episodes)
                       for reason in ("collision", "navigation", "docking", "detection", "grasp", "time")}
    return row


def _rate(wins: int, n: int) -> dict[str, Any]:
    low, high = wilson_interval(wins, n) if n else (0.0, 1.0)
    return {"wins": wins, "n": n, "rate": wins / n if n else 0.0, "ci": [low, high]}


def _failure(episode: dict[str, Any]) -> str | None:
    """Why an episode failed: the first stage it did not pass (a collision or a timeout named as such)."""
    if episode["is_success"]:
        return None
    if episode.get("collision", "none") != "none":
        return "collision"
    for key, name in (("navigation", "navigation"), ("localization", "docking"), ("detection", "detection")):
        if not episode[key]:
            return name
    return "time" if episode.get("truncated") and not episode["grasp"] else "grasp"


def markdown(rows: dict[str, dict[str, Any]], seeds: Sequence[int], env_id: str = ENV_ID) -> str:
    """The Table 4 analogue (Markdown): ours beside the paper's, per object and stage."""
    lines = [f"{env_id}, `{POLICY}`, seeds {seeds[0]}-{seeds[-1]} ({len(seeds)} runs per object). Each stage's rate "
             "is among the runs that reached it, as the paper's Table 4 counts (95 % Wilson intervals); the paper's "
             "20 runs per object in parentheses.", "",
             "| object | navigation | docking | detection | grasping | overall | time (s) | docking error (cm) | "
             "failures |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name, row in rows.items():
        paper = PAPER_TABLE4.get(name, {})
        cells = []
        for label, _ in TABLE_STAGES:
            r = row[label]
            theirs = f"; paper {paper[label]:.2f}" if label in paper else ""
            cells.append(f"{r['rate']:.2f} [{r['ci'][0]:.2f}, {r['ci'][1]:.2f}] ({r['wins']}/{r['n']}{theirs})")
        o = row["overall"]
        paper_overall = float(np.prod(list(paper.values()))) if paper else float("nan")
        overall = f"{o['rate']:.2f} [{o['ci'][0]:.2f}, {o['ci'][1]:.2f}] (paper {paper_overall:.2f})"
        time = "-" if row["time"] is None else (f"{row['time']:.1f}" + (
            f" [{row['time_ci'][0]:.1f}, {row['time_ci'][1]:.1f}]" if row["time_ci"] else ""))
        error = row["docking_position_error"]
        docking = f"{100 * error:.2f}" if np.isfinite(error) else "-"
        failures = ", ".join(f"{k} {v}" for k, v in row["failures"].items() if v) or "none"
        lines.append(f"| {name} | {' | '.join(cells)} | {overall} | {time} | {docking} | {failures} |")
    return "\n".join(lines) + "\n"


def plot_stages(rows: dict[str, dict[str, Any]], path: Path) -> Path:
    """Bars per object and stage: ours with the 95 % interval, the paper's beside them."""
    labels = [label for label, _ in TABLE_STAGES] + ["overall"]
    fig, axes = plt.subplots(1, len(rows), figsize=(4.2 * len(rows), 3.6), sharey=True, squeeze=False)
    x = np.arange(len(labels))
    for ax, (name, row) in zip(axes[0], rows.items(), strict=True):
        ours = np.array([row[label]["rate"] for label in labels])
        ci = np.array([row[label]["ci"] for label in labels]).T
        paper = PAPER_TABLE4.get(name)
        ax.bar(x - 0.2, ours, 0.4, yerr=np.abs(ci - ours), capsize=3, label="mobimanip (sim)")
        if paper:
            values = [paper.get(label, np.nan) for label, _ in TABLE_STAGES]
            ax.bar(x + 0.2, [*values, float(np.prod(list(paper.values())))], 0.4, label="paper (Table 4)")
        ax.set_xticks(x, labels, rotation=20)
        ax.set_title(name)
        ax.set_ylim(0, 1.05)
    axes[0][0].set_ylabel("rate among runs reaching the stage")
    axes[0][0].legend(loc="lower left", fontsize=8)
    return save_figure(fig, path)


def reproduce_pick(runs: int = 20, seed: int = 100, out: str | Path = "reproduce/pick",
                   objects: Sequence[str] = OBJECTS, env_id: str = ENV_ID, progress: bool = True,
                   env_kwargs: dict[str, Any] | None = None) -> str:
    """Run ``mobile-pick`` for every object on the same seeds; write the results files, the table and the figure.

    Returns:
        The Markdown table.
    """
    if runs < 1:
        raise ValueError(f"runs must be >= 1, got {runs}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    seeds = list(range(seed, seed + runs))
    rows: dict[str, dict[str, Any]] = {}
    for name in objects:
        results = out / f"{name}.json"
        doc = evaluate(env_id, POLICY, runs, seed, env_kwargs={**(env_kwargs or {}), "target": name}, out=results,
                       progress=progress, resume=results.is_file())
        rows[name] = stage_rates(doc["episodes"])
        (out / "pick.md").write_text(markdown(rows, seeds, env_id))
    plot_stages(rows, out / "pick_stages.png")
    return markdown(rows, seeds, env_id)


__all__ = ["ENV_ID", "OBJECTS", "PAPER_TABLE4", "TABLE_STAGES", "markdown", "plot_stages", "reproduce_pick",
           "stage_rates"]
