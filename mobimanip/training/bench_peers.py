"""``mobimanip bench --peers``: TrackGrasp-v0 and -v1 beside panda-gym's pick-and-place, in simulated s per second.

Env speed is training speed, and a step is not the same amount of simulated time in every suite: TrackGrasp steps
50 ms (20 Hz control, 12 physics substeps of 1/240 s), panda-gym 40 ms (20 substeps of 1/500 s). The fair
comparison is simulated seconds per wall-clock second under seeded random actions, measured in one run with the
envs taking turns (``rounds`` slices each) so that the machine's load hits them alike.

v0 keeps its seeded dynamics; v1 has the desk's three solver shortcuts on (``DeskPhysicsConfig``: the desk objects
other than the target asleep until touched, the parked base on its stand without wheel contacts and fixed to the
world rather than welded), which change the dynamics slightly. Where the time goes is measured too, on the bare
physics step (``stepSimulation``) of each scene: v0's desk, v1's, v0's with the idle objects removed, and panda-gym's.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym

import mobimanip  # noqa: F401  (registers the envs)
from mobimanip.training.bench import variant_name

#: Our envs and the peer they are compared with (panda-gym's hardest single-arm task, as panda-gym registers it).
OURS = (("mobimanip/TrackGrasp-v0", {"obs_mode": "state"}), ("mobimanip/TrackGrasp-v1", {"obs_mode": "state"}))
PEER = "PandaPickAndPlace-v3"

#: The issue's target: at least this share of the peer's simulated seconds per second.
TARGET_RATIO = 0.8


def _import_panda_gym() -> None:
    try:
        import panda_gym  # noqa: F401  (registers PandaPickAndPlace-v3)
    except ImportError as err:
        raise ValueError("mobimanip bench --peers times panda-gym's PandaPickAndPlace-v3: pip install "
                         "\"mobimanip[peers]\" (or pip install panda-gym)") from err


def _stepper(env: gym.Env, seed: int) -> Callable[[], None]:
    """One env step under seeded random actions, resetting at episode ends."""
    env.reset(seed=seed)
    env.action_space.seed(seed)

    def step() -> None:
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()

    return step


def _alternate(calls: dict[str, Callable[[], None]], seconds: float, rounds: int) -> dict[str, float]:
    """Calls per second of each function, timed in ``rounds`` interleaved slices of ``seconds / rounds`` in all."""
    counts = dict.fromkeys(calls, 0)
    spent = dict.fromkeys(calls, 0.0)
    for fn in calls.values():
        fn()  # warm-up
    slice_s = seconds / (rounds * len(calls))
    for _ in range(rounds):
        for name, fn in calls.items():
            start = time.perf_counter()
            while time.perf_counter() - start < slice_s:
                fn()
                counts[name] += 1
            spent[name] += time.perf_counter() - start
    return {name: counts[name] / spent[name] for name in calls}


def _idle_objects(env: gym.Env) -> list[str]:
    unwrapped = env.unwrapped
    return [name for name in unwrapped.world.object_names if name != unwrapped.target_name]


def _without_idle_objects(env: gym.Env) -> None:
    """Remove the desk objects other than the target from a TrackGrasp env's world (a throwaway copy)."""
    for name in _idle_objects(env):
        env.unwrapped.sim.remove(name)


def bench_peers(seconds: float = 6.0, rounds: int = 6, seed: int = 0) -> dict[str, Any]:
    """TrackGrasp-v0 and -v1 (``state``) and panda-gym's PandaPickAndPlace-v3, stepped and physics-stepped in one
    run.

    Returns:
        ``envs``: per env ``steps_per_s``, ``step_s`` (simulated seconds per step), ``sim_seconds_per_s``,
        ``substep_s`` and ``substeps_per_step``; ``ratios`` (each of ours over the peer's simulated seconds per
        second), ``best`` (the larger) and ``target``; ``substep_us``: the wall time of one bare physics substep of
        v0's desk scene, of v1's (idle objects asleep, the base on its stand), of v0's with the desk objects other
        than the target removed, and of the peer's scene.

    Raises:
        ValueError: when panda-gym is not installed (with the command that installs it).
    """
    _import_panda_gym()
    ours = {env_id: gym.make(env_id, **kwargs) for env_id, kwargs in OURS}
    peer = gym.make(PEER)
    bare = gym.make(OURS[0][0], **OURS[0][1])
    try:
        bare.reset(seed=seed)
        _without_idle_objects(bare)
        steppers = {env_id: _stepper(env, seed) for env_id, env in ours.items()}
        steps = _alternate({**steppers, PEER: _stepper(peer, seed)}, seconds, rounds)
        v0, v1 = (ours[env_id].unwrapped for env_id, _ in OURS)
        for env in (v0, v1, peer):  # the bare substeps of a fresh episode's scene, not of what random actions left
            env.reset(seed=seed)
        substeps = _alternate({"v0 desk scene": v0.sim.step, "v1 desk scene": v1.sim.step,
                               "v0 without idle objects": bare.unwrapped.sim.step,
                               PEER: peer.unwrapped.sim.physics_client.stepSimulation}, seconds / 2, rounds)
        timing = {env_id: (env.unwrapped.control_dt, env.unwrapped.sim.time_step) for env_id, env in ours.items()}
        timing[PEER] = (peer.unwrapped.sim.dt, peer.unwrapped.sim.timestep)
    finally:
        for env in (*ours.values(), peer, bare):
            env.close()
    names = {env_id: variant_name(env_id, kwargs) for env_id, kwargs in OURS}
    names[PEER] = f"panda-gym {PEER}"
    envs = {names[name]: {"steps_per_s": steps[name], "step_s": step_s, "sim_seconds_per_s": steps[name] * step_s,
                          "substep_s": substep_s, "substeps_per_step": round(step_s / substep_s)}
            for name, (step_s, substep_s) in timing.items()}
    peer_rate = envs[names[PEER]]["sim_seconds_per_s"]
    ratios = {names[env_id]: envs[names[env_id]]["sim_seconds_per_s"] / peer_rate for env_id, _ in OURS}
    return {"envs": envs, "ratios": ratios, "best": max(ratios.values()), "target": TARGET_RATIO,
            "substep_us": {names.get(name, name): 1e6 / rate for name, rate in substeps.items()},
            "seconds": seconds, "seed": seed}


def format_peers(report: dict[str, Any]) -> str:
    """The report as a few lines of text."""
    lines = [f"{'env (random actions)':38s} {'steps/s':>8s} {'step':>7s} {'sim s/s':>8s}"]
    for name, row in report["envs"].items():
        lines.append(f"{name:38s} {row['steps_per_s']:8.0f} {row['step_s'] * 1e3:5.0f}ms "
                     f"{row['sim_seconds_per_s']:8.1f}   ({row['substeps_per_step']} substeps of "
                     f"{row['substep_s'] * 1e3:.2f} ms)")
    for name, ratio in report["ratios"].items():
        met = "met" if ratio >= report["target"] else "not met"
        lines.append(f"simulated seconds per second, {name} / panda-gym: {ratio:.2f} "
                     f"(target >= {report['target']:.1f}: {met})")
    lines.append("one bare physics substep (stepSimulation): " + "; ".join(
        f"{name} {us:.0f} us" for name, us in report["substep_us"].items()))
    return "\n".join(lines)


__all__ = ["OURS", "PEER", "TARGET_RATIO", "bench_peers", "format_peers"]
