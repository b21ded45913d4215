"""``mobimanip reproduce tracking``: the paper's grasp results (Sec. 4.3.2-4.3.3) in simulation.

* Velocity sweep (Sec. 4.3.3): success rate and mean tracking error of ``ibvs`` (the paper) and
  ``ibvs-predictive`` (ours) for target speeds 0-0.3 m/s; the paper tracks reliably below 0.1 m/s and
  fails when the object moves faster. Markdown, JSON and a PNG.
* Table 3 analogue (Sec. 4.3.2): grasp success of ``ibvs`` for the seven objects of Fig. 11 under the three
  light presets, with the noisy-mask detection (its recall falls with the target's contrast, so light
  matters; the learned detector replaces it in a later issue). The objects stand still, as in Table 3.

Every trial is one seeded TrackGrasp-v0 episode (``obs_mode="detection"``, ``control="joint_velocity"``);
trial ``i`` uses seed ``seed + i`` for every row, so rows differ only in what the row changes.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import gymnasium as gym
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from tqdm.auto import tqdm

import mobimanip  # noqa: F401  (registers the env ids)
from mobimanip import policies
from mobimanip.training.evaluate import run_episode

ENV_ID = "mobimanip/TrackGrasp-v0"
SPEEDS = (0.0, 0.05, 0.1, 0.2, 0.3)
SWEEP_POLICIES = ("ibvs", "ibvs-predictive")
LIGHTS = ("high", "normal", "dark")
OBJECTS = ("yida_bottle", "yellow_glue", "tennis_ball", "cube", "water_bottle", "stick", "paper_cup")
#: The paper's Table 3 (success rate: high light, normal, dark) for the side-by-side.
PAPER_TABLE3 = {"yida_bottle": (0.90, 0.95, 0.80), "yellow_glue": (0.80, 0.90, 0.80),
                "tennis_ball": (0.95, 0.95, 0.70), "cube": (0.85, 0.90, 0.75),
                "water_bottle": (0.75, 0.85, 0.75), "stick": (0.85, 0.90, 0.50),
                "paper_cup": (0.90, 0.90, 0.65)}
BASE_KWARGS: dict[str, Any] = {"obs_mode": "detection", "control": "joint_velocity"}


def run_trials(policy_name: str, env_kwargs: dict[str, Any], trials: int, seed: int,
               bar: tqdm | None = None) -> dict[str, Any]:
    """``trials`` seeded episodes; success rate, and the tracking error averaged over the steps before the
    grasp in which the target was in view (px from the image centre; m from the TCP)."""
    env = gym.make(ENV_ID, **{**BASE_KWARGS, **env_kwargs})
    try:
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
    return {"policy": policy_name, "env_kwargs": env_kwargs, "trials": trials,
            "success_rate": float(np.mean(success)),
            "mean_tracking_error_px": float(np.nanmean([r["mean_tracking_error_px"] for r in records])),
            "mean_tracking_error_m": float(np.nanmean([r["mean_tracking_error_m"] for r in records])),
            "mean_time_s": float(np.mean([r["length"] for r in records])) / 20.0, "episodes": records}


def velocity_sweep(trials: int, seed: int, speeds=SPEEDS, names=SWEEP_POLICIES, progress: bool = True
                   ) -> list[dict[str, Any]]:
    """One row per (policy, speed): the target moves ``linear`` at that speed, a random object each trial."""
    bar = tqdm(total=len(speeds) * len(names) * trials, desc="velocity sweep", unit="ep", disable=not progress)
    rows = [run_trials(name, {"object_speed": speed, "motion": "linear"}, trials, seed, bar)
            for name in names for speed in speeds]
    bar.close()
    return rows


def table3(trials: int, seed: int, objects=OBJECTS, lights=LIGHTS, policy_name: str = "ibvs",
           progress: bool = True) -> list[dict[str, Any]]:
    """One row per (object, light): that object, standing still, grasped by ``policy_name``."""
    bar = tqdm(total=len(objects) * len(lights) * trials, desc="table 3", unit="ep", disable=not progress)
    rows = [run_trials(policy_name, {"target": name, "object_speed": 0.0, "lighting": light}, trials, seed, bar)
            for name in objects for light in lights]
    bar.close()
    return rows


def wilson_interval(successes: int, trials: int, z: float = 1.96) -> tuple[float, float]:
    """The Wilson score interval of a success rate (95 % for ``z = 1.96``); sound at 0 and 1 successes too."""
    if trials < 1 or not 0 <= successes <= trials:
        raise ValueError(f"need 0 <= successes <= trials and trials >= 1, got {successes} of {trials}")
    p, n = successes / trials, trials
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return float(max(0.0, centre - half)), float(min(1.0, centre + half))


def sweep_markdown(rows: list[dict[str, Any]]) -> str:
    lines = ["| Policy | speed (m/s) | success | tracking error (px) | tracking error (cm) | time (s) |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['policy']} | {r['env_kwargs']['object_speed']:.2f} | {r['success_rate']:.2f} | "
                     f"{r['mean_tracking_error_px']:.1f} | {100 * r['mean_tracking_error_m']:.1f} | "
                     f"{r['mean_time_s']:.1f} |")
    return "\n".join(lines) + "\n"


def table3_markdown(rows: list[dict[str, Any]]) -> str:
    by = {(r["env_kwargs"]["target"], r["env_kwargs"]["lighting"]): r["success_rate"] for r in rows}
    objects = list(dict.fromkeys(r["env_kwargs"]["target"] for r in rows))
    lines = ["| Object | high light | normal | dark | paper (high / normal / dark) |", "|---|---|---|---|---|"]
    for name in objects:
        cells = " | ".join(f"{by[(name, light)]:.2f}" if (name, light) in by else "-" for light in LIGHTS)
        paper = " / ".join(f"{v:.2f}" for v in PAPER_TABLE3.get(name, ()))
        lines.append(f"| {name} | {cells} | {paper} |")
    return "\n".join(lines) + "\n"


def plot_sweep(rows: list[dict[str, Any]], path: Path) -> Path:
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.8))
    for name in dict.fromkeys(r["policy"] for r in rows):
        mine = [r for r in rows if r["policy"] == name]
        speeds = [r["env_kwargs"]["object_speed"] for r in mine]
        rates = np.array([r["success_rate"] for r in mine])
        bounds = np.array([wilson_interval(round(r["success_rate"] * r["trials"]), r["trials"]) for r in mine])
        a.errorbar(speeds, rates, yerr=[rates - bounds[:, 0], bounds[:, 1] - rates], fmt="o-", capsize=3,
                   label=name)
        b.plot(speeds, [r["mean_tracking_error_px"] for r in mine], "o-", label=name)
    a.axvline(0.1, color="grey", ls=":", lw=1)
    a.text(0.102, 0.05, "paper: reliable below 0.1 m/s", color="grey", fontsize=8)
    a.set(xlabel="target speed (m/s)", ylabel="grasp success rate (95 % Wilson interval)", ylim=(-0.02, 1.02))
    b.set(xlabel="target speed (m/s)", ylabel="mean tracking error (px from image centre)")
    a.legend()
    fig.suptitle(f"TrackGrasp-v0 velocity sweep ({rows[0]['trials']} trials per point)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def reproduce_tracking(trials: int = 10, seed: int = 0, out: str | Path = "reproduce/tracking",
                       parts: tuple[str, ...] = ("sweep", "table3"), progress: bool = True) -> dict[str, Any]:
    """Run the chosen parts, write their Markdown/JSON/PNG into ``out``, print the tables; returns the summary."""
    if trials < 1:
        raise ValueError(f"trials must be >= 1, got {trials}")
    unknown = set(parts) - {"sweep", "table3"}
    if unknown:
        raise ValueError(f"parts must be 'sweep' and/or 'table3', got {sorted(unknown)}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    summary: dict[str, Any] = {"trials": trials, "seed": seed}
    if "sweep" in parts:
        rows = velocity_sweep(trials, seed, progress=progress)
        text = sweep_markdown(rows)
        (out / "velocity_sweep.md").write_text(text)
        (out / "velocity_sweep.json").write_text(json.dumps(rows, indent=1, default=float) + "\n")
        plot_sweep(rows, out / "velocity_sweep.png")
        print(text)
        summary["sweep"] = [{k: r[k] for k in r if k != "episodes"} for r in rows]
    if "table3" in parts:
        rows = table3(trials, seed, progress=progress)
        text = table3_markdown(rows)
        (out / "table3.md").write_text(text)
        (out / "table3.json").write_text(json.dumps(rows, indent=1, default=float) + "\n")
        print(text)
        summary["table3"] = [{k: r[k] for k in r if k != "episodes"} for r in rows]
    (out / "summary.json").write_text(json.dumps(summary, indent=1, default=float) + "\n")
    print(f"wrote {out.resolve()}")
    return summary
