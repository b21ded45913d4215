"""``mobimanip reproduce localization``: the paper's localization results (Sec. 4.3.1) in simulation.

* Table 2 analogue: N runs from random starts per method; mean |x|, |y| and position error (cm), heading
  error (rad) over the runs without a collision, success rate (final position error < 1.1 cm, no collision) and
  the collisions (people walking into the robot, in the paper's world), as Markdown and JSON.
* Fig. 9 analogue: the position and yaw error of the estimate against time, AMCL vs scan matching vs ours.
* Fig. 10 analogue: fewer than three reflectors visible for an interval; error against time for
  trilateration only, AMCL, T-AMCL and ours, and each one's time to get back under 2 cm.
* Kidnapping: the robot is carried away mid-run; each method's time to recover.
* The Cramer-Rao lower bound of the position error at the target, beside ours.

Errors in the figures are those of each method's *estimate* against the true pose; Table 2's are those
of the robot's final pose against the target, as in the paper.

Each part's files are written as soon as it is done (Table 2 after every method), so that Ctrl-C keeps what
was finished; ``summary.json`` then says ``"complete": false`` and which parts are done.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

import mobimanip
from mobimanip import policies
from mobimanip.classical.reflectors import TriangleLibrary, crlb_position_rms, locate
from mobimanip.geometry import wrap_angle
from mobimanip.maps import load_landmarks
from mobimanip.training.evaluate import resolve_env_kwargs
from mobimanip.training.progress import progress_bar
from mobimanip.training.results import Interrupted, git_commit, uncommitted_changes, write_json_atomic

ENV_ID = "mobimanip/Localization-v0"
TABLE_METHODS = ("dead-reckoning", "trilateration", "amcl", "t-amcl", "scan-matching", "reflector-amcl")
LABELS = {"dead-reckoning": "Dead reckoning", "trilateration": "Trilateration only", "amcl": "AMCL [5]",
          "t-amcl": "T-AMCL", "scan-matching": "Scan matching (Hector-style) [35]", "reflector-amcl": "Ours",
          "reflector-amcl-plus": "Ours + timing (beyond the paper)"}
#: The paper's Table 2 (cm, cm, cm, rad, success rate), for the side-by-side.
PAPER_TABLE2 = {"amcl": (3.91, 3.32, 5.14, 0.027, 0.20), "scan-matching": (4.63, 3.84, 6.12, 0.032, 0.35),
                "reflector-amcl": (0.82, 0.73, 1.09, 0.017, 0.90)}
RECOVERED = 0.02  # m: "back under 2 cm"


@dataclass
class Trace:
    """One episode, step by step (times in s, poses in the map frame)."""

    method: str
    seed: int
    time: list[float] = field(default_factory=list)
    true_pose: list[tuple[float, float, float]] = field(default_factory=list)
    true_pose_map: list[np.ndarray] = field(default_factory=list)  # the truth in the map frame (a built map's)
    estimate: list[np.ndarray] = field(default_factory=list)
    visible: list[int] = field(default_factory=list)
    final: dict[str, Any] = field(default_factory=dict)

    def errors(self) -> tuple[np.ndarray, np.ndarray]:
        """Position (m) and yaw (rad) error of the estimate at every step, against the truth in the map frame
        (the world's for the exact map of v0; a built map's frame in v1)."""
        truth = np.array(self.true_pose_map if self.true_pose_map else self.true_pose)
        est = np.array(self.estimate)
        pos = np.hypot(*(est[:, :2] - truth[:, :2]).T)
        yaw = np.abs(wrap_angle(est[:, 2] - truth[:, 2]))
        return pos, yaw

    def time_under(self, threshold: float, after: float) -> float | None:
        """Seconds from ``after`` until the estimate's position error is first below ``threshold`` (None: never)."""
        pos, _ = self.errors()
        t = np.array(self.time)
        hits = np.flatnonzero((t >= after) & (pos < threshold))
        return None if len(hits) == 0 else float(t[hits[0]] - after)


def run_trace(method: str, seed: int, env_kwargs: dict[str, Any] | None = None, env_id: str = ENV_ID) -> Trace:
    """One episode of ``method`` from ``reset(seed=seed)``, recording the estimate after every step."""
    kwargs, _ = resolve_env_kwargs(env_id, method, env_kwargs)  # what the method needs (none so far)
    env = gym.make(env_id, **kwargs)
    trace = Trace(method, seed)
    try:
        policy = policies.make(method, env)
        obs, info = env.reset(seed=seed)
        start = np.array([True])
        while True:
            # The policy's estimate after predict() is of the pose at which ``obs`` was taken: pair it with
            # that step's true pose, not the next one (which would add a control period of lag).
            action, _ = policy.predict(obs, episode_start=start)
            start = np.array([False])
            trace.time.append(info["time"])
            trace.true_pose.append(info["true_pose"])
            trace.true_pose_map.append(env.unwrapped.to_map(np.asarray(info["true_pose"], float)))
            trace.estimate.append(np.array(policy.pose_estimate(), float))
            trace.visible.append(info["reflectors_visible"])
            obs, _, terminated, truncated, info = env.step(action)
            if terminated or truncated:
                break
        target = env.unwrapped.target
        x, y, _ = info["true_pose"]
        trace.final = {"is_success": bool(info["is_success"]), "position_error": info["position_error"],
                       "heading_error": info["heading_error"], "x_error": abs(x - target[0]),
                       "y_error": abs(y - target[1]), "time": info["time"], "collision": info["collision"],
                       "truncated": bool(truncated and not terminated)}
    finally:
        env.close()
    return trace


def table2_row(finals: list[dict[str, Any]]) -> dict[str, Any]:
    """One method's row of Table 2 from its runs' :attr:`Trace.final` records.

    The errors are means over the runs that ended without a collision (in the paper's world a passer-by may walk
    into the robot, which ends the run wherever it stands; ``collisions`` counts those runs, NaN errors when every
    run collided); the success rate counts a collision as a failure.
    """
    clean = [f for f in finals if not f.get("collision")]
    if finals and not clean:  # every run collided: NaN errors
        clean = [{k: math.nan for k in finals[0]}]

    def mean(key: str, scale: float = 1.0) -> float:
        return scale * float(np.mean([f[key] for f in clean]))

    return {
        "x_cm": mean("x_error", 100), "y_cm": mean("y_error", 100), "position_cm": mean("position_error", 100),
        "position_cm_std": 100 * float(np.std([f["position_error"] for f in clean])),
        "theta_rad": mean("heading_error"),
        "success_rate": float(np.mean([f["position_error"] < 0.011 and not f.get("collision") for f in finals])),
        "env_success_rate": float(np.mean([f["is_success"] for f in finals])),
        "collisions": int(sum(bool(f.get("collision")) for f in finals)),
        "runs": finals,
    }


def table2(runs: int, seed: int, methods=TABLE_METHODS,
           on_row: Callable[[dict[str, Any]], None] | None = None, env_id: str = ENV_ID) -> dict[str, Any]:
    """Table 2 analogue: per method, means over ``runs`` episodes seeded ``seed..seed+runs-1``.

    ``on_row(rows)`` is called after each method. On Ctrl-C the method under way gets a row of its finished
    runs (``"complete": false``), ``on_row`` sees it, and the KeyboardInterrupt goes on.
    """
    rows: dict[str, Any] = {}
    for method in methods:
        finals: list[dict[str, Any]] = []
        try:
            for k in progress_bar(range(runs), desc=f"table 2: {method}", unit="run", mininterval=1.0):
                finals.append(run_trace(method, seed + k, env_id=env_id).final)
        except KeyboardInterrupt:
            if finals:
                rows[method] = {**table2_row(finals), "complete": False}
                if on_row is not None:
                    on_row(rows)
            raise
        rows[method] = table2_row(finals)
        if on_row is not None:
            on_row(rows)
    return rows


def table2_markdown(rows: dict[str, Any]) -> str:
    lines = ["| Method | x (cm) | y (cm) | position (cm) | theta (rad) | success (< 1.1 cm) | collisions | paper |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | --- |"]
    for method, r in rows.items():
        paper = PAPER_TABLE2.get(method)
        ref = f"{paper[2]:.2f} cm, {paper[3]:.3f} rad, {paper[4]:.2f}" if paper else ""
        lines.append(f"| {LABELS.get(method, method)} | {r['x_cm']:.2f} | {r['y_cm']:.2f} | "
                     f"{r['position_cm']:.2f} ± {r['position_cm_std']:.2f} | {r['theta_rad']:.4f} | "
                     f"{r['success_rate']:.2f} | {r.get('collisions', 0)} of {len(r['runs'])} | {ref} |")
    return "\n".join(lines)


def _plot_errors(traces: list[Trace], path: Path, title: str, shade: tuple[float, float] | None = None,
                 shade_label: str = "< 3 reflectors visible") -> Path:
    fig, (ax_pos, ax_yaw) = plt.subplots(1, 2, figsize=(13, 4.2))
    for trace in traces:
        pos, yaw = trace.errors()
        label = LABELS.get(trace.method, trace.method)
        ax_pos.plot(trace.time, 100 * pos, label=label)
        ax_yaw.plot(trace.time, yaw, label=label)
    for ax, unit in ((ax_pos, "position error of the estimate [cm]"), (ax_yaw, "yaw error of the estimate [rad]")):
        ax.set_xlabel("time [s]")
        ax.set_ylabel(unit)
        ax.set_yscale("log")
        ax.grid(True, which="both", alpha=0.3)
        if shade:
            ax.axvspan(*shade, color="grey", alpha=0.2, label=shade_label)
    ax_pos.axhline(100 * RECOVERED, color="k", lw=0.8, ls=":")
    ax_pos.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def survey_std(env: gym.Env) -> float:
    """The per-axis standard deviation of a built map's landmark survey error (m; 0 for the exact map): from the
    mapping run's mean error once the map's rigid offset is out, a Rayleigh mean ``sigma sqrt(pi / 2)``."""
    built = env.unwrapped.built_map
    if built is None:
        return 0.0
    return float(built.record["survey_error_aligned_m"]["mean"]) / math.sqrt(math.pi / 2)


def crlb_at_target(seed: int, env_id: str = ENV_ID) -> dict[str, float]:
    """CRLB of the position error for the reflectors visible at the target of episode ``seed``; on a built map with
    its survey error counted (:func:`~mobimanip.classical.reflectors.position_crlb`'s ``survey_std``)."""
    env = gym.make(env_id)
    env.reset(seed=seed)
    target = env.unwrapped.target.copy()
    target_map = env.unwrapped.to_map(target, taught=True)
    sensor = env.unwrapped.reflector_sensor
    files = env.unwrapped.prior_knowledge()
    survey = survey_std(env)
    env.close()
    env = gym.make(env_id, start=tuple(target), target=tuple(target), reflector_range_noise=0.0,
                   reflector_bearing_noise=0.0, num_people=0, reflector_spurious=False)
    obs, _ = env.reset(seed=seed)
    env.close()
    landmarks = load_landmarks(files["landmarks"])
    returns = obs["reflectors"][obs["reflector_mask"].astype(bool)].astype(float)
    fix = locate(TriangleLibrary(landmarks), returns, sensor.range_std, sensor.bearing_std)
    if fix is None:
        raise RuntimeError(f"fewer than 3 reflectors identified at the target {target} of seed {seed}")
    xy = fix.landmarks_xy
    rms = crlb_position_rms(xy, target_map, sensor.range_std, sensor.bearing_std, survey)
    return {"crlb_position_rms_m": float(rms), "reflectors": len(xy), "target": target.tolist(),
            "survey_std_m": survey}


def _write_table2(out: Path, rows: dict[str, Any]) -> None:
    (out / "table2.md").write_text(table2_markdown(rows) + "\n")
    write_json_atomic(rows, out / "table2.json")


def outages(trace: Trace, fewer_than: int = 3, at_least: float = 0.5) -> list[tuple[float, float]]:
    """The intervals ``(start, end)`` (s) in which fewer than ``fewer_than`` reflectors were seen for at least
    ``at_least`` seconds: the outages of a trace, forced or caused by people."""
    t, visible = np.array(trace.time), np.array(trace.visible)
    low = visible < fewer_than
    found, start = [], None
    for time, is_low in zip(t, low, strict=True):
        if is_low and start is None:
            start = time
        elif not is_low and start is not None:
            if time - start >= at_least:
                found.append((float(start), float(time)))
            start = None
    return found


def reproduce_localization(runs: int = 20, seed: int = 0, out: str | Path = "reproduce/localization",
                           methods: tuple[str, ...] | None = None, env_id: str = ENV_ID) -> dict[str, Any]:
    """Everything above; writes ``table2.md``, ``table2.json``, ``fig9.png``, ``fig10.png``, ``kidnap.png``,
    ``summary.json``, each part as soon as it is done.

    Ctrl-C writes ``summary.json`` with ``"complete": false`` and the parts done, and raises
    :class:`~mobimanip.training.results.Interrupted`.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    done: list[str] = []
    if methods is None:  # the paper's world adds ours, built for it
        methods = TABLE_METHODS if env_id == ENV_ID else (*TABLE_METHODS, "reflector-amcl-plus")
    try:
        summary = _reproduce(runs, seed, out, tuple(methods), done, env_id)
    except KeyboardInterrupt:
        note = {"runs": runs, "seed": seed, "complete": False, "parts_done": done, "version": mobimanip.__version__}
        write_json_atomic(note, out / "summary.json")
        raise Interrupted(f"parts done: {', '.join(done) or 'none'}; kept in {out} (summary.json says "
                          "\"complete\": false)") from None
    return summary


def fig10_part(seed: int, out: Path, env_id: str = ENV_ID, ours: tuple[str, ...] = ("reflector-amcl",)
               ) -> tuple[dict[str, Any], dict[str, Any], tuple[float, float]]:
    """The Fig. 10 analogue: at most two reflectors from 6 to 14 s (forced, in either world), the robot started 6-8 m
    from its target; trilateration only, AMCL, T-AMCL and ``ours``. Writes ``fig10.png`` into ``out``.

    In the paper's world people walk through the lobby too, but with its nine posts they rarely leave fewer than
    three in view (over development seeds 0-4 with six people, the fewest seen at once was four), so the outage is
    forced there as well; any the people add are counted with it (:func:`outages`).

    Returns:
        ``(time back under 2 cm after the outage, s or None; the estimate error during it; the forced interval)``,
        the first two keyed by method.
    """
    outage = (6.0, 14.0)
    kwargs = {"distance_range": (6.0, 8.0), "reflector_blackouts": [(outage[0], outage[1], 2)]}
    fig10 = [run_trace(m, seed, kwargs, env_id) for m in ("trilateration", "amcl", "t-amcl", *ours)]
    title = f"Fig. 10 analogue: at most 2 reflectors from {outage[0]} to {outage[1]} s"
    if env_id != ENV_ID:
        title += " (and the people)"
    _plot_errors(fig10, out / "fig10.png", title, shade=outage)
    after_outage: dict[str, Any] = {}
    during_outage: dict[str, Any] = {}
    for t in fig10:
        by_people = [o for o in outages(t) if o[1] <= outage[0] or o[0] >= outage[1]]  # apart from the forced one
        found = [outage, *by_people]
        pos, _ = t.errors()
        times = np.array(t.time)
        inside = np.zeros(len(times), bool)
        for start, end in found:
            inside |= (times >= start) & (times < end)
        after_outage[t.method] = t.time_under(RECOVERED, outage[1])
        during_outage[t.method] = {"max_cm": 100 * float(pos[inside].max()), "mean_cm": 100 * float(pos[inside].mean()),
                                   "outages": len(found)}
    return after_outage, during_outage, outage


def _reproduce(runs: int, seed: int, out: Path, methods: tuple[str, ...], done: list[str],
               env_id: str = ENV_ID) -> dict[str, Any]:
    """The body of :func:`reproduce_localization`; appends each part's name to ``done`` once it is written.

    The Fig. 10 outage is forced in both worlds (:func:`fig10_part`).
    """
    rows = table2(runs, seed, methods, on_row=lambda rows: _write_table2(out, rows), env_id=env_id)
    done.append("table2")
    ours = tuple(m for m in ("reflector-amcl", "reflector-amcl-plus") if m in methods)

    fig9 = [run_trace(m, seed, env_id=env_id) for m in ("amcl", "scan-matching", *ours)]
    _plot_errors(fig9, out / "fig9.png", f"Fig. 9 analogue (seed {seed}): estimate error against time")
    done.append("fig9")

    after_outage, during_outage, outage = fig10_part(seed, out, env_id, ours)
    done.append("fig10")

    kidnap_time = 4.0
    env = gym.make(env_id)
    env.reset(seed=seed)
    work = env.unwrapped.scenario.work_area
    env.close()
    kidnap = {"kidnap": (kidnap_time, work.center[0] - 2.5, work.center[1] + 1.0, 0.5), "distance_range": (6.0, 8.0)}
    kid = [run_trace(m, seed, kidnap, env_id) for m in ("amcl", "t-amcl", "scan-matching", *ours)]
    after_kidnap = {t.method: t.time_under(RECOVERED, kidnap_time + 1e-9) for t in kid}
    _plot_errors(kid, out / "kidnap.png", f"Kidnapping at {kidnap_time} s: carried to {kidnap['kidnap'][1:]}",
                 shade=(kidnap_time, kidnap_time + 0.125), shade_label="kidnapping")
    done.append("kidnap")

    bound = crlb_at_target(seed, env_id)
    summary = {
        "env_id": env_id, "runs": runs, "seed": seed,
        "table2": {m: {k: v for k, v in r.items() if k != "runs"} for m, r in rows.items()},
        "outage": {"interval_s": outage, "time_to_under_2cm_after_s": after_outage,
                   "estimate_error_during": during_outage},
        "kidnap": {"at_s": kidnap_time, "to_pose": kidnap["kidnap"][1:], "time_to_under_2cm_s": after_kidnap},
        "crlb": bound,
        "complete": True,
        "version": mobimanip.__version__,
        "commit": git_commit(),
        "uncommitted_changes": uncommitted_changes(),
    }
    write_json_atomic(summary, out / "summary.json")
    print(table2_markdown(rows))
    print()
    crlb_cm = 100 * bound["crlb_position_rms_m"]
    survey = f", the survey error of {100 * bound['survey_std_m']:.2f} cm per axis counted" \
        if bound["survey_std_m"] else ""
    print(f"single-scan CRLB of the position error at the target of seed {seed} ({bound['reflectors']} "
          f"reflectors{survey}): {crlb_cm:.3f} cm rms")
    for name in ours:
        if name in rows:
            mean_cm = rows[name]["position_cm"]
            print(f"  {LABELS[name]}: {mean_cm:.3f} cm mean final error, {mean_cm / crlb_cm:.2f} times the bound (the "
                  "filter combines many scans while it docks, so it can go below it)")
    for name, value in after_outage.items():
        during = during_outage[name]
        when = f"{outage[0]}-{outage[1]} s" + (f" ({during['outages'] - 1} more from people)"
                                               if during["outages"] > 1 else "")
        print(f"reflector outage {when}: {LABELS[name]} estimate error during it mean {during['mean_cm']:.2f} cm, "
              f"max {during['max_cm']:.2f} cm; back under 2 cm after it in "
              f"{'never' if value is None else f'{value:.2f} s'}")
    for name, value in after_kidnap.items():
        print(f"after the kidnapping, {LABELS[name]} back under 2 cm in "
              f"{'never' if value is None else f'{value:.2f} s'}")
    print(f"wrote {out.resolve()}/{{table2.md,table2.json,fig9.png,fig10.png,kidnap.png,summary.json}}")
    return summary


__all__ = ["Trace", "crlb_at_target", "fig10_part", "outages", "reproduce_localization", "run_trace", "survey_std",
           "table2", "table2_markdown"]
