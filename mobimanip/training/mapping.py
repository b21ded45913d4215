"""The mapping run: drive the robot through a scenario, build its map by SLAM and survey its reflectors.

As the paper's operators did (Sec. 3.1.1: Gmapping, the reflectors marked on the map), and as every real robot's
map is made: the occupancy grid comes from the robot's own scans on its own pose estimates
(:class:`~mobimanip.classical.mapping.HectorSLAM`), and the landmark file from its own reflector returns on those
poses (:class:`~mobimanip.classical.mapping.ReflectorSurvey`). Their errors are the mapping run's, not typed
numbers.

The run: an operator drives the robot (steering on where it really is, as a person with a joystick does) at
walking pace through a tour of the free space: points on a grid that keep the robot clear of the walls, visited
nearest first, joined by planned paths. The sensors are the v1 worlds' (beam-model reflector returns, motion
distortion, the wheel drive and its odometry). The map frame is anchored at the run's start pose, so it starts out
aligned with the world and drifts as SLAM does. An operator marks each post she placed on the map, i.e. picks the
surveyed reflector nearest to it.

The result is written as the files a real robot loads (``map.yaml`` + ``map.pgm`` as map_server writes them, and
``reflectors.yaml``) plus ``mapping.json`` (the run's settings and its measured pose and survey errors), where the
v1 envs look for them (:mod:`mobimanip.maps.built`): built once per scenario and seed, reused after.
"""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from mobimanip.classical.global_planner import GlobalPlanner
from mobimanip.classical.mapping import HectorSLAM, OccupancyGridMapper, ReflectorSurvey
from mobimanip.envs.realism import MAPPING_SENSING
from mobimanip.geometry import compose, fit_rigid, wrap_angle
from mobimanip.maps.built import built_map_dir
from mobimanip.maps.io import save_landmarks, save_occupancy_map


@dataclass(frozen=True)
class MappingSettings:
    """How the mapping run drives and maps.

    Attributes:
        speed: driving speed, m/s (walking pace with a joystick; hector_mapping copes with faster).
        tour_spacing: the tour visits points of a grid this coarse, m.
        tour_clearance: tour points keep this far from every obstacle, m.
        lookahead: the operator steers toward the path point this far ahead, m.
        resolution: map cell size, m (the packaged v0 map's).
        margin: the map's extent: the walls' bounding box plus this, m.
        max_steps: a run never takes more scans than this.
    """

    speed: float = 0.3
    tour_spacing: float = 2.0
    tour_clearance: float = 0.7
    lookahead: float = 0.5
    resolution: float = 0.05
    margin: float = 1.0
    max_steps: int = 20_000


def tour_points(clearance: Callable[[np.ndarray], np.ndarray], low: np.ndarray, high: np.ndarray,
                start: np.ndarray, spacing: float, keep: float) -> np.ndarray:
    """The tour: grid points (``spacing`` apart within ``low..high``) with ``keep`` m of clearance, visited greedily
    nearest first from ``start``; ``(k, 2)`` map-frame positions."""
    xs = np.arange(low[0] + spacing / 2, high[0], spacing)
    ys = np.arange(low[1] + spacing / 2, high[1], spacing)
    grid = np.array([(x, y) for y in ys for x in xs])
    points = grid[clearance(grid) >= keep]
    order, here, left = [], np.asarray(start, float)[:2], list(range(len(points)))
    while left:
        k = min(left, key=lambda i: float(np.hypot(*(points[i] - here))))
        order.append(k)
        left.remove(k)
        here = points[k]
    return points[order]


def _pursuit(pose: np.ndarray, path: np.ndarray, progress: int, lookahead: float, speed: float
             ) -> tuple[np.ndarray, int]:
    """The operator's command: toward the first path point ``lookahead`` ahead of the robot; turning on the spot
    when it points more than 60 degrees off."""
    while progress < len(path) - 1 and np.hypot(*(path[progress] - pose[:2])) < lookahead:
        progress += 1
    target = path[progress]
    heading = math.atan2(target[1] - pose[1], target[0] - pose[0])
    error = float(wrap_angle(heading - pose[2]))
    v = speed * max(0.0, math.cos(error)) if abs(error) < math.radians(60) else 0.0
    return np.array([v, float(np.clip(2.0 * error, -0.8, 0.8))], np.float32), progress


def _densify(waypoints: np.ndarray, step: float = 0.1) -> np.ndarray:
    points = [waypoints[0]]
    for a, b in itertools.pairwise(waypoints):
        n = max(1, math.ceil(float(np.hypot(*(b - a))) / step))
        points.extend(a + (b - a) * (i / n) for i in range(1, n + 1))
    return np.array(points)


def _stats(values: np.ndarray) -> dict[str, float]:
    return {"mean": float(np.mean(values)), "max": float(np.max(values))}


def map_errors(truths: np.ndarray, estimates: np.ndarray, surveyed: np.ndarray, true_posts: np.ndarray,
               work_area: Any) -> dict[str, Any]:
    """What the mapping run got wrong, measured against the world.

    * ``pose_error_m`` / ``heading_error_rad``: the SLAM poses against the true ones (the map frame starts at the
      run's start pose, so the world's);
    * ``world_to_map``: the rigid motions ``(x, y, theta)`` that carry world poses into the map frame, fitted to
      the run's poses (``global``) and to those in the work area (``work_area``, 1 m around it): a place in the
      world, taught in the work area, has the map coordinates the second one gives;
    * ``survey_error_m``: each marked post against the true one, as surveyed and after the global fit (what is
      left once the map's rigid offset from the world is taken out: the part a localizer feels).
    """
    lo, hi = np.asarray(work_area.low) - 1.0, np.asarray(work_area.high) + 1.0
    near = np.all((truths[:, :2] >= lo) & (truths[:, :2] <= hi), axis=1)
    fits = {"global": fit_rigid(truths[:, :2], estimates[:, :2])}
    fits["work_area"] = fit_rigid(truths[near, :2], estimates[near, :2]) if near.sum() >= 2 else fits["global"]
    aligned = np.array([compose(fits["global"], np.r_[p, 0.0])[:2] for p in true_posts])
    survey = np.hypot(*(surveyed - true_posts).T)
    survey_aligned = np.hypot(*(surveyed - aligned).T)
    return {
        "pose_error_m": _stats(np.hypot(*(estimates[:, :2] - truths[:, :2]).T)),
        "heading_error_rad": _stats(np.abs(wrap_angle(estimates[:, 2] - truths[:, 2]))),
        "world_to_map": {name: [float(v) for v in fit] for name, fit in fits.items()},
        "survey_error_m": {"per_post": survey.round(5).tolist(), **_stats(survey)},
        "survey_error_aligned_m": {"per_post": survey_aligned.round(5).tolist(), **_stats(survey_aligned)},
    }


def taught_frame_offset(surveyed: np.ndarray, true_posts: np.ndarray, work_area_to_map: np.ndarray,
                        place: np.ndarray) -> tuple[float, float]:
    """How far a localizer anchored on the surveyed posts puts a taught place from where it was taught.

    A localizer that trusts the landmark file locates the robot in the frame the surveyed posts define: the rigid
    fit of the true posts onto them. A place taught in the work area has the map coordinates of the work-area fit
    (:func:`map_errors`'s ``world_to_map["work_area"]``). Where the two fits differ, a robot docked perfectly in the
    posts' frame stands off the world place by their difference there: a floor no such localizer can go below.

    Args:
        surveyed: ``(n, 2)`` the posts as the landmark file has them, map frame, m.
        true_posts: ``(n, 2)`` the same posts in the world, m.
        work_area_to_map: ``(x, y, theta)`` the work-area fit.
        place: ``(x, y)`` or ``(x, y, theta)`` a world place, m (and rad).

    Returns:
        ``(position m, heading rad)`` of the difference at ``place``.
    """
    posts_frame = fit_rigid(np.asarray(true_posts, float), np.asarray(surveyed, float))
    pose = np.zeros(3)
    pose[:len(place)] = np.asarray(place, float)[:3]
    a, b = compose(posts_frame, pose), compose(np.asarray(work_area_to_map, float), pose)
    return float(np.hypot(*(a - b)[:2])), float(abs(wrap_angle(a[2] - b[2])))


def mapping_run(env_id: str, env_kwargs: dict[str, Any], seed: int, out_dir: Path,
                settings: MappingSettings = MappingSettings(), progress: Callable[[int, int], None] | None = None
                ) -> dict[str, Any]:
    """Drive the tour in ``env_id`` (a base env: Localization-v0 with the v1 sensor switches), build the map and
    survey the posts; write the files into ``out_dir``. Returns the ``mapping.json`` record."""
    env = gym.make(env_id, disable_env_checker=True, **env_kwargs).unwrapped
    try:
        obs, info = env.reset(seed=seed)
        scenario, world = env.scenario, env.world
        (x0, y0), (x1, y1) = scenario.wall_bounds
        low = np.array([x0 - settings.margin, y0 - settings.margin])
        high = np.array([x1 + settings.margin, y1 + settings.margin])
        start = np.asarray(info["true_pose"], float)
        planner = GlobalPlanner(world.collision_grid, inflation=0.45)
        tour = tour_points(planner.clearance.clearance, np.array([x0, y0]), np.array([x1, y1]), start,
                           settings.tour_spacing, settings.tour_clearance)
        lidar = env.sensing.lidar_info()
        angles = lidar.angles()
        mapper = OccupancyGridMapper(low, high, settings.resolution, range_max=lidar.range_max)
        slam = HectorSLAM(mapper, start)
        survey = ReflectorSurvey()
        truths, estimates, steps, here = [], [], 0, start.copy()
        for goal in tour:
            try:
                path = _densify(planner.plan(here, np.r_[goal, 0.0]).waypoints)
            except ValueError:
                continue  # a tour point the planner cannot reach from here: skip it
            k = 0
            while steps < settings.max_steps:
                truth = np.asarray(env.robot.pose, float)
                if np.hypot(*(path[-1] - truth[:2])) < 0.25:
                    break
                command, k = _pursuit(truth, path, k, settings.lookahead, settings.speed)
                obs, _, terminated, _, info = env.step(command)
                steps += 1
                estimate = slam.update(obs["odometry"], obs["lidar"], angles)
                n = int(obs["reflector_mask"].sum())
                survey.add(estimate, obs["reflectors"][:n, 0], obs["reflectors"][:n, 1])
                truth = np.asarray(info["true_pose"], float)
                truths.append(truth)
                estimates.append(estimate)
                if progress is not None:
                    progress(steps, settings.max_steps)
                if terminated and info.get("collision"):
                    raise RuntimeError(f"the mapping run collided at {truth.round(2)}; lower the speed or raise "
                                       f"tour_clearance")
            here = np.asarray(env.robot.pose, float)
        true_posts = np.asarray(world.reflector_positions, float)
        landmarks = survey.landmarks(true_posts, scenario.reflector_radius)
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        save_occupancy_map(mapper.occupancy_map(), out_dir)
        save_landmarks(landmarks, out_dir / "reflectors.yaml")
        truths_, estimates_ = np.array(truths).reshape(-1, 3), np.array(estimates).reshape(-1, 3)
        record = {
            "env_id": env_id, "env_kwargs": env_kwargs, "seed": seed, "settings": asdict(settings),
            "scans": steps, "tour_points": len(tour), "start_pose": start.tolist(),
            **map_errors(truths_, estimates_, landmarks.positions, true_posts, scenario.work_area),
        }
        (out_dir / "mapping.json").write_text(json.dumps(record, indent=2))
        return record
    finally:
        env.close()


def build_map(scenario: str | Path | None = None, seed: int = 0, out: str | Path | None = None,
              settings: MappingSettings = MappingSettings(), progress: Callable[[int, int], None] | None = None
              ) -> tuple[Path, dict[str, Any]]:
    """The mapping run of ``scenario`` (a scenario file; None for the paper's lobby) with the paper's sensors,
    from the middle of its start region facing east, written into ``out`` (default: where the v1 envs look,
    :func:`mobimanip.maps.built.built_map_dir`). Returns the directory and the ``mapping.json`` record."""
    from mobimanip.sim.scenario import DEFAULT_SCENARIO, load_scenario

    scenario_file = Path(scenario) if scenario is not None else DEFAULT_SCENARIO
    sc = load_scenario(scenario_file)
    directory = Path(out) if out is not None else built_map_dir(scenario_file, sc.name, seed, DEFAULT_SCENARIO)
    start = (*sc.start_region.center, 0.0)
    kwargs = {**MAPPING_SENSING, "settle_steps": 100_000, "start": start}  # the operator stops when she likes
    if scenario is not None:
        kwargs["scenario"] = str(scenario_file)
    record = mapping_run("mobimanip/Localization-v0", kwargs, seed, directory, settings, progress)
    return directory, record


__all__ = ["MappingSettings", "build_map", "map_errors", "mapping_run", "taught_frame_offset", "tour_points"]
