"""``SimRobotServer``: the simulator standing in as the robot behind a rosbridge-protocol server on 127.0.0.1.

A small server of rosbridge's v2 JSON protocol (``advertise``, ``subscribe``, ``publish``, ``unsubscribe``,
``auth``) over a websocket (Autobahn, which ``roslibpy`` already brings), for the loopback tests of
:class:`~mobimanip.robot_io.rosbridge.RosBridgeBackend` and for trying a profile without a robot. It runs in
lockstep: each ``geometry_msgs/Twist`` on ``cmd_vel`` steps the stage env one control period, after which the
server publishes that step's odometry, reflector centres and scan (in that order), so that a run over the link is
the run of the simulator on the same seed. It records every message it receives with its arrival time, and can
stall, drop the connection or publish a message of the caller's (malformed ones for the tests).

For MobilePick the server also publishes the arm's joint states, the wrist camera's colour and depth frames
(its env runs in ``obs_mode="rgbd"``, so that the client's detector sees the frames the simulator's own detector
would) and the parking mode, and collects the joint velocities, the gripper command and the park requests that
come before each step's twist.

The server answers as fast as the simulator steps, which on a loaded machine can take longer than a real robot's
scan period: clients of it use :data:`LOOPBACK_WATCHDOG_S` as their watchdog timeout, except where the watchdog
itself is measured.
"""

from __future__ import annotations

import asyncio
import json
import threading
import time
from typing import Any

import gymnasium as gym
import numpy as np

from mobimanip.envs.track_grasp import gripper_command_for
from mobimanip.robot_io import ros_messages as msgs
from mobimanip.robot_io.pick_io import joint_state_message
from mobimanip.robot_io.profile import RobotProfile
from mobimanip.robot_io.rosbridge import rosauth_mac

#: The watchdog timeout (s) of a client of the loopback server: the simulated robot may answer a command later than
#: the real one's 8 Hz scans would come (a busy machine), and a stall there is a slow simulator, not a lost robot.
LOOPBACK_WATCHDOG_S = 2.0


class SimRobotServer:
    """A stage env behind a rosbridge-protocol server.

    Args:
        env: a base stage env (``gym.make("mobimanip/Localization-v0")``); the server steps it, and closes it.
        profile: the topics and frames to speak (its host and port are ignored: the server binds 127.0.0.1 on
            ``port``, 0 for a free one).
        port: the port to bind.
        secret: when given, commands count only from a client that authenticated with it (rosauth).
    """

    def __init__(self, env: gym.Env, profile: RobotProfile, port: int = 0, secret: str | None = None) -> None:
        self.env, self.profile, self.secret = env, profile, secret
        self.layout = getattr(env.unwrapped, "layout", None)  # MobilePick: the arm too
        if self.layout is not None and "rgb" not in env.observation_space.spaces:
            raise ValueError("the loopback robot publishes its camera's frames: make its MobilePick env with "
                             "obs_mode='rgbd' (the client runs the detector on them)")
        self._arm_command = np.zeros(len(profile.arm_joints))
        self._gripper = 1.0  # open
        self._park = 0.0
        lidar = env.unwrapped.lidar_info()
        self._scan_geometry = (lidar.angle_min, lidar.angle_increment, lidar.range_min, lidar.range_max,
                               lidar.scan_time)
        self.control_dt = float(env.unwrapped.control_dt)
        #: ``(time.monotonic(), op, topic, message)`` of every message received.
        self.received: list[tuple[float, str, str, Any]] = []
        self.stalled = False
        #: ``time.monotonic()`` of the latest message published.
        self.last_publish = time.monotonic()
        self.last_outcome: tuple[float, bool, bool, dict[str, Any]] | None = None
        self._clients: list[Any] = []
        self._subscribers: dict[str, list[Any]] = {}
        self._latched: dict[str, dict[str, Any]] = {}
        self._steps = 0
        self._loop = asyncio.new_event_loop()
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._serve, args=(port,), name="sim-robot-server", daemon=True)
        self._thread.start()
        if not self._ready.wait(10.0):
            raise RuntimeError("the loopback rosbridge server did not start")

    # -- the server ---------------------------------------------------------------------------------------------
    def _serve(self, port: int) -> None:
        from autobahn.asyncio.websocket import WebSocketServerFactory, WebSocketServerProtocol

        server = self

        class Protocol(WebSocketServerProtocol):
            authenticated = False

            def onOpen(self) -> None:  # noqa: N802  (Autobahn's names)
                server._clients.append(self)

            def onClose(self, was_clean: bool, code: int, reason: str) -> None:  # noqa: N802
                if self in server._clients:
                    server._clients.remove(self)
                for clients in server._subscribers.values():
                    if self in clients:
                        clients.remove(self)

            def onMessage(self, payload: bytes, is_binary: bool) -> None:  # noqa: N802
                server._handle(self, json.loads(payload.decode("utf8")))

        asyncio.set_event_loop(self._loop)
        factory = WebSocketServerFactory("ws://127.0.0.1")
        factory.protocol = Protocol
        self._server = self._loop.run_until_complete(self._loop.create_server(factory, "127.0.0.1", port))
        self.port = self._server.sockets[0].getsockname()[1]
        self._ready.set()
        self._loop.run_forever()

    def _handle(self, client: Any, doc: dict[str, Any]) -> None:
        op, topic = str(doc.get("op", "")), str(doc.get("topic", ""))
        self.received.append((time.monotonic(), op, topic, doc.get("msg")))
        if op == "auth":
            client.authenticated = self.secret is not None and doc.get("mac") == rosauth_mac(
                self.secret, doc["client"], doc["dest"], doc["rand"], doc["t"], doc["level"], doc["end"])
        elif op == "subscribe":
            self._subscribers.setdefault(topic, []).append(client)
            if topic in self._latched:
                self._send(client, topic, self._latched[topic])
        elif op == "unsubscribe" and client in self._subscribers.get(topic, []):
            self._subscribers[topic].remove(client)
        elif op == "publish":
            if self.secret is not None and not client.authenticated:
                return  # rosbridge ignores an unauthenticated client
            topics = self.profile.topics
            if topic == topics["cmd_vel"].name:
                if not self.stalled:
                    self._step(msgs.twist_command(doc["msg"]))
            elif self.layout is not None and topic == topics["joint_velocity"].name:
                self._arm_command = msgs.float64_array_values(doc["msg"], len(self.profile.arm_joints))
            elif self.layout is not None and topic == topics["gripper"].name:
                gap, _ = msgs.gripper_command_values(doc["msg"])
                self._gripper = gripper_command_for(gap)
            elif self.layout is not None and topic == topics["park"].name:
                self._park = 1.0 if msgs.boolean_value(doc["msg"]) else -1.0

    def _send(self, client: Any, topic: str, message: dict[str, Any]) -> None:
        client.sendMessage(json.dumps({"op": "publish", "topic": topic, "msg": message}).encode("utf8"))

    def _publish(self, role: str, message: dict[str, Any]) -> None:
        topic = self.profile.topics[role].name
        self._latched[topic] = message
        for client in list(self._subscribers.get(topic, [])):
            self._send(client, topic, message)
        self.last_publish = time.monotonic()

    # -- the robot ------------------------------------------------------------------------------------------------
    def _step(self, command: np.ndarray) -> None:
        if self.layout is not None:  # the whole command: twist, joint velocities, gripper, park (used once)
            command = np.r_[command, self._arm_command, self._gripper, self._park]
            self._park = 0.0
        obs, reward, terminated, truncated, info = self.env.step(command.astype(np.float32))
        self._steps += 1
        self.last_outcome = (float(reward), bool(terminated), bool(truncated), info)
        self._publish_observation(obs)

    def _publish_observation(self, obs: dict[str, np.ndarray]) -> None:
        p, stamp, v = self.profile, self._steps * self.control_dt, self.profile.ros_version
        robot = self.env.unwrapped.robot
        self._publish("odom", msgs.odometry(obs["odometry"], robot.twist, stamp, p.odom_frame, p.base_frame, v))
        self._publish("reflectors", msgs.reflector_poses(obs["reflectors"], obs["reflector_mask"], stamp,
                                                         p.laser_frame, v))
        if self.layout is not None:
            self._publish_arm(obs, stamp)
        angle_min, increment, range_min, range_max, scan_time = self._scan_geometry
        self._publish("scan", msgs.laser_scan(obs["lidar"], angle_min, increment, range_min, range_max, scan_time,
                                              stamp, p.laser_frame, v))

    def _publish_arm(self, obs: dict[str, np.ndarray], stamp: float) -> None:
        """The parking mode, the joint states (the finger gap as the profile's ``gripper_joint``) and the camera's
        colour and depth frames (the depth last: it completes a frame pair)."""
        p, v = self.profile, self.profile.ros_version
        self._publish("parked", msgs.boolean(bool(obs["parked"][0] > 0.5)))
        self._publish("joint_states", joint_state_message(obs, [*p.arm_joints, p.gripper_joint], stamp, v))
        self._publish("color", msgs.image(obs["rgb"], "rgb8", stamp, p.camera_frame, v))
        self._publish("depth", msgs.image(obs["depth"][..., 0], "32FC1", stamp, p.camera_frame, v))

    def _call(self, fn: Any, *args: Any) -> Any:
        """Run ``fn`` on the server's thread and wait for it (the env and the sockets live there)."""
        done, result = threading.Event(), {}

        def run() -> None:
            try:
                result["value"] = fn(*args)
            except BaseException as err:
                result["error"] = err
            done.set()

        self._loop.call_soon_threadsafe(run)
        if not done.wait(30.0):
            raise TimeoutError("the loopback server did not answer")
        if "error" in result:
            raise result["error"]
        return result.get("value")

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None) -> dict[str, np.ndarray]:
        """Reset the env and publish its first observation (latched for subscribers yet to come); returns it."""
        def run() -> dict[str, np.ndarray]:
            obs, _ = self.env.reset(seed=seed, options=options)
            self._steps = 0
            self._arm_command[:] = 0.0
            self._gripper, self._park = 1.0, 0.0
            self._publish_observation(obs)
            return obs
        return self._call(run)

    def inject(self, role: str, message: dict[str, Any]) -> None:
        """Publish ``message`` on ``role``'s topic (a malformed one, say)."""
        self._call(self._publish, role, message)

    def drop(self) -> None:
        """Close every client's connection, as a lost link would."""
        def run() -> None:
            for client in list(self._clients):
                client.dropConnection(abort=True)
        self._call(run)

    def commands(self) -> list[tuple[float, np.ndarray]]:
        """The base commands received: ``(arrival time.monotonic(), (v, omega))``."""
        name = self.profile.topics["cmd_vel"].name
        return [(t, msgs.twist_command(m)) for t, op, topic, m in self.received if op == "publish" and topic == name]

    def close(self) -> None:
        def run() -> None:
            for client in list(self._clients):
                client.dropConnection(abort=True)
            self._server.close()
        try:
            self._call(run)
        finally:
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join(timeout=5.0)
            self.env.close()


__all__ = ["LOOPBACK_WATCHDOG_S", "SimRobotServer"]
