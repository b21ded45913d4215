"""The docking route: clearance on a map, the planner round obstacles, and the localization policies in the
lobby (they never drive into furniture; review item 11)."""

from __future__ import annotations

import itertools
import math
import re

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import mobimanip  # noqa: F401
from mobimanip import policies
from mobimanip.classical.navigation import DockingController, GoToPoseController, RoutePlanner
from mobimanip.geometry import compose
from mobimanip.maps import FREE, OCCUPIED, OccupancyMap
from mobimanip.maps.clearance import ClearanceMap
from mobimanip.protocol import test_seeds
from mobimanip.robot_model import CHASSIS_HALF_WIDTH, CHASSIS_RADIUS, CHASSIS_SIZE
from mobimanip.training.evaluate import run_episode

RES = 0.05
POST = np.array([3.0, 2.0])  # a reflector-like post, radius 4 cm, in a walled 6 m x 4 m room
POST_RADIUS = 0.04


def _room(wall_across: bool = False) -> OccupancyMap:
    grid = np.full((80, 120), FREE, np.int8)
    grid[[0, -1], :] = OCCUPIED
    grid[:, [0, -1]] = OCCUPIED
    occupancy = OccupancyMap(grid, RES, (0.0, 0.0, 0.0))
    xs, ys = occupancy.cell_centers()
    grid[(xs - POST[0]) ** 2 + (ys - POST[1]) ** 2 <= POST_RADIUS**2] = OCCUPIED
    if wall_across:
        grid[:, 60] = OCCUPIED
    return occupancy


def _planner(wall_across: bool = False) -> RoutePlanner:
    return RoutePlanner(ClearanceMap(_room(wall_across)), CHASSIS_RADIUS, CHASSIS_HALF_WIDTH)


def _distance_to_post(points: np.ndarray) -> np.ndarray:
    return np.hypot(*(np.atleast_2d(points) - POST).T) - POST_RADIUS


def _polyline(points: np.ndarray, step: float = 0.005) -> np.ndarray:
    legs = [a + np.linspace(0, 1, max(2, int(np.hypot(*(b - a)) / step)))[:, None] * (b - a)
            for a, b in itertools.pairwise(points)]
    return np.concatenate(legs)


# -- clearance ------------------------------------------------------------------------------------
@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 39), st.integers(0, 39)), min_size=1, max_size=6),
       st.floats(0.3, 1.7), st.floats(0.3, 1.7))
def test_clearance_is_a_lower_bound_within_one_and_a_half_cell_diagonals(cells, x, y) -> None:
    grid = np.full((40, 40), FREE, np.int8)
    for r, c in cells:
        grid[r, c] = OCCUPIED
    res = 0.05
    clearance = ClearanceMap(OccupancyMap(grid, res, (0.0, 0.0, 0.0)))
    # True distance from (x, y) to the nearest occupied square, or to the map's edge.
    rows, cols = np.nonzero(grid)
    dx = np.maximum(np.maximum(cols * res - x, 0.0), x - (cols + 1) * res)
    dy = np.maximum(np.maximum(rows * res - y, 0.0), y - (rows + 1) * res)
    truth = min(float(np.hypot(dx, dy).min()), x, y, 2.0 - x, 2.0 - y)
    bound = float(clearance.clearance(np.array([x, y])))
    assert bound <= truth + 1e-9
    # It errs by one diagonal by construction, plus at most half a diagonal from the point to its cell's centre.
    assert bound >= truth - 1.5 * clearance.slack - 1e-9


def test_a_thin_post_between_the_old_test_rings_is_seen() -> None:
    # The old start test looked at rings of radius r and r/2 and the centre: a 4 cm post 0.43 m from the
    # centre, between the rings at 0.287 m and 0.574 m, went unseen. The clearance sees the whole disc.
    clearance = ClearanceMap(_room())
    centre = POST + np.array([0.43, 0.0])
    assert clearance.clearance(centre) < 0.574
    assert clearance.clearance(centre) > 0.574 - 0.43 - clearance.slack - RES  # and it is not far off


# -- the planner ----------------------------------------------------------------------------------
def test_a_clear_straight_path_is_direct() -> None:
    route = _planner().plan(np.array([1.0, 3.2, 2.0]), np.array([5.0, 3.2, 0.0]))
    assert route.status == "direct"
    np.testing.assert_array_equal(route.waypoints, [[5.0, 3.2]])


def test_a_post_on_the_straight_line_is_gone_round_with_the_inflated_clearance() -> None:
    planner = _planner()
    start, goal = np.array([1.0, 2.0, 0.0]), np.array([5.0, 2.0, 0.0])
    route = planner.plan(start, goal)
    assert route.status == "detour", route.reason
    path = np.vstack([start[:2], route.waypoints])
    np.testing.assert_array_equal(path[-1], goal[:2])
    assert 3 <= len(path) <= 6  # a few shortcut legs, not a staircase of cells
    for a, b in itertools.pairwise(path):
        assert planner.leg_is_clear(a, b)
    # In true geometry: where the robot turns, its turning disc plus the margin stays off the post's
    # surface; along every leg, its half width plus the margin does.
    assert _distance_to_post(path).min() >= CHASSIS_RADIUS + planner.margin
    assert _distance_to_post(_polyline(path)).min() >= CHASSIS_HALF_WIDTH + planner.margin
    assert np.hypot(*(np.diff(path, axis=0)).T).sum() < 4.0 + 1.0  # and it is not a long way round


def test_a_wall_across_the_room_is_refused() -> None:
    route = _planner(wall_across=True).plan(np.array([1.0, 2.0, 0.0]), np.array([5.0, 2.0, 0.0]))
    assert route.status == "refused" and len(route.waypoints) == 0
    assert "no path from the start to the target keeps 0.52 m" in route.reason


@pytest.mark.parametrize("name, start, goal", [("start", (3.0, 2.3, 1.5), (5.0, 2.0, 0.0)),
                                              ("target", (1.0, 3.0, 0.0), (3.3, 2.0, 0.0))])
def test_a_start_or_target_with_no_room_to_turn_nor_a_straight_way_out_is_refused(name: str, start: tuple,
                                                                                  goal: tuple) -> None:
    route = _planner().plan(np.array(start), np.array(goal), max_reverse=0.4)
    assert route.status == "refused"
    assert route.reason.startswith(f"the {name}") and "no straight way out that keeps 0.30 m" in route.reason


@pytest.mark.parametrize("heading, backwards", [(math.pi / 2, False), (-math.pi / 2, True), (0.0, False)])
def test_a_start_with_no_room_to_turn_leaves_straight_along_its_heading(heading: float, backwards: bool) -> None:
    planner = _planner()
    start = np.array([3.0, 2.45, heading])  # 0.41 m from the post's surface: the corners would hit it turning
    assert not planner.can_turn_at(start)
    route = planner.plan(start, np.array([5.0, 3.2, 0.0]), max_reverse=0.4)
    assert route.status == "detour", route.reason
    out = route.waypoints[0] - start[:2]
    along = out @ np.array([math.cos(heading), math.sin(heading)])
    assert abs(out @ np.array([-math.sin(heading), math.cos(heading)])) < 1e-9  # on the heading's line
    assert bool(along < 0) == backwards and (abs(along) < 0.4 if backwards else along > 0)
    assert planner.can_turn_at(route.waypoints[0])


def test_bad_planner_arguments_name_the_value() -> None:
    clearance = ClearanceMap(_room())
    with pytest.raises(ValueError, match=re.escape("radius must be a positive number of metres, got -0.1")):
        RoutePlanner(clearance, -0.1, 0.2)
    with pytest.raises(ValueError, match=re.escape("half_width must be at most the circumscribed radius 0.3 m")):
        RoutePlanner(clearance, 0.3, 0.4)
    with pytest.raises(ValueError, match="margin must be a non-negative number of metres, got nan"):
        RoutePlanner(clearance, 0.5, 0.2, float("nan"))
    with pytest.raises(ValueError, match=re.escape("waypoint_tolerance must be a positive number of metres, got 0.0")):
        DockingController(_planner(), waypoint_tolerance=0.0)


# -- the docking controller ----------------------------------------------------------------------
def _drive(controller, pose: np.ndarray, target: np.ndarray, dt: float = 0.125, steps: int = 1500) -> np.ndarray:
    """Poses of a perfect unicycle driven by ``controller`` (drive then turn in each period)."""
    poses = [pose]
    for _ in range(steps):
        v, w = controller.command(poses[-1], target)
        poses.append(compose(poses[-1], np.array([v * dt, 0.0, w * dt])))
        if controller.phase in ("done", "refused"):
            break
    return np.array(poses)


def _post_to_chassis(poses: np.ndarray, post: np.ndarray = POST) -> np.ndarray:
    """Distance from the surface of a post (4 cm radius) to the chassis rectangle at each pose ``(n, 3)``, metres."""
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    d = post - poses[:, :2]
    local = np.abs(np.c_[c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]])  # post centre, base frame
    outside = np.maximum(local - np.array([CHASSIS_SIZE[0] / 2, CHASSIS_HALF_WIDTH]), 0.0)
    return np.hypot(*outside.T) - POST_RADIUS


def test_docking_round_a_post_keeps_the_chassis_clear_and_reaches_the_target() -> None:
    controller = DockingController(_planner())
    target = np.array([5.0, 2.0, 0.4])
    poses = _drive(controller, np.array([1.0, 2.0, -2.0]), target)
    assert controller.route.status == "detour" and controller.phase == "done"
    assert _post_to_chassis(poses).min() >= 0.05  # the chassis never came within 5 cm of the post
    assert np.hypot(*(poses[-1, :2] - target[:2])) < 0.004
    assert abs(math.remainder(poses[-1, 2] - target[2], 2 * math.pi)) < math.radians(0.3)


@pytest.mark.parametrize("heading", [-math.pi / 2, 0.3])
def test_docking_from_a_start_with_no_room_to_turn_turns_only_once_it_has_room(heading: float) -> None:
    controller = DockingController(_planner())
    start, target = np.array([3.0, 2.45, heading]), np.array([5.0, 3.2, 0.0])  # 0.41 m from the post's surface
    poses = _drive(controller, start, target)
    assert controller.route.status == "detour" and controller.phase == "done"
    near = np.hypot(*(poses[:, :2] - POST).T) - POST_RADIUS < CHASSIS_RADIUS  # where turning would hit
    assert near[0]
    np.testing.assert_allclose(poses[near, 2], heading, atol=1e-9)  # it drove (or backed) straight out
    gaps = _post_to_chassis(poses)
    assert gaps.min() >= gaps[0] - 1e-9  # and never came closer to the post than where it started
    assert np.hypot(*(poses[-1, :2] - target[:2])) < 0.004


def test_with_a_clear_straight_path_docking_commands_exactly_what_the_plain_controller_does() -> None:
    docking, plain = DockingController(_planner()), GoToPoseController()
    pose, target = np.array([1.0, 3.2, 2.5]), np.array([5.0, 3.2, 1.0])
    for _ in range(1500):
        command = plain.command(pose, target)
        np.testing.assert_array_equal(docking.command(pose, target), command)
        pose = compose(pose, np.array([command[0] * 0.125, 0.0, command[1] * 0.125]))
        if plain.phase == "done":
            break
    assert plain.phase == "done" and docking.route.status == "direct"


def test_a_refused_route_stands_still() -> None:
    controller = DockingController(_planner(wall_across=True))
    target = np.array([5.0, 2.0, 0.0])
    for _ in range(3):
        np.testing.assert_array_equal(controller.command(np.array([1.0, 2.0, 0.0]), target), np.zeros(2))
    assert controller.phase == "refused" and controller.route.status == "refused"


# -- in the lobby ---------------------------------------------------------------------------------
LOBBY = "mobimanip/Localization-v0"
LOBBY_POST = np.array([5.39, 2.99])  # the reflector post that stands in the start region


def _obstacle_squares_near(grid: OccupancyMap, xy: np.ndarray, reach: float) -> tuple[np.ndarray, np.ndarray]:
    """Lower-left corners ``(x, y)`` of the non-free cells within ``reach`` of ``xy`` (brute force)."""
    lo = grid.world_to_cell(xy - reach)
    hi = grid.world_to_cell(xy + reach) + 1
    window = grid.grid[lo[0]:hi[0], lo[1]:hi[1]]
    rows, cols = np.nonzero(window != FREE)
    return (grid.origin[0] + (cols + lo[1]) * grid.resolution, grid.origin[1] + (rows + lo[0]) * grid.resolution)


def _room_to_turn(grid: OccupancyMap, xy: np.ndarray, reach: float = 1.0) -> float:
    """Exact distance from ``xy`` to the nearest non-free cell square (capped at ``reach``), metres."""
    x0, y0 = _obstacle_squares_near(grid, xy, reach)
    dx = np.maximum(np.maximum(x0 - xy[0], 0.0), xy[0] - (x0 + grid.resolution))
    dy = np.maximum(np.maximum(y0 - xy[1], 0.0), xy[1] - (y0 + grid.resolution))
    return float(min(np.hypot(dx, dy).min(initial=reach), reach))


def _corridor_is_clear(grid: OccupancyMap, start: np.ndarray, target: np.ndarray, half_width: float) -> bool:
    """No non-free cell centre within ``half_width`` of the segment ``start -> target`` (brute force)."""
    middle, length = (start + target) / 2, float(np.hypot(*(target - start)))
    x0, y0 = _obstacle_squares_near(grid, middle, length / 2 + half_width + grid.resolution)
    cx, cy = x0 + grid.resolution / 2 - start[0], y0 + grid.resolution / 2 - start[1]
    axis = (target - start) / length
    along, across = cx * axis[0] + cy * axis[1], -cx * axis[1] + cy * axis[0]
    return not ((along >= 0) & (along <= length) & (np.abs(across) <= half_width)).any()


def test_random_tasks_leave_the_chassis_room_to_turn_at_both_ends_and_a_corridor_between() -> None:
    from mobimanip.envs.localization import TURN_MARGIN

    env = gym.make(LOBBY)
    grid = env.unwrapped.world.collision_grid
    outline = env.unwrapped.robot.footprint(np.zeros(3))
    radius, half_width = np.hypot(*outline.T).max(), np.abs(outline[:, 1]).max()
    assert radius == pytest.approx(CHASSIS_RADIUS)
    short = []
    for seed in test_seeds(100):
        obs, info = env.reset(seed=seed)
        start, target = np.array(info["true_pose"][:2]), obs["target"][:2].astype(float)
        for xy in (start, target):
            if _room_to_turn(grid, xy) < radius + TURN_MARGIN:
                short.append((seed, tuple(np.round(xy, 2))))
        if not _corridor_is_clear(grid, start, target, half_width):
            short.append((seed, "corridor"))
    env.close()
    assert short == []


def _episode(env: gym.Env, policy_name: str, seed: int) -> tuple[dict, object, np.ndarray]:
    """One episode: its record, the policy's route and the true poses ``(n, 3)`` after every step."""
    policy = policies.make(policy_name, env)
    poses = []
    record = run_episode(env, policy, seed, on_step=lambda _obs, info: poses.append(info["true_pose"]))
    return record, policy.route(), np.array(poses)


def test_reflector_amcl_goes_round_the_post_on_its_straight_path_and_docks() -> None:
    # The straight path from the start to the target passes 8 cm from the post: the old controller drove
    # into it.
    env = gym.make(LOBBY, start=(4.4, 2.6, 2.0), target=(7.0, 3.4, 0.3))
    for seed in test_seeds(2):
        record, route, poses = _episode(env, "reflector-amcl", seed)
        assert route.status == "detour", route.reason
        assert not record["collision"] and record["is_success"], record
        assert _post_to_chassis(poses, LOBBY_POST).min() >= 0.05  # the chassis kept 5 cm from the post
    env.close()


#: Episodes of the old start sampler in which reflector-amcl drove into a reflector post within 3 s (the one
#: at (5.39, 2.99), or at (3.75, 6.98) for 136): ``seed: (start, target)``, replayed with those poses fixed.
OLD_COLLISIONS = {126: ((5.716, 2.738, -2.496), (6.612, 5.325, -2.726)),
                  136: ((3.287, 7.016, 0.039), (6.855, 2.711, -2.410)),
                  177: ((4.354, 2.123, -0.366), (8.177, 5.222, -2.191)),  # the post on the straight path
                  196: ((5.505, 2.670, -3.060), (8.364, 3.751, 1.427))}


@pytest.mark.parametrize("seed", sorted(OLD_COLLISIONS))
def test_the_old_colliding_episodes_are_driven_out_of_or_refused_not_driven_into_the_post(seed: int) -> None:
    start, target = OLD_COLLISIONS[seed]
    env = gym.make(LOBBY, start=start, target=target)
    record, route, poses = _episode(env, "reflector-amcl", seed)
    env.close()
    assert not record["collision"]
    if route.status == "refused":  # the start is too close to the post to turn or to drive straight out
        assert route.reason.startswith("the start") and not record["is_success"]
        np.testing.assert_allclose(poses[-1], start, atol=1e-9)  # it stood still
    else:
        assert route.status == "detour" and record["is_success"], (route, record)


def test_the_seeds_that_collided_no_longer_do() -> None:
    # Test seeds in which reflector-amcl collided with the old sampler and controller.
    env = gym.make(LOBBY)
    collided = [seed for seed in (126, 196, 276) if _episode(env, "reflector-amcl", seed)[0]["collision"]]
    env.close()
    assert collided == []


@settings(max_examples=40, deadline=None)
@given(history=st.lists(st.tuples(st.floats(-0.05, 0.05), st.floats(-0.05, 0.05), st.floats(-0.5, 0.5)),
                        min_size=1, max_size=8),
       query=st.tuples(st.floats(-0.05, 0.05), st.floats(-0.05, 0.05), st.floats(-0.5, 0.5)))
def test_a_memoryless_controller_commands_a_function_of_the_pose(history, query) -> None:
    """``memoryless=True``: whatever poses came before, the command for a pose is a fresh controller's (a DAgger
    teacher's labels must not depend on the history the learner drove)."""
    target = np.array([0.0, 0.0, 0.3])
    kwargs = {"memoryless": True, "position_tolerance": 0.005, "heading_tolerance": math.radians(0.5)}
    used = GoToPoseController(**kwargs)
    for pose in history:
        used.command(np.array(pose), target)
    np.testing.assert_array_equal(used.command(np.array(query), target),
                                  GoToPoseController(**kwargs).command(np.array(query), target))


def test_the_reference_controller_latches_its_stop_and_the_memoryless_one_does_not() -> None:
    """Why the teacher needs ``memoryless``: once the reference controller has stopped at the target it keeps still
    when the pose is then turned 20 degrees away; the memoryless one turns back."""
    target = np.zeros(3)
    turned = np.array([0.0, 0.0, math.radians(20.0)])
    reference, memoryless = GoToPoseController(), GoToPoseController(memoryless=True)
    for controller in (reference, memoryless):
        np.testing.assert_array_equal(controller.command(np.zeros(3), target), [0.0, 0.0])  # arrived: stop
    np.testing.assert_array_equal(reference.command(turned, target), [0.0, 0.0])
    v, omega = memoryless.command(turned, target)
    assert v == 0.0 and omega < -0.1  # turns back towards the target heading (rad/s)


def _align_on_a_lagged_drive(pulse_align: bool, start_error: float, estimate_age: float = 0.025) -> float:
    """Final heading error (rad) of the controller turning the v1 base: its twist ramped under the base's
    acceleration limit (2.5 rad/s^2, ``Robot``'s default), then the wheel drive's dead time and lag; on the true
    heading ``estimate_age`` s ago, until the episode's end rule (four still commands)."""
    from mobimanip.sim.drive import WheelDrive, WheelGeometry

    drive = WheelDrive(WheelGeometry(0.08, 0.08, 0.5), motor_delay=0.02, motor_time_constant=0.05)
    controller = GoToPoseController(dt=0.125, heading_tolerance=math.radians(0.3), align_angular_speed=0.4,
                                    pulse_align=pulse_align)
    target = np.array([0.0, 0.0, start_error])
    part = 0.025  # the drive is stepped in parts of a control period, to keep the poses an estimate is late by
    history = [drive.pose.copy()]
    omega = 0.0
    still = 0
    for _ in range(200):
        command = controller.command(history[max(0, len(history) - 1 - round(estimate_age / part))], target)
        omega += float(np.clip(command[1] - omega, -2.5 * 0.125, 2.5 * 0.125))
        for _ in range(5):
            history.append(drive.step((0.0, omega), part))
        still = still + 1 if not command.any() else 0
        if still >= 4:
            break
    assert still >= 4, "the controller never came to rest"
    return abs(float(drive.pose[2]) - start_error)


@pytest.mark.parametrize("start_error", [0.05, 0.3, -1.2])
def test_the_pulsed_alignment_ends_inside_the_tolerance_where_the_continuous_one_coasts_past_it(
        start_error: float) -> None:
    # The continuous alignment stops once the heading is inside 0.3 deg, and the base turns on: its ramp down under
    # the acceleration limit, the drive's dead time and lag, the estimate's age. Measured 1.5-2.6 deg here, as in
    # Localization-v1 (reflector-amcl-plus, development seeds 0-9: 0.5-2.4 deg at the end, the estimate within
    # 0.1 deg). The pulsed one looks again once the base has settled.
    assert _align_on_a_lagged_drive(True, start_error) < math.radians(0.3)
    assert _align_on_a_lagged_drive(False, start_error) > math.radians(1.0)


def test_pulse_settings_are_checked() -> None:
    with pytest.raises(ValueError, match="settle_steps"):
        GoToPoseController(pulse_align=True, settle_steps=-1)
    with pytest.raises(ValueError, match="max_pulses"):
        GoToPoseController(pulse_align=True, max_pulses=0)
