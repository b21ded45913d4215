"""The robot profile (``--profile robot.yml``): where the rosbridge server is, how to authenticate, the topics and
frames, the files a policy loads, and tighter command limits. ``configs/robot/example_robot.yml`` documents
every key.

The backend only connects out, to the host named here, and never listens on a port. A secret for rosbridge's
authentication is read from a file or an environment variable, never from the command line or the profile
itself, and never logged.
"""

from __future__ import annotations

import importlib.resources
import os
import warnings
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from mobimanip import robot_model
from mobimanip.yaml_files import read_yaml_mapping

#: The topics of a base stage and their default names and types (ROS 1 names; ROS 2 the same with ``/msg/``).
BASE_TOPICS = {
    "cmd_vel": ("/cmd_vel", "geometry_msgs/Twist"),
    "odom": ("/odom", "nav_msgs/Odometry"),
    "scan": ("/scan", "sensor_msgs/LaserScan"),
    "reflectors": ("/nav350/reflectors", "geometry_msgs/PoseArray"),
}

#: The topics of the arm stage (MobilePick's desk part): joint states, the UR driver's joint-velocity command, the
#: gripper, the wrist camera's colour and aligned depth images, and the base's parking mode (``park`` commands it,
#: ``parked`` reports it: the arm acts only while the base is parked).
ARM_TOPICS = {
    "joint_states": ("/joint_states", "sensor_msgs/JointState"),
    "joint_velocity": ("/joint_group_vel_controller/command", "std_msgs/Float64MultiArray"),
    "gripper": ("/gripper/command", "control_msgs/GripperCommand"),
    "color": ("/camera/color/image_raw", "sensor_msgs/Image"),
    "depth": ("/camera/aligned_depth_to_color/image_raw", "sensor_msgs/Image"),
    "park": ("/mobimanip/park", "std_msgs/Bool"),
    "parked": ("/mobimanip/parked", "std_msgs/Bool"),
}

#: Every topic role a profile may name.
TOPICS = {**BASE_TOPICS, **ARM_TOPICS}

#: The example profile shipped with the package.
EXAMPLE_PROFILE = ("configs", "robot", "example_robot.yml")


@dataclass(frozen=True)
class TopicSpec:
    """A topic: its name and message type (``sensor_msgs/LaserScan``)."""

    name: str
    type: str


@dataclass(frozen=True)
class RobotProfile:
    """How to reach and drive one robot.

    Attributes:
        host: the rosbridge server's host (the robot).
        port: its port.
        secure: ``wss://`` instead of ``ws://``.
        secret_file: a file holding the rosbridge authentication secret (rosauth), or None.
        secret_env: an environment variable holding it, or None.
        ros_version: 1 or 2 (the header fields and message type names differ).
        topics: ``{role: TopicSpec}`` for the roles of :data:`BASE_TOPICS` and, for the arm, :data:`ARM_TOPICS`.
        base_frame: the robot's base frame (``child_frame_id`` of the odometry).
        odom_frame: the odometry frame.
        laser_frame: the scanner frame (the scan's and the reflectors' ``frame_id``).
        camera_frame: the wrist camera's colour optical frame (the images' ``frame_id``; the depth is aligned to it).
        arm_joints: the UR5e's joint names in ``joint_states``, base to wrist (the order of the joint-velocity
            command).
        gripper_joint: the ``joint_states`` entry whose position is the gripper's finger gap, m.
        prior: the files a policy loads, ``{"map_yaml", "landmarks", "robot_urdf", "lidar", ...}`` (paths relative
            to the profile), as an env's ``prior_knowledge()``.
        max_linear_speed: tighter than the stage's, m/s (None: the stage's).
        max_angular_speed: rad/s (None: the stage's).
        watchdog_timeout: seconds without an observation before the robot is stopped.
        connect_timeout: seconds to wait for the connection and for the first message of each topic.
    """

    host: str
    port: int = 9090
    secure: bool = False
    secret_file: str | None = None
    secret_env: str | None = None
    ros_version: int = 1
    topics: dict[str, TopicSpec] = field(default_factory=lambda: {k: TopicSpec(*v) for k, v in TOPICS.items()})
    base_frame: str = "base_link"
    odom_frame: str = "odom"
    laser_frame: str = "laser"
    camera_frame: str = "camera_color_optical_frame"
    arm_joints: tuple[str, ...] = robot_model.ARM_JOINTS
    gripper_joint: str = "finger_gap"
    prior: dict[str, Path] = field(default_factory=dict)
    max_linear_speed: float | None = None
    max_angular_speed: float | None = None
    watchdog_timeout: float = 0.2
    connect_timeout: float = 5.0

    def __post_init__(self) -> None:
        if not isinstance(self.host, str) or not self.host:
            raise ValueError(f"profile: host must be a host name or address, got {self.host!r}")
        if not isinstance(self.port, int) or not 0 < self.port < 65536:
            raise ValueError(f"profile: port must be an integer in 1-65535, got {self.port!r}")
        if self.ros_version not in (1, 2):
            raise ValueError(f"profile: ros_version must be 1 or 2, got {self.ros_version!r}")
        missing = sorted(set(BASE_TOPICS) - set(self.topics))
        if missing:
            raise ValueError(f"profile: topics lacks {missing} (roles: {sorted(BASE_TOPICS)})")
        if len(self.arm_joints) != len(robot_model.ARM_JOINTS) or not all(isinstance(n, str) for n in self.arm_joints):
            raise ValueError(f"profile: arm_joints must name the arm's {len(robot_model.ARM_JOINTS)} joints, base to "
                             f"wrist, got {self.arm_joints!r}")
        for name in ("watchdog_timeout", "connect_timeout", "max_linear_speed", "max_angular_speed"):
            value = getattr(self, name)
            if value is not None and not (isinstance(value, (int, float)) and value > 0):
                raise ValueError(f"profile: {name} must be a positive number, got {value!r}")

    @property
    def url(self) -> str:
        return f"{'wss' if self.secure else 'ws'}://{self.host}:{self.port}"

    def secret(self) -> str | None:
        """The authentication secret from ``secret_file`` or ``secret_env`` (None: no authentication).

        Raises:
            FileNotFoundError: for a ``secret_file`` that does not exist.
            KeyError: for a ``secret_env`` that is not set.
        """
        if self.secret_file is not None:
            path = Path(self.secret_file).expanduser()
            if not path.is_file():
                raise FileNotFoundError(f"profile: secret_file {path} not found")
            return path.read_text().strip()
        if self.secret_env is not None:
            if self.secret_env not in os.environ:
                raise KeyError(f"profile: the environment variable {self.secret_env} (secret_env) is not set")
            return os.environ[self.secret_env]
        return None

    def warn_if_open(self) -> None:
        """Warn when neither ``wss://`` nor authentication guards the connection."""
        if not self.secure and self.secret_file is None and self.secret_env is None:
            warnings.warn(f"the robot profile for {self.host} uses neither wss:// nor rosbridge authentication: "
                          f"anyone on that network can command the robot", stacklevel=2)


def load_profile(path: str | Path) -> RobotProfile:
    """Read a profile YAML (a path, or ``example`` for the shipped example).

    Raises:
        FileNotFoundError: a missing file.
        ValueError: unknown keys (naming them and the known ones), bad values.
    """
    if str(path) == "example":
        with importlib.resources.as_file(importlib.resources.files("mobimanip").joinpath(*EXAMPLE_PROFILE)) as p:
            return load_profile(p)
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"robot profile not found: {path}")
    doc = read_yaml_mapping(path, "robot profile")
    if "secret" in doc or "password" in doc:
        raise ValueError(f"{path}: a secret never goes in the profile; name a secret_file or secret_env")
    known = {f.name for f in fields(RobotProfile)}
    unknown = sorted(set(doc) - known)
    if unknown:
        raise ValueError(f"{path}: unknown profile keys {unknown}; known: {sorted(known)}")
    kwargs: dict[str, Any] = dict(doc)
    topics = {k: TopicSpec(*v) for k, v in TOPICS.items()}
    for role, spec in (doc.get("topics") or {}).items():
        if role not in TOPICS:
            raise ValueError(f"{path}: unknown topic role {role!r}; roles: {sorted(TOPICS)}")
        if not isinstance(spec, dict) or set(spec) - {"name", "type"}:
            raise ValueError(f"{path}: topics.{role} must be a mapping with name and type")
        topics[role] = TopicSpec(str(spec.get("name", topics[role].name)), str(spec.get("type", topics[role].type)))
    kwargs["topics"] = topics
    if "arm_joints" in doc:
        kwargs["arm_joints"] = tuple(doc["arm_joints"])
    kwargs["prior"] = {str(k): (path.parent / str(v)).resolve() for k, v in (doc.get("prior") or {}).items()}
    return RobotProfile(**kwargs)


__all__ = ["ARM_TOPICS", "BASE_TOPICS", "TOPICS", "RobotProfile", "TopicSpec", "load_profile"]
