"""MobilePick's arm as a robot gives it, for the backends that read a robot's messages (rosbridge, bags).

A robot's UR driver takes joint velocities and its camera sends frames, not detections: :func:`robot_arm_settings`
checks that a MobilePick env is made that way and gives what a backend needs from it, and :func:`arm_observation`
turns the arm's readings (joint states, the parking mode, the latest colour and depth frame) into the env's own
observation entries, the ``detection`` row computed by the env's detector from the frame.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces

#: MobilePick's observation keys besides the base stage's: the arm's readings, the detection, the parking mode.
ARM_KEYS = ("joint_pos", "joint_vel", "gripper", "detection", "parked")


@dataclass(frozen=True)
class ArmSettings:
    """What a backend needs of MobilePick's arm.

    Attributes:
        detector: the env's detector (a callable on an ``(h, w, 3)`` uint8 RGB frame).
        camera_size: the wrist camera's ``(width, height)``, px.
        object_names: the objects the operator may name.
    """

    detector: Any
    camera_size: tuple[int, int]
    object_names: tuple[str, ...]


def robot_arm_settings(pick: Any, env_id: str) -> ArmSettings:
    """The arm settings of the unwrapped MobilePick env ``pick``, checked for what a robot can serve.

    Raises:
        ValueError: for TCP-twist control (the UR driver takes joint velocities), an observation mode other than
            ``detection``, the simulator's mask detector (a robot has no segmentation mask) or late frames
            (``detection_latency``: a robot's latency is real).
    """
    arm = pick.arm_world
    if arm.control != "joint_velocity":
        raise ValueError(f"{env_id} on a robot: the UR driver takes joint velocities; make the env with "
                         f"arm_world={{'control': 'joint_velocity'}} (got control={arm.control!r})")
    if arm.obs_mode != "detection" or arm.detector is None:
        raise ValueError(f"{env_id} on a robot: the arm observes the detector's box of the named object; make the env "
                         f"with obs_mode='detection' and detector='learned' or 'color' (the simulator's 'mask' "
                         f"detector reads a segmentation mask no camera gives); got obs_mode={arm.obs_mode!r}, "
                         f"detector={arm.detector_name!r}")
    if arm.stamped:
        raise ValueError(f"{env_id} on a robot: frames come as the camera sends them; make the env with "
                         f"detection_latency=0 (the robot's own latency is real)")
    return ArmSettings(arm.detector, (int(arm.camera.width), int(arm.camera.height)), tuple(pick.object_names))


def arm_observation(space: spaces.Dict, joints: tuple[np.ndarray, np.ndarray], parked: bool,
                    frame: tuple[np.ndarray, np.ndarray] | None, detector: Any, target_object: str
                    ) -> dict[str, np.ndarray]:
    """MobilePick's arm entries from a robot's readings.

    Args:
        space: the env's observation space.
        joints: ``(positions, velocities)`` of the six arm joints then the finger gap (rad, rad/s; m, m/s), as
            :func:`~mobimanip.robot_io.ros_messages.joint_readings` gives them.
        parked: the base's parking mode.
        frame: the latest ``(rgb (h, w, 3) uint8, depth (h, w) float32 m)`` camera frame; read only while parked.
        detector: the env's detector; ``target_object`` the object the operator named.

    Returns:
        ``joint_pos``, ``joint_vel``, ``gripper`` clipped to the env's bounds, ``detection`` (the detector's row of
        ``target_object`` while parked, zeros while driving, as the env gives it), ``parked``.
    """
    from mobimanip.envs.track_grasp import detect_target

    q, qd = joints
    detection = np.zeros(space["detection"].shape, np.float32)
    if parked:
        if frame is None:
            raise ValueError("parked without a camera frame: the detection needs one")
        detection = detect_target(detector, frame[0], frame[1], target_object)
    return {
        "joint_pos": np.clip(q[:-1], space["joint_pos"].low, space["joint_pos"].high).astype(np.float32),
        "joint_vel": np.clip(qd[:-1], space["joint_vel"].low, space["joint_vel"].high).astype(np.float32),
        "gripper": np.clip(q[-1:], space["gripper"].low, space["gripper"].high).astype(np.float32),
        "detection": detection, "parked": np.array([1.0 if parked else 0.0], np.float32)}


def joint_state_message(observation: Mapping[str, np.ndarray], names: Sequence[str], stamp: float,
                        ros_version: int = 1) -> dict[str, Any]:
    """The ``sensor_msgs/JointState`` a robot publishes of MobilePick's arm in ``observation``: the six joints
    (rad, rad/s) and the finger gap as one more joint (m; its speed is not measured: 0), under ``names``."""
    from mobimanip.robot_io import ros_messages as msgs

    return msgs.joint_state(names, [*observation["joint_pos"], float(observation["gripper"][0])],
                            [*observation["joint_vel"], 0.0], stamp, ros_version)


def robot_commands(command: np.ndarray, parked: bool = False, joint_count: int | None = None
                   ) -> dict[str, dict[str, Any]]:
    """The messages a stage's command becomes on a robot, by topic role, in the order they are sent (the base twist
    last: it closes a step's command). A base stage's command is its twist alone (``cmd_vel``); MobilePick's is:

    - ``park``: ``std_msgs/Bool``, only when the command asks for the other mode (``park > 0.5`` while driving,
      ``< -0.5`` while parked);
    - ``gripper``: ``control_msgs/GripperCommand`` (the finger gap, m, at the 2F-85's force limit), only while parked;
    - ``joint_velocity``: ``std_msgs/Float64MultiArray`` (rad/s; zeros while driving: the arm stays stowed);
    - ``cmd_vel``: ``geometry_msgs/Twist`` (zeros while parked: the base stays put).

    Args:
        command: the stage's action through the command filter (MobilePick's: twist, joint velocities, gripper,
            park).
        parked: MobilePick's parking mode as the robot last reported it.
        joint_count: MobilePick's arm joints; None for a base stage.
    """
    from mobimanip import robot_model
    from mobimanip.envs.mobile_pick import ARM_ACTION, BASE_ACTION
    from mobimanip.envs.track_grasp import finger_gap_for
    from mobimanip.robot_io import ros_messages as msgs

    command = np.asarray(command, float)
    if joint_count is None:
        return {"cmd_vel": msgs.twist(float(command[0]), float(command[1]))}
    park, arm = float(command[-1]), command[ARM_ACTION]  # the joint velocities, then the gripper
    messages: dict[str, dict[str, Any]] = {}
    if (park > 0.5 and not parked) or (park < -0.5 and parked):
        messages["park"] = msgs.boolean(park > 0.5)
    if parked:
        messages["gripper"] = msgs.gripper_command(finger_gap_for(arm[-1]), robot_model.GRIPPER_FORCE_LIMIT)
    messages["joint_velocity"] = msgs.float64_array(arm[:-1] if parked else np.zeros(joint_count))
    v, w = (0.0, 0.0) if parked else (float(c) for c in command[BASE_ACTION])
    messages["cmd_vel"] = msgs.twist(v, w)
    return messages


__all__ = ["ARM_KEYS", "ArmSettings", "arm_observation", "joint_state_message", "robot_arm_settings", "robot_commands"]
