"""Bags (``rosbags``, ROS 1 ``.bag`` and ROS 2 folders): simulated episodes recorded as a robot would log them, and
``RosbagBackend``, which replays a bag's observations through a localizer or a policy offline.

A recorded base-stage episode holds, on the profile's topics, the odometry, the reflector centres and the scan of
every step (stamped with the step's time), the command sent after each, and the operator's task inputs in the map
frame: Localization's ``initial_pose`` as ``/initialpose`` (``geometry_msgs/PoseWithCovarianceStamped``, as RViz
sends it) and ``target`` as ``/move_base_simple/goal`` (``geometry_msgs/PoseStamped``); Approach's ``goal`` there
too, and its ``start_prior`` box as the rectangle ``/start_prior`` (``geometry_msgs/PolygonStamped``, corners
counter-clockwise from the lower left). A JSON file beside the bag says what made it (env
id and kwargs, seed, policy, commit) and where the prior-knowledge files are (copied beside it).

Replayed, the bag gives back the episode's observations exactly (the scan's ranges are float32 in the message
as in the env, the rest round to the same float32 values), so a policy or localizer fed from it computes what it
computed in the simulator, bit for bit.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import fields as dataclass_fields
from dataclasses import is_dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from mobimanip.geometry import yaw_from_quaternion, yaw_quaternion
from mobimanip.robot_io import ros_messages as msgs
from mobimanip.robot_io.backend import Backend, StepOutcome
from mobimanip.robot_io.profile import BASE_TOPICS
from mobimanip.robot_io.sim import stage_limits

#: The topics of the operator's task inputs and their types (``goal`` and ``target`` share RViz's goal topic: a
#: stage has one or the other).
TASK_TOPICS = {"initial_pose": ("/initialpose", "geometry_msgs/PoseWithCovarianceStamped"),
               "target": ("/move_base_simple/goal", "geometry_msgs/PoseStamped"),
               "goal": ("/move_base_simple/goal", "geometry_msgs/PoseStamped"),
               "start_prior": ("/start_prior", "geometry_msgs/PolygonStamped")}
#: The observation keys a bag carries: the sensors', and each base stage's task inputs.
SENSED_KEYS = ("lidar", "reflectors", "reflector_mask", "odometry")
STAGE_TASKS = ({"initial_pose", "target"}, {"goal", "start_prior"})
#: Bag formats: ROS 1 (one ``.bag`` file) and ROS 2 (a folder, sqlite3 storage).
FORMATS = ("ros1", "ros2")
#: Offsets of the messages within a step, ns (the order a robot's log would have: sensors, then the command).
_ORDER_NS = {"odom": 0, "reflectors": 1_000, "scan": 2_000, "cmd_vel": 3_000}


def _typestore(ros_version: int) -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS1_NOETIC if ros_version == 1 else Stores.ROS2_HUMBLE)


def _msgtype(name: str) -> str:
    """``sensor_msgs/LaserScan`` -> rosbags' ``sensor_msgs/msg/LaserScan``."""
    package, _, message = name.partition("/")
    return name if "/msg/" in name else f"{package}/msg/{message}"


def to_typed(doc: Mapping[str, Any], msgtype: str, store: Any) -> Any:
    """A rosbridge-style dict as rosbags' message object of ``msgtype`` (fields the type lacks are left out)."""
    from rosbags.typesys.base import Nodetype

    if msgtype == "builtin_interfaces/msg/Time":
        return store.types[msgtype](sec=int(doc.get("secs", doc.get("sec", 0))),
                                    nanosec=int(doc.get("nsecs", doc.get("nanosec", 0))))
    values = {}
    for name, (kind, detail) in store.fielddefs[msgtype][1]:
        value = doc[name]
        if kind == Nodetype.NAME:
            values[name] = to_typed(value, detail, store)
        elif kind in (Nodetype.ARRAY, Nodetype.SEQUENCE):
            element = detail[0]
            if element[0] == Nodetype.BASE and element[1][0] != "string":
                values[name] = np.asarray(value, dtype=np.dtype(element[1][0]))
            elif element[0] == Nodetype.NAME:
                values[name] = [to_typed(v, element[1], store) for v in value]
            else:
                values[name] = list(value)
        else:
            values[name] = value
    return store.types[msgtype](**values)


def from_typed(message: Any) -> Any:
    """rosbags' message object as a rosbridge-style dict (a ROS 1 stamp's ``secs``/``nsecs``)."""
    if type(message).__name__ == "builtin_interfaces__msg__Time" or getattr(message, "__msgtype__", "") == \
            "builtin_interfaces/msg/Time":
        return {"secs": int(message.sec), "nsecs": int(message.nanosec)}
    if is_dataclass(message):
        return {f.name: from_typed(getattr(message, f.name)) for f in dataclass_fields(message)
                if f.name != "__msgtype__"}
    if isinstance(message, np.ndarray):
        return message.tolist() if message.dtype.kind != "f" else message
    if isinstance(message, list):
        return [from_typed(m) for m in message]
    return message


def _pose_doc(pose: np.ndarray, stamp_s: float, frame: str, ros_version: int, covariance: bool) -> dict[str, Any]:
    x, y, theta = (float(v) for v in pose)
    qx, qy, qz, qw = yaw_quaternion(theta)
    inner = {"position": {"x": x, "y": y, "z": 0.0}, "orientation": {"x": qx, "y": qy, "z": qz, "w": qw}}
    body = {"pose": inner, "covariance": [0.0] * 36} if covariance else inner
    return {"header": msgs.header(stamp_s, frame, ros_version), "pose": body}


def _box_doc(box: np.ndarray, frame: str, ros_version: int) -> dict[str, Any]:
    x0, y0, x1, y1 = (float(v) for v in box)
    corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
    return {"header": msgs.header(0.0, frame, ros_version),
            "polygon": {"points": [{"x": x, "y": y, "z": 0.0} for x, y in corners]}}


def _box_from_doc(doc: Mapping[str, Any]) -> np.ndarray:
    points = np.array([[p["x"], p["y"]] for p in doc["polygon"]["points"]], np.float32)
    return np.array([*points.min(axis=0), *points.max(axis=0)], np.float32)


def _pose_from_doc(doc: Mapping[str, Any]) -> np.ndarray:
    pose = doc["pose"]["pose"] if "covariance" in doc["pose"] else doc["pose"]
    q = pose["orientation"]
    yaw = yaw_from_quaternion([q["x"], q["y"], q["z"], q["w"]])
    return np.array([pose["position"]["x"], pose["position"]["y"], yaw], np.float32)


class BagWriter:
    """Writes one base-stage episode to a bag (:func:`record_bag` drives it)."""

    def __init__(self, path: Path, fmt: str, control_dt: float, lidar: Any, frames: Mapping[str, str]) -> None:
        if fmt not in FORMATS:
            raise ValueError(f"bag format must be one of {FORMATS}, got {fmt!r}")
        self.ros_version = 1 if fmt == "ros1" else 2
        self.store = _typestore(self.ros_version)
        if fmt == "ros1":
            from rosbags.rosbag1 import Writer

            self.writer = Writer(path)
        else:
            from rosbags.rosbag2 import Writer

            self.writer = Writer(path, version=8)
        self.writer.open()
        self.control_dt, self.lidar, self.frames = control_dt, lidar, dict(frames)
        self.connections = {role: self.writer.add_connection(name, _msgtype(kind), typestore=self.store)
                            for role, (name, kind) in BASE_TOPICS.items()}
        self.connections["goal_topic"] = self.writer.add_connection(*_task_connection("goal"), typestore=self.store)
        for role in ("initial_pose", "start_prior"):
            self.connections[role] = self.writer.add_connection(*_task_connection(role), typestore=self.store)

    def _write(self, role: str, doc: Mapping[str, Any], step: int, offset_ns: int = 0) -> None:
        msgtype = self.connections[role].msgtype
        message = to_typed(doc, msgtype, self.store)
        data = (self.store.serialize_ros1(message, msgtype) if self.ros_version == 1
                else self.store.serialize_cdr(message, msgtype))
        self.writer.write(self.connections[role], round(step * self.control_dt * 1e9) + offset_ns, data)

    def task(self, observation: Mapping[str, np.ndarray]) -> None:
        """The operator's inputs of the episode (map frame), before its first scan."""
        v, frame = self.ros_version, "map"
        if "initial_pose" in observation:
            self._write("initial_pose", _pose_doc(observation["initial_pose"], 0.0, frame, v, covariance=True), 0)
        if "start_prior" in observation:
            self._write("start_prior", _box_doc(observation["start_prior"], frame, v), 0)
        goal = observation["target"] if "target" in observation else observation["goal"]
        self._write("goal_topic", _pose_doc(goal, 0.0, frame, v, covariance=False), 0)

    def observation(self, observation: Mapping[str, np.ndarray], twist: np.ndarray, step: int) -> None:
        stamp, v, f, lidar = step * self.control_dt, self.ros_version, self.frames, self.lidar
        self._write("odom", msgs.odometry(observation["odometry"], twist, stamp, f["odom"], f["base"], v), step,
                    _ORDER_NS["odom"])
        self._write("reflectors", msgs.reflector_poses(observation["reflectors"], observation["reflector_mask"],
                                                       stamp, f["laser"], v), step, _ORDER_NS["reflectors"])
        scan = msgs.laser_scan(observation["lidar"], lidar.angle_min, lidar.angle_increment, lidar.range_min,
                               lidar.range_max, lidar.scan_time, stamp, f["laser"], v)
        scan["ranges"] = np.asarray(observation["lidar"], np.float32)  # float32 on the wire as in the env
        self._write("scan", scan, step, _ORDER_NS["scan"])

    def command(self, command: np.ndarray, step: int) -> None:
        self._write("cmd_vel", msgs.twist(float(command[0]), float(command[1])), step, _ORDER_NS["cmd_vel"])

    def close(self) -> None:
        self.writer.close()


def _task_connection(role: str) -> tuple[str, str]:
    name, kind = TASK_TOPICS[role]
    return name, _msgtype(kind)


def check_bag_stage(env_id: str, keys: set[str]) -> set[str]:
    """The task keys of a stage a bag can carry (Localization's or Approach's); raises ValueError otherwise."""
    for task in STAGE_TASKS:
        if keys == set(SENSED_KEYS) | task:
            return task
    raise ValueError(f"a bag carries a base stage's observations ({list(SENSED_KEYS)} with Localization's "
                     f"initial_pose and target or Approach's goal and start_prior); {env_id} has {sorted(keys)}")


def bag_path(folder: str | Path, env_id: str, policy: str, seed: int, fmt: str) -> Path:
    """Where ``mobimanip record --format`` (:func:`mobimanip.training.record_bag.record_bag`) puts an episode:
    ``<folder>/<Env-vN>_<policy>_seed<k>.bag`` (ROS 2: a folder)."""
    name = f"{env_id.split('/')[-1]}_{Path(policy).stem}_seed{seed}"
    return Path(folder) / (f"{name}.bag" if fmt == "ros1" else name)


class RosbagBackend(Backend):
    """A recorded base-stage episode as the robot: each :meth:`observe` hands out the next scan's observation (with
    the latest odometry and reflectors before it); :meth:`apply` keeps the command (``commands``) for comparison
    with the bag's own (``recorded_commands``). The episode is truncated at the bag's last scan.

    Args:
        path: the bag (a ``.bag`` file or a ROS 2 bag folder) with its JSON file beside it
            (:func:`mobimanip.training.record_bag.record_bag`).
    """

    def __init__(self, path: str | Path) -> None:
        from rosbags.highlevel import AnyReader

        self.path = Path(path)
        meta_path = Path(f"{self.path}.json")
        if not self.path.exists() or not meta_path.is_file():
            raise FileNotFoundError(f"no bag with its record at {self.path} (and {meta_path})")
        self.meta = json.loads(meta_path.read_text())
        self.env_id = str(self.meta["env_id"])
        stage = gym.make(self.env_id, **self.meta.get("env_kwargs", {}))
        try:
            self.observation_space, self.action_space = stage.observation_space, stage.action_space
            self.control_dt = float(stage.unwrapped.control_dt)
            self.limits = stage_limits(stage)
            num_beams, range_max = stage.unwrapped.lidar_info().num_beams, stage.unwrapped.lidar_info().range_max
        finally:
            stage.close()
        self.settings: dict[str, Any] = {}
        prior_dir = self.path.parent / f"{self.path.name}.prior"
        from mobimanip import robot_model

        self.prior = {"robot_urdf": robot_model.ROBOT_URDF,
                      **{k: prior_dir / v for k, v in self.meta.get("prior", {}).items()}}
        max_returns = int(self.observation_space["reflectors"].shape[0])
        task_keys = check_bag_stage(self.env_id, set(self.observation_space.spaces))
        goal_key = "target" if "target" in task_keys else "goal"
        names = {name: role for role, (name, _) in BASE_TOPICS.items()}
        names.update({TASK_TOPICS[key][0]: key for key in task_keys})
        self.task: dict[str, np.ndarray] = {}
        self.recorded_commands: list[np.ndarray] = []
        self._observations: list[dict[str, np.ndarray]] = []
        latest: dict[str, Any] = {}
        store = _typestore(1 if self.meta.get("format", "ros1") == "ros1" else 2)
        with AnyReader([self.path], default_typestore=store) as reader:
            for connection, _, raw in reader.messages():
                role = names.get(connection.topic)
                if role is None:
                    continue
                doc = from_typed(reader.deserialize(raw, connection.msgtype))
                if role == "start_prior":
                    self.task[role] = _box_from_doc(doc)
                elif role in (goal_key, "initial_pose"):
                    self.task[role] = _pose_from_doc(doc)
                elif role == "cmd_vel":
                    self.recorded_commands.append(msgs.twist_command(doc))
                elif role == "odom":
                    latest["odometry"] = msgs.odometry_pose(doc)
                elif role == "reflectors":
                    latest["reflectors"], latest["reflector_mask"] = msgs.reflector_returns(doc, max_returns)
                else:
                    doc["ranges"] = np.asarray(doc["ranges"], float).tolist()
                    self._observations.append({"lidar": msgs.scan_ranges(doc, num_beams, range_max),
                                               **{k: v.copy() for k, v in latest.items()}})
        if not self._observations:
            raise ValueError(f"{self.path} holds no scan on {BASE_TOPICS['scan'][0]}")
        self._next = 0
        self.commands: list[np.ndarray] = []

    def _observation(self, k: int) -> dict[str, np.ndarray]:
        obs = {**self._observations[k], **self.task}
        return {key: obs[key].copy() for key in self.observation_space.spaces}

    def start_episode(self, seed: int | None = None, options: dict[str, Any] | None = None
                      ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        self._next, self.commands = 1, []
        return self._observation(0), {}

    def apply(self, command: np.ndarray) -> None:
        self.commands.append(np.asarray(command, float).copy())

    def observe(self) -> dict[str, np.ndarray]:
        if self._next >= len(self._observations):
            raise EOFError(f"{self.path} has no scan after its {len(self._observations)}th")
        self._next += 1
        return self._observation(self._next - 1)

    def outcome(self) -> StepOutcome:
        return StepOutcome(truncated=self._next >= len(self._observations))

    def stop(self) -> None:
        """A bag moves nothing."""

    def prior_knowledge(self) -> dict[str, Path]:
        return dict(self.prior)


__all__ = ["FORMATS", "SENSED_KEYS", "STAGE_TASKS", "TASK_TOPICS", "BagWriter", "RosbagBackend", "bag_path",
           "check_bag_stage", "from_typed", "to_typed"]
