"""``mobimanip demo``: one episode of the default scene with a reference policy, pictures and results."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from tqdm.auto import tqdm

import mobimanip
from mobimanip import policies
from mobimanip.maps import OCCUPIED, UNKNOWN, load_landmarks, load_occupancy_map
from mobimanip.training.evaluate import run_episode
from mobimanip.training.results import results_document, write_results

DEFAULT_POLICY = {"mobimanip/Localization-v0": "reflector-amcl"}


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


def run_demo(env_id: str = "mobimanip/Localization-v0", policy_name: str | None = None, seed: int = 0,
             out: str | Path = "mobimanip_demo", env_kwargs: dict[str, Any] | None = None) -> dict[str, Path]:
    """Run one episode, write ``top_down.png``, ``camera.png`` and ``results.json`` into ``out``."""
    policy_name = policy_name or DEFAULT_POLICY.get(env_id)
    if policy_name is None:
        raise ValueError(f"no default policy for {env_id!r}; pass --policy")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    env_kwargs = dict(env_kwargs or {})
    env = gym.make(env_id, render_mode="rgb_array", **env_kwargs)
    try:
        policy = policies.make(policy_name, env)
        true_path: list[tuple[float, float, float]] = []
        estimated: list[np.ndarray] = []
        bar = tqdm(total=env.spec.max_episode_steps, desc=f"demo {policy_name}", unit="step", mininterval=0.5)

        def on_step(obs: dict[str, np.ndarray], info: dict[str, Any]) -> None:
            true_path.append(info["true_pose"])
            estimate = policy.pose_estimate() if hasattr(policy, "pose_estimate") else None
            if estimate is not None and len(true_path) > 1:
                estimated.append(np.array(estimate))
            bar.update(1)
            bar.set_postfix(error_cm=f"{100 * info['position_error']:.1f}")

        record = run_episode(env, policy, seed, on_step)
        bar.close()
        target = env.unwrapped.target.copy()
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


__all__ = ["mobimanip", "plot_top_down", "run_demo", "save_camera_frame"]
