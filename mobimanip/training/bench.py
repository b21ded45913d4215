"""``mobimanip bench``: env steps per second next to the simulator's own limits, measured in one run."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import mobimanip
from mobimanip.training.progress import progress_bar

#: Further settings of an env benched under their own name (``ENV_ID obs_mode=...``): the image modes.
ENV_VARIANTS: dict[str, list[dict[str, Any]]] = {
    "mobimanip/TrackGrasp-v0": [{"obs_mode": "detection"}, {"obs_mode": "detection", "detector": "color"},
                                {"obs_mode": "detection", "detector": "learned", "camera_size": (160, 120)},
                                {"obs_mode": "rgbd", "camera_size": (128, 128)}],
    "mobimanip/TrackGrasp-v1": [{"obs_mode": "detection"}],  # the learned detector on 160x120 frames
}


def variant_name(env_id: str, env_kwargs: dict[str, Any]) -> str:
    """``"mobimanip/TrackGrasp-v0 obs_mode=rgbd"``: the env id and the non-default kwargs of a bench row."""
    shown = [f"{k}={'x'.join(map(str, v)) if k == 'camera_size' else v}" for k, v in env_kwargs.items()]
    return " ".join([env_id, *shown])


#: Action entries held at zero in a bench, by env name: MobilePick's ``park`` (a random park far from the desk is
#: refused without a step of either world, and a bench of refused parks would time nothing). Its bench is therefore
#: of the driving phase; the parked phase is TrackGrasp-v0's step, benched in its own row.
HELD_ACTIONS: dict[str, tuple[int, ...]] = {"mobimanip/MobilePick": (-1,)}


def _sampler(env: gym.Env, env_id: str) -> Callable[[], np.ndarray]:
    """Seeded random actions for a bench, with the ``HELD_ACTIONS`` of ``env_id`` at zero."""
    held = HELD_ACTIONS.get(env_id.rsplit("-v", 1)[0], ())

    def sample() -> np.ndarray:
        action = env.action_space.sample()
        for index in held:
            action[index] = 0.0
        return action

    return sample


def _rate(fn: Callable[[], Any], seconds: float, min_calls: int = 5) -> float:
    """Calls per second of ``fn``, timed for about ``seconds``."""
    fn()  # warm-up
    calls, start = 0, time.perf_counter()
    while calls < min_calls or time.perf_counter() - start < seconds:
        fn()
        calls += 1
    return calls / (time.perf_counter() - start)


def bench_env(env_id: str, seconds: float = 3.0, seed: int = 0, rounds: int = 10,
              env_kwargs: dict[str, Any] | None = None) -> dict[str, float]:
    """Steps/s of ``env_id`` at default settings under seeded random actions, beside its simulator limit.

    The limit is the rate of the simulator calls alone that one step makes (``env.raw_step_calls()``).
    Env steps and raw calls alternate in ``rounds`` slices so that a change in the machine's load hits
    both alike; resets are timed apart (``reset_ms``, resets after the first). ``env_kwargs`` go to
    ``gym.make``.
    """
    env = gym.make(env_id, **(env_kwargs or {}))
    try:
        env.reset(seed=seed)
        env.action_space.seed(seed)
        sample = _sampler(env, env_id)
        poses = []  # a warm-up rollout: the raw calls replay its poses
        for _ in range(200):
            _, _, terminated, truncated, _ = env.step(sample())
            poses.append(env.unwrapped.robot.pose.copy())
            if terminated or truncated:
                env.reset()
        raw_call = env.unwrapped.raw_step_calls(np.array(poses))
        raw_call()
        env.reset(seed=seed)
        steps = raw_calls = 0
        stepping = raw_time = 0.0
        resets: list[float] = []
        slice_s = seconds / (2 * rounds)
        for _ in range(rounds):
            deadline = time.perf_counter() + slice_s
            while time.perf_counter() < deadline:
                action = sample()
                t0 = time.perf_counter()
                _, _, terminated, truncated, _ = env.step(action)
                stepping += time.perf_counter() - t0
                steps += 1
                if terminated or truncated:
                    t0 = time.perf_counter()
                    env.reset()
                    resets.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            while time.perf_counter() - t0 < slice_s:
                raw_call()
                raw_calls += 1
            raw_time += time.perf_counter() - t0
        while len(resets) < 10:
            t0 = time.perf_counter()
            env.reset()
            resets.append(time.perf_counter() - t0)
    finally:
        env.close()
    steps_per_s, limit = steps / stepping, raw_calls / raw_time
    return {"steps_per_s": steps_per_s, "limit_steps_per_s": limit, "fraction_of_limit": steps_per_s / limit,
            "reset_ms": 1e3 * float(np.mean(resets)), "steps": steps}


def bench_raw(seconds: float = 3.0, camera_size: tuple[int, int] = (128, 128)) -> dict[str, float]:
    """The simulator alone in the paper's lobby: physics steps, lidar scans and wrist-camera frames per second."""
    from mobimanip.envs.localization import LocalizationEnv
    from mobimanip.envs.track_grasp import DESK_STANDOFF
    from mobimanip.sim.robot import ARM_DESK_VIEW
    from mobimanip.sim.sensors import WristCamera

    env = LocalizationEnv()
    try:
        env.reset(seed=0)
        desk = env.scenario.desk
        lidar = env.lidar
        ray_from, ray_to = (a[: lidar.num_beams].copy() for a in lidar.rays(env.robot.lidar_origin(),
                                                                            env.robot.pose[2]))
        scans = _rate(lambda: env.sim.raw_ray_test(ray_from, ray_to, num_threads=lidar.num_threads), seconds)
        # Park in front of the desk with the camera looking down at the objects.
        env.robot.set_pose((desk.center[0] - DESK_STANDOFF, desk.center[1], 0.0))
        env.robot.set_arm(ARM_DESK_VIEW)
        camera = WristCamera(env.sim, *camera_size)
        position, rotation = env.robot.camera_pose()
        rng = np.random.default_rng(0)
        frames = _rate(lambda: camera.capture(position, rotation, rng, segmentation=False), seconds)
        frames_seg = _rate(lambda: camera.capture(position, rotation, rng), seconds)
        frame = camera.capture(position, rotation, rng)
        visible = [name for name, body in env.sim.bodies.items() if (frame.segmentation == body).any()]
        step = _rate(env.sim.step, seconds)  # last: the unactuated arm sags under gravity while it runs
    finally:
        env.close()
    return {"step_simulation_per_s": step, "lidar_scans_per_s": scans, "lidar_beams": lidar.num_beams,
            "camera_frames_per_s": frames, "camera_frames_with_segmentation_per_s": frames_seg,
            "camera_resolution": list(camera_size), "camera_bodies_in_view": visible}


def run_bench(env_ids: list[str] | None = None, seconds: float = 3.0, out: str | Path | None = None,
              progress: bool = True) -> dict[str, Any]:
    """Benchmark every registered env and the raw simulator; print a table; write JSON to ``out``."""
    env_ids = list(mobimanip.ENV_IDS) if env_ids is None else env_ids
    report: dict[str, Any] = {"envs": {}, "raw": {}, "version": mobimanip.__version__}
    rows = [(env_id, {}) for env_id in env_ids]
    rows += [(env_id, kwargs) for env_id in env_ids for kwargs in ENV_VARIANTS.get(env_id, [])]
    for env_id, kwargs in progress_bar(rows, desc="bench envs", disable=not progress):
        report["envs"][variant_name(env_id, kwargs)] = {**bench_env(env_id, seconds, env_kwargs=kwargs),
                                                        "env_id": env_id, "env_kwargs": kwargs}
    report["raw"] = bench_raw(seconds)
    report["localizers"] = bench_localizers()
    print(format_table(report))
    if out is not None:
        path = Path(out)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(report, indent=2) + "\n")
        plot = plot_localizers(report["localizers"], path.with_name(path.stem + "_localizers.png"))
        print(f"wrote {path} and {plot}")
    return report


def plot_localizers(curves: dict[str, dict[str, list[float]]], path: Path) -> Path:
    """Update time against particle count, on linear axes so that linear growth reads as a line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4))
    for name, curve in curves.items():
        ax.plot(curve["particles"], curve["update_ms"], "o-", label=name)
    ax.axhline(3.0, color="k", ls=":", lw=0.8, label="3 ms")
    ax.set_xlabel("particles")
    ax.set_ylabel("one filter update [ms] (60 beams)")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def format_table(report: dict[str, Any]) -> str:
    lines = [f"{'env':44s} {'steps/s':>9s} {'limit/s':>9s} {'of limit':>9s} {'reset ms':>9s}"]
    for env_id, r in report["envs"].items():
        lines.append(f"{env_id:44s} {r['steps_per_s']:9.1f} {r['limit_steps_per_s']:9.1f} "
                     f"{100 * r['fraction_of_limit']:8.1f}% {r['reset_ms']:9.2f}")
    raw = report["raw"]
    lines += ["", "raw simulator (paper lobby):",
              f"  stepSimulation            {raw['step_simulation_per_s']:9.1f} /s",
              f"  lidar scans ({raw['lidar_beams']} beams)  {raw['lidar_scans_per_s']:9.1f} /s",
              f"  camera {raw['camera_resolution'][0]}x{raw['camera_resolution'][1]} RGB-D      "
              f"{raw['camera_frames_per_s']:9.1f} frames/s "
              f"({raw['camera_frames_with_segmentation_per_s']:.1f} with segmentation)",
              f"  camera sees: {', '.join(raw['camera_bodies_in_view'])}"]
    if "localizers" in report:
        lines += ["", "localizer update (60 beams) [ms] against the particle count:"]
        for name, curve in report["localizers"].items():
            cells = "  ".join(f"{n:>6d}: {t:6.2f}" for n, t in zip(curve["particles"], curve["update_ms"], strict=True))
            lines.append(f"  {name:15s} {cells}")
    return "\n".join(lines)


def bench_localizers(particles: tuple[int, ...] = (500, 1000, 2000, 5000, 10000, 20000), repeats: int = 30,
                     seed: int = 0) -> dict[str, dict[str, list[float]]]:
    """Milliseconds per filter update of AMCL and the reflector AMCL (Algorithm 1) against the particle count.

    The inputs are a real scan (1440 beams, 60 used) and reflector returns of Localization-v0 at a reset
    pose; the count is pinned (``min_particles = max_particles``) so every update costs what its size says.
    """
    from mobimanip.classical.amcl import AMCL, AMCLParams
    from mobimanip.classical.reflector_amcl import ReflectorAMCL
    from mobimanip.envs.localization import LocalizationEnv
    from mobimanip.maps import load_landmarks, load_occupancy_map

    env = LocalizationEnv()
    try:
        obs, info = env.reset(seed=seed)
        files = env.prior_knowledge()
    finally:
        env.close()
    occupancy, landmarks = load_occupancy_map(files["map_yaml"]), load_landmarks(files["landmarks"])
    ranges = obs["lidar"].astype(float)
    angles = -np.pi + 2 * np.pi * np.arange(len(ranges)) / len(ranges)
    returns = obs["reflectors"][obs["reflector_mask"].astype(bool)].astype(float)
    truth = np.array(info["true_pose"])
    cov = np.diag([0.05**2, 0.05**2, 0.03**2])
    report: dict[str, dict[str, list[float]]] = {}
    for name in ("amcl", "reflector-amcl"):
        times = []
        for n in particles:
            params = AMCLParams(min_particles=n, max_particles=n)
            rng = np.random.default_rng(seed)
            if name == "amcl":
                filt = AMCL(occupancy, params, rng=rng)
                filt.initialize(truth, cov)

                def step(k: int, filt: AMCL = filt) -> None:
                    filt.update(np.array([0.0, 0.0, 0.0]) + k * 1e-3, ranges, angles, force_update=True)
            else:
                filt = ReflectorAMCL(occupancy, landmarks, params, rng=rng)
                filt.initialize(truth, cov)

                def step(k: int, filt: ReflectorAMCL = filt) -> None:
                    filt.update(np.array([0.0, 0.0, 0.0]) + k * 1e-3, ranges, angles, returns)
            for k in range(3):
                step(k)
            best = float("inf")
            for rep in range(5):  # the best of five rounds: the least disturbed by the machine's other load
                start = time.perf_counter()
                for k in range(repeats):
                    step(3 + (rep + 1) * repeats + k)
                best = min(best, (time.perf_counter() - start) / repeats)
            times.append(1e3 * best)
        report[name] = {"particles": list(particles), "update_ms": times}
    return report
