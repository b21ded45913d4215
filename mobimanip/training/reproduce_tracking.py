"""``mobimanip reproduce tracking``: the paper's grasp results (Sec. 4.3.2-4.3.3) in simulation.

* Velocity sweep (Sec. 4.3.3): success rate and mean tracking error of ``ibvs`` (the paper) and
  ``ibvs-predictive`` (ours) for target speeds 0-0.3 m/s; the paper tracks reliably below 0.1 m/s and
  fails when the object moves faster. Markdown, JSON and a PNG.
* Table 3 analogue (Sec. 4.3.2): grasp success of ``ibvs`` and ``ibvs-predictive`` for the seven objects of
  Fig. 11 under the three light presets, with Wilson intervals, beside the paper's. The objects stand still, as
  in Table 3. The detections come from the env's detector (``detector``: TrackGrasp-v0's default is the noisy
  mask, whose recall falls with the target's contrast; TrackGrasp-v1's is the learned single-shot detector with
  its dark-light preprocessing, as in the paper).

Every trial is one seeded TrackGrasp-v0 episode, or TrackGrasp-v1's in the paper's world (``env_id``: late
detections and a calibration with errors, ``docs/realism.md``), with ``control="joint_velocity"`` and the
``obs_mode="detection"`` that the IBVS policies declare they need; trial ``i`` uses seed ``seed + i`` for every
row, so rows differ only in what the row changes. Each part's files are rewritten after every row, so that Ctrl-C
keeps the finished rows (``summary.json`` then says ``"complete": false``).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure
from tqdm.auto import tqdm

import mobimanip
from mobimanip import policies
from mobimanip.training.evaluate import make_env, resolve_env_kwargs, run_episode
from mobimanip.training.progress import progress_bar
from mobimanip.training.results import (
    Interrupted,
    git_commit,
    uncommitted_changes,
    wilson_interval,
    write_json_atomic,
)

ENV_ID = "mobimanip/TrackGrasp-v0"
#: The envs the reproduction runs in: the ideal world and the paper's.
ENV_IDS = (ENV_ID, "mobimanip/TrackGrasp-v1")
SPEEDS = (0.0, 0.05, 0.1, 0.2, 0.3)
SWEEP_POLICIES = ("ibvs", "ibvs-predictive")
LIGHTS = ("high", "normal", "dark")
OBJECTS = ("yida_bottle", "yellow_glue", "tennis_ball", "cube", "water_bottle", "stick", "paper_cup")
#: The paper's Table 3 (success rate: high light, normal, dark) for the side-by-side.
PAPER_TABLE3 = {"yida_bottle": (0.90, 0.95, 0.80), "yellow_glue": (0.80, 0.90, 0.80),
                "tennis_ball": (0.95, 0.95, 0.70), "cube": (0.85, 0.90, 0.75),
                "water_bottle": (0.75, 0.85, 0.75), "stick": (0.85, 0.90, 0.50),
                "paper_cup": (0.90, 0.90, 0.65)}
#: Every trial's env kwargs besides the row's (the policies add the ``obs_mode`` they need).
BASE_KWARGS: dict[str, Any] = {"control": "joint_velocity"}

#: Called with the rows finished so far, after each row.
RowsCallback = Callable[[list[dict[str, Any]]], None]


def run_trials(policy_name: str, env_kwargs: dict[str, Any], trials: int, seed: int,
               bar: tqdm | None = None, env_id: str = ENV_ID) -> dict[str, Any]:
    """``trials`` seeded episodes; success rate, the tracking error averaged over the steps before the
    grasp in which the target was in view (px from the image centre; m from the TCP), and the mean episode
    duration (s, at the env's own control rate)."""
    kwargs, _ = resolve_env_kwargs(env_id, policy_name, {**BASE_KWARGS, **env_kwargs})
    env = make_env(env_id, kwargs)
    try:
        control_dt = float(env.unwrapped.control_dt)
        policy = policies.make(policy_name, env)
        records = []
        for i in range(trials):
            errors_px: list[float] = []
            errors_m: list[float] = []

            def on_step(_obs: dict[str, Any], info: dict[str, Any], px=errors_px, m=errors_m) -> None:
                if not info["grasped"]:
                    m.append(info["tracking_error_m"])
                    if info["target_visible"]:
                        px.append(info["tracking_error_px"])

            record = run_episode(env, policy, seed + i, on_step)
            record["mean_tracking_error_px"] = float(np.mean(errors_px)) if errors_px else float("nan")
            record["mean_tracking_error_m"] = float(np.mean(errors_m)) if errors_m else float("nan")
            record["target"] = env.unwrapped.target_name
            records.append(record)
            if bar is not None:
                bar.update(1)
    finally:
        env.close()
    success = [r["is_success"] for r in records]
    return {"policy": policy_name, "env_id": env_id, "env_kwargs": env_kwargs, "trials": trials,
            "success_rate": float(np.mean(success)),
            "mean_tracking_error_px": float(np.nanmean([r["mean_tracking_error_px"] for r in records])),
            "mean_tracking_error_m": float(np.nanmean([r["mean_tracking_error_m"] for r in records])),
            "mean_time_s": float(np.mean([r["length"] for r in records])) * control_dt, "episodes": records}


def _rows(cells: list[tuple[str, dict[str, Any]]], trials: int, seed: int, desc: str, progress: bool,
          on_row: RowsCallback | None, env_id: str = ENV_ID) -> list[dict[str, Any]]:
    """One :func:`run_trials` row per ``(policy, env_kwargs)`` cell, ``on_row`` after each."""
    bar = progress_bar(total=len(cells) * trials, desc=desc, unit="ep", disable=not progress)
    rows: list[dict[str, Any]] = []
    try:
        for name, kwargs in cells:
            rows.append(run_trials(name, kwargs, trials, seed, bar, env_id))
            if on_row is not None:
                on_row(list(rows))
    finally:
        bar.close()
    return rows


def velocity_sweep(trials: int, seed: int, speeds=SPEEDS, names=SWEEP_POLICIES, progress: bool = True,
                   on_row: RowsCallback | None = None, env_id: str = ENV_ID,
                   env_kwargs: dict[str, Any] | None = None) -> list[dict[str, Any]]:
    """One row per (policy, speed): the target moves ``linear`` at that speed, a random object each trial."""
    cells = [(name, {**(env_kwargs or {}), "object_speed": speed, "motion": "linear"})
             for name in names for speed in speeds]
    return _rows(cells, trials, seed, "velocity sweep", progress, on_row, env_id)


#: The policies of the Table 3 analogue: the paper's and ours.
TABLE3_POLICIES = ("ibvs", "ibvs-predictive")


def table3(trials: int, seed: int, objects=OBJECTS, lights=LIGHTS, names=TABLE3_POLICIES,
           progress: bool = True, on_row: RowsCallback | None = None, env_id: str = ENV_ID,
           env_kwargs: dict[str, Any] | None = None) -> list[dict[str, Any]]:
    """One row per (policy, object, light): that object, standing still, grasped by the policy; ``env_kwargs``
    (e.g. ``{"detector": "learned"}``) go into every row."""
    cells = [(name, {**(env_kwargs or {}), "target": obj, "object_speed": 0.0, "lighting": light})
             for name in names for obj in objects for light in lights]
    return _rows(cells, trials, seed, "table 3", progress, on_row, env_id)


def sweep_markdown(rows: list[dict[str, Any]]) -> str:
    lines = ["| Policy | speed (m/s) | success | tracking error (px) | tracking error (cm) | time (s) |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['policy']} | {r['env_kwargs']['object_speed']:.2f} | {r['success_rate']:.2f} | "
                     f"{r['mean_tracking_error_px']:.1f} | {100 * r['mean_tracking_error_m']:.1f} | "
                     f"{r['mean_time_s']:.1f} |")
    return "\n".join(lines) + "\n"


def _rate_cell(row: dict[str, Any]) -> str:
    """``0.85 [0.64, 0.95]``: the success rate and its 95 % Wilson interval (the rate alone without trials)."""
    rate = row["success_rate"]
    if "trials" not in row:
        return f"{rate:.2f}"
    low, high = wilson_interval(round(rate * row["trials"]), int(row["trials"]))
    return f"{rate:.2f} [{low:.2f}, {high:.2f}]"


def pooled_rate(rows: list[dict[str, Any]]) -> tuple[int, int, float, float]:
    """``(successes, trials, low, high)`` over every cell of ``rows`` (each cell's ``success_rate`` times its
    ``trials``), with the 95 % Wilson interval of the pooled rate."""
    successes = sum(round(r["success_rate"] * r["trials"]) for r in rows)
    trials = sum(int(r["trials"]) for r in rows)
    low, high = wilson_interval(successes, trials)
    return successes, trials, low, high


def table3_markdown(rows: list[dict[str, Any]]) -> str:
    """One table per policy: success per object and light with Wilson intervals, the paper's beside it; under
    each, the rate pooled over its cells (:func:`pooled_rate`) beside the paper's mean over Table 3."""
    policies_in = list(dict.fromkeys(r.get("policy", "ibvs") for r in rows))
    blocks = []
    for policy_name in policies_in:
        mine = [r for r in rows if r.get("policy", "ibvs") == policy_name]
        by = {(r["env_kwargs"]["target"], r["env_kwargs"]["lighting"]): r for r in mine}
        objects = list(dict.fromkeys(r["env_kwargs"]["target"] for r in mine))
        detector = mine[0]["env_kwargs"].get("detector", "the env's default")
        lines = [f"{policy_name} (detector: {detector}):", "",
                 "| Object | high light | normal | dark | paper (high / normal / dark) |", "|---|---|---|---|---|"]
        for name in objects:
            cells = " | ".join(_rate_cell(by[(name, light)]) if (name, light) in by else "-" for light in LIGHTS)
            paper = " / ".join(f"{v:.2f}" for v in PAPER_TABLE3.get(name, ()))
            lines.append(f"| {name} | {cells} | {paper} |")
        if all("trials" in r for r in mine):
            wins, trials, low, high = pooled_rate(mine)
            paper_mean = float(np.mean([v for name in objects for v in PAPER_TABLE3.get(name, ())]))
            lines += ["", f"Pooled over its {len(mine)} cells: {wins / trials:.2f} [{low:.2f}, {high:.2f}] "
                          f"({wins} of {trials}); the paper's IBVS over the same objects: {paper_mean:.2f}."]
        blocks.append("\n".join(lines))
    return "\n\n".join(blocks) + "\n"


def plot_table3(rows: list[dict[str, Any]], path: Path) -> Path:
    """One panel per light preset: each object's success per policy (bars, 95 % Wilson intervals) and the
    paper's (black ticks)."""
    policy_names = list(dict.fromkeys(r.get("policy", "ibvs") for r in rows))
    objects = list(dict.fromkeys(r["env_kwargs"]["target"] for r in rows))
    fig, axes = plt.subplots(1, len(LIGHTS), figsize=(13, 3.8), sharey=True)
    x = np.arange(len(objects))
    width = 0.8 / max(1, len(policy_names))
    for ax, light in zip(axes, LIGHTS, strict=True):
        for k, name in enumerate(policy_names):
            by = {r["env_kwargs"]["target"]: r for r in rows
                  if r.get("policy", "ibvs") == name and r["env_kwargs"]["lighting"] == light}
            rates = np.array([by[o]["success_rate"] if o in by else np.nan for o in objects])
            bounds = np.array([wilson_interval(round(by[o]["success_rate"] * by[o]["trials"]), by[o]["trials"])
                               if o in by else (np.nan, np.nan) for o in objects])
            ax.bar(x + (k - (len(policy_names) - 1) / 2) * width, rates, width,
                   yerr=[rates - bounds[:, 0], bounds[:, 1] - rates], capsize=2, label=name)
        paper = [PAPER_TABLE3[o][LIGHTS.index(light)] if o in PAPER_TABLE3 else np.nan for o in objects]
        ax.scatter(x, paper, marker="_", s=300, color="black", zorder=3, label="paper (Table 3)")
        ax.set_xticks(x, [o.replace("_", " ") for o in objects], rotation=35, ha="right", fontsize=8)
        ax.set(title=f"{light} light", ylim=(0, 1.05))
    axes[0].set_ylabel("grasp success (95 % Wilson interval)")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), frameon=False)
    env_name = str(rows[0].get("env_id", ENV_ID)).split("/")[-1] if rows else ENV_ID.split("/")[-1]
    fig.suptitle(f"{env_name} Table 3 analogue ({_trials_label(rows)})")
    fig.tight_layout(rect=(0.0, 0.08, 1.0, 1.0))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _trials_label(rows: list[dict[str, Any]]) -> str:
    counts = sorted({int(r["trials"]) for r in rows})
    text = " or ".join(map(str, counts))
    return f"{text} trial{'s' if counts != [1] else ''} per point"


def sweep_figure(rows: list[dict[str, Any]]) -> Figure:
    """Success rate (95 % Wilson interval) and tracking error against the target speed, one curve per
    policy; the legend sits below the panels, clear of the curves."""
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4.2))
    for name in dict.fromkeys(r["policy"] for r in rows):
        mine = [r for r in rows if r["policy"] == name]
        speeds = [r["env_kwargs"]["object_speed"] for r in mine]
        rates = np.array([r["success_rate"] for r in mine])
        bounds = np.array([wilson_interval(round(r["success_rate"] * r["trials"]), r["trials"]) for r in mine])
        a.errorbar(speeds, rates, yerr=[rates - bounds[:, 0], bounds[:, 1] - rates], fmt="o-", capsize=3,
                   label=name)
        b.plot(speeds, [r["mean_tracking_error_px"] for r in mine], "o-", label=name)
    a.axvline(0.1, color="grey", ls=":", lw=1)
    a.text(0.104, 0.04, "paper: reliable below 0.1 m/s", color="grey", fontsize=8, rotation=90, va="bottom")
    a.set(xlabel="target speed (m/s)", ylabel="grasp success rate (95 % Wilson interval)", ylim=(-0.02, 1.02))
    b.set(xlabel="target speed (m/s)", ylabel="mean tracking error (px from image centre)")
    handles, labels = a.get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=max(1, len(labels)), frameon=False)
    env_name = str(rows[0].get("env_id", ENV_ID)).split("/")[-1] if rows else ENV_ID.split("/")[-1]
    fig.suptitle(f"{env_name} velocity sweep ({_trials_label(rows)})")
    fig.tight_layout(rect=(0.0, 0.07, 1.0, 1.0))
    return fig


def plot_sweep(rows: list[dict[str, Any]], path: Path) -> Path:
    """:func:`sweep_figure` as a PNG."""
    fig = sweep_figure(rows)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _write_sweep(out: Path, rows: list[dict[str, Any]]) -> str:
    text = sweep_markdown(rows)
    (out / "velocity_sweep.md").write_text(text)
    write_json_atomic(rows, out / "velocity_sweep.json", indent=1)
    plot_sweep(rows, out / "velocity_sweep.png")
    return text


def _write_table3(out: Path, rows: list[dict[str, Any]]) -> str:
    text = table3_markdown(rows)
    (out / "table3.md").write_text(text)
    write_json_atomic(rows, out / "table3.json", indent=1)
    plot_table3(rows, out / "table3.png")
    return text


def reproduce_tracking(trials: int = 10, seed: int = 0, out: str | Path = "reproduce/tracking",
                       parts: tuple[str, ...] = ("sweep", "table3"), progress: bool = True,
                       env_id: str = ENV_ID, detector: str | None = None) -> dict[str, Any]:
    """Run the chosen parts, write their Markdown/JSON/PNG into ``out``, print the tables; returns the summary.

    ``detector`` (``"mask"``, ``"color"`` or ``"learned"``; ``None``: the env's default) makes every trial's
    detections.

    Each part's files are rewritten after every row. Ctrl-C writes ``summary.json`` with ``"complete": false``
    and the rows finished so far, and raises :class:`~mobimanip.training.results.Interrupted`.
    """
    if trials < 1:
        raise ValueError(f"trials must be >= 1, got {trials}")
    if env_id not in ENV_IDS:
        raise ValueError(f"env_id must be one of {list(ENV_IDS)}, got {env_id!r}")
    unknown = set(parts) - {"sweep", "table3"}
    if unknown:
        raise ValueError(f"parts must be 'sweep' and/or 'table3', got {sorted(unknown)}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    used = [*(SWEEP_POLICIES if "sweep" in parts else ()), *(TABLE3_POLICIES if "table3" in parts else ())]
    extra = {} if detector is None else {"detector": detector}
    for name in dict.fromkeys(used):
        _, note = resolve_env_kwargs(env_id, name, BASE_KWARGS)
        if note:
            print(note)
    summary: dict[str, Any] = {"env_id": env_id, "trials": trials, "seed": seed, "complete": False, **extra,
                               "version": mobimanip.__version__, "commit": git_commit(),
                               "uncommitted_changes": uncommitted_changes()}
    rows_so_far: dict[str, list[dict[str, Any]]] = {}

    def keep(part: str, write: Callable[[Path, list[dict[str, Any]]], str]) -> RowsCallback:
        def on_row(rows: list[dict[str, Any]]) -> None:
            rows_so_far[part] = rows
            write(out, rows)
        return on_row

    try:
        if "sweep" in parts:
            rows = velocity_sweep(trials, seed, progress=progress, on_row=keep("sweep", _write_sweep), env_id=env_id,
                                  env_kwargs=extra)
            print(_write_sweep(out, rows))
        if "table3" in parts:
            rows = table3(trials, seed, progress=progress, on_row=keep("table3", _write_table3), env_id=env_id,
                          env_kwargs=extra)
            print(_write_table3(out, rows))
    except KeyboardInterrupt:
        done = {part: len(rows) for part, rows in rows_so_far.items()}
        summary.update({part: [{k: r[k] for k in r if k != "episodes"} for r in rows]
                        for part, rows in rows_so_far.items()})
        write_json_atomic(summary, out / "summary.json", indent=1)
        kept = ", ".join(f"{part} {n} rows" for part, n in done.items()) or "no finished rows"
        raise Interrupted(f"kept {kept} in {out} (summary.json says \"complete\": false)") from None
    summary.update({part: [{k: r[k] for k in r if k != "episodes"} for r in rows]
                    for part, rows in rows_so_far.items()})
    summary["complete"] = True
    write_json_atomic(summary, out / "summary.json", indent=1)
    print(f"wrote {out.resolve()}")
    return summary
