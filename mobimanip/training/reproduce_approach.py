"""``mobimanip reproduce approach``: the navigation step of the paper (Sec. 4.2.2, Fig. 8) in Approach-v0.

The paper drives its robot from the corridor to the work area with AMCL and the ROS navigation stack, and
reports no numbers for this step. This command measures it: ``navigator`` (global localization, reflector
AMCL, global path, DWB-like local planner) with the people's motion predicted and without (people as static
obstacles), and ``navigator-dead-reckoning`` (the same global fix, then wheel odometry only) for scale. Every
policy runs through :func:`mobimanip.training.evaluate.evaluate` on the same seeds (``seed, seed + 1, ...``;
the documented test seeds start at 100). Outputs in ``--out``: one results file per policy (resumable: a rerun
with the same arguments runs only the missing episodes), ``approach.md`` (success with its 95 % Wilson interval,
SPL, collisions by kind, time to goal, minimum distance to a person, each mean with its bootstrap interval, and the
episodes that came within :data:`CLOSE_PASS` of a person; then the paired comparison of prediction on and off
over the same seeds, :func:`prediction_effect`) and ``approach_paths.png`` (a few episodes' paths on the map with
the people's tracks).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from scipy import stats

from mobimanip import policies
from mobimanip.maps import load_occupancy_map
from mobimanip.training.evaluate import evaluate, make_env, run_episode
from mobimanip.training.figures import save_figure
from mobimanip.training.results import BOOTSTRAP_RESAMPLES, CONFIDENCE, bootstrap_ci, wilson_interval

ENV_ID = "mobimanip/Approach-v0"
POLICIES = ("navigator", "navigator-static", "navigator-dead-reckoning")
#: How the table names each policy.
LABELS = {"navigator": "navigator (people predicted)", "navigator-static": "navigator (people static)",
          "navigator-dead-reckoning": "dead reckoning after the global fix"}


#: A pass closer than this to a person (m, chassis outline to the body's disc) is counted as a close pass.
CLOSE_PASS = 0.1
#: The low percentile of the per-episode minimum distance to a person that :func:`prediction_effect` compares (the
#: near misses, where prediction has something to gain; the mean is dominated by episodes nobody came near).
LOW_PERCENTILE = 5.0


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


def _mcnemar_p(only_a: int, only_b: int) -> float:
    """McNemar's exact two-sided p-value from the discordant pair counts (a binomial test at 1/2)."""
    n = only_a + only_b
    return 1.0 if n == 0 else float(stats.binomtest(only_a, n, 0.5).pvalue)


def _paired_ci(a: np.ndarray, b: np.ndarray, statistic: Callable[..., np.ndarray], seed: int = 0
               ) -> list[float]:
    """Percentile bootstrap interval of ``statistic(a) - statistic(b)`` over seeds resampled in pairs."""
    rng = np.random.default_rng(seed)
    picks = rng.integers(len(a), size=(BOOTSTRAP_RESAMPLES, len(a)))
    diffs = statistic(a[picks], axis=1) - statistic(b[picks], axis=1)
    tail = 50.0 * (1.0 - CONFIDENCE)
    return [float(np.percentile(diffs, tail)), float(np.percentile(diffs, 100.0 - tail))]


def prediction_effect(predicted: Sequence[dict[str, Any]], static: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Prediction on against off over the same seeds, paired by seed.

    Success, person collisions and close passes (< :data:`CLOSE_PASS`) each with the counts of seeds where only
    one of the two had it and McNemar's exact p-value; the per-episode minimum distance to a person (m): the
    mean paired difference and the difference of the :data:`LOW_PERCENTILE` th percentiles, each with a paired
    bootstrap interval; the time to goal over the seeds both reached.

    Raises:
        ValueError: if the two lists do not hold the same seeds.
    """
    on = {e["seed"]: e for e in predicted}
    off = {e["seed"]: e for e in static}
    if sorted(on) != sorted(off) or not on:
        raise ValueError(f"prediction_effect needs episodes of the same seeds, got {len(on)} predicted and "
                         f"{len(off)} static ones on different seeds")
    seeds = sorted(on)
    report: dict[str, Any] = {"episodes": len(seeds)}
    outcomes = {"success": lambda e: bool(e["is_success"]), "person_collision": lambda e: e["collision"] == "person",
                "close_pass": lambda e: e["min_person_distance"] < CLOSE_PASS}
    for key, happened in outcomes.items():
        a = np.array([happened(on[s]) for s in seeds])
        b = np.array([happened(off[s]) for s in seeds])
        only_on, only_off = int((a & ~b).sum()), int((b & ~a).sum())
        report[key] = {"predicted": int(a.sum()), "static": int(b.sum()), "only_predicted": only_on,
                       "only_static": only_off, "mcnemar_p": _mcnemar_p(only_on, only_off)}
    a = np.array([on[s]["min_person_distance"] for s in seeds], float)
    b = np.array([off[s]["min_person_distance"] for s in seeds], float)
    report["min_person_distance"] = {
        "mean": [float(a.mean()), float(b.mean())], "mean_difference": float((a - b).mean()),
        "mean_difference_ci": _paired_ci(a, b, np.mean),
        "low_percentile": LOW_PERCENTILE,
        "percentile": [float(np.percentile(a, LOW_PERCENTILE)), float(np.percentile(b, LOW_PERCENTILE))],
        "percentile_difference": float(np.percentile(a, LOW_PERCENTILE) - np.percentile(b, LOW_PERCENTILE)),
        "percentile_difference_ci": _paired_ci(a, b, lambda x, axis: np.percentile(x, LOW_PERCENTILE, axis=axis)),
    }
    both = [s for s in seeds if on[s]["is_success"] and off[s]["is_success"]]
    if both:
        t_on = np.array([on[s]["time_to_goal"] for s in both], float)
        t_off = np.array([off[s]["time_to_goal"] for s in both], float)
        report["time_to_goal"] = {"episodes": len(both), "mean": [float(t_on.mean()), float(t_off.mean())],
                                  "mean_difference_ci": _paired_ci(t_on, t_off, np.mean)}
    return report


def prediction_markdown(report: dict[str, Any]) -> str:
    """:func:`prediction_effect` as a short table (Markdown)."""
    def counts(key: str) -> str:
        r = report[key]
        return (f"| {key.replace('_', ' ')} | {r['predicted']} | {r['static']} | {r['only_predicted']} / "
                f"{r['only_static']} | p = {r['mcnemar_p']:.3g} (McNemar, exact) |")

    d = report["min_person_distance"]
    pct = f"{d['low_percentile']:g}th percentile"
    lines = [f"Prediction on against off, paired over the same {report['episodes']} seeds", "",
             "| | predicted | static | only predicted / only static | difference (predicted - static) |",
             "| --- | --- | --- | --- | --- |",
             counts("success"), counts("person_collision"),
             counts("close_pass").replace("close pass", f"passes < {CLOSE_PASS:g} m"),
             f"| min. person distance, mean (m) | {d['mean'][0]:.3f} | {d['mean'][1]:.3f} | | "
             f"{d['mean_difference']:+.3f} [{d['mean_difference_ci'][0]:+.3f}, {d['mean_difference_ci'][1]:+.3f}] |",
             f"| min. person distance, {pct} (m) | {d['percentile'][0]:.3f} | {d['percentile'][1]:.3f} | | "
             f"{d['percentile_difference']:+.3f} [{d['percentile_difference_ci'][0]:+.3f}, "
             f"{d['percentile_difference_ci'][1]:+.3f}] |"]
    if "time_to_goal" in report:
        t = report["time_to_goal"]
        lines.append(f"| time to goal, both reached (s, {t['episodes']} seeds) | {t['mean'][0]:.1f} | "
                     f"{t['mean'][1]:.1f} | | {t['mean'][0] - t['mean'][1]:+.1f} [{t['mean_difference_ci'][0]:+.1f}, "
                     f"{t['mean_difference_ci'][1]:+.1f}] |")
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
    rows, done = [], {}
    for name in names:
        results = out / f"{name}.json"
        doc = evaluate(ENV_ID, name, episodes, seed, out=results, progress=progress, resume=results.is_file())
        rows.append(table_row(name, doc["episodes"]))
        done[name] = doc["episodes"]
        (out / "approach.md").write_text(markdown(rows, seeds))
    text = markdown(rows, seeds)
    if "navigator" in done and "navigator-static" in done:
        text += "\n" + prediction_markdown(prediction_effect(done["navigator"], done["navigator-static"]))
        (out / "approach.md").write_text(text)
    if path_seeds:
        runs, occupancy = record_paths(seeds[:path_seeds])
        plot_paths(runs, occupancy, out / "approach_paths.png")
    return text


__all__ = ["CLOSE_PASS", "ENV_ID", "LOW_PERCENTILE", "POLICIES", "markdown", "plot_paths", "prediction_effect",
           "prediction_markdown", "record_paths", "reproduce_approach", "table_row"]
