"""``mobimanip bench --watchdog``: how soon the watchdog's stop reaches the wire once the robot stops talking.

Over the loopback link (``robot_io.loopback``): the robot drives (a non-zero twist each step), then stalls, answering
nothing more. Per trial it reports, on one machine clock, the time from the robot's last scan (its publication on
the server) to the zero twist's arrival at the server, and to the stop leaving the client (``stops_sent``); the
issue's bound is 250 ms with the default 200 ms ``watchdog_timeout``.
"""

from __future__ import annotations

import statistics
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from mobimanip.training.progress import progress_bar

ENV_ID = "mobimanip/Localization-v0"


def bench_watchdog(trials: int = 20, progress: bool = True) -> dict[str, Any]:
    """Stall the loopback robot ``trials`` times; returns the latencies (ms) and their summary."""
    from mobimanip.lidar_info import write_lidar_info
    from mobimanip.robot_io import BackendEnv
    from mobimanip.robot_io.loopback import SimRobotServer
    from mobimanip.robot_io.profile import RobotProfile
    from mobimanip.robot_io.rosbridge import RosBridgeBackend

    if trials < 1:
        raise ValueError(f"trials must be >= 1, got {trials}")
    robot = gym.make(ENV_ID)
    server = SimRobotServer(robot, RobotProfile(host="127.0.0.1"))
    wire, sent = [], []
    try:
        with tempfile.TemporaryDirectory(prefix="mobimanip_watchdog_") as folder:
            files = robot.unwrapped.prior_knowledge()
            write_lidar_info(robot.unwrapped.lidar_info(), Path(folder) / "lidar.yaml")
            profile = RobotProfile(host="127.0.0.1", port=server.port, prior={
                "map_yaml": files["map_yaml"], "landmarks": files["landmarks"], "lidar": Path(folder) / "lidar.yaml"})
            for k in progress_bar(range(trials), desc="watchdog stalls", unit="trial", disable=not progress):
                first = server.reset(seed=k)
                server.stalled = False
                with warnings.catch_warnings():
                    warnings.filterwarnings("ignore", message=".*neither wss:// nor rosbridge authentication")
                    env = BackendEnv(RosBridgeBackend(ENV_ID, profile))
                try:
                    env.reset(options={key: first[key] for key in ("initial_pose", "target")})
                    for _ in range(3):
                        env.step(np.array([0.2, 0.0]))
                    server.stalled = True
                    last_scan = server.last_publish
                    env.backend.apply(np.array([0.2, 0.0]))  # the robot no longer answers
                    deadline = time.monotonic() + 3.0
                    while time.monotonic() < deadline and not (_stop_after(server, last_scan)
                                                               and env.backend.stops_sent):
                        time.sleep(0.001)
                    arrival = _stop_after(server, last_scan)
                    if arrival is None:
                        raise RuntimeError("the watchdog's stop did not reach the loopback robot within 3 s")
                    wire.append(1000.0 * (arrival - last_scan))
                    sent.append(1000.0 * (env.backend.stops_sent[-1] - last_scan))
                finally:
                    env.close()
    finally:
        server.close()
    return {"trials": trials, "timeout_ms": 1000.0 * RobotProfile(host="x").watchdog_timeout,
            "to_wire_ms": wire, "sent_ms": sent,
            "to_wire_median_ms": statistics.median(wire), "to_wire_max_ms": max(wire),
            "sent_median_ms": statistics.median(sent), "sent_max_ms": max(sent)}


def _stop_after(server: Any, since: float) -> float | None:
    return next((t for t, command in server.commands() if t > since and not command.any()), None)


def format_watchdog(report: dict[str, Any]) -> str:
    return (f"watchdog (timeout {report['timeout_ms']:.0f} ms), {report['trials']} stalls of the loopback robot, "
            f"from its last scan:\n"
            f"  stop sent by the client   median {report['sent_median_ms']:.1f} ms, "
            f"max {report['sent_max_ms']:.1f} ms\n"
            f"  stop on the robot's wire  median {report['to_wire_median_ms']:.1f} ms, "
            f"max {report['to_wire_max_ms']:.1f} ms")


__all__ = ["bench_watchdog", "format_watchdog"]
