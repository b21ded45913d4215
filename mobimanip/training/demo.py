"""``mobimanip demo``: one episode of the default scene with a reference policy, pictures and results."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

import mobimanip
from mobimanip import policies
from mobimanip.maps import OCCUPIED, UNKNOWN, load_landmarks, load_occupancy_map
from mobimanip.training.evaluate import check_env_id, make_env, resolve_env_kwargs, run_episode
from mobimanip.training.progress import progress_bar
from mobimanip.training.results import results_document, write_results

DEFAULT_POLICY = {"mobimanip/Localization-v0": "reflector-amcl", "mobimanip/Approach-v0": "navigator",
                  "mobimanip/TrackGrasp-v0": "ibvs-predictive", "mobimanip/MobilePick-v0": "mobile-pick",
                  "mobimanip/MobilePick-v1": "mobile-pick"}

#: The demo's default: the whole task.
DEFAULT_ENV = "mobimanip/MobilePick-v0"
#: The TrackGrasp demo's scene: joint-velocity control, as in the reproduction (the user's kwargs override it).
#: The observation mode is the policy's to declare (the IBVS grasps need ``obs_mode="detection"``).
GRASP_DEMO_KWARGS = {"control": "joint_velocity"}


def plot_top_down(map_yaml: Path, landmarks_yaml: Path, true_path: np.ndarray, estimated_path: np.ndarray,
                  target: np.ndarray, path: Path, title: str) -> Path:
    """Top-down PNG: the occupancy map, reflectors, target, and the true and estimated paths (map frame)."""
    occ = load_occupancy_map(map_yaml)
    marks = load_landmarks(landmarks_yaml)
    image = np.full(occ.grid.shape, 1.0)
    image[occ.grid == UNKNOWN] = 0.8
    image[occ.grid == OCCUPIED] = 0.0
    rows, cols = occ.grid.shape
    x0, y0, res = occ.origin[0], occ.origin[1], occ.resolution
    extent = (x0, x0 + cols * res, y0, y0 + rows * res)
    fig, (ax, zoom) = plt.subplots(1, 2, figsize=(14, 5.5), gridspec_kw={"width_ratios": [2.2, 1]})
    for a in (ax, zoom):
        a.imshow(image, cmap="gray", origin="lower", extent=extent, vmin=0, vmax=1)
        a.plot(*marks.positions.T, "o", color="tab:red", ms=5, label="reflectors")
        a.plot(true_path[:, 0], true_path[:, 1], "-", color="tab:green", lw=2, label="true path")
        if len(estimated_path):
            a.plot(estimated_path[:, 0], estimated_path[:, 1], "--", color="tab:blue", lw=1.5, label="estimated path")
        a.plot(*true_path[0, :2], "s", color="tab:green", ms=8, label="start")
        a.plot(*target[:2], "*", color="tab:orange", ms=12, label="target")
        a.set_xlabel("x [m] (map)")
        a.set_ylabel("y [m] (map)")
        a.set_aspect("equal")
    for k, p in zip(marks.ids, marks.positions, strict=True):
        ax.annotate(str(k), p, textcoords="offset points", xytext=(4, 4), fontsize=7, color="tab:red")
    ax.set_title(title)
    ax.legend(loc="lower left", fontsize=8)
    r = max(0.05, 1.5 * float(np.hypot(*(true_path[-1, :2] - target[:2]))))
    tip = target[:2] + r / 2 * np.array([np.cos(target[2]), np.sin(target[2])])  # the target heading
    zoom.annotate("", xy=tip, xytext=target[:2], arrowprops={"arrowstyle": "->", "color": "tab:orange"})
    zoom.set_xlim(target[0] - r, target[0] + r)
    zoom.set_ylim(target[1] - r, target[1] + r)
    zoom.set_title(f"final approach ({2 * r:.2f} m window)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def save_camera_frame(env: gym.Env, path: Path) -> Path:
    """The wrist camera's RGB and depth side by side, and the third-person view, as one PNG."""
    from mobimanip.sim.robot import ARM_LOOK_AHEAD
    from mobimanip.sim.sensors import WristCamera

    base = env.unwrapped
    view = base.render() if base.render_mode == "rgb_array" else None
    camera = WristCamera(base.sim, 320, 240)
    base.robot.set_arm(ARM_LOOK_AHEAD)  # after the episode: the stowed camera would only see the chassis
    position, rotation = base.robot.camera_pose()
    frame = camera.capture(position, rotation, np.random.default_rng(0), segmentation=False)
    fig, axes = plt.subplots(1, 3, figsize=(14, 3.8))
    axes[0].imshow(frame.rgb)
    axes[0].set_title("wrist camera RGB, arm raised after the episode")
    im = axes[1].imshow(frame.depth, cmap="viridis", vmin=0.0, vmax=min(5.0, float(frame.depth.max())))
    axes[1].set_title("wrist camera depth [m]")
    fig.colorbar(im, ax=axes[1], fraction=0.046)
    if view is not None:
        axes[2].imshow(view)
    axes[2].set_title("third-person view at the end")
    for a in axes:
        a.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def run_demo(env_id: str = DEFAULT_ENV, policy_name: str | None = None, seed: int = 0,
             out: str | Path = "mobimanip_demo", env_kwargs: dict[str, Any] | None = None,
             env_kwargs_origins: dict[str, str] | None = None,
             log: Callable[[str], None] | None = None, video: str | Path | None = None,
             target_object: str | None = None) -> dict[str, Path]:
    """Run one episode, write ``top_down.png``, ``camera.png`` and ``results.json`` into ``out``
    (TrackGrasp-v0: ``grasp.png`` and ``results.json``; MobilePick: ``stages.png``, ``top_down.png``,
    ``results.json`` and the ``video`` file, see :mod:`mobimanip.training.demo_pick`; ``target_object`` names its
    object).

    The env kwargs are ``env_kwargs`` plus what the policy needs; ``log`` gets one line saying what was
    applied (``env_kwargs_origins``: per kwarg, the file or flag it came from, for the errors).
    """
    check_env_id(env_id)
    policy_name = policy_name or DEFAULT_POLICY.get(env_id)
    if policy_name is None:
        raise ValueError(f"no default policy for {env_id!r}; pass --policy")
    env_kwargs = dict(env_kwargs or {})
    if env_id == "mobimanip/TrackGrasp-v0":
        env_kwargs = {**GRASP_DEMO_KWARGS, **env_kwargs}
    env_kwargs, note = resolve_env_kwargs(env_id, policy_name, env_kwargs, env_kwargs_origins)
    if note and log is not None:
        log(note)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    pick = env_id.startswith("mobimanip/MobilePick-")
    if not pick and (video is not None or target_object is not None):
        raise ValueError(f"--video and --target are for mobimanip/MobilePick-v0 and -v1, not {env_id!r}")
    if pick:
        from mobimanip.training.demo_pick import run_pick_demo

        return run_pick_demo(env_id, policy_name, seed, out, env_kwargs, env_kwargs_origins, video=video,
                             target_object=target_object, log=log)
    if env_id == "mobimanip/TrackGrasp-v0":
        return run_grasp_demo(policy_name, seed, out, env_kwargs, env_kwargs_origins)
    env = make_env(env_id, env_kwargs, env_kwargs_origins, render_mode="rgb_array")
    try:
        policy = policies.make(policy_name, env)
        true_path: list[tuple[float, float, float]] = []
        estimated: list[np.ndarray] = []
        bar = progress_bar(total=env.spec.max_episode_steps, desc=f"demo {policy_name}", unit="step",
                           mininterval=0.5)

        def on_step(obs: dict[str, np.ndarray], info: dict[str, Any]) -> None:
            true_path.append(info["true_pose"])
            estimate = policy.pose_estimate() if hasattr(policy, "pose_estimate") else None
            if estimate is not None and len(true_path) > 1:
                estimated.append(np.array(estimate))
            bar.update(1)
            bar.set_postfix(error_cm=f"{100 * info['position_error']:.1f}", refresh=False)

        record = run_episode(env, policy, seed, on_step)
        bar.close()
        target = (env.unwrapped.goal if env_id == "mobimanip/Approach-v0" else env.unwrapped.target).copy()
        prior = env.unwrapped.prior_knowledge()
        files = {
            "top_down": plot_top_down(
                prior["map_yaml"], prior["landmarks"], np.array(true_path), np.array(estimated), target,
                out / "top_down.png",
                f"{policy_name} on {env_id}, seed {seed}: final error {100 * record['position_error']:.2f} cm, "
                f"{'success' if record['is_success'] else 'failure'}"),
            "camera": save_camera_frame(env, out / "camera.png"),
        }
    finally:
        env.close()
    document = results_document(env_id, env_kwargs, policy_name, {}, [seed], [record])
    files["results"] = write_results(document, out / "results.json")
    return files


def run_grasp_demo(policy_name: str, seed: int, out: Path, env_kwargs: dict[str, Any],
                   env_kwargs_origins: dict[str, str] | None = None) -> dict[str, Path]:
    """One TrackGrasp-v0 episode: ``grasp.png`` (third-person views at four moments, tracking error and lift
    height against time, the grasp phases) and ``results.json``. ``env_kwargs`` as they are (see
    :func:`run_demo` for the policy's)."""
    env_id = "mobimanip/TrackGrasp-v0"
    env = make_env(env_id, env_kwargs, env_kwargs_origins, render_mode="rgb_array")
    try:
        policy = policies.make(policy_name, env)
        errors, lifts, views = [], [], []
        bar = progress_bar(total=env.spec.max_episode_steps, desc=f"demo {policy_name}", unit="step",
                           mininterval=0.5)

        def on_step(obs: dict[str, np.ndarray], info: dict[str, Any]) -> None:
            errors.append(info["tracking_error_px"] if info["target_visible"] else float("nan"))  # gaps: unseen
            lifts.append(100 * info["lift_height"])
            if len(errors) % 20 == 1:
                views.append((info["time"], env.render()))
            bar.update(1)

        record = run_episode(env, policy, seed, on_step)
        bar.close()
        views.append((record["length"] * env.unwrapped.control_dt, env.render()))
        phases = policy.tracking_history()["phase"] if hasattr(policy, "tracking_history") else []
        target, dt, lift_height = env.unwrapped.target_name, env.unwrapped.control_dt, env.unwrapped.lift_height
    finally:
        env.close()
    time_s = np.arange(len(errors)) * dt
    picks = [views[int(i)] for i in np.linspace(0, len(views) - 1, 4).round()]
    fig = plt.figure(figsize=(14, 6.5))
    for i, (t, image) in enumerate(picks):
        ax = fig.add_subplot(2, 4, i + 1)
        ax.imshow(image)
        ax.set_title(f"t = {t:.1f} s")
        ax.axis("off")
    ax = fig.add_subplot(2, 2, 3)
    ax.plot(time_s, errors, color="tab:blue")
    ax.set(xlabel="time (s)", ylabel="target to image centre (px)")
    ax2 = fig.add_subplot(2, 2, 4)
    ax2.plot(time_s, lifts, color="tab:green")
    ax2.axhline(100 * lift_height, color="grey", ls=":", lw=1)
    ax2.set(xlabel="time (s)", ylabel="lift of the target (cm)")
    for name in ("plunge", "close", "lift"):
        starts = [k for k in range(1, len(phases)) if phases[k] == name and phases[k - 1] != name]
        for k in starts:
            ax2.axvline(k * dt, color="k", lw=0.6, alpha=0.4)
            ax2.text(k * dt, ax2.get_ylim()[1] * 0.9, name, fontsize=7, rotation=90)
    fig.suptitle(f"{policy_name} on {env_id} ({target}, {env_kwargs.get('object_speed', 0.05)} m/s), seed {seed}: "
                 f"{'success' if record['is_success'] else 'failure'} after {record['length']} steps")
    fig.tight_layout()
    fig.savefig(out / "grasp.png", dpi=100)
    plt.close(fig)
    document = results_document(env_id, env_kwargs, policy_name, {}, [seed], [record])
    return {"grasp": out / "grasp.png", "results": write_results(document, out / "results.json")}


__all__ = ["mobimanip", "plot_top_down", "run_demo", "run_grasp_demo", "save_camera_frame"]
