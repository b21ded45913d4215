"""``mobimanip demo`` on MobilePick-v0 (the default): one episode of the whole task, a picture per stage, a video.

Writes into ``--out``: ``stages.png`` (the start, the arrival in the work area, the docked robot, the wrist camera's
frame with the named object's detected box, the lifted object), ``top_down.png`` (the map with the true and
estimated paths and the docking target), ``results.json``, and with ``--video`` ``episode.mp4`` or ``episode.gif``
(the lobby from above while the base drives, the desk while the arm works).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from mobimanip import policies
from mobimanip.envs.mobile_pick import STAGES
from mobimanip.training.demo import plot_top_down
from mobimanip.training.evaluate import make_env, run_episode
from mobimanip.training.progress import progress_bar
from mobimanip.training.results import results_document, write_results

#: Video formats by file suffix.
VIDEO_FORMATS = ("mp4", "gif")

#: A video frame every this many seconds of episode time (the acting world's step is 0.125 s or 0.05 s).
VIDEO_PERIOD_S = 0.25

#: Video playback rate, frames per second: four times real time at ``VIDEO_PERIOD_S``.
VIDEO_FPS = 16


def write_video(frames: list[np.ndarray], path: Path, fps: int = VIDEO_FPS) -> Path:
    """Write RGB ``frames`` (equal sizes, uint8) as MP4 (opencv, ``mp4v``) or GIF (Pillow), by ``path``'s suffix.

    Raises:
        ValueError: for another suffix, or no frames.
    """
    suffix = path.suffix.lower().lstrip(".")
    if suffix not in VIDEO_FORMATS:
        raise ValueError(f"video file must end in {', '.join('.' + f for f in VIDEO_FORMATS)}, got {path.name!r}")
    if not frames:
        raise ValueError("no frames to write")
    path.parent.mkdir(parents=True, exist_ok=True)
    if suffix == "gif":
        from PIL import Image

        images = [Image.fromarray(frame) for frame in frames]
        images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
        return path
    import cv2

    height, width = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (width, height))
    try:
        for frame in frames:
            writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
    finally:
        writer.release()
    return path


def _with_box(rgb: np.ndarray, detection: np.ndarray) -> np.ndarray:
    """The wrist frame with the detection row's box ``(u, v, w, h)`` drawn (px), if it is valid."""
    import cv2

    image = np.ascontiguousarray(rgb.copy())
    if detection[5] > 0.5:
        u, v, w, h = (float(x) for x in detection[:4])
        cv2.rectangle(image, (round(u - w / 2), round(v - h / 2)), (round(u + w / 2), round(v + h / 2)),
                      (255, 40, 40), 1)
    return image


def run_pick_demo(env_id: str, policy_name: str, seed: int, out: Path, env_kwargs: dict[str, Any],
                  env_kwargs_origins: dict[str, str] | None = None, video: str | Path | None = None,
                  target_object: str | None = None,
                  log: Callable[[str], None] | None = None) -> dict[str, Path]:
    """One MobilePick episode (module docstring); ``video``: the video file's name in ``out`` (or a path).

    Returns:
        The files written, by name.
    """
    if video is not None:
        video = Path(video)
        if video.suffix.lower().lstrip(".") not in VIDEO_FORMATS:
            raise ValueError(f"--video must end in .mp4 or .gif, got {str(video)!r}")
        video = video if video.is_absolute() or video.parent != Path(".") else out / video
    env = make_env(env_id, env_kwargs, env_kwargs_origins, render_mode="rgb_array")
    try:
        pick = env.unwrapped
        policy = policies.make(policy_name, env)
        pictures: dict[str, tuple[float, np.ndarray]] = {}
        frames: list[np.ndarray] = []
        true_path: list[tuple[float, float, float]] = []
        estimated: list[np.ndarray] = []
        state = {"next_frame": 0.0, "reached": set(), "time": 0.0}
        bar = progress_bar(total=pick.config.task.time_limit, desc=f"demo {policy_name}", unit="s (episode)",
                           mininterval=0.5, bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f} s of episode time "
                                                       "[{elapsed}<{remaining}{postfix}]")

        def on_step(obs: dict[str, np.ndarray], info: dict[str, Any]) -> None:
            bar.update(info["time"] - state["time"])
            state["time"] = info["time"]
            phase = policy.phase() if hasattr(policy, "phase") else None
            bar.set_postfix(phase=phase or "-", t=f"{info['time']:.0f}s", refresh=False)
            if not info["parked"]:
                true_path.append(info["true_pose"])
                episode = policy.episode_state() if hasattr(policy, "episode_state") else None
                if episode is not None:  # the estimate of the base stage that drives
                    estimate = (episode.docking if phase == "dock" else episode.navigation).estimate()
                    if estimate is not None:
                        estimated.append(estimate)
            if "start" not in pictures:
                pictures["start"] = (info["time"], pick.base_world.render())
            for stage in STAGES:
                if info[stage] and stage not in state["reached"]:
                    state["reached"].add(stage)
                    pictures[stage] = (info["time"], _stage_picture(pick, stage, obs))
            if video is not None and info["time"] >= state["next_frame"] - 1e-9:
                frames.append(pick.render())
                state["next_frame"] = info["time"] + VIDEO_PERIOD_S

        options = None if target_object is None else {"target_object": target_object}
        record = run_episode(env, policy, seed, on_step, options=options)
        bar.close()
        prior = pick.prior_knowledge()
        target_map = pick.base_world.to_map(pick.dock_target, taught=True)
        files = {
            "stages": _plot_stages(pictures, out / "stages.png",
                                   f"{policy_name} on {env_id}, seed {seed}: {record['target']}, "
                                   f"{'success' if record['is_success'] else 'failure'} after {record['time']:.0f} s"),
            "top_down": plot_top_down(prior["map_yaml"], prior["landmarks"], np.array(true_path),
                                      np.array(estimated), target_map, out / "top_down.png",
                                      f"{policy_name} on {env_id}, seed {seed}: docked "
                                      f"{100 * record['docking_position_error']:.2f} cm from the target"),
        }
        if video is not None:
            files["video"] = write_video(frames, video)
    finally:
        env.close()
    document = results_document(env_id, env_kwargs, policy_name, {}, [seed], [record])
    files["results"] = write_results(document, out / "results.json")
    if log is not None:
        stages = ", ".join(f"{s} {'yes' if record[s] else 'no'} ({record[f'{s}_time']:.1f} s)" for s in STAGES)
        log(f"{record['target']}: {stages}")
    return files


def _stage_picture(pick: Any, stage: str, obs: dict[str, np.ndarray]) -> np.ndarray:
    """What shows a stage best: the lobby from above for navigation and docking, the wrist camera's frame with the
    detected box for detection, the desk view for the grasp."""
    if stage in ("navigation", "localization"):
        return pick.base_world.render()
    if stage == "detection":
        arm = pick.arm_world
        position, rotation = arm.robot.camera_pose()
        frame = arm.camera.capture(position, rotation, np.random.default_rng(0), segmentation=False)
        return _with_box(frame.rgb, obs["detection"]) if "detection" in obs else frame.rgb
    return pick.arm_world.render()


def _plot_stages(pictures: dict[str, tuple[float, np.ndarray]], path: Path, title: str) -> Path:
    names = ["start", *STAGES]
    labels = {"start": "start (corridor)", "navigation": "navigation: in the work area",
              "localization": "docked on the reflectors", "detection": "detection (wrist camera)",
              "grasp": "grasped and lifted"}
    fig, axes = plt.subplots(1, len(names), figsize=(3.6 * len(names), 3.4))
    for ax, name in zip(axes, names, strict=True):
        if name in pictures:
            time, image = pictures[name]
            ax.imshow(image)
            ax.set_title(f"{labels[name]}\nt = {time:.1f} s", fontsize=9)
        else:
            ax.set_title(f"{labels[name]}\nnot reached", fontsize=9)
        ax.axis("off")
    fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


__all__ = ["VIDEO_FORMATS", "run_pick_demo", "write_video"]
