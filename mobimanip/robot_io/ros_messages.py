"""ROS messages as rosbridge carries them (JSON dicts), to and from a stage's observation and command arrays.

Pure functions, no connection: each checks what it reads and raises :class:`MalformedMessageError` naming the
field, so that a bad message on the wire ends in a stop and a clear error, never in a command. The field sets
are those of the ROS message definitions (ROS 1 and ROS 2 differ only in the header: ``seq`` and the stamp's
``secs``/``nsecs`` against ``sec``/``nanosec``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from mobimanip.geometry import wrap_angle, yaw_from_quaternion, yaw_quaternion

#: Fields of each message type used here (sensor_msgs/LaserScan, geometry_msgs/PoseArray, nav_msgs/Odometry,
#: geometry_msgs/Twist), without the header's own fields.
FIELDS = {
    "sensor_msgs/LaserScan": ("header", "angle_min", "angle_max", "angle_increment", "time_increment", "scan_time",
                              "range_min", "range_max", "ranges", "intensities"),
    "geometry_msgs/PoseArray": ("header", "poses"),
    "nav_msgs/Odometry": ("header", "child_frame_id", "pose", "twist"),
    "geometry_msgs/Twist": ("linear", "angular"),
    "sensor_msgs/JointState": ("header", "name", "position", "velocity", "effort"),
    "sensor_msgs/Image": ("header", "height", "width", "encoding", "is_bigendian", "step", "data"),
    "std_msgs/Float64MultiArray": ("layout", "data"),
    "control_msgs/GripperCommand": ("position", "max_effort"),
    "std_msgs/Bool": ("data",),
}

#: Image encodings read here (REP 118 for depth): the numpy type and channels of each.
IMAGE_ENCODINGS = {"rgb8": (np.dtype(np.uint8), 3), "bgr8": (np.dtype(np.uint8), 3),
                   "32FC1": (np.dtype("<f4"), 1), "16UC1": (np.dtype("<u2"), 1)}


class MalformedMessageError(ValueError):
    """A message that does not hold what its type and the stage promise (the robot is stopped)."""


def _field(msg: Mapping[str, Any], name: str, what: str) -> Any:
    if not isinstance(msg, Mapping) or name not in msg:
        raise MalformedMessageError(f"{what}: no field {name!r}")
    return msg[name]


def _number(value: Any, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise MalformedMessageError(f"{what} is {value!r}; expected a number")
    return float(value)


def _finite(value: Any, what: str) -> float:
    x = _number(value, what)
    if not math.isfinite(x):
        raise MalformedMessageError(f"{what} is {x}; expected a finite number")
    return x


def header(stamp_s: float, frame_id: str, ros_version: int = 1, seq: int = 0) -> dict[str, Any]:
    """A std_msgs/Header at ``stamp_s`` seconds."""
    secs = math.floor(stamp_s)
    nanos = min(round((stamp_s - secs) * 1e9), 999_999_999)
    if ros_version == 2:
        return {"stamp": {"sec": secs, "nanosec": nanos}, "frame_id": frame_id}
    return {"seq": int(seq), "stamp": {"secs": secs, "nsecs": nanos}, "frame_id": frame_id}


def stamp_seconds(msg: Mapping[str, Any], what: str) -> float:
    """The header stamp of ``msg`` in seconds (ROS 1 or ROS 2 fields)."""
    stamp = _field(_field(msg, "header", what), "stamp", f"{what}.header")
    if "secs" in stamp:
        return _finite(stamp["secs"], f"{what} stamp secs") + 1e-9 * _finite(stamp.get("nsecs", 0), f"{what} nsecs")
    return _finite(_field(stamp, "sec", f"{what}.header.stamp"), f"{what} stamp sec") + 1e-9 * _finite(
        stamp.get("nanosec", 0), f"{what} nanosec")


def frame_id(msg: Mapping[str, Any], what: str) -> str:
    return str(_field(_field(msg, "header", what), "frame_id", f"{what}.header"))


# -- the scan --------------------------------------------------------------------------------------------------
def laser_scan(ranges: np.ndarray, angle_min: float, angle_increment: float, range_min: float, range_max: float,
               scan_time: float, stamp_s: float, frame: str, ros_version: int = 1) -> dict[str, Any]:
    """A sensor_msgs/LaserScan of ``ranges`` (m; ``range_max`` where nothing was hit)."""
    n = len(ranges)
    return {"header": header(stamp_s, frame, ros_version), "angle_min": float(angle_min),
            "angle_max": float(angle_min + angle_increment * (n - 1)), "angle_increment": float(angle_increment),
            "time_increment": float(scan_time / n), "scan_time": float(scan_time), "range_min": float(range_min),
            "range_max": float(range_max), "ranges": [float(r) for r in np.asarray(ranges, float)],
            "intensities": []}


def scan_ranges(msg: Mapping[str, Any], num_beams: int, range_max: float) -> np.ndarray:
    """The stage's ``lidar`` observation from a LaserScan: ``(num_beams,)`` float32 m.

    Beams without a hit read ``range_max``, as in the simulated scan: ``+inf`` (REP 117: nothing within range),
    ``-inf`` (too close) and values outside the message's range limits.

    Raises:
        MalformedMessageError: when the beam count differs from the scanner's published geometry, a range is NaN
            (REP 117: an erroneous measurement) or null, or a field is missing or not a number.
    """
    ranges = _field(msg, "ranges", "LaserScan")
    if not isinstance(ranges, Sequence) or isinstance(ranges, (str, bytes)):
        raise MalformedMessageError(f"LaserScan.ranges is {type(ranges).__name__}; expected a list of numbers")
    if len(ranges) != num_beams:
        raise MalformedMessageError(f"LaserScan.ranges has {len(ranges)} beams; the scanner publishes {num_beams} "
                                    f"(prior_knowledge()['lidar'])")
    values = np.array([_number(r, f"LaserScan.ranges[{k}]") for k, r in enumerate(ranges)], float)
    bad = np.flatnonzero(np.isnan(values))
    if len(bad):
        raise MalformedMessageError(f"LaserScan.ranges[{int(bad[0])}] is NaN ({len(bad)} beams): an erroneous "
                                    f"measurement (REP 117)")
    low = _finite(_field(msg, "range_min", "LaserScan"), "LaserScan.range_min")
    high = min(_finite(_field(msg, "range_max", "LaserScan"), "LaserScan.range_max"), range_max)
    values[(values < low) | (values > high)] = range_max  # the infinities too
    return values.astype(np.float32)


# -- reflectors ------------------------------------------------------------------------------------------------
def reflector_poses(returns: np.ndarray, mask: np.ndarray, stamp_s: float, frame: str,
                    ros_version: int = 1) -> dict[str, Any]:
    """A geometry_msgs/PoseArray of the reflector centres in the scanner frame, from ``(range m, bearing rad)``."""
    poses = []
    for (r, b), seen in zip(np.asarray(returns, float), np.asarray(mask), strict=True):
        if seen:
            poses.append({"position": {"x": float(r * math.cos(b)), "y": float(r * math.sin(b)), "z": 0.0},
                          "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}})
    return {"header": header(stamp_s, frame, ros_version), "poses": poses}


def reflector_returns(msg: Mapping[str, Any], max_returns: int) -> tuple[np.ndarray, np.ndarray]:
    """The stage's ``reflectors`` ``(max_returns, 2)`` float32 ``(range m, bearing rad)``, sorted by bearing, and
    ``reflector_mask`` ``(max_returns,)`` int8, from a PoseArray of reflector centres in the scanner frame (the
    NAV350's landmark output). More returns than ``max_returns`` keep the nearest."""
    poses = _field(msg, "poses", "PoseArray")
    if not isinstance(poses, Sequence):
        raise MalformedMessageError("PoseArray.poses is not a list")
    points = np.array([[_finite(_field(_field(p, "position", f"poses[{k}]"), axis, f"poses[{k}].position"),
                                f"PoseArray.poses[{k}].position.{axis}") for axis in ("x", "y")]
                       for k, p in enumerate(poses)], float).reshape(-1, 2)
    ranges, bearings = np.hypot(points[:, 0], points[:, 1]), np.arctan2(points[:, 1], points[:, 0])
    if len(ranges) > max_returns:
        nearest = np.argsort(ranges, kind="stable")[:max_returns]
        ranges, bearings = ranges[nearest], bearings[nearest]
    order = np.argsort(bearings, kind="stable")
    returns = np.zeros((max_returns, 2), np.float32)
    mask = np.zeros(max_returns, np.int8)
    returns[: len(order), 0], returns[: len(order), 1] = ranges[order], bearings[order]
    mask[: len(order)] = 1
    return returns, mask


# -- odometry --------------------------------------------------------------------------------------------------
def odometry(pose: Sequence[float], twist: Sequence[float], stamp_s: float, frame: str, child_frame: str,
             ros_version: int = 1) -> dict[str, Any]:
    """A nav_msgs/Odometry of the planar pose ``(x m, y m, theta rad)`` and twist ``(v m/s, omega rad/s)``."""
    x, y, theta = (float(v) for v in pose)
    qx, qy, qz, qw = yaw_quaternion(theta)
    zeros = [0.0] * 36
    return {"header": header(stamp_s, frame, ros_version), "child_frame_id": child_frame,
            "pose": {"pose": {"position": {"x": x, "y": y, "z": 0.0},
                              "orientation": {"x": qx, "y": qy, "z": qz, "w": qw}}, "covariance": zeros},
            "twist": {"twist": {"linear": {"x": float(twist[0]), "y": 0.0, "z": 0.0},
                                "angular": {"x": 0.0, "y": 0.0, "z": float(twist[1])}}, "covariance": zeros}}


def odometry_pose(msg: Mapping[str, Any]) -> np.ndarray:
    """The stage's ``odometry`` observation ``(x m, y m, theta rad)`` float32 from a nav_msgs/Odometry."""
    pose = _field(_field(msg, "pose", "Odometry"), "pose", "Odometry.pose")
    position = _field(pose, "position", "Odometry.pose.pose")
    q = _field(pose, "orientation", "Odometry.pose.pose")
    x, y = (_finite(_field(position, a, "Odometry.pose.pose.position"), f"Odometry position.{a}") for a in "xy")
    quaternion = [_finite(_field(q, a, "Odometry.pose.pose.orientation"), f"Odometry orientation.{a}") for a in "xyzw"]
    if not 0.5 < math.fsum(c * c for c in quaternion) < 1.5:
        raise MalformedMessageError(f"Odometry orientation {quaternion} is not a unit quaternion")
    return np.array([x, y, wrap_angle(yaw_from_quaternion(quaternion))], np.float32)


# -- the command -----------------------------------------------------------------------------------------------
def twist(linear: float, angular: float) -> dict[str, Any]:
    """A geometry_msgs/Twist of a base command ``(v m/s, omega rad/s)``."""
    return {"linear": {"x": float(linear), "y": 0.0, "z": 0.0}, "angular": {"x": 0.0, "y": 0.0, "z": float(angular)}}


def twist_command(msg: Mapping[str, Any]) -> np.ndarray:
    """``(v m/s, omega rad/s)`` from a geometry_msgs/Twist."""
    return np.array([_finite(_field(_field(msg, "linear", "Twist"), "x", "Twist.linear"), "Twist.linear.x"),
                     _finite(_field(_field(msg, "angular", "Twist"), "z", "Twist.angular"), "Twist.angular.z")])


# -- the arm: joint states, images, commands -----------------------------------------------------------------
def joint_state(names: Sequence[str], positions: Sequence[float], velocities: Sequence[float], stamp_s: float,
                ros_version: int = 1) -> dict[str, Any]:
    """A sensor_msgs/JointState (rad and rad/s; a prismatic finger joint in m and m/s)."""
    return {"header": header(stamp_s, "", ros_version), "name": [str(n) for n in names],
            "position": [float(v) for v in positions], "velocity": [float(v) for v in velocities], "effort": []}


def joint_readings(msg: Mapping[str, Any], names: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """``(positions, velocities)`` float64 of the joints ``names`` (in that order) from a sensor_msgs/JointState,
    whose joints may come in any order and include others (a driver publishes the gripper's too).

    Raises:
        MalformedMessageError: a joint missing, arrays of unequal lengths, or a value not finite.
    """
    listed = _field(msg, "name", "JointState")
    position, velocity = _field(msg, "position", "JointState"), _field(msg, "velocity", "JointState")
    for label, values in (("name", listed), ("position", position), ("velocity", velocity)):
        if not isinstance(values, Sequence) or isinstance(values, (str, bytes)):
            raise MalformedMessageError(f"JointState.{label} is {type(values).__name__}; expected a list")
    if not len(listed) == len(position) == len(velocity):
        raise MalformedMessageError(f"JointState has {len(listed)} names, {len(position)} positions and "
                                    f"{len(velocity)} velocities; expected as many of each")
    index = {str(n): k for k, n in enumerate(listed)}
    missing = [n for n in names if n not in index]
    if missing:
        raise MalformedMessageError(f"JointState has no joint {missing[0]!r} (it lists {list(listed)})")
    q = np.array([_finite(position[index[n]], f"JointState.position of {n}") for n in names])
    qd = np.array([_finite(velocity[index[n]], f"JointState.velocity of {n}") for n in names])
    return q, qd


def image(array: np.ndarray, encoding: str, stamp_s: float, frame: str, ros_version: int = 1) -> dict[str, Any]:
    """A sensor_msgs/Image of ``array`` (``(h, w, 3)`` uint8 for ``rgb8``, ``(h, w)`` float32 m for ``32FC1``), its
    ``data`` base64 as rosbridge carries ``uint8[]``."""
    import base64

    dtype, channels = IMAGE_ENCODINGS[encoding]
    data = np.ascontiguousarray(np.asarray(array).astype(dtype, copy=False))
    height, width = data.shape[:2]
    return {"header": header(stamp_s, frame, ros_version), "height": int(height), "width": int(width),
            "encoding": encoding, "is_bigendian": 0, "step": int(width * channels * dtype.itemsize),
            "data": base64.b64encode(data.tobytes()).decode("ascii")}


def image_array(msg: Mapping[str, Any], size: tuple[int, int], kind: str) -> np.ndarray:
    """A camera frame from a sensor_msgs/Image: ``kind="color"``: ``(h, w, 3)`` uint8 RGB (``rgb8``, ``bgr8``);
    ``"depth"``: ``(h, w)`` float32 m (``32FC1`` m or ``16UC1`` mm, REP 118; NaN and 0, no measurement, read 0).

    Args:
        msg: the message (``data`` base64, as rosbridge sends ``uint8[]``, or a list of bytes).
        size: the camera's ``(width, height)`` (its camera_info).
        kind: ``"color"`` or ``"depth"``.

    Raises:
        MalformedMessageError: an encoding that is not one of ``kind``'s, another size than the camera's, a
            ``step`` or data length that does not match, big-endian data.
    """
    import base64

    encoding = str(_field(msg, "encoding", "Image"))
    allowed = ("rgb8", "bgr8") if kind == "color" else ("32FC1", "16UC1")
    if encoding not in allowed:
        raise MalformedMessageError(f"{kind} Image has encoding {encoding!r}; expected one of {list(allowed)}")
    width, height = (int(_finite(_field(msg, k, "Image"), f"Image.{k}")) for k in ("width", "height"))
    if (width, height) != tuple(size):
        raise MalformedMessageError(f"{kind} Image is {width}x{height}; the camera's camera_info says "
                                    f"{size[0]}x{size[1]}")
    if _field(msg, "is_bigendian", "Image"):
        raise MalformedMessageError(f"{kind} Image is big-endian; expected little-endian data")
    dtype, channels = IMAGE_ENCODINGS[encoding]
    row = width * channels * dtype.itemsize
    if int(_finite(_field(msg, "step", "Image"), "Image.step")) != row:
        raise MalformedMessageError(f"{kind} Image.step is {msg['step']}; {width} px of {encoding} are {row} bytes")
    data = _field(msg, "data", "Image")
    raw = base64.b64decode(data, validate=True) if isinstance(data, str) else bytes(bytearray(data))
    if len(raw) != row * height:
        raise MalformedMessageError(f"{kind} Image has {len(raw)} bytes of data; {width}x{height} {encoding} is "
                                    f"{row * height}")
    array = np.frombuffer(raw, dtype).reshape(height, width, channels)
    if kind == "color":
        return np.ascontiguousarray(array[..., ::-1] if encoding == "bgr8" else array)
    depth = array[..., 0].astype(np.float32) * (np.float32(1e-3) if encoding == "16UC1" else np.float32(1.0))
    depth[~np.isfinite(depth)] = 0.0
    return depth


def float64_array(values: Sequence[float]) -> dict[str, Any]:
    """A std_msgs/Float64MultiArray of ``values`` (the UR driver's joint-velocity command, rad/s)."""
    return {"layout": {"dim": [], "data_offset": 0}, "data": [float(v) for v in values]}


def float64_array_values(msg: Mapping[str, Any], length: int) -> np.ndarray:
    """The ``data`` of a std_msgs/Float64MultiArray, checked to have ``length`` finite numbers."""
    data = _field(msg, "data", "Float64MultiArray")
    if not isinstance(data, Sequence) or len(data) != length:
        raise MalformedMessageError(f"Float64MultiArray.data must be {length} numbers, got {data!r}")
    return np.array([_finite(v, f"Float64MultiArray.data[{k}]") for k, v in enumerate(data)])


def gripper_command(position: float, max_effort: float) -> dict[str, Any]:
    """A control_msgs/GripperCommand: the finger gap to reach (m) with at most ``max_effort`` (N)."""
    return {"position": float(position), "max_effort": float(max_effort)}


def gripper_command_values(msg: Mapping[str, Any]) -> tuple[float, float]:
    """``(position m, max_effort N)`` of a control_msgs/GripperCommand."""
    return (_finite(_field(msg, "position", "GripperCommand"), "GripperCommand.position"),
            _finite(_field(msg, "max_effort", "GripperCommand"), "GripperCommand.max_effort"))


def boolean(value: bool) -> dict[str, Any]:
    """A std_msgs/Bool."""
    return {"data": bool(value)}


def boolean_value(msg: Mapping[str, Any]) -> bool:
    """The ``data`` of a std_msgs/Bool."""
    value = _field(msg, "data", "Bool")
    if not isinstance(value, bool):
        raise MalformedMessageError(f"Bool.data is {value!r}; expected true or false")
    return value


__all__ = ["FIELDS", "IMAGE_ENCODINGS", "MalformedMessageError", "boolean", "boolean_value", "float64_array",
           "float64_array_values", "frame_id", "gripper_command", "gripper_command_values", "header", "image",
           "image_array", "joint_readings", "joint_state", "laser_scan", "odometry", "odometry_pose",
           "reflector_poses", "reflector_returns", "scan_ranges", "stamp_seconds", "twist", "twist_command"]
