"""Passers-by (Crowd) and unmapped clutter (Clutter, with_boxes) in the paper's lobby."""

from __future__ import annotations

import math
import time
from collections.abc import Iterator

import numpy as np
import pytest

from mobimanip.maps import FREE, OCCUPIED
from mobimanip.maps.clearance import ClearanceMap
from mobimanip.sim import SimClient
from mobimanip.sim.clutter import Clutter
from mobimanip.sim.crowd import FAR, Crowd
from mobimanip.sim.scenario import Box, Region, load_scenario
from mobimanip.sim.world import World, with_boxes

DT = 0.125
LOBBY = load_scenario()
ROBOT_RADIUS = 0.47  # the 0.810 m x 0.493 m base's circumscribed circle


@pytest.fixture(scope="module")
def world() -> Iterator[World]:
    sim = SimClient()
    yield World(sim, LOBBY)
    sim.close()


@pytest.fixture(scope="module")
def clearance(world) -> ClearanceMap:
    return ClearanceMap(world.collision_grid)


def _crowd(world: World, count: int, tag: str, **kwargs) -> Crowd:
    """A crowd with body names of its own (the world is shared by the module's tests)."""
    return Crowd(world.sim, world.collision_grid, count, prefix=tag, **kwargs)


def _robot_path(k: int) -> tuple[np.ndarray, np.ndarray]:
    """A robot crossing the lobby back and forth at 0.5 m/s along y = 5 (x in [1.5, 10.5]); position, velocity."""
    period = 2 * 9.0 / 0.5
    s = (k * DT) % period / period * 2
    x = 1.5 + 9.0 * (s if s < 1 else 2 - s)
    return np.array([x, 5.0]), np.array([0.5 if s < 1 else -0.5, 0.0])


@pytest.mark.parametrize("count", [3, 6])
def test_people_keep_off_walls_each_other_and_the_robot_and_walk_around(world, clearance, count) -> None:
    crowd = _crowd(world, count, f"walker{count}")
    rng = np.random.default_rng(count)
    crowd.reset(rng, keep_clear=[(_robot_path(0)[0], ROBOT_RADIUS)])
    r = crowd.radius
    trail, speeds, robot_gap = [], [], np.inf
    for k in range(1, 3001):  # 375 s
        robot, robot_v = _robot_path(k)
        before = np.hypot(*(crowd.positions - robot).T)
        crowd.step(DT, rng, robot, robot_v, ROBOT_RADIUS)
        p = crowd.positions
        # Nobody walks into the robot's disc: a step ends outside it, or no nearer than where it began (this
        # robot drives blindly, so it may run into someone standing: that is the robot's collision).
        after = np.hypot(*(p - robot).T)
        assert (after >= np.minimum(before, r + ROBOT_RADIUS) - 1e-9).all(), (k, before, after)
        trail.append(p)
        speeds.append(np.hypot(*crowd.velocities.T))
        assert (clearance.clearance(p) >= r).all(), (k, p)
        d = np.hypot(*(p[:, None] - p[None]).transpose(2, 0, 1)) + np.eye(count) * 9
        assert d.min() >= 2 * r, (k, d.min())
        robot_gap = min(robot_gap, float(after.min()))
    trail, speeds = np.array(trail), np.array(speeds)
    # An independent wall check every 50 steps: the exact distance to the nearest non-free cell square.
    grid = world.collision_grid
    rows, cols = np.nonzero(grid.grid != FREE)
    lo = np.stack([grid.origin[0] + cols * grid.resolution, grid.origin[1] + rows * grid.resolution], 1)
    for p in trail[::50].reshape(-1, 2):
        near = np.clip(p, lo, lo + grid.resolution)
        assert np.hypot(*(near - p).T).min() >= r
    assert speeds.max() <= crowd.speed_range[1] + 1e-9
    # They walk: most of the time near their preferred speed, and few steps standing.
    assert np.median(speeds) >= crowd.speed_range[0] * 0.9 and (speeds < 0.05).mean() < 0.2
    # They cover the building: each person's positions span a box of 8 m or more across (lobby 12 x 10 m,
    # corridor 14 x 2.4 m).
    span = trail.max(axis=0) - trail.min(axis=0)
    assert (np.hypot(*span.T) >= 8.0).all(), span
    assert robot_gap < r + ROBOT_RADIUS + 0.5  # the robot did meet people on the way


def test_a_standing_robot_is_walked_around_and_never_entered(world) -> None:
    crowd = _crowd(world, 4, "stand")
    rng = np.random.default_rng(7)
    robot = np.array([5.0, 5.0])
    crowd.reset(rng, keep_clear=[(robot, ROBOT_RADIUS)])
    for _ in range(2000):
        crowd.step(DT, rng, robot, (0.0, 0.0), ROBOT_RADIUS)
        assert np.hypot(*(crowd.positions - robot).T).min() >= crowd.radius + ROBOT_RADIUS - 1e-9


def test_same_seed_same_trajectories_and_other_seed_other_ones(world) -> None:
    def run(seed: int, tag: str) -> np.ndarray:
        crowd = _crowd(world, 3, tag)
        rng = np.random.default_rng(seed)
        crowd.reset(rng)
        out = []
        for k in range(400):
            crowd.step(DT, rng, *_robot_path(k), ROBOT_RADIUS)
            out.append(crowd.positions)
        return np.array(out)

    a, b, c = run(11, "seed_a"), run(11, "seed_b"), run(12, "seed_c")
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)


def test_goals_come_from_the_regions(world) -> None:
    region = Region((6.0, 5.0), (4.0, 4.0))
    crowd = _crowd(world, 3, "regional", regions=(region,))
    rng = np.random.default_rng(3)
    crowd.reset(rng)
    goals = [crowd.goals]
    for _ in range(1500):
        crowd.step(DT, rng)
        goals.append(crowd.goals)
    goals = np.concatenate(goals)
    moved = goals[~np.isclose(goals, 0).all(axis=1)]
    inside = np.all((moved >= region.low) & (moved <= region.high), axis=1)
    # Every goal lies in the region, except a person's own spot while it waits for a reachable goal.
    assert inside.mean() > 0.9
    with pytest.raises(ValueError, match=r"regions\[0\] .* holds no free point"):
        Crowd(world.sim, world.collision_grid, 1, regions=(Region((9.6, 4.0), (0.3, 0.3)),))  # on the desk


def test_person_bodies_block_lidar_rays_and_moving_them_unblocks(world) -> None:
    sim = world.sim
    crowd = _crowd(world, 1, "blocker")
    rng = np.random.default_rng(0)
    crowd.reset(rng)
    p = crowd.positions[0]
    ray_from = np.array([[p[0] - 1.0, p[1], 0.30], [p[0], p[1] - 1.0, 1.2]])  # lidar plane, reflector top
    ray_to = ray_from + np.array([[2.0, 0, 0], [0, 2.0, 0]])
    hit = sim.ray_test_batch(ray_from, ray_to)
    # The prism's face is 1 m - r from the ray's start (within the polygon's 9 mm overshoot).
    assert np.allclose(hit * 2.0, 1.0 - crowd.radius, atol=0.01), hit
    saved = sim.save_state()
    snap = crowd.snapshot()
    for _ in range(20):
        crowd.step(DT, rng)
    assert np.hypot(*(crowd.positions[0] - p)) > 1.0
    gone = np.abs(crowd.positions[0] - p) > crowd.radius + 0.01  # off each ray's line
    assert np.array_equal(sim.ray_test_batch(ray_from, ray_to) > 0.99, gone[::-1]), (crowd.positions[0], p)
    sim.restore_state(saved)
    assert np.allclose(sim.base_pose(crowd.names[0])[0][:2], p)  # the body's pose is back...
    # ... but pybullet's restoreState leaves the ray cast's bounding boxes where they were: Crowd.restore
    # sets the poses again, which moves them.
    crowd.restore(snap)
    assert np.array_equal(crowd.positions[0], p)
    assert np.allclose(sim.ray_test_batch(ray_from, ray_to), hit)
    # distance_to / touches: the outline of a robot next to the person.
    outline = p + np.array([[crowd.radius + 0.1, 0.0], [crowd.radius + 0.1, 0.5]])
    assert crowd.distance_to(outline) == pytest.approx(0.1)
    assert not crowd.touches(outline) and crowd.touches(outline - [0.2, 0.0])


def test_an_empty_crowd_is_far_and_cheap(world) -> None:
    crowd = Crowd(world.sim, world.collision_grid, 0)
    crowd.reset(np.random.default_rng(0))
    crowd.step(DT, np.random.default_rng(0), (5.0, 5.0), (0.0, 0.0), ROBOT_RADIUS)
    assert crowd.distance_to(np.zeros((3, 2))) == FAR and math.isfinite(FAR)
    assert crowd.positions.shape == (0, 2)
    with pytest.raises(ValueError, match="count"):
        Crowd(world.sim, world.collision_grid, -1)


def test_stepping_three_people_is_cheap(world) -> None:
    crowd = _crowd(world, 3, "timed")
    rng = np.random.default_rng(5)
    crowd.reset(rng)
    steps = 2000
    best = np.inf
    for _ in range(3):
        start = time.process_time()
        for k in range(steps):
            crowd.step(DT, rng, *_robot_path(k), ROBOT_RADIUS)
        best = min(best, (time.process_time() - start) / steps)
    # ~0.5 ms on the loaded 2-core development machine (a small numpy call costs ~2-3 us there); a lidar scan
    # costs several ms. The bound leaves room for a slower CI machine.
    assert best < 2e-3, best


# ------------------------------------------------------------------------------------------------ clutter
def test_clutter_lands_in_free_space_obeys_the_predicate_and_shows_in_with_boxes(world) -> None:
    sim = world.sim
    clutter = Clutter(sim, world.collision_grid, 3)
    keep = np.array([7.6, 4.0])

    def away(box: Box) -> bool:
        return math.dist(box.center, keep) > 3.0

    grid = world.collision_grid
    for seed in range(5):
        boxes = clutter.reset(np.random.default_rng(seed), away)
        assert len(boxes) == 3 and all(away(b) for b in boxes)
        marked = with_boxes(grid, boxes)
        assert (marked.grid[grid.grid == OCCUPIED] == OCCUPIED).all()  # nothing un-marked
        added = (marked.grid == OCCUPIED) & (grid.grid != OCCUPIED)
        area = sum(b.size[0] * b.size[1] for b in boxes)
        assert abs(added.sum() * grid.resolution**2 - area) < 0.1 * area  # each footprint, once, on free cells
        assert (grid.grid[added] == FREE).all()
        for box in boxes:
            assert marked.grid[tuple(grid.world_to_cell(np.array(box.center)))] == OCCUPIED
            # The lidar sees the box: a ray at 0.30 m through its centre stops at it.
            start = np.array([[box.center[0] - 2.0, box.center[1], 0.3]])
            frac = sim.ray_test_batch(start, start + np.array([[4.0, 0.0, 0.0]]))[0]
            assert frac * 4.0 < 2.0
            low, high = np.array(sim.pb.getAABB(sim.bodies[clutter.body_name(box)]))
            assert abs((low[:2] + high[:2]) / 2 - box.center).max() < 1e-6
            assert high[2] == pytest.approx(box.size[2], abs=2e-3)  # AABB margin 1 mm
        for i, a in enumerate(boxes):  # apart from each other
            for b in boxes[i + 1:]:
                only_a = with_boxes(grid, [a]).grid == OCCUPIED
                only_b = with_boxes(grid, [b]).grid == OCCUPIED
                assert not (only_a & only_b & (grid.grid != OCCUPIED)).any()
    with pytest.raises(RuntimeError, match="clutter_0"):
        clutter.reset(np.random.default_rng(0), lambda box: False)


def test_people_avoid_clutter_given_as_free_space(world) -> None:
    clutter = Clutter(world.sim, world.collision_grid, 2, catalogue=(("crate", (1.0, 1.0, 1.0)),), prefix="crates")
    rng = np.random.default_rng(2)
    boxes = clutter.reset(rng, lambda box: box.center[0] > 1.0)  # in the lobby, where people walk
    grid = with_boxes(world.collision_grid, boxes)
    crowd = _crowd(world, 4, "cluttered")
    crowd.reset(rng, free_space=grid)
    check = ClearanceMap(grid)
    for _ in range(1500):
        crowd.step(DT, rng)
        assert (check.clearance(crowd.positions) >= crowd.radius).all()
