"""robot_io: the backend protocol, the simulator backend, and the limits and watchdog every backend enforces."""

from __future__ import annotations

import math
import threading
import time

import gymnasium as gym
import numpy as np
import pytest

import mobimanip  # noqa: F401  (registers the envs)
from mobimanip import policies
from mobimanip.robot_io import BackendEnv, CommandFilter, CommandLimits, SimBackend, UnsafeCommandError, Watchdog
from mobimanip.training.run_robot import format_runs, make_backend_env, run_policy

LOCALIZATION = "mobimanip/Localization-v0"


def _rollout(env: gym.Env, policy_name: str, seed: int, steps: int) -> tuple[list, list]:
    policy = policies.make(policy_name, env)
    observation, _ = env.reset(seed=seed)
    observations, actions, state = [observation], [], None
    for k in range(steps):
        action, state = policy.predict(observation, state, np.array([k == 0]), deterministic=True)
        observation, _, terminated, truncated, _ = env.step(action)
        observations.append(observation)
        actions.append(np.asarray(action).copy())
        if terminated or truncated:
            break
    return observations, actions


@pytest.mark.parametrize(("env_id", "policy_name", "env_kwargs"), [
    (LOCALIZATION, "reflector-amcl", {}),
    ("mobimanip/TrackGrasp-v0", "ibvs", {"obs_mode": "detection"}),
])
def test_a_policy_on_the_sim_backend_does_what_it_does_on_the_env(env_id, policy_name, env_kwargs) -> None:
    """Built from the backend's prior knowledge and settings, the policy sees the same observations and sends the
    same commands as on the env itself (the limits pass what the env's own ramps would execute)."""
    direct = gym.make(env_id, **env_kwargs)
    through = BackendEnv(SimBackend.make(env_id, **env_kwargs))
    try:
        obs_a, act_a = _rollout(direct, policy_name, 4, 60)
        obs_b, act_b = _rollout(through, policy_name, 4, 60)
    finally:
        direct.close()
        through.close()
    assert len(act_a) == len(act_b) > 10
    assert all(np.array_equal(a, b) for a, b in zip(act_a, act_b, strict=True))
    for a, b in zip(obs_a, obs_b, strict=True):
        assert all(np.array_equal(a[key], b[key]) for key in a)


def test_a_nan_command_never_reaches_the_robot_and_stops_it() -> None:
    backend = SimBackend.make(LOCALIZATION)
    env = BackendEnv(backend)
    try:
        env.reset(seed=0)
        env.step(np.array([0.2, 0.0]))
        pose, stops = backend.env.unwrapped.robot.pose.copy(), backend.stops
        for bad in (np.array([np.nan, 0.0]), np.array([0.1, np.inf]), np.array([0.1, 0.0, 0.0]), "fast"):
            with pytest.raises(UnsafeCommandError, match="stopped"):
                env.step(bad)
        assert np.array_equal(backend.env.unwrapped.robot.pose, pose)  # the simulator was never stepped
        assert backend.stops == stops + 4 and env.commands_sent == 1
        assert np.array_equal(env.filter.last, [0.0, 0.0])  # and the next command ramps from standstill
    finally:
        env.close()


def test_commands_are_clipped_to_the_speed_limits_and_ramped_under_the_acceleration_limits() -> None:
    limits = CommandLimits.for_base(0.5, 1.0, 1.0, 2.5)
    command = CommandFilter(limits, dt=0.05)
    sent = [command([5.0, -5.0]) for _ in range(12)]
    assert np.allclose(sent[0], [0.05, -0.125]) and np.allclose(sent[3], [0.2, -0.5])
    assert np.allclose(sent[-1], [0.5, -1.0])  # at the speed limits, however far beyond them the policy asked
    assert np.all(np.abs(np.diff(sent, axis=0)) <= [0.05 + 1e-12, 0.125 + 1e-12])
    gripper = CommandFilter(CommandLimits((1.0,), (math.inf,)), dt=0.05)
    assert gripper([1.0])[0] == 1.0  # no rate limit: at once
    with pytest.raises(ValueError, match="positive"):
        CommandLimits((0.5, float("nan")), (1.0, 1.0))
    with pytest.raises(ValueError, match="one max_abs and one max_rate"):
        CommandLimits((0.5,), (1.0, 1.0))


def test_the_backend_limits_come_from_the_stage() -> None:
    env = make_backend_env(LOCALIZATION)
    try:
        robot = env.backend.env.unwrapped.robot
        assert env.limits.max_abs == (robot.max_linear_speed, robot.max_angular_speed)
        assert env.limits.max_rate == (robot.max_linear_accel, robot.max_angular_accel)
        with pytest.raises(ValueError, match="backend 'serial' is not available"):
            make_backend_env(LOCALIZATION, "serial")
    finally:
        env.close()


def test_the_watchdog_trips_once_when_observations_stop_and_rearms_on_the_next() -> None:
    now, trips = [0.0], []
    dog = Watchdog(lambda: trips.append(now[0]), timeout=0.2, clock=lambda: now[0])
    for t in (0.05, 0.1, 0.19):
        now[0] = t
        dog.feed() if t == 0.1 else None
        assert not dog.check()
    now[0] = 0.31  # 0.21 s after the last observation
    assert dog.check() and trips == [0.31]
    now[0] = 0.5
    assert dog.check() and trips == [0.31]  # one stop per stall, not one per check
    dog.feed()
    now[0] = 0.65
    assert not dog.check()
    now[0] = 0.71
    assert dog.check() and trips == [0.31, 0.71]


def test_the_watchdog_thread_stops_a_stalled_stream() -> None:
    tripped = threading.Event()
    started = time.monotonic()  # before start(), whose feed() the timeout counts from
    dog = Watchdog(tripped.set, timeout=0.05, period=0.005).start()
    try:
        assert tripped.wait(2.0)  # a generous bound for a loaded CI machine; the latency is measured elsewhere
        assert dog.trips[0] - started >= 0.05
    finally:
        dog.close()


def test_an_error_on_the_way_to_the_robot_stops_it() -> None:
    backend = SimBackend.make(LOCALIZATION)
    env = BackendEnv(backend)
    env.reset(seed=0)

    def broken(command: np.ndarray) -> None:
        raise ConnectionError("socket closed")

    backend.apply = broken
    stops = backend.stops
    with pytest.raises(ConnectionError):
        env.step(np.array([0.1, 0.0]))
    assert backend.stops == stops + 1
    env.close()
    assert backend.stops == stops + 2
    env.close()  # twice is harmless


def test_mobimanip_run_drives_a_stage_and_reports_each_episode() -> None:
    records = run_policy("mobimanip/TrackGrasp-v0", "ibvs", episodes=2, seed=3, progress=False)
    assert [r["seed"] for r in records] == [3, 4] and all(r["steps"] > 0 for r in records)
    assert all("is_success" in r for r in records)
    assert format_runs(records).splitlines()[-1] == f"success {sum(r['is_success'] for r in records)} of 2"
    with pytest.raises(ValueError, match="episodes must be"):
        run_policy(LOCALIZATION, "reflector-amcl", episodes=0)
