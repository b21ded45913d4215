"""``mobimanip detector dataset``: labelled wrist-camera renders of the desk scene, as COCO JSON plus PNGs.

The camera poses are those the grasp stage really sees: the arm configurations of ``state-servo``, ``ibvs`` and
``ibvs-predictive`` episodes on TrackGrasp-v0 (from the approach height at the start down to the grasp; the
image-based servos swing the camera further than the state servo does), with the target standing still and
moving, one every few steps, each jittered per image (:class:`~mobimanip.envs.detection_scenes.DeskScenes`).
Everything is drawn from ``seed``: the episodes run on seeds ``DATA_EPISODE_SEED + 100 * seed + j`` (outside the
test and development lists of ``docs/protocol.md``), the scenes from ``numpy.random.default_rng(seed)``.

A dataset folder holds ``images/<id>.png`` (RGB, the detector's input size), ``annotations.json`` (COCO: images
with their ``light`` preset, annotations with ``bbox`` ``[x, y, w, h]`` px, the visible mask ``area`` and
``fallen``, categories 1-7 named as the scenario's objects) and ``dataset.json`` (how it was made). Never
committed: it is regenerated from its seed.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import gymnasium as gym
import numpy as np

import mobimanip
from mobimanip.training.progress import progress_bar
from mobimanip.training.results import git_commit, uncommitted_changes

#: First episode seed of the arm-pose runs (far from the test seeds 100-199 and the development seeds 0-99).
DATA_EPISODE_SEED = 50000

#: Arm configurations kept per episode step: one every this many steps (20 Hz: every 0.25 s).
POSE_EVERY_STEPS = 5


#: The policies whose grasp-stage arm configurations the camera takes, with the observation mode each needs.
POSE_POLICIES = (("state-servo", "state"), ("ibvs", "detection"), ("ibvs-predictive", "detection"))


def grasp_stage_arm_poses(episodes: int, seed: int, env_id: str = "mobimanip/TrackGrasp-v0") -> np.ndarray:
    """Arm joint configurations ``(m, 6)`` (rad) that the grasp stage's policies pass through.

    Episode ``j`` runs policy ``POSE_POLICIES[j % 3]`` (the image-based ones on the env's ground-truth-mask
    detections) seeded ``DATA_EPISODE_SEED + 100 * seed + j``; every other round of three has the target standing
    still (as in Table 3), the rest at the env's default motion. A configuration is kept every
    :data:`POSE_EVERY_STEPS` steps until the target is grasped (the lift after it looks at the gripper's inside,
    not at the desk).
    """
    from mobimanip import policies

    envs: dict[tuple[str, bool], gym.Env] = {}
    try:
        poses = []
        for j in range(episodes):
            name, obs_mode = POSE_POLICIES[j % len(POSE_POLICIES)]
            still = (j // len(POSE_POLICIES)) % 2 == 0
            key = (obs_mode, still)
            if key not in envs:
                envs[key] = gym.make(env_id, obs_mode=obs_mode, **({"object_speed": 0.0} if still else {}))
            env = envs[key]
            policy = policies.make(name, env)
            obs, info = env.reset(seed=DATA_EPISODE_SEED + 100 * seed + j)
            state, start = None, True
            for step in range(10_000):
                if step % POSE_EVERY_STEPS == 0:
                    poses.append(np.asarray(obs["joint_pos"], float))
                action, state = policy.predict(obs, state, np.array([start]), deterministic=True)
                start = False
                obs, _, terminated, truncated, info = env.step(action)
                if terminated or truncated or info.get("grasped"):
                    break
        return np.array(poses)
    finally:
        for env in envs.values():
            env.close()


def coco_categories(names: tuple[str, ...]) -> list[dict[str, Any]]:
    return [{"id": k + 1, "name": name, "supercategory": "object"} for k, name in enumerate(names)]


def write_dataset(out: str | Path, images: int, seed: int = 0, size: tuple[int, int] = (160, 120),
                  pose_episodes: int = 30, lights: tuple[str, ...] | None = None, progress: bool = True,
                  log: Callable[[str], None] | None = None) -> Path:
    """Render ``images`` labelled frames into ``out`` (see the module docstring); returns the annotations path.

    Args:
        out: dataset folder (created; an existing dataset there is refused).
        images: frames to render.
        seed: seed of everything drawn.
        size: ``(width, height)`` px.
        pose_episodes: grasp-stage episodes whose arm configurations the camera takes.
        lights: light presets to cycle through (default all three, in equal shares).
        progress: show a progress bar.
    """
    from mobimanip.envs.detection_scenes import LIGHT_PRESETS, DeskScenes

    if images < 1:
        raise ValueError(f"images must be at least 1, got {images!r}")
    out = Path(out)
    annotations_path = out / "annotations.json"
    if annotations_path.exists():
        raise FileExistsError(f"{annotations_path} exists: choose another --out or delete it")
    lights = tuple(lights or LIGHT_PRESETS)
    (out / "images").mkdir(parents=True, exist_ok=True)
    if log:
        log(f"collecting grasp-stage arm poses from {pose_episodes} episodes of {[p for p, _ in POSE_POLICIES]}")
    arm_poses = grasp_stage_arm_poses(pose_episodes, seed)
    env = gym.make("mobimanip/TrackGrasp-v0", camera_size=tuple(size)).unwrapped
    env.reset(seed=seed)
    scenes = DeskScenes(env, seed=seed)
    names = tuple(scenes.objects)
    category = {name: k + 1 for k, name in enumerate(names)}
    rng = np.random.default_rng(seed)
    coco: dict[str, Any] = {"images": [], "annotations": [], "categories": coco_categories(names)}
    try:
        for image_id in progress_bar(range(1, images + 1), desc="rendering", unit="image", disable=not progress):
            sample = scenes.sample(rng, arm_poses[int(rng.integers(len(arm_poses)))],
                                   light=lights[(image_id - 1) % len(lights)])
            file_name = f"images/{image_id:06d}.png"
            cv2.imwrite(str(out / file_name), cv2.cvtColor(sample.rgb, cv2.COLOR_RGB2BGR))
            coco["images"].append({"id": image_id, "file_name": file_name, "width": int(size[0]),
                                   "height": int(size[1]), "light": sample.light})
            for a in sample.annotations:
                x0, y0, x1, y1 = a.box
                coco["annotations"].append({
                    "id": len(coco["annotations"]) + 1, "image_id": image_id, "category_id": category[a.name],
                    "bbox": [x0, y0, x1 - x0, y1 - y0], "area": float(a.area), "iscrowd": 0,
                    "fallen": a.fallen})
    finally:
        scenes.close()
        env.close()
    annotations_path.write_text(json.dumps(coco))
    (out / "dataset.json").write_text(json.dumps({
        "images": images, "seed": seed, "size": list(size), "lights": list(lights), "pose_episodes": pose_episodes,
        "arm_poses": len(arm_poses), "classes": list(names), "version": mobimanip.__version__,
        "commit": git_commit(), "uncommitted_changes": uncommitted_changes()}, indent=2))
    return annotations_path


def load_coco(folder: str | Path) -> dict[str, Any]:
    """A dataset folder's ``annotations.json``.

    Raises:
        FileNotFoundError: naming the missing file.
    """
    path = Path(folder) / "annotations.json"
    if not path.is_file():
        raise FileNotFoundError(f"no COCO annotations at {path}: make a dataset with `mobimanip detector dataset "
                                f"--out {folder}`")
    return json.loads(path.read_text())


def boxes_per_image(coco: dict[str, Any]) -> dict[int, list[tuple[list[float], int]]]:
    """``{image_id: [(corner box px, category_id), ...]}`` from COCO annotations."""
    out: dict[int, list[tuple[list[float], int]]] = {im["id"]: [] for im in coco["images"]}
    for a in coco["annotations"]:
        x, y, w, h = a["bbox"]
        out[a["image_id"]].append(([x, y, x + w, y + h], int(a["category_id"])))
    return out


def light_split(coco: dict[str, Any]) -> dict[str, list[int]]:
    """Image ids per light preset."""
    out: dict[str, list[int]] = {}
    for im in coco["images"]:
        out.setdefault(im.get("light", "normal"), []).append(im["id"])
    return out


__all__ = ["DATA_EPISODE_SEED", "POSE_POLICIES", "boxes_per_image", "coco_categories", "grasp_stage_arm_poses",
           "light_split", "load_coco", "write_dataset"]
