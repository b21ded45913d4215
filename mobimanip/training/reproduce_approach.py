"""``mobimanip reproduce approach``: the navigation step of the paper (Sec. 4.2.2, Fig. 8) in Approach-v0.

The paper drives its robot from the corridor to the work area with AMCL and the ROS navigation stack, and
reports no numbers for this step. This command measures it: ``navigator`` (global localization, reflector
AMCL, global path, DWB-like local planner) with the people's motion predicted and without (people as static
obstacles), and ``navigator-dead-reckoning`` (the same global fix, then wheel odometry only) for scale. Every
policy runs through :func:`mobimanip.training.evaluate.evaluate` on the same seeds (``seed, seed + 1, ...``;
the documented test seeds start at 100). Outputs in ``--out``: one results file per policy (resumable: a rerun
with the same arguments runs only the missing episodes), ``approach.md`` (success with its 95 % Wilson interval,
SPL, collisions by kind, time to goal, minimum distance to a person, each mean with its bootstrap interval, and the
episodes that came within :data:`CLOSE_PASS` of a person) and
``approach_paths.png`` (a few episodes' paths on the map with the people's tracks).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from mobimanip import policies
from mobimanip.maps import load_occupancy_map
from mobimanip.training.evaluate import evaluate, make_env, run_episode
from mobimanip.training.figures import save_figure
from mobimanip.training.results import bootstrap_ci, wilson_interval

ENV_ID = "mobimanip/Approach-v0"
POLICIES = ("navigator", "navigator-static", "navigator-dead-reckoning")
#: How the table names each policy.
LABELS = {"navigator": "navigator (people predicted)", "navigator-static": "navigator (people static)",
          "navigator-dead-reckoning": "dead reckoning after the global fix"}


#: A pass closer than this to a person (m, chassis outline to the body's disc) is counted as a close pass.
CLOSE_PASS = 0.1


def _mean_ci(values: Sequence[float], digits: int = 2) -> str:
    values = [float(v) for v in values]
    if not values:
        return "-"
    ci = bootstrap_ci(values)
    mean = float(np.mean(values))
    return f"{mean:.{digits}f}" + (f" [{ci[0]:.{digits}f}, {ci[1]:.{digits}f}]" if ci else "")


def table_row(name: str, episodes: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """One policy's row: success with its Wilson interval, SPL, collisions by kind, time, person distance."""
    n = len(episodes)
    wins = sum(bool(e["is_success"]) for e in episodes)
    low, high = wilson_interval(wins, n)
    successes = [e for e in episodes if e["is_success"]]
    return {
        "policy": name, "episodes": n, "success": wins / n if n else 0.0, "success_ci": [low, high],
        "spl": float(np.mean([e["spl"] for e in episodes])) if n else 0.0,
        "spl_text": _mean_ci([e["spl"] for e in episodes]),
        "static_collisions": sum(e["collision"] == "static" for e in episodes),
        "person_collisions": sum(e["collision"] == "person" for e in episodes),
        "timeouts": sum(bool(e.get("truncated")) for e in episodes),
        "time_text": _mean_ci([e["time_to_goal"] for e in successes], 1),
        "path_ratio_text": _mean_ci([e["path_length"] / e["shortest_path_length"] for e in successes]),
        "min_person_text": _mean_ci([e["min_person_distance"] for e in episodes]),
        "close_passes": sum(e["min_person_distance"] < CLOSE_PASS for e in episodes),
    }


def markdown(rows: Sequence[dict[str, Any]], seeds: Sequence[int]) -> str:
    """The results table (Markdown)."""
    lines = [f"Approach-v0, seeds {seeds[0]}-{seeds[-1]} ({len(seeds)} episodes; 95 % intervals: Wilson for "
             "success, bootstrap for means)", "",
             "| policy | success | SPL | static / person collisions | timeouts | time to goal (s) | path / shortest "
             f"| min. person distance (m) | passes < {CLOSE_PASS:g} m |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        lo, hi = r["success_ci"]
        lines.append(f"| {LABELS.get(r['policy'], r['policy'])} | {r['success']:.2f} [{lo:.2f}, {hi:.2f}] | "
                     f"{r['spl_text']} | {r['static_collisions']} / {r['person_collisions']} | {r['timeouts']} | "
                     f"{r['time_text']} | {r['path_ratio_text']} | {r['min_person_text']} | {r['close_passes']} |")
    return "\n".join(lines) + "\n"


def record_paths(seeds: Sequence[int], policy_name: str = "navigator") -> tuple[list[dict[str, Any]], Any]:
    """Episodes with the robot's true path and the people's tracks, for the figure (map frame, m)."""
    env = make_env(ENV_ID)
    try:
        policy = policies.make(policy_name, env)
        runs = []
        for seed in seeds:
            robot, people = [], []

            def on_step(obs: dict[str, Any], info: dict[str, Any], robot=robot, people=people) -> None:
                robot.append(info["true_pose"][:2])
                people.append(env.unwrapped.crowd.positions.copy())

            record = run_episode(env, policy, seed, on_step)
            runs.append({"seed": seed, "robot": np.array(robot), "people": np.array(people),
                         "goal": env.unwrapped.goal.copy(), "boxes": list(env.unwrapped.clutter.boxes),
                         "success": record["is_success"], "collision": record["collision"]})
        map_yaml = env.unwrapped.prior_knowledge()["map_yaml"]
        return runs, load_occupancy_map(map_yaml)
    finally:
        env.close()


def plot_paths(runs: list[dict[str, Any]], occupancy: Any, path: Path) -> Path:
    """The map with each episode's robot path (solid) and its people's tracks (dotted)."""
    rows, cols = occupancy.shape
    x0, y0 = occupancy.origin[:2]
    extent = (x0, x0 + cols * occupancy.resolution, y0, y0 + rows * occupancy.resolution)
    fig, ax = plt.subplots(figsize=(11, 5.2))
    ax.imshow(occupancy.grid != 0, origin="lower", extent=extent, cmap="Greys", vmin=0, vmax=1.6)
    colours = plt.cm.tab10.colors
    for k, run in enumerate(runs):
        colour = colours[k % len(colours)]
        outcome = "success" if run["success"] else f"failed ({run['collision']})"
        ax.plot(*run["robot"].T, "-", color=colour, lw=2, label=f"seed {run['seed']}: {outcome}")
        ax.plot(*run["goal"][:2], "*", color=colour, ms=12)
        for person in range(run["people"].shape[1] if run["people"].ndim == 3 else 0):
            ax.plot(*run["people"][:, person].T, ":", color=colour, lw=1, alpha=0.7)
        for box in run["boxes"]:
            ex, ey = box.extent
            ax.add_patch(plt.Rectangle((box.center[0] - ex, box.center[1] - ey), 2 * ex, 2 * ey, color=colour,
                                       alpha=0.4))
    ax.set_xlabel("x (m, map frame)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal")
    ax.set_title("Approach-v0: navigator paths (solid), people (dotted), unmapped boxes (shaded), goals (stars)")
    ax.legend(loc="upper left", fontsize=8)
    return save_figure(fig, path)


def reproduce_approach(episodes: int = 100, seed: int = 100, out: str | Path = "reproduce/approach",
                       names: Sequence[str] = POLICIES, path_seeds: int = 4, progress: bool = True) -> str:
    """Run every policy on the same seeds, write the results files, the table and the paths figure.

    Returns:
        The Markdown table.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    seeds = list(range(seed, seed + episodes))
    rows = []
    for name in names:
        results = out / f"{name}.json"
        doc = evaluate(ENV_ID, name, episodes, seed, out=results, progress=progress, resume=results.is_file())
        rows.append(table_row(name, doc["episodes"]))
        (out / "approach.md").write_text(markdown(rows, seeds))
    if path_seeds:
        runs, occupancy = record_paths(seeds[:path_seeds])
        plot_paths(runs, occupancy, out / "approach_paths.png")
    return markdown(rows, seeds)


__all__ = ["CLOSE_PASS", "ENV_ID", "POLICIES", "markdown", "plot_paths", "record_paths", "reproduce_approach",
           "table_row"]
