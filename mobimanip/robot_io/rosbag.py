"""Bags (``rosbags``, ROS 1 ``.bag`` and ROS 2 folders): simulated episodes recorded as a robot would log them, and
``RosbagBackend``, which replays a bag's observations through a localizer or a policy offline.

A recorded base-stage episode holds, on the profile's topics, the odometry, the reflector centres and the scan of
every step (stamped with the step's time), the command sent after each, and the operator's task inputs in the map
frame: Localization's ``initial_pose`` as ``/initialpose`` (``geometry_msgs/PoseWithCovarianceStamped``, as RViz
sends it) and ``target`` as ``/move_base_simple/goal`` (``geometry_msgs/PoseStamped``); Approach's ``goal`` there
too, and its ``start_prior`` box as the rectangle ``/start_prior`` (``geometry_msgs/PolygonStamped``, corners
counter-clockwise from the lower left). A JSON file beside the bag says what made it (env
id and kwargs, seed, policy, commit) and where the prior-knowledge files are (copied beside it).

A MobilePick episode adds what a robot's arm logs: the parking mode (``std_msgs/Bool``), the joint states
(``sensor_msgs/JointState``, the finger gap as one more joint) at every step, the wrist camera's colour (``rgb8``) and
aligned depth (``32FC1``) ``sensor_msgs/Image`` while parked (driving, the arm is stowed and its view unused), and
the arm's commands as a robot receives them (:func:`~mobimanip.robot_io.pick_io.robot_commands`: joint velocities,
the gripper, park requests); its docking target is a pose of its own on ``/docking_target`` (RViz's goal topic
carries the navigation goal), and the object the operator named is in the JSON file. Replayed, the ``detection``
row is computed again by the env's detector from the logged frames, as a robot backend computes it.

Replayed, the bag gives back the episode's observations exactly (the scan's ranges are float32 in the message
as in the env, the rest round to the same float32 values), so a policy or localizer fed from it computes what it
computed in the simulator, bit for bit.
"""

from __future__ import annotations

import json
import math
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
from mobimanip.robot_io.pick_io import (
    ARM_KEYS,
    arm_observation,
    joint_state_message,
    robot_arm_settings,
    robot_commands,
)
from mobimanip.robot_io.profile import ARM_TOPICS, BASE_TOPICS, TOPICS
from mobimanip.robot_io.sim import stage_limits

#: The topics of the operator's task inputs and their types (``goal`` and ``target`` share RViz's goal topic: a
#: stage has one or the other).
TASK_TOPICS = {"initial_pose": ("/initialpose", "geometry_msgs/PoseWithCovarianceStamped"),
               "target": ("/move_base_simple/goal", "geometry_msgs/PoseStamped"),
               "goal": ("/move_base_simple/goal", "geometry_msgs/PoseStamped"),
               "start_prior": ("/start_prior", "geometry_msgs/PolygonStamped")}
#: MobilePick's docking target (its navigation ``goal`` is on RViz's goal topic).
DOCKING_TARGET_TOPIC = ("/docking_target", "geometry_msgs/PoseStamped")
#: The observation keys a bag carries: the sensors', and each stage's task inputs (Localization's, Approach's,
#: MobilePick's, which also has the arm's :data:`~mobimanip.robot_io.pick_io.ARM_KEYS`).
SENSED_KEYS = ("lidar", "reflectors", "reflector_mask", "odometry")
STAGE_TASKS = ({"initial_pose", "target"}, {"goal", "start_prior"}, {"goal", "start_prior", "target"})
#: Bag formats: ROS 1 (one ``.bag`` file) and ROS 2 (a folder, sqlite3 storage).
FORMATS = ("ros1", "ros2")
#: Offsets of the messages within a step, ns (the order a robot's log would have: sensors, the scan closing them,
#: then the commands, the base twist closing them).
_ORDER_NS = {"odom": 0, "reflectors": 1_000, "parked": 1_200, "joint_states": 1_400, "color": 1_600, "depth": 1_800,
             "scan": 2_000, "park": 2_500, "gripper": 2_600, "joint_velocity": 2_700, "cmd_vel": 3_000}
#: The least time between two steps in the log, ns (above the offsets within a step).
MIN_STEP_NS = 10_000
#: The arm's topic roles a MobilePick bag carries (sensors, then commands).
ARM_SENSOR_ROLES = ("parked", "joint_states", "color", "depth")
ARM_COMMAND_ROLES = ("park", "gripper", "joint_velocity")


#: Message types the gripper's driver speaks that rosbags' stores lack (control_msgs is not in ROS's base set).
EXTRA_TYPES = {"control_msgs/msg/GripperCommand": "float64 position\nfloat64 max_effort\n"}


def _typestore(ros_version: int) -> Any:
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC if ros_version == 1 else Stores.ROS2_HUMBLE)
    for name, definition in EXTRA_TYPES.items():
        store.register(get_types_from_msg(definition, name))
    return store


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
    if isinstance(message, np.ndarray):  # an image's uint8[] as bytes, floats as they are, other numbers as lists
        if message.dtype == np.uint8:
            return message.tobytes()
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
    """Writes one episode to a bag (:func:`mobimanip.training.record_bag.record_bag` drives it).

    Args:
        path: the bag to create (a ``.bag`` file, or a ROS 2 folder).
        fmt: ``"ros1"`` or ``"ros2"``.
        lidar: the scanner's geometry (``lidar_info()``).
        frames: ``{"odom", "base", "laser"}`` frame ids, and ``"camera"`` for MobilePick.
        arm_joints: MobilePick's joint names in ``joint_states`` (the six arm joints, then the finger gap); empty
            for a base stage.
    """

    def __init__(self, path: Path, fmt: str, lidar: Any, frames: Mapping[str, str],
                 arm_joints: tuple[str, ...] = ()) -> None:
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
        self.lidar, self.frames = lidar, dict(frames)
        self.arm_joints = tuple(arm_joints)
        self._step_ns: int | None = None  # the log time of the latest step's observation
        topics = {**BASE_TOPICS, **({r: ARM_TOPICS[r] for r in ARM_SENSOR_ROLES + ARM_COMMAND_ROLES}
                                    if self.arm_joints else {})}
        self.connections = {role: self.writer.add_connection(name, _msgtype(kind), typestore=self.store)
                            for role, (name, kind) in topics.items()}
        self.connections["goal_topic"] = self.writer.add_connection(*_task_connection("goal"), typestore=self.store)
        for role in ("initial_pose", "start_prior"):
            self.connections[role] = self.writer.add_connection(*_task_connection(role), typestore=self.store)
        if self.arm_joints:
            self.connections["docking_target"] = self.writer.add_connection(*_task_connection("target", pick=True),
                                                                            typestore=self.store)

    def _write(self, role: str, doc: Mapping[str, Any], time_ns: int) -> None:
        msgtype = self.connections[role].msgtype
        message = to_typed(doc, msgtype, self.store)
        data = (self.store.serialize_ros1(message, msgtype) if self.ros_version == 1
                else self.store.serialize_cdr(message, msgtype))
        self.writer.write(self.connections[role], time_ns, data)

    def _step_time(self, stamp: float) -> tuple[float, int]:
        """A step's ``(header stamp s, log time ns)``: its time, or :data:`MIN_STEP_NS` after the step before when
        it took no time (MobilePick's park), so that the log keeps the steps in order."""
        time_ns = round(stamp * 1e9)
        if self._step_ns is not None and time_ns < self._step_ns + MIN_STEP_NS:
            time_ns = self._step_ns + MIN_STEP_NS
            stamp = time_ns / 1e9
        self._step_ns = time_ns
        return stamp, time_ns

    def task(self, observation: Mapping[str, np.ndarray]) -> None:
        """The operator's inputs of the episode (map frame), before its first scan."""
        v, frame = self.ros_version, "map"
        if "initial_pose" in observation:
            self._write("initial_pose", _pose_doc(observation["initial_pose"], 0.0, frame, v, covariance=True), 0)
        if "start_prior" in observation:
            self._write("start_prior", _box_doc(observation["start_prior"], frame, v), 0)
        if self.arm_joints:
            self._write("docking_target", _pose_doc(observation["target"], 0.0, frame, v, covariance=False), 0)
        goal = observation["goal"] if "goal" in observation else observation["target"]
        self._write("goal_topic", _pose_doc(goal, 0.0, frame, v, covariance=False), 0)

    def observation(self, observation: Mapping[str, np.ndarray], twist: np.ndarray, stamp: float,
                    camera: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        """One step's sensor messages at episode time ``stamp`` (s); MobilePick's also carry the arm's readings and,
        while parked, the ``camera`` frame ``(rgb (h, w, 3) uint8, depth (h, w) float32 m)`` behind the
        observation's detection."""
        v, f, lidar = self.ros_version, self.frames, self.lidar
        stamp, ns = self._step_time(stamp)
        self._write("odom", msgs.odometry(observation["odometry"], twist, stamp, f["odom"], f["base"], v),
                    ns + _ORDER_NS["odom"])
        self._write("reflectors", msgs.reflector_poses(observation["reflectors"], observation["reflector_mask"],
                                                       stamp, f["laser"], v), ns + _ORDER_NS["reflectors"])
        if self.arm_joints:
            self._arm(observation, stamp, ns, camera)
        scan = msgs.laser_scan(observation["lidar"], lidar.angle_min, lidar.angle_increment, lidar.range_min,
                               lidar.range_max, lidar.scan_time, stamp, f["laser"], v)
        scan["ranges"] = np.asarray(observation["lidar"], np.float32)  # float32 on the wire as in the env
        self._write("scan", scan, ns + _ORDER_NS["scan"])

    def _arm(self, observation: Mapping[str, np.ndarray], stamp: float, ns: int,
             camera: tuple[np.ndarray, np.ndarray] | None) -> None:
        v, parked = self.ros_version, bool(observation["parked"][0] > 0.5)
        self._write("parked", msgs.boolean(parked), ns + _ORDER_NS["parked"])
        self._write("joint_states", joint_state_message(observation, self.arm_joints, stamp, v),
                    ns + _ORDER_NS["joint_states"])
        if parked:
            if camera is None:
                raise ValueError("a parked step is logged with the camera frame its detection came from")
            for role, array, encoding in (("color", camera[0], "rgb8"), ("depth", camera[1], "32FC1")):
                image = msgs.image(array, encoding, stamp, self.frames["camera"], v)
                dtype = msgs.IMAGE_ENCODINGS[encoding][0]
                image["data"] = np.frombuffer(np.ascontiguousarray(array, dtype).tobytes(), np.uint8)
                self._write(role, image, ns + _ORDER_NS[role])

    def command(self, command: np.ndarray, parked: bool = False) -> None:
        """The command sent after the latest step's observation, as the robot receives it: the base twist, and
        MobilePick's arm messages (:func:`~mobimanip.robot_io.pick_io.robot_commands`, ``parked`` the mode the
        latest observation reported)."""
        if self._step_ns is None:
            raise RuntimeError("a command is logged after an observation")
        messages = robot_commands(command, parked, len(self.arm_joints) - 1 if self.arm_joints else None)
        for role, message in messages.items():
            self._write(role, message, self._step_ns + _ORDER_NS[role])

    def close(self) -> None:
        self.writer.close()


def _task_connection(role: str, pick: bool = False) -> tuple[str, str]:
    """The topic and (rosbags') type of a task input: MobilePick's docking ``target`` on its own topic
    (:data:`DOCKING_TARGET_TOPIC`), the others as :data:`TASK_TOPICS` has them."""
    name, kind = DOCKING_TARGET_TOPIC if pick and role == "target" else TASK_TOPICS[role]
    return name, _msgtype(kind)


def check_bag_stage(env_id: str, keys: set[str]) -> set[str]:
    """The task keys of a stage a bag can carry (Localization's, Approach's or MobilePick's); raises ValueError
    otherwise."""
    arm = set(ARM_KEYS) if "parked" in keys else set()
    for task in STAGE_TASKS:
        if keys == set(SENSED_KEYS) | task | arm and bool(arm) == (task == STAGE_TASKS[2]):
            return task
    raise ValueError(f"a bag carries a base stage's observations ({list(SENSED_KEYS)} with Localization's "
                     f"initial_pose and target or Approach's goal and start_prior) or MobilePick's (Approach's with "
                     f"the docking target and {list(ARM_KEYS)}); {env_id} has {sorted(keys)}")


def bag_path(folder: str | Path, env_id: str, policy: str, seed: int, fmt: str) -> Path:
    """Where ``mobimanip record --format`` (:func:`mobimanip.training.record_bag.record_bag`) puts an episode:
    ``<folder>/<Env-vN>_<policy>_seed<k>.bag`` (ROS 2: a folder)."""
    name = f"{env_id.split('/')[-1]}_{Path(policy).stem}_seed{seed}"
    return Path(folder) / (f"{name}.bag" if fmt == "ros1" else name)


class RosbagBackend(Backend):
    """A recorded episode as the robot: each :meth:`observe` hands out the next scan's observation (with the latest
    odometry and reflectors before it, and MobilePick's latest arm readings and camera frame); :meth:`apply` keeps
    the command (``commands``) and the messages a robot would have received for it (``sent_messages``), for
    comparison with the bag's own (``recorded_commands``: what ``/cmd_vel`` carries; ``recorded_messages``). The
    episode is truncated at the bag's last scan.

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
        self.settings: dict[str, Any] = {}
        stage = gym.make(self.env_id, **self.meta.get("env_kwargs", {}))
        try:
            self.observation_space, self.action_space = stage.observation_space, stage.action_space
            self.control_dt = float(stage.unwrapped.control_dt)
            self.limits = stage_limits(stage)
            num_beams, range_max = stage.unwrapped.lidar_info().num_beams, stage.unwrapped.lidar_info().range_max
            self.layout = getattr(stage.unwrapped, "layout", None)  # MobilePick's: the arm too
            if self.layout is not None:
                arm = robot_arm_settings(stage.unwrapped, self.env_id)
                self.detector, self.camera_size = arm.detector, arm.camera_size
        finally:
            stage.close()
        prior_dir = self.path.parent / f"{self.path.name}.prior"
        from mobimanip import robot_model

        self.prior = {"robot_urdf": robot_model.ROBOT_URDF,
                      **{k: prior_dir / v for k, v in self.meta.get("prior", {}).items()}}
        if self.layout is not None:
            from mobimanip.envs.mobile_pick import stage_view

            missing = [key for key in ("target_object", "arm_joints") if key not in self.meta]
            if missing:
                raise ValueError(f"{meta_path} records a MobilePick episode without {missing} (the object the "
                                 f"operator named, the joint names of /joint_states): record it with mobimanip record")
            self.target_object = str(self.meta["target_object"])
            self.settings["stage_env"] = lambda name: stage_view(self.layout, name, self.observation_space,
                                                                 self.action_space, self.prior)
        self.max_returns = int(self.observation_space["reflectors"].shape[0])
        self.num_beams, self.range_max = num_beams, range_max
        self._read(AnyReader)
        self._next = 0
        self.commands: list[np.ndarray] = []
        self.sent_messages: list[dict[str, Any]] = []

    def _read(self, reader_type: Any) -> None:
        """Every scan's observation, the task inputs and each step's command messages, in the bag's order."""
        task_keys = check_bag_stage(self.env_id, set(self.observation_space.spaces))
        arm = self.layout is not None
        names = {TOPICS[role][0]: role for role in (*BASE_TOPICS, *((*ARM_SENSOR_ROLES, *ARM_COMMAND_ROLES)
                                                                    if arm else ()))}
        names.update({_task_connection(key, arm)[0]: key for key in task_keys})
        self.task: dict[str, np.ndarray] = {}
        self.recorded_commands: list[np.ndarray] = []
        self.recorded_messages: list[dict[str, Any]] = []
        self._observations: list[dict[str, np.ndarray]] = []
        self._times: list[float] = []  # each scan's stamp: the episode's clock, s
        latest: dict[str, Any] = {}
        pending: dict[str, Any] = {}
        store = _typestore(1 if self.meta.get("format", "ros1") == "ros1" else 2)
        with reader_type([self.path], default_typestore=store) as reader:
            for connection, _, raw in reader.messages():
                role = names.get(connection.topic)
                if role is None:
                    continue
                doc = from_typed(reader.deserialize(raw, connection.msgtype))
                if role == "start_prior":
                    self.task[role] = _box_from_doc(doc)
                elif role in ("goal", "target", "initial_pose"):
                    self.task[role] = _pose_from_doc(doc)
                elif role in ARM_COMMAND_ROLES:
                    pending[role] = doc
                elif role == "cmd_vel":  # the twist closes a step's command
                    self.recorded_commands.append(msgs.twist_command(doc))
                    self.recorded_messages.append({**pending, role: doc})
                    pending = {}
                elif role == "odom":
                    latest["odometry"] = msgs.odometry_pose(doc)
                elif role == "reflectors":
                    latest["reflectors"], latest["reflector_mask"] = msgs.reflector_returns(doc, self.max_returns)
                elif role == "scan":
                    doc["ranges"] = np.asarray(doc["ranges"], float).tolist()
                    self._times.append(msgs.stamp_seconds(doc, "scan"))
                    observation = {"lidar": msgs.scan_ranges(doc, self.num_beams, self.range_max),
                                   **{k: v.copy() for k, v in latest.items() if k in SENSED_KEYS}}
                    if arm:
                        observation.update(self._arm_entries(latest))
                    self._observations.append(observation)
                else:
                    latest[role] = self._arm_reading(role, doc)
        if not self._observations:
            raise ValueError(f"{self.path} holds no scan on {BASE_TOPICS['scan'][0]}")

    def _arm_reading(self, role: str, doc: dict[str, Any]) -> Any:
        if role == "parked":
            return msgs.boolean_value(doc)
        if role == "joint_states":
            doc.update({key: list(np.asarray(doc[key], float)) for key in ("position", "velocity")})
            return msgs.joint_readings(doc, self.meta["arm_joints"])
        return msgs.image_array(doc, self.camera_size, role)

    def _arm_entries(self, latest: Mapping[str, Any]) -> dict[str, np.ndarray]:
        """MobilePick's arm entries at a scan: the detection computed from the latest frame while parked."""
        parked = bool(latest["parked"])
        frame = (latest["color"], latest["depth"]) if parked else None
        return arm_observation(self.observation_space, latest["joint_states"], parked, frame, self.detector,
                               self.target_object)

    def _observation(self, k: int) -> dict[str, np.ndarray]:
        obs = {**self._observations[k], **self.task}
        return {key: obs[key].copy() for key in self.observation_space.spaces}

    def start_episode(self, seed: int | None = None, options: dict[str, Any] | None = None
                      ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        self._next, self.commands, self.sent_messages = 1, [], []
        return self._observation(0), {}

    def apply(self, command: np.ndarray) -> None:
        command = np.asarray(command, float).copy()
        self.commands.append(command)
        if self.layout is None:
            self.sent_messages.append(robot_commands(command))
        else:
            parked = bool(self._observations[self._next - 1]["parked"][0] > 0.5)
            self.sent_messages.append(robot_commands(command, parked, len(self.meta["arm_joints"]) - 1))

    def observe(self) -> dict[str, np.ndarray]:
        if self._next >= len(self._observations):
            raise EOFError(f"{self.path} has no scan after its {len(self._observations)}th")
        self._next += 1
        return self._observation(self._next - 1)

    def outcome(self) -> StepOutcome:
        """Truncated at the bag's last scan; ``info["time"]``: the latest scan's stamp (the episode's clock, s)."""
        return StepOutcome(truncated=self._next >= len(self._observations), info={"time": self._times[self._next - 1]})

    def command_max_difference(self) -> float:
        """The largest difference between a number the replayed policy sent and the bag's (inf where a step's
        messages differ in kind or the replay sent more steps than the bag holds)."""
        worst = 0.0
        for sent, recorded in zip(self.sent_messages, self.recorded_messages, strict=False):
            if sent.keys() != recorded.keys():
                return math.inf
            a, b = _numbers(sent), _numbers(recorded)
            if len(a) != len(b):
                return math.inf
            worst = max(worst, float(np.max(np.abs(np.subtract(a, b)), initial=0.0)))
        return worst if len(self.sent_messages) <= len(self.recorded_messages) else math.inf

    def stop(self) -> None:
        """A bag moves nothing."""

    def prior_knowledge(self) -> dict[str, Path]:
        return dict(self.prior)


def _numbers(doc: Any) -> list[float]:
    """Every number of a message dict, in field order (bools as 0/1)."""
    if isinstance(doc, Mapping):
        return [x for value in doc.values() for x in _numbers(value)]
    if isinstance(doc, (list, tuple, np.ndarray)):
        return [x for value in doc for x in _numbers(value)]
    return [float(doc)] if isinstance(doc, (int, float, bool, np.number)) else []


__all__ = ["ARM_COMMAND_ROLES", "ARM_SENSOR_ROLES", "DOCKING_TARGET_TOPIC", "FORMATS", "SENSED_KEYS", "STAGE_TASKS",
           "TASK_TOPICS", "BagWriter", "RosbagBackend", "bag_path", "check_bag_stage", "from_typed", "to_typed"]
