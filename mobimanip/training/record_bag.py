"""``mobimanip record --format ros1|ros2``: a simulated base-stage episode written as a robot would log it
(:mod:`mobimanip.robot_io.rosbag` has the format and replays it)."""

from __future__ import annotations

import json
import shutil
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from mobimanip import policies
from mobimanip.lidar_info import write_lidar_info
from mobimanip.robot_io.rosbag import BagWriter, bag_path, check_bag_stage
from mobimanip.robot_io.safety import CommandFilter
from mobimanip.robot_io.sim import stage_limits
from mobimanip.training.results import git_commit, uncommitted_changes


def record_bag(env_id: str, policy_name: str, seed: int, folder: str | Path, fmt: str = "ros1",
               env_kwargs: Mapping[str, Any] | None = None, policy_kwargs: Mapping[str, Any] | None = None,
               ) -> dict[str, Any]:
    """Run one simulated episode of ``policy_name`` and write it as a bag; returns the episode's record, with the
    policy's pose estimate at each step (``estimates``) where it has one, and the commands sent (``commands``:
    the policy's actions through the backends' :class:`~mobimanip.robot_io.safety.CommandFilter`, as a robot
    backend sends them and as ``/cmd_vel`` carries them).

    Raises:
        FileExistsError: when the bag is there already.
        ValueError: for a stage whose task inputs a bag does not carry yet (only Localization's).
    """
    path = bag_path(folder, env_id, policy_name, seed, fmt)
    if path.exists():
        raise FileExistsError(f"{path} exists: choose another folder or remove it")
    env = gym.make(env_id, **dict(env_kwargs or {}))
    try:
        check_bag_stage(env_id, set(env.observation_space.spaces))
        policy = policies.make(policy_name, env, **dict(policy_kwargs or {}))
        unwrapped = env.unwrapped
        lidar = unwrapped.lidar_info()
        path.parent.mkdir(parents=True, exist_ok=True)
        prior_dir = path.parent / f"{path.name}.prior"
        prior_dir.mkdir(exist_ok=True)
        files = unwrapped.prior_knowledge()
        prior = {"map_yaml": prior_dir / "map.yaml", "landmarks": prior_dir / "reflectors.yaml",
                 "lidar": prior_dir / "lidar.yaml"}
        map_doc = (Path(files["map_yaml"]).read_text())
        shutil.copyfile(files["map_yaml"], prior["map_yaml"])
        image = next(line.split(":", 1)[1].strip() for line in map_doc.splitlines() if line.startswith("image"))
        shutil.copyfile(Path(files["map_yaml"]).parent / image, prior_dir / Path(image).name)
        shutil.copyfile(files["landmarks"], prior["landmarks"])
        write_lidar_info(lidar, prior["lidar"])
        writer = BagWriter(path, fmt, unwrapped.control_dt, lidar,
                           {"odom": "odom", "base": "base_link", "laser": lidar.frame_id or "laser"})
        estimates, commands = [], []
        try:
            observation, _ = env.reset(seed=seed)
            writer.task(observation)
            writer.observation(observation, unwrapped.robot.twist, 0)
            command_filter = CommandFilter(stage_limits(env), unwrapped.control_dt)  # what a robot backend sends
            step, done, info = 0, False, {}
            while not done:
                action, _ = policy.predict(observation, None, np.array([step == 0]), deterministic=True)
                estimate = policy.pose_estimate() if hasattr(policy, "pose_estimate") else None
                estimates.append(None if estimate is None else np.asarray(estimate, float).tolist())
                command = command_filter(action)
                commands.append(command.tolist())
                writer.command(command, step)
                observation, _, terminated, truncated, info = env.step(command.astype(np.float32))
                step += 1
                writer.observation(observation, unwrapped.robot.twist, step)
                done = terminated or truncated
        finally:
            writer.close()
    finally:
        env.close()
    record = {"env_id": env_id, "env_kwargs": dict(env_kwargs or {}), "policy": policy_name,
              "policy_kwargs": dict(policy_kwargs or {}), "seed": seed, "format": fmt, "steps": step,
              "is_success": bool(info.get("is_success", False)),
              "prior": {k: v.name for k, v in prior.items()}, "commit": git_commit(),
              "uncommitted_changes": uncommitted_changes(), "estimates": estimates, "commands": commands}
    Path(f"{path}.json").write_text(json.dumps(record, indent=1))
    return record


__all__ = ["record_bag"]
