"""``mobimanip run``: a policy driving a stage through a backend, episode by episode.

Backends: ``sim`` (the stage env), ``ros`` (a robot behind rosbridge, ``--profile``; the operator's task inputs as
``--reset-option``) and ``loopback`` (the simulator behind a rosbridge-protocol server on 127.0.0.1, driven over
the same link and code as ``ros``: a check of the whole path without a robot, each episode on its seed). The same
policy object and the same :class:`~mobimanip.robot_io.env.BackendEnv` serve all three: the policy is built from
the backend's prior knowledge and sees only observations. Ctrl-C stops the robot before the command returns.
"""

from __future__ import annotations

import signal
import tempfile
import time
import warnings
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from mobimanip import policies
from mobimanip.robot_io import BackendEnv, SimBackend
from mobimanip.robot_io.profile import RobotProfile, load_profile
from mobimanip.training.evaluate import resolve_env_kwargs
from mobimanip.training.progress import progress_bar

#: The backends ``mobimanip run`` can drive.
BACKENDS = ("sim", "ros", "loopback", "rosbag")


def make_backend_env(env_id: str, backend: str = "sim", env_kwargs: Mapping[str, Any] | None = None,
                     profile: str | Path | RobotProfile | None = None, bag: str | Path | None = None) -> BackendEnv:
    """A :class:`BackendEnv` for ``env_id`` on ``backend`` (``sim``, ``ros`` with ``profile``, ``rosbag`` with
    ``bag``).

    Raises:
        ValueError: for a backend that is not one of :data:`BACKENDS`, or ``ros`` without a profile.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend {backend!r} is not available; expected one of {', '.join(BACKENDS)}")
    if backend == "sim":
        return BackendEnv(SimBackend.make(env_id, **dict(env_kwargs or {})))
    if backend == "loopback":
        raise ValueError("the loopback backend runs whole episodes: use run_policy(..., backend='loopback')")
    if backend == "rosbag":
        from mobimanip.robot_io.rosbag import RosbagBackend

        if bag is None:
            raise ValueError("--backend rosbag needs --bag FILE (mobimanip record --format ros1 writes them)")
        replay = RosbagBackend(bag)
        if replay.env_id != env_id:
            raise ValueError(f"{bag} is an episode of {replay.env_id}, not of {env_id}")
        return BackendEnv(replay)
    if profile is None:
        raise ValueError("--backend ros needs --profile FILE (an example: mobimanip/configs/robot/example_robot.yml)")
    from mobimanip.robot_io.rosbridge import RosBridgeBackend

    profile = profile if isinstance(profile, RobotProfile) else load_profile(profile)
    return BackendEnv(RosBridgeBackend(env_id, profile, env_kwargs))


@contextmanager
def _stop_on_sigint(env: BackendEnv) -> Iterator[None]:
    """On Ctrl-C the robot is stopped at once, then the KeyboardInterrupt goes on as usual."""
    previous = signal.getsignal(signal.SIGINT)

    def handler(signum: int, frame: Any) -> None:
        env.stop()
        raise KeyboardInterrupt

    try:
        signal.signal(signal.SIGINT, handler)
    except ValueError:  # not the main thread: Python delivers no signal here anyway
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def run_policy(env_id: str, policy_name: str, backend: str = "sim", episodes: int = 1, seed: int = 0,
               env_kwargs: Mapping[str, Any] | None = None, policy_kwargs: Mapping[str, Any] | None = None,
               max_steps: int | None = None, profile: str | Path | RobotProfile | None = None,
               reset_options: Mapping[str, Any] | None = None, bag: str | Path | None = None, progress: bool = True,
               log: Callable[[str], None] | None = None) -> list[dict[str, Any]]:
    """Run ``policy_name`` on ``env_id`` through ``backend`` for ``episodes`` episodes (seeds ``seed, seed + 1,
    ...`` where the backend can be seeded); returns one record per episode (``seed``, ``steps``, ``seconds`` of
    control time, ``wall_seconds``, and ``is_success`` where the backend knows it: on ``loopback`` the simulator
    behind the server judges it).

    ``max_steps`` ends an episode the backend would not end (a robot: default the stage's time limit);
    ``reset_options`` are the operator's task inputs on a robot (``initial_pose``, ``target``, ``goal``, ...).
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if backend not in BACKENDS:
        raise ValueError(f"backend {backend!r} is not available; expected one of {', '.join(BACKENDS)}")
    kwargs, note = resolve_env_kwargs(env_id, policy_name, env_kwargs)
    if note and log:
        log(note)
    def bar() -> Any:
        return progress_bar(range(episodes), desc=f"run {policy_name} on {env_id} ({backend})", unit="ep",
                            disable=not progress)

    if backend == "loopback":
        return [_loopback_episode(env_id, policy_name, kwargs, policy_kwargs, seed + k, max_steps) for k in bar()]
    env = make_backend_env(env_id, backend, kwargs, profile, bag)  # a bad profile or a lost robot: before the bar
    if backend == "rosbag":  # a bag is one episode, of the seed it was recorded on
        seed = int(env.backend.meta.get("seed", seed))
    records = []
    try:
        policy = policies.make(policy_name, env, **dict(policy_kwargs or {}))
        with _stop_on_sigint(env):
            for k in bar():
                records.append(_episode(env, policy, seed + k, _limit(env, max_steps), reset_options))
    finally:
        env.close()
    return records


def _limit(env: gym.Env, max_steps: int | None) -> int:
    return max_steps or (env.spec.max_episode_steps if env.spec is not None else None) or 10_000


def _loopback_episode(env_id: str, policy_name: str, env_kwargs: Mapping[str, Any],
                      policy_kwargs: Mapping[str, Any] | None, seed: int, max_steps: int | None) -> dict[str, Any]:
    """One episode over a fresh rosbridge link to the simulator standing in as the robot (reset on ``seed``)."""
    from mobimanip.lidar_info import write_lidar_info
    from mobimanip.robot_io.loopback import LOOPBACK_WATCHDOG_S, SimRobotServer
    from mobimanip.robot_io.rosbridge import TASK_KEYS, RosBridgeBackend

    pick = env_id.startswith("mobimanip/MobilePick-")
    # MobilePick: the simulated robot renders its camera's frames and the client detects on them, as on a robot
    robot = gym.make(env_id, **{**dict(env_kwargs), **({"obs_mode": "rgbd"} if pick else {})})
    server = SimRobotServer(robot, RobotProfile(host="127.0.0.1"))
    with tempfile.TemporaryDirectory(prefix="mobimanip_loopback_") as folder:
        try:
            first = server.reset(seed=seed)
            files = robot.unwrapped.prior_knowledge()
            write_lidar_info(robot.unwrapped.lidar_info(), Path(folder) / "lidar.yaml")
            prior = {"map_yaml": files["map_yaml"], "landmarks": files["landmarks"],
                     "lidar": Path(folder) / "lidar.yaml"}
            if pick:
                prior.update(camera_info=files["camera_info"], robot_urdf=files["robot_urdf"])
            with warnings.catch_warnings():  # a link on 127.0.0.1 to our own server: nobody else can command it
                warnings.filterwarnings("ignore", message=".*neither wss:// nor rosbridge authentication")
                profile = RobotProfile(host="127.0.0.1", port=server.port, prior=prior,
                                       watchdog_timeout=LOOPBACK_WATCHDOG_S)
                env = BackendEnv(RosBridgeBackend(env_id, profile, env_kwargs))
            try:
                policy = policies.make(policy_name, env, **dict(policy_kwargs or {}))
                options = {key: first[key] for key in TASK_KEYS if key in first}
                if pick:  # the operator names the object the simulator drew
                    options["target_object"] = robot.unwrapped.target_name
                def judged() -> bool:  # the simulator behind the server ends the episode, as the env would
                    outcome = server.last_outcome
                    return outcome is not None and (outcome[1] or outcome[2])

                with _stop_on_sigint(env):
                    record = _episode(env, policy, seed, _limit(robot, max_steps), options, judged)
            finally:
                env.close()
            if server.last_outcome is not None:
                judged_info = server.last_outcome[3]
                record["is_success"] = bool(judged_info.get("is_success", False))
                if "time" in judged_info:  # the simulator's clock (MobilePick's parked steps are 0.05 s)
                    record["seconds"] = round(float(judged_info["time"]), 3)
            return record
        finally:
            server.close()


def _episode(env: BackendEnv, policy: Any, seed: int, limit: int, options: Mapping[str, Any] | None = None,
             judged: Callable[[], bool] | None = None) -> dict[str, Any]:
    started = time.perf_counter()
    observation, info = env.reset(seed=seed, options=dict(options) if options else None)
    state, start, steps = None, True, 0
    terminated = truncated = False
    while not (terminated or truncated) and steps < limit:
        action, state = policy.predict(observation, state, np.array([start]), deterministic=True)
        start = False
        observation, _, terminated, truncated, info = env.step(action)
        steps += 1
        terminated = terminated or (judged is not None and judged())
    env.stop()
    # the episode's own clock where the backend reports one (MobilePick's steps are 0.125 s driving, 0.05 s parked)
    seconds = float(info["time"]) if "time" in info else steps * env.control_dt
    record = {"seed": seed, "steps": steps, "seconds": round(seconds, 3),
              "wall_seconds": round(time.perf_counter() - started, 3)}
    if "is_success" in info:
        record["is_success"] = bool(info["is_success"])
    compare = getattr(env.backend, "command_max_difference", None)
    if compare is not None:  # a replayed bag: how far the policy's commands are from the recorded ones, on the wire
        record["command_max_difference"] = compare()
    return record


def format_runs(records: list[dict[str, Any]]) -> str:
    """One line per episode and, where the backend knows success, the count."""
    lines = [f"seed {r['seed']}: {r['steps']} steps ({r['seconds']:.1f} s of control, {r['wall_seconds']:.1f} s wall)"
             + (f", success {r['is_success']}" if "is_success" in r else "")
             + (f", largest difference from the recorded commands {r['command_max_difference']:.3g}"
                if "command_max_difference" in r else "") for r in records]
    known = [r["is_success"] for r in records if "is_success" in r]
    if known:
        lines.append(f"success {sum(known)} of {len(known)}")
    return "\n".join(lines)


__all__ = ["BACKENDS", "format_runs", "make_backend_env", "run_policy"]
