"""``RosBridgeBackend``: a base stage (Localization, Approach) or the whole task (MobilePick) on a robot behind a
rosbridge server (``roslibpy``).

Subscribes the scan (``sensor_msgs/LaserScan``), the NAV350's reflector centres (``geometry_msgs/PoseArray`` in the
scanner frame) and the odometry (``nav_msgs/Odometry``); publishes base twists (``geometry_msgs/Twist``) on
``cmd_vel``. MobilePick adds the arm: ``sensor_msgs/JointState`` (the UR5e's joints and the finger gap), the wrist
camera's colour and aligned depth ``sensor_msgs/Image`` (the named object's ``detection`` row is computed here, by
the env's own detector, from each frame), the base's parking mode (``std_msgs/Bool`` on ``parked``), and publishes
the UR driver's joint velocities (``std_msgs/Float64MultiArray``), the gripper's ``control_msgs/GripperCommand`` and
the park requests (``std_msgs/Bool`` on ``park``). Topic names, types and frames come from the
:class:`~mobimanip.robot_io.profile.RobotProfile`.

What the robot cannot publish (Localization's ``initial_pose`` and ``target``, Approach's ``goal`` and
``start_prior``, MobilePick's ``goal``, ``start_prior``, ``target`` and the ``target_object`` the operator names)
the operator gives as ``reset(options={...})``, in the map frame.

Safety: every message is checked as it arrives; a malformed one, a stalled stream (no scan for the profile's
``watchdog_timeout``, 200 ms by default: the watchdog sends zero twists at once, from its own thread) and a dropped
connection each stop the robot and fail the backend: every later call raises, so no command follows them (a new
backend, that is a new connection, is the way on).
"""

from __future__ import annotations

import hashlib
import math
import random
import socket
import string
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from mobimanip import robot_model
from mobimanip.lidar_info import read_lidar_info
from mobimanip.robot_io import ros_messages as msgs
from mobimanip.robot_io.backend import Backend, StepOutcome
from mobimanip.robot_io.pick_io import ARM_KEYS, arm_observation, robot_arm_settings, robot_commands
from mobimanip.robot_io.profile import RobotProfile
from mobimanip.robot_io.safety import CommandLimits, Watchdog
from mobimanip.robot_io.sim import stage_limits

#: Observation keys the robot's sensors give.
SENSED_KEYS = ("lidar", "reflectors", "reflector_mask", "odometry")
#: Topics without a header (no stamp, no frame).
HEADERLESS = ("parked",)
#: Observation keys the operator gives at reset (map frame).
TASK_KEYS = ("initial_pose", "target", "goal", "start_prior")
#: Prior-knowledge files the profile must name.
PRIOR_KEYS = ("map_yaml", "landmarks", "lidar")


class RobotLinkError(RuntimeError):
    """The robot stopped talking, or said something that cannot be used: the robot was stopped."""


def rosauth_mac(secret: str, client: str, dest: str, rand: str, t: int, level: str, end: int) -> str:
    """rosauth's MAC: SHA-512 of the secret, client, destination, random string, time, level and end time."""
    return hashlib.sha512(f"{secret}{client}{dest}{rand}{t}{level}{end}".encode()).hexdigest()


class RosBridgeBackend(Backend):
    """A base stage's observations and commands over rosbridge.

    Args:
        env_id: the stage env (its observation and action spaces, control period and command limits).
        profile: where the robot is and how it speaks.
        env_kwargs: the stage's kwargs (as for ``gym.make``), for its spaces.

    Raises:
        ValueError: for a stage whose observation has keys a robot does not give here, or a profile without the
            prior-knowledge files.
        RobotLinkError: when the connection or the first messages do not come within ``connect_timeout``.
    """

    def __init__(self, env_id: str, profile: RobotProfile, env_kwargs: Mapping[str, Any] | None = None) -> None:
        stage = gym.make(env_id, **dict(env_kwargs or {}))
        try:
            self.env_id = env_id
            self.observation_space, self.action_space = stage.observation_space, stage.action_space
            self.control_dt = float(stage.unwrapped.control_dt)
            limits = stage_limits(stage)
            self.layout = getattr(stage.unwrapped, "layout", None)  # MobilePick's: the arm too
            if self.layout is not None:
                self._configure_arm(stage.unwrapped)
        finally:
            stage.close()
        keys = set(self.observation_space.spaces)
        speaks = set(SENSED_KEYS) | set(TASK_KEYS) | (set(ARM_KEYS) if self.layout is not None else set())
        unknown = sorted(keys - speaks)
        if unknown or not set(SENSED_KEYS) <= keys:
            raise ValueError(f"RosBridgeBackend speaks the base stages' observations {list(SENSED_KEYS)} plus "
                             f"{list(TASK_KEYS)} (MobilePick: plus {list(ARM_KEYS)}); {env_id} has {sorted(keys)}")
        self.task_keys = [k for k in TASK_KEYS if k in keys]
        missing = [k for k in PRIOR_KEYS if k not in profile.prior]
        if missing:
            raise ValueError(f"the robot profile names no prior-knowledge files {missing} (prior: map_yaml, "
                             f"landmarks, lidar; the robot's own map, reflector survey and scanner geometry)")
        self.profile = profile
        self.prior = {"robot_urdf": robot_model.ROBOT_URDF, **profile.prior}
        lidar = read_lidar_info(self.prior["lidar"])
        if self.observation_space["lidar"].shape != (lidar.num_beams,):
            raise ValueError(f"{self.prior['lidar']} publishes {lidar.num_beams} beams; {env_id}'s scan has "
                             f"{self.observation_space['lidar'].shape[0]}")
        self.num_beams, self.range_max = lidar.num_beams, float(lidar.range_max)
        self.max_returns = int(self.observation_space["reflectors"].shape[0])
        self.limits = CommandLimits(  # the base twist's bounds tightened by the profile's, the rest the stage's
            (min(limits.max_abs[0], profile.max_linear_speed or math.inf),
             min(limits.max_abs[1], profile.max_angular_speed or math.inf), *limits.max_abs[2:]), limits.max_rate)
        self.settings: dict[str, Any] = {}
        if self.layout is not None:
            from mobimanip.envs.mobile_pick import stage_view

            missing = [k for k in ("camera_info",) if k not in profile.prior]
            if missing:
                raise ValueError(f"the robot profile names no prior-knowledge file {missing} (the wrist camera's "
                                 f"calibration, which the grasp stage loads)")
            self.settings["stage_env"] = lambda stage: stage_view(self.layout, stage, self.observation_space,
                                                                  self.action_space, self.prior)
        self._condition = threading.Condition()
        self._latest: dict[str, Any] = {}
        self._scans = 0
        self._seen_scans = 0
        self._frames = 0
        self._seen_frames = 0
        self._target_object: str | None = None
        self._error: Exception | None = None
        self._task: dict[str, np.ndarray] = {}
        self._closed = False
        self._send_lock = threading.Lock()
        self._moving = False  # whether the latest command sent was not zero
        #: ``time.monotonic()`` of every zero twist sent (stops), for measuring how soon a stop goes out.
        self.stops_sent: list[float] = []
        self.watchdog = Watchdog(self._watchdog_stop, profile.watchdog_timeout)
        self._connect()

    def _configure_arm(self, pick: Any) -> None:
        """MobilePick's arm: the detector that turns the camera's frames into the ``detection`` row, the camera's
        size, the objects the operator may name (:func:`~mobimanip.robot_io.pick_io.robot_arm_settings`, which
        refuses what a robot cannot serve)."""
        settings = robot_arm_settings(pick, self.env_id)
        self.detector, self.camera_size, self.object_names = (settings.detector, settings.camera_size,
                                                              settings.object_names)

    # -- the connection ------------------------------------------------------------------------------------
    def _connect(self) -> None:
        import roslibpy

        profile = self.profile
        profile.warn_if_open()
        self.ros = roslibpy.Ros(profile.host, profile.port, is_secure=profile.secure, transport="asyncio")
        try:
            self.ros.run(timeout=profile.connect_timeout)
        except Exception as err:
            raise RobotLinkError(f"no rosbridge at {profile.url} within {profile.connect_timeout} s: {err}") from err
        self.ros.on("close", self._on_close)
        secret = profile.secret()
        if secret is not None:
            self._authenticate(secret)
        topics = profile.topics
        self._cmd = roslibpy.Topic(self.ros, topics["cmd_vel"].name, topics["cmd_vel"].type)
        self._cmd.advertise()
        self._subscriptions = []
        readers = [("odom", self._on_odom), ("reflectors", self._on_reflectors), ("scan", self._on_scan)]
        self._arm_publishers: dict[str, Any] = {}
        if self.layout is not None:
            readers += [("parked", self._on_parked), ("joint_states", self._on_joint_states),
                        ("color", self._on_color), ("depth", self._on_depth)]
            for role in ("park", "gripper", "joint_velocity"):
                topic = roslibpy.Topic(self.ros, topics[role].name, topics[role].type)
                topic.advertise()
                self._arm_publishers[role] = topic
        for role, parse in readers:
            topic = roslibpy.Topic(self.ros, topics[role].name, topics[role].type, queue_length=1)
            topic.subscribe(parse)
            self._subscriptions.append(topic)
        self.watchdog.start()

    def _authenticate(self, secret: str) -> None:
        client = socket.gethostbyname(socket.gethostname())
        dest = self.profile.host
        rand = "".join(random.SystemRandom().choices(string.ascii_letters + string.digits, k=10))
        t = int(time.time())
        end = t + 24 * 3600
        # roslibpy's authenticate() waits for the "ready" event, which has passed by now: send it at once, first.
        self.ros.send_on_ready(_message({"op": "auth", "mac": rosauth_mac(secret, client, dest, rand, t, "user", end),
                                         "client": client, "dest": dest, "rand": rand, "t": t, "level": "user",
                                         "end": end}))

    def _fail(self, error: Exception) -> None:
        with self._condition:
            if self._error is None:
                self._error = error
            self._condition.notify_all()
        self.stop()

    def _on_close(self, *args: Any) -> None:
        if not self._closed:
            self._fail(RobotLinkError(f"the connection to {self.profile.url} was dropped"))

    def _store(self, role: str, value: Any, message: Mapping[str, Any]) -> None:
        with self._condition:
            self._latest[role] = value
            if role not in HEADERLESS:
                self._latest[f"{role}_stamp"] = msgs.stamp_seconds(message, role)
            if role == "scan":
                self._scans += 1
            elif role == "depth":  # the colour frame comes first, its aligned depth completes the pair
                self._frames += 1
            self._condition.notify_all()

    def _guarded(self, role: str, parse: Any, message: Mapping[str, Any]) -> None:
        try:
            frame = self._frame(role)
            if frame is not None and msgs.frame_id(message, role) not in ("", frame):
                raise msgs.MalformedMessageError(f"{role} in frame {msgs.frame_id(message, role)!r}; the profile "
                                                 f"says {frame!r}")
            self._store(role, parse(message), message)
        except Exception as err:  # a malformed message: stop and report, never act on it
            self._fail(RobotLinkError(f"{self.profile.topics[role].name}: {err}"))
            return
        if role in ("scan", "depth"):
            self.watchdog.feed()

    def _frame(self, role: str) -> str | None:
        """The ``frame_id`` the profile gives ``role``'s messages (None: no header, or any frame)."""
        if role in HEADERLESS or role == "joint_states":
            return None
        if role in ("color", "depth"):
            return self.profile.camera_frame
        return self.profile.odom_frame if role == "odom" else self.profile.laser_frame

    def _on_scan(self, message: Mapping[str, Any]) -> None:
        self._guarded("scan", lambda m: msgs.scan_ranges(m, self.num_beams, self.range_max), message)

    def _on_reflectors(self, message: Mapping[str, Any]) -> None:
        self._guarded("reflectors", lambda m: msgs.reflector_returns(m, self.max_returns), message)

    def _on_odom(self, message: Mapping[str, Any]) -> None:
        self._guarded("odom", msgs.odometry_pose, message)

    def _on_parked(self, message: Mapping[str, Any]) -> None:
        self._guarded("parked", msgs.boolean_value, message)

    def _on_joint_states(self, message: Mapping[str, Any]) -> None:
        names = [*self.profile.arm_joints, self.profile.gripper_joint]
        self._guarded("joint_states", lambda m: msgs.joint_readings(m, names), message)

    def _on_color(self, message: Mapping[str, Any]) -> None:
        self._guarded("color", lambda m: msgs.image_array(m, self.camera_size, "color"), message)

    def _on_depth(self, message: Mapping[str, Any]) -> None:
        self._guarded("depth", lambda m: msgs.image_array(m, self.camera_size, "depth"), message)

    # -- the protocol ----------------------------------------------------------------------------------------
    def start_episode(self, seed: int | None = None, options: dict[str, Any] | None = None
                      ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Check the operator's task inputs (``options``) and wait for a scan, odometry and reflectors."""
        options = dict(options or {})
        if self.layout is not None:
            name = options.pop("target_object", None)
            if name not in self.object_names:
                raise ValueError(f"{self.env_id} on a robot needs reset(options={{'target_object': NAME}}), the "
                                 f"object the operator names: one of {list(self.object_names)}; got {name!r}")
            self._target_object = name
        missing = [k for k in self.task_keys if k not in options]
        if missing:
            raise ValueError(f"{self.env_id} on a robot needs reset(options=...) with {missing} (map frame; "
                             f"the robot cannot sense them)")
        self._task = {}
        for key in self.task_keys:
            value = np.asarray(options[key], np.float32)
            space = self.observation_space[key]
            if value.shape != space.shape or not np.all(np.isfinite(value)):
                raise ValueError(f"options[{key!r}] must be {space.shape} finite numbers (map frame), got "
                                 f"{options[key]!r}")
            self._task[key] = value
        deadline = time.monotonic() + self.profile.connect_timeout
        needed = ("scan", "odom", "reflectors") + (("parked", "joint_states", "color", "depth")
                                                   if self.layout is not None else ())
        with self._condition:
            while not self._error and not all(r in self._latest for r in needed):
                if not self._condition.wait(max(deadline - time.monotonic(), 0.0)) and time.monotonic() > deadline:
                    break
        self._check()
        missing_topics = [self.profile.topics[r].name for r in needed if r not in self._latest]
        if missing_topics:
            self.stop()
            raise RobotLinkError(f"no message on {missing_topics} within {self.profile.connect_timeout} s")
        self._seen_scans, self._seen_frames = self._scans, self._frames
        return self._observation(), {}

    def apply(self, command: np.ndarray) -> None:
        self._check()
        with self._condition:  # what observe() waits for: a scan (a frame, parked) that came after this command
            self._seen_scans, self._seen_frames = self._scans, self._frames
        with self._send_lock:
            parked = self.layout is not None and bool(self._latest.get("parked", False))
            joints = len(self.profile.arm_joints) if self.layout is not None else None
            messages = robot_commands(command, parked, joints)  # MobilePick: the arm's first, the twist last
            for role, message in messages.items():
                (self._cmd if role == "cmd_vel" else self._arm_publishers[role]).publish(_message(message))
            v, w = msgs.twist_command(messages["cmd_vel"])
            self._moving = parked or v != 0.0 or w != 0.0  # parked: the arm may be moving

    def observe(self) -> dict[str, np.ndarray]:
        """The observation of the first scan after the latest command (parked in MobilePick: of the first camera
        frame); the other readings are the latest that came with or before it. Counting from the command, not from
        the previous observation: a scan that came late, after an observation of the arm's frames, does not pass
        for the next one."""
        deadline = time.monotonic() + self.profile.watchdog_timeout
        arm = self.layout is not None and bool(self._latest.get("parked", False))  # the arm's loop: camera frames
        role = "depth" if arm else "scan"

        def waiting() -> bool:
            return self._frames <= self._seen_frames if arm else self._scans <= self._seen_scans

        with self._condition:
            while not self._error and waiting():
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    break
                self._condition.wait(remaining)
        self._check()
        if waiting():  # a stalled link stays failed: no command follows it
            self._fail(RobotLinkError(f"no {'depth frame' if arm else 'scan'} on {self.profile.topics[role].name} "
                                      f"for {self.profile.watchdog_timeout} s"))
            self._check()
        with self._condition:
            self._seen_scans, self._seen_frames = self._scans, self._frames
        return self._observation()

    def _observation(self) -> dict[str, np.ndarray]:
        with self._condition:
            returns, mask = self._latest["reflectors"]
            obs = {"lidar": self._latest["scan"].copy(), "reflectors": returns.copy(), "reflector_mask": mask.copy(),
                   "odometry": self._latest["odom"].copy()}
            if self.layout is not None:
                obs.update(self._arm_observation())
        return {key: (obs[key] if key in obs else self._task[key].copy()) for key in self.observation_space.spaces}

    def _arm_observation(self) -> dict[str, np.ndarray]:
        """The arm's entries (under the condition's lock), from the latest joint states, parking mode and frame."""
        latest = self._latest
        return arm_observation(self.observation_space, latest["joint_states"], bool(latest["parked"]),
                               (latest["color"], latest["depth"]), self.detector, self._target_object)

    def _check(self) -> None:
        if self._error is not None:
            raise RobotLinkError(f"{self._error} (the robot was stopped)") from self._error

    def outcome(self) -> StepOutcome:
        return StepOutcome()

    def stop(self) -> None:
        """A zero twist, unless the latest command sent was one already (the link is TCP: it arrived)."""
        if self._closed or not getattr(self, "_cmd", None) or not self.ros.is_connected:
            return
        with self._send_lock:
            if not self._moving:
                return
            try:
                started = time.monotonic()
                self._cmd.publish(_message(msgs.twist(0.0, 0.0)))
                if "joint_velocity" in getattr(self, "_arm_publishers", {}):
                    zeros = msgs.float64_array([0.0] * len(self.profile.arm_joints))
                    self._arm_publishers["joint_velocity"].publish(_message(zeros))
                self._moving = False
                self.stops_sent.append(started)
            except Exception:  # the link is gone: the robot's own command timeout stops it
                pass

    def _watchdog_stop(self) -> None:
        self.stop()

    def prior_knowledge(self) -> dict[str, Path]:
        return dict(self.prior)

    def close(self) -> None:
        if self._closed:
            return
        self.stop()
        self._closed = True
        self.watchdog.close()
        try:
            for topic in getattr(self, "_subscriptions", []):
                topic.unsubscribe()
            for topic in getattr(self, "_arm_publishers", {}).values():
                topic.unadvertise()
            self._cmd.unadvertise()
            self.ros.close()
        except Exception:  # closing a dropped link
            pass


def _message(doc: dict[str, Any]) -> Any:
    import roslibpy

    return roslibpy.Message(doc)


__all__ = ["ARM_KEYS", "PRIOR_KEYS", "SENSED_KEYS", "TASK_KEYS", "RobotLinkError", "RosBridgeBackend", "rosauth_mac"]
