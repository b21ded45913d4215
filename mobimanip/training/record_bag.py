"""``mobimanip record --format ros1|ros2``: a simulated episode written as a robot would log it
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
from mobimanip.robot_io.pick_io import robot_arm_settings
from mobimanip.robot_io.profile import RobotProfile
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
    backend sends them and as the bag's command topics carry them).

    A MobilePick episode is recorded as a robot would give it (``env_kwargs`` must make one: joint-velocity
    control, a detector that reads camera frames); its env kwarg ``target`` names the object.

    Raises:
        FileExistsError: when the bag is there already.
        ValueError: for a stage whose observations a bag does not carry (TrackGrasp's; MobilePick's made with
            what a robot cannot serve).
    """
    path = bag_path(folder, env_id, policy_name, seed, fmt)
    if path.exists():
        raise FileExistsError(f"{path} exists: choose another folder or remove it")
    env = gym.make(env_id, **dict(env_kwargs or {}))
    try:
        check_bag_stage(env_id, set(env.observation_space.spaces))
        unwrapped = env.unwrapped
        pick = getattr(unwrapped, "layout", None) is not None
        if pick:
            robot_arm_settings(unwrapped, env_id)  # what a robot cannot serve, a bag cannot replay
        policy = policies.make(policy_name, env, **dict(policy_kwargs or {}))
        lidar = unwrapped.lidar_info()
        path.parent.mkdir(parents=True, exist_ok=True)
        prior_dir = path.parent / f"{path.name}.prior"
        prior_dir.mkdir(exist_ok=True)
        prior = _copy_prior(unwrapped, lidar, prior_dir, pick)
        robot = RobotProfile(host="localhost")  # the default profile's frames and joint names, as a robot logs them
        arm_joints = (*robot.arm_joints, robot.gripper_joint) if pick else ()
        writer = BagWriter(path, fmt, lidar, {"odom": robot.odom_frame, "base": robot.base_frame,
                                              "laser": lidar.frame_id or robot.laser_frame,
                                              "camera": robot.camera_frame}, arm_joints)
        estimates, commands = [], []
        try:
            observation, info = env.reset(seed=seed)
            writer.task(observation)
            dt = float(unwrapped.control_dt)
            writer.observation(observation, unwrapped.robot.twist, _stamp(info, 0, dt, pick), _camera(unwrapped, pick))
            command_filter = CommandFilter(stage_limits(env), unwrapped.control_dt)  # what a robot backend sends
            step, done = 0, False
            while not done:
                action, _ = policy.predict(observation, None, np.array([step == 0]), deterministic=True)
                estimate = policy.pose_estimate() if hasattr(policy, "pose_estimate") else None
                estimates.append(None if estimate is None else np.asarray(estimate, float).tolist())
                command = command_filter(action)
                commands.append(command.tolist())
                writer.command(command, parked=pick and bool(observation["parked"][0] > 0.5))
                observation, _, terminated, truncated, info = env.step(command.astype(np.float32))
                step += 1
                writer.observation(observation, unwrapped.robot.twist, _stamp(info, step, dt, pick),
                                   _camera(unwrapped, pick))
                done = terminated or truncated
        finally:
            writer.close()
        target_object = unwrapped.target_name if pick else None
    finally:
        env.close()
    record = {"env_id": env_id, "env_kwargs": dict(env_kwargs or {}), "policy": policy_name,
              "policy_kwargs": dict(policy_kwargs or {}), "seed": seed, "format": fmt, "steps": step,
              "is_success": bool(info.get("is_success", False)),
              "prior": {k: v.name for k, v in prior.items()}, "commit": git_commit(),
              "uncommitted_changes": uncommitted_changes(), "estimates": estimates, "commands": commands}
    if pick:
        record.update(target_object=target_object, arm_joints=list(arm_joints))
    Path(f"{path}.json").write_text(json.dumps(record, indent=1))
    return record


def _stamp(info: Mapping[str, Any], step: int, dt: float, pick: bool) -> float:
    """A logged step's time stamp, s: the step count times the scan period ``dt`` for a base stage (whose steps are
    all one period), MobilePick's own clock (``info["time"]``: 0.125 s steps driving, 0.05 s parked)."""
    return float(info["time"]) if pick else step * dt


def _camera(env: Any, pick: bool) -> tuple[np.ndarray, np.ndarray] | None:
    """MobilePick's camera frame behind the latest observation (while parked), else None."""
    frame = env.camera_frame() if pick else None
    return None if frame is None else (frame.rgb, frame.depth)


def _copy_prior(env: Any, lidar: Any, prior_dir: Path, pick: bool) -> dict[str, Path]:
    """The prior-knowledge files a policy loads, copied beside the bag: the map (with its image), the reflector
    survey, the scanner's geometry and, for MobilePick, the wrist camera's calibration."""
    files = env.prior_knowledge()
    prior = {"map_yaml": prior_dir / "map.yaml", "landmarks": prior_dir / "reflectors.yaml",
             "lidar": prior_dir / "lidar.yaml"}
    map_doc = Path(files["map_yaml"]).read_text()
    shutil.copyfile(files["map_yaml"], prior["map_yaml"])
    image = next(line.split(":", 1)[1].strip() for line in map_doc.splitlines() if line.startswith("image"))
    shutil.copyfile(Path(files["map_yaml"]).parent / image, prior_dir / Path(image).name)
    shutil.copyfile(files["landmarks"], prior["landmarks"])
    write_lidar_info(lidar, prior["lidar"])
    if pick:
        prior["camera_info"] = prior_dir / Path(files["camera_info"]).name
        shutil.copyfile(files["camera_info"], prior["camera_info"])
    return prior


__all__ = ["record_bag"]
