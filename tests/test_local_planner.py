"""The DWB-style local planner: cruising a free path, stopping at an unmapped wall, yielding to a person, and
staying inside the dynamic window."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from mobimanip.classical.local_planner import (
    LocalPlanner,
    LocalPlannerParams,
    point_along,
    project_onto_polyline,
    rectangle_discs,
)
from mobimanip.geometry import unicycle_step
from mobimanip.maps import FREE, OCCUPIED, OccupancyMap
from mobimanip.maps.clearance import ClearanceMap
from mobimanip.robot_model import CHASSIS_SIZE

RES = 0.05
PARAMS = LocalPlannerParams()
PATH = np.array([[1.0, 4.0], [13.0, 4.0]])
GOAL = np.array([13.0, 4.0, 0.0])


def _planner() -> LocalPlanner:
    grid = np.full((160, 280), FREE, np.int8)  # 14 m x 8 m
    grid[[0, -1], :] = OCCUPIED
    grid[:, [0, -1]] = OCCUPIED
    return LocalPlanner(PARAMS, ClearanceMap(OccupancyMap(grid, RES, (0.0, 0.0, 0.0))))


def _rectangle_gap(pose: np.ndarray, points: np.ndarray) -> np.ndarray:
    """True distance from points (m, 2) to the chassis rectangle at pose."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    rel = np.atleast_2d(points) - pose[:2]
    x, y = rel @ np.array([c, s]), rel @ np.array([-s, c])
    return np.hypot(np.maximum(np.abs(x) - CHASSIS_SIZE[0] / 2, 0.0), np.maximum(np.abs(y) - CHASSIS_SIZE[1] / 2, 0.0))


def _drive(planner: LocalPlanner, steps: int, obstacles=None, people=None):
    """Closed loop on the true pose; ``obstacles(k)`` and ``people(k)`` give what the planner sees at step k."""
    pose, twist = np.array([1.0, 4.0, 0.0]), np.zeros(2)
    poses, twists = [pose], [twist]
    for k in range(steps):
        plan = planner.command(pose, twist, PATH, GOAL, None if obstacles is None else obstacles(k),
                               () if people is None else people(k))
        twist = plan.twist
        pose = unicycle_step(pose, twist, PARAMS.dt)
        poses.append(pose)
        twists.append(twist)
    return np.array(poses), np.array(twists)


def _assert_in_the_window(twists: np.ndarray) -> None:
    dv, dw = np.abs(np.diff(twists, axis=0)).T
    assert dv.max() <= PARAMS.linear_accel * PARAMS.dt + 1e-9
    assert dw.max() <= PARAMS.angular_accel * PARAMS.dt + 1e-9
    assert twists[:, 0].max() <= PARAMS.max_linear_speed + 1e-12 and twists[:, 0].min() >= PARAMS.min_linear_speed
    assert np.abs(twists[:, 1]).max() <= PARAMS.max_angular_speed + 1e-12


def test_discs_cover_the_chassis() -> None:
    discs = rectangle_discs()
    assert discs.shape == (3, 3) and discs[:, 2].max() < 0.29  # much tighter than the 0.474 m circumscribed disc
    corners = np.array([[sx * CHASSIS_SIZE[0] / 2, sy * CHASSIS_SIZE[1] / 2] for sx in (-1, 1) for sy in (-1, 1)])
    assert np.all(np.min(np.hypot(*(corners[:, None] - discs[None, :, :2]).transpose(2, 0, 1)) - discs[:, 2],
                         axis=1) <= 1e-12)
    with pytest.raises(ValueError, match="count must be a positive integer, got 0"):
        rectangle_discs(count=0)


def test_polyline_helpers() -> None:
    path = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]])
    distance, arc = project_onto_polyline(np.array([[1.0, 0.5], [3.0, 1.0]]), path)
    np.testing.assert_allclose(distance, [0.5, 1.0])
    np.testing.assert_allclose(arc, [1.0, 3.0])
    np.testing.assert_allclose(point_along(path, 3.5), [2.0, 1.5])
    np.testing.assert_allclose(point_along(path, 99.0), [2.0, 2.0])


def test_params_are_validated() -> None:
    with pytest.raises(ValueError, match=r"min_linear_speed must be in \[-max_linear_speed, 0\].*got 0\.1"):
        LocalPlannerParams(min_linear_speed=0.1)
    with pytest.raises(ValueError, match="horizon must cover the stopping time"):
        LocalPlannerParams(horizon=0.5)
    with pytest.raises(ValueError, match="linear_samples must be an integer >= 2, got 1"):
        LocalPlannerParams(linear_samples=1)


def test_a_free_straight_path_is_driven_near_max_speed_and_slows_for_the_goal() -> None:
    poses, twists = _drive(_planner(), 200)
    _assert_in_the_window(twists)
    cruising = twists[(poses[:, 0] > 3.0) & (poses[:, 0] < 10.0), 0]
    assert cruising.min() >= 0.95 * PARAMS.max_linear_speed
    assert np.abs(poses[:, 1] - 4.0).max() < 0.05  # on the path
    near = np.flatnonzero(np.hypot(*(poses[:, :2] - GOAL[:2]).T) < 0.5)
    assert len(near) and twists[near[0], 0] < 0.6 * PARAMS.max_linear_speed  # slowed for the hand-over
    assert np.hypot(*(poses[-1, :2] - GOAL[:2])) < 0.5


def test_a_wall_of_scan_points_dropped_across_the_path_stops_the_robot_before_contact() -> None:
    wall = np.stack([np.full(161, 5.0), np.linspace(0.0, 8.0, 161)], axis=-1)
    dropped = {}

    def seen(k: int):
        return wall if "at" in dropped else None

    planner, pose, twist, poses, twists = _planner(), np.array([1.0, 4.0, 0.0]), np.zeros(2), [], [np.zeros(2)]
    for _ in range(240):
        if pose[0] > 3.0 and "at" not in dropped:
            dropped["at"] = len(poses)  # 2 m ahead of the centre, 1.6 m ahead of the bumper, at full speed
            assert twist[0] > 0.95 * PARAMS.max_linear_speed
        twist = planner.command(pose, twist, PATH, GOAL, seen(0)).twist
        pose = unicycle_step(pose, twist, PARAMS.dt)
        poses.append(pose)
        twists.append(twist)
    poses, twists = np.array(poses), np.array(twists)
    _assert_in_the_window(twists)
    after = poses[dropped["at"]:]
    gaps = np.array([_rectangle_gap(p, wall).min() for p in after])
    assert gaps.min() >= PARAMS.obstacle_margin - 1e-9  # never touches, and keeps the margin
    assert np.abs(twists[-20:, 0]).max() < 0.01  # stopped
    assert gaps[-1] < 0.6  # and not far short of the wall: it crept up


def test_the_robot_yields_to_a_crossing_person_and_then_continues() -> None:
    start, velocity, radius = np.array([5.0, 0.5]), np.array([0.0, 0.5]), 0.25  # reaches the path at t = 7 s

    def people(k: int):
        return [(start + k * PARAMS.dt * velocity, velocity, radius)]

    poses, twists = _drive(_planner(), 320, people=people)
    _assert_in_the_window(twists)
    person = start + PARAMS.dt * np.arange(len(poses))[:, None] * velocity
    gaps = np.array([_rectangle_gap(p, q)[0] for p, q in zip(poses, person, strict=True)]) - radius
    assert gaps.min() >= PARAMS.people_margin - 1e-9  # never within the margin
    # It yielded: slowed down well below cruising as the person crossed ahead, and passed x = 6 m later than
    # it does on the free path (the time lost waiting).
    crossing = twists[int(4.0 / PARAMS.dt):int(9.0 / PARAMS.dt), 0]
    assert crossing.min() < 0.7 * PARAMS.max_linear_speed
    free, _ = _drive(_planner(), 120)
    assert np.argmax(poses[:, 0] >= 6.0) >= np.argmax(free[:, 0] >= 6.0) + round(0.5 / PARAMS.dt)
    assert np.hypot(*(poses[-1, :2] - GOAL[:2])) < 1.0  # and went on to the goal


def test_a_command_takes_a_few_milliseconds() -> None:
    planner = _planner()
    rng = np.random.default_rng(0)
    scan = rng.uniform([0.0, 0.0], [14.0, 8.0], (400, 2))
    scan = scan[np.hypot(*(scan - (1.0, 4.0)).T) > 1.5]
    crowd = [(rng.uniform([4.0, 1.0], [12.0, 7.0]), rng.normal(0.0, 0.5, 2), 0.25) for _ in range(5)]
    planner.command(np.array([1.0, 4.0, 0.0]), np.array([0.3, 0.0]), PATH, GOAL, scan, crowd)
    start = time.perf_counter()
    for _ in range(20):
        planner.command(np.array([1.0, 4.0, 0.0]), np.array([0.3, 0.0]), PATH, GOAL, scan, crowd)
    per_command = (time.perf_counter() - start) / 20
    assert per_command < 0.03  # measured a few ms on the shared 2-core machine; the bound leaves room for its load
