"""Approach-v0: the task's rules (start, prior, goal, people, unmapped boxes, metrics) and the navigator."""

from __future__ import annotations

import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import mobimanip
from mobimanip import policies
from mobimanip.protocol import test_seeds
from mobimanip.training.evaluate import run_episode
from mobimanip.training.results import wilson_interval

ENV_ID = "mobimanip/Approach-v0"
OFFICE = Path(mobimanip.__file__).parent / "scenarios" / "office_l.yaml"


def _rollout(env: gym.Env, seed: int, steps: int) -> list:
    env.action_space.seed(seed)
    obs, info = env.reset(seed=seed)
    trace = [(obs, info["true_pose"], env.unwrapped.crowd.positions.copy())]
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        trace.append((obs, reward, info["true_pose"], env.unwrapped.crowd.positions.copy()))
        if terminated or truncated:
            break
    return trace


def _same(a: object, b: object) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, tuple | list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return bool(np.array_equal(np.asarray(a), np.asarray(b)))


def test_seeded_episodes_are_identical_people_included() -> None:
    env_a, env_b = gym.make(ENV_ID), gym.make(ENV_ID)
    try:
        a, b = _rollout(env_a, 7, 60), _rollout(env_b, 7, 60)
        assert _same(a, b)
        people = np.array([step[-1] for step in a])
        assert np.abs(people[-1] - people[0]).max() > 1.0, "the people should walk about"
        c = _rollout(env_a, 8, 5)
        assert not _same(a[0][2], c[0][2]), "another seed gives other people"
    finally:
        env_a.close()
        env_b.close()


def test_start_lies_in_the_corridor_and_inside_the_prior_goal_in_the_work_area() -> None:
    env = gym.make(ENV_ID)
    try:
        sc = env.unwrapped.scenario
        for seed in range(5):
            obs, info = env.reset(seed=seed)
            x, y, _ = info["true_pose"]
            lo, hi = sc.approach_start_region.low, sc.approach_start_region.high
            assert lo[0] <= x <= hi[0] and lo[1] <= y <= hi[1]
            box = obs["start_prior"]
            assert box[0] <= x <= box[2] and box[1] <= y <= box[3]
            gx, gy, _ = obs["goal"]
            wa = sc.work_area
            assert wa.low[0] - 1e-6 <= gx <= wa.high[0] + 1e-6 and wa.low[1] - 1e-6 <= gy <= wa.high[1] + 1e-6
            assert info["shortest_path_length"] >= math.hypot(gx - x, gy - y) - 1e-6
            assert info["collision"] == "none" and info["spl"] == 0.0 and not info["is_success"]
            assert env.unwrapped.time_limit > info["shortest_path_length"] / env.unwrapped.robot.max_linear_speed
    finally:
        env.close()


def test_a_prior_box_that_excludes_the_true_start_is_an_error_at_construction() -> None:
    with pytest.raises(ValueError, match=r"start_prior .* excludes the fixed start"):
        gym.make(ENV_ID, start=(-8.0, 5.0, 0.0), start_prior=(-5.0, 4.0, -1.0, 6.0))
    with pytest.raises(ValueError, match="does not contain the start region"):
        gym.make(ENV_ID, start_prior=(-5.0, 4.0, -1.0, 6.0))
    env = gym.make(ENV_ID, start_prior=(-14.0, 3.8, 0.0, 6.2))  # a wider box is fine
    env.close()


def test_driving_into_a_wall_is_a_static_collision_that_ends_the_episode() -> None:
    env = gym.make(ENV_ID, start=(-8.0, 5.0, math.pi / 2), num_people=0, num_obstacles=0)
    try:
        env.reset(seed=0)
        for _ in range(40):
            _, reward, terminated, _truncated, info = env.step(np.array([0.5, 0.0]))
            if terminated:
                break
        assert terminated and info["collision"] == "static" and not info["is_success"]
        assert reward < -5.0
    finally:
        env.close()


def test_the_steps_cheap_disc_bounds_never_disagree_with_the_exact_collision_and_person_tests() -> None:
    """The step skips the outline's exact tests where a disc bound settles them: over poses spread through the lobby,
    walls, boxes and people included, the bound never calls clear what the exact test finds in an obstacle, and the
    person bound never exceeds the exact gap."""
    from mobimanip.sim.world import points_in_obstacle

    env = gym.make(ENV_ID)
    try:
        env.reset(seed=4)
        unwrapped = env.unwrapped
        rng = np.random.default_rng(0)
        (x0, y0), (x1, y1) = unwrapped.scenario.wall_bounds
        low, high = (x0 - 0.5, y0 - 0.5), (x1 + 0.5, y1 + 0.5)  # outside the walls too
        clear = in_obstacle = 0
        for x, y, theta in np.c_[rng.uniform(low, high, (3000, 2)), rng.uniform(-np.pi, np.pi, 3000)]:
            unwrapped.robot.pose = np.array([x, y, theta])
            footprint = unwrapped.robot.footprint()
            exact = points_in_obstacle(unwrapped._episode_grid, footprint)
            if unwrapped._clear_of_obstacles():
                clear += 1
                assert not exact, (x, y, theta)
            in_obstacle += exact
            assert unwrapped._person_gap_bound() <= unwrapped.crowd.distance_to(footprint)
            grid_clearance = unwrapped.world.collision_clearance
            assert grid_clearance.clearance_of_point(x, y) == grid_clearance.clearance(np.array([x, y]))
        assert clear > 500 and in_obstacle > 500  # both sides of the bound are exercised
    finally:
        env.close()


def test_people_block_the_lidar() -> None:
    env = gym.make(ENV_ID, num_people=3, num_obstacles=0)
    try:
        obs, _ = env.reset(seed=3)
        crowd = env.unwrapped.crowd
        pose = np.asarray(env.unwrapped.robot.pose)
        angles = env.unwrapped.sensing.lidar.angles
        # The beam nearest each person's bearing ends at the person (when no wall is nearer).
        for person in crowd.positions:
            rel = person - pose[:2]
            distance = float(np.hypot(*rel))
            bearing = math.atan2(rel[1], rel[0]) - pose[2]
            k = int(np.argmin(np.abs(np.angle(np.exp(1j * (angles - bearing))))))
            assert obs["lidar"][k] <= distance + 0.1
    finally:
        env.close()


def test_progress_reward_follows_the_geodesic_distance() -> None:
    env = gym.make(ENV_ID, num_people=0, num_obstacles=0)
    try:
        env.reset(seed=4)
        total = 0.0
        before = env.unwrapped._geodesic_distance()
        for _ in range(8):
            _, reward, *_ = env.step(np.array([0.0, 0.5]))  # turning on the spot: no progress
            total += reward
        assert abs(total) < 1e-6 + abs(before - env.unwrapped._geodesic_distance())
    finally:
        env.close()


def test_works_in_a_second_building() -> None:
    env = gym.make(ENV_ID, scenario=str(OFFICE))
    try:
        obs, info = env.reset(seed=1)
        assert env.observation_space.contains(obs)
        _x, y, _ = info["true_pose"]
        assert y < -2.5, "Approach-v0 starts in the office's corridor"
        for _ in range(20):
            obs, *_ = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs)
    finally:
        env.close()


def _navigate(env_kwargs: dict, seeds: list[int], name: str = "navigator") -> list[dict]:
    env = gym.make(ENV_ID, **env_kwargs)
    try:
        policy = policies.make(name, env)
        return [run_episode(env, policy, s) for s in seeds]
    finally:
        env.close()


def test_navigator_reaches_the_goal_without_people() -> None:
    """The whole chain (global fix, AMCL, plan, local planner, docking) on two test seeds, nobody about."""
    records = _navigate({"num_people": 0, "num_obstacles": 0}, list(test_seeds(2)))
    for r in records:
        assert r["is_success"], r
        assert r["collision"] == "none"
        assert r["position_error"] < 0.10 and r["heading_error"] < math.radians(5)
        assert r["path_length"] < 1.3 * r["shortest_path_length"]


@pytest.mark.slow
def test_navigator_success_over_test_seeds_with_people_and_boxes() -> None:
    """20 test seeds with the defaults (3 people, 2 boxes): success >= 0.95 is the target (issue); the lower
    Wilson bound of the observed rate must stay above 0.75, and there are no static collisions."""
    records = _navigate({}, list(test_seeds(20, offset=200)))
    wins = sum(r["is_success"] for r in records)
    assert wilson_interval(wins, len(records))[1] >= 0.95
    assert wilson_interval(wins, len(records))[0] >= 0.75
    assert not any(r["collision"] == "static" for r in records)


def test_navigator_in_the_second_building() -> None:
    records = _navigate({"scenario": str(OFFICE), "num_people": 2}, list(test_seeds(1, offset=300)))
    assert records[0]["is_success"], records[0]


def test_navigator_holds_while_a_walker_is_hidden_in_the_blind_disc() -> None:
    """A walker's track that coasts (no measurement this scan) inside the lidar's blind disc holds the robot for
    ``blind_hold_time`` after the last measurement; one that is measured, or that coasts far away, does not."""
    from mobimanip.classical.people_tracking import Track
    from mobimanip.policies.navigator import ApproachState

    env = gym.make(ENV_ID, num_people=0, num_obstacles=0)
    try:
        nav = policies.make("navigator", env)
        hold = nav.params.blind_hold_time
        blind = nav.lidar.range_min + nav.params.person_radius  # 0.75 m around the scanner

        def track(position: tuple[float, float], velocity: tuple[float, float], coasting: float) -> Track:
            return Track(1, np.array(position), np.array(velocity), np.eye(4) * 0.01, True, 5.0, coasting)

        state = ApproachState(pose=np.zeros(3), time=10.0)
        nav._hold_if_hidden(track((0.4, 0.0), (1.0, 0.0), 0.0), state)  # measured this scan
        assert state.hold_until == -math.inf
        nav._hold_if_hidden(track((3.0, 0.0), (1.0, 0.0), 0.25), state)  # coasting, far from the robot
        assert state.hold_until == -math.inf
        # Last measured at (blind + 0.1) m, coasted 0.25 s at 1 m/s: now inside the disc.
        nav._hold_if_hidden(track((blind - 0.15, 0.0), (-1.0, 0.0), 0.25), state)
        assert state.hold_until == pytest.approx(10.0 - 0.25 + hold)
        # Coasted straight through the disc and out again: still held (the person may have stopped in it).
        state = ApproachState(pose=np.zeros(3), time=10.0)
        nav._hold_if_hidden(track((-1.0, 0.3), (-2.0, 0.0), 1.0), state)
        assert state.hold_until == pytest.approx(9.0 + hold)
    finally:
        env.close()


@pytest.mark.parametrize("env_id", ["mobimanip/Localization-v0", ENV_ID])
def test_localizer_observation_adds_the_localizers_estimate(env_id: str) -> None:
    from mobimanip.policies import LocalizerObservation

    env = LocalizerObservation(gym.make(env_id), "reflector-amcl")
    try:
        obs, info = env.reset(seed=int(test_seeds(1, offset=400)[0]))
        assert env.observation_space.contains(obs)
        errors = []
        for _ in range(16):
            obs, _, terminated, truncated, info = env.step(np.array([0.2, 0.1]))
            assert env.observation_space.contains(obs)
            errors.append(float(np.hypot(*(obs["pose_estimate"][:2] - np.asarray(info["true_pose"][:2])))))
            if terminated or truncated:
                break
        assert max(errors) < 0.05, errors  # the filter's error, not the prior's (metres)
    finally:
        env.close()
    with pytest.raises(ValueError, match="not one of"):
        LocalizerObservation(gym.make(ENV_ID), "amcl")
    with pytest.raises(ValueError, match="wraps"):
        LocalizerObservation(gym.make("mobimanip/TrackGrasp-v0"))


def test_goal_in_estimated_frame_resolves_metres_and_millimetres() -> None:
    """The goal relative to the estimate: the coarse entries carry metres, the fine ones millimetres, the bearing
    its direction; for Localization-v0's ``target`` and Approach-v0's ``goal`` alike."""
    from mobimanip.policies.localizer_observation import (
        HEADING_SCALES,
        POSITION_SCALES,
        GoalFeatures,
        GoalInEstimatedFrame,
        LocalizerObservation,
    )

    # The estimate at (1, 2) facing +y; the goal 3 m ahead of it and 2 mm to its right, turned by -0.01 rad.
    features = GoalFeatures.features(np.array([1.0, 2.0, np.pi / 2]), np.array([1.002, 5.0, np.pi / 2 - 0.01]))
    n = len(POSITION_SCALES)
    dx, dy = features[0:2 * n:2], features[1:2 * n:2]
    np.testing.assert_allclose(dx, np.clip(3.0 / np.array(POSITION_SCALES), -1, 1), atol=1e-5)
    np.testing.assert_allclose(dy, np.clip(-0.002 / np.array(POSITION_SCALES), -1, 1), atol=1e-5)
    heading = features[2 * n:2 * n + len(HEADING_SCALES)]
    np.testing.assert_allclose(heading, np.clip(-0.01 / np.array(HEADING_SCALES), -1, 1), atol=1e-5)
    np.testing.assert_allclose(features[-2:], [1.0, -0.002 / 3.0], atol=1e-5)
    assert dy[-1] == pytest.approx(-0.5, abs=1e-4)  # 2 mm is half of the finest scale: resolved
    np.testing.assert_array_equal(GoalFeatures.features(np.zeros(3), np.zeros(3))[-2:], [1.0, 0.0])

    for env_id in ("mobimanip/Localization-v0", ENV_ID):
        env = GoalInEstimatedFrame(LocalizerObservation(gym.make(env_id), "reflector-amcl"))
        try:
            obs, _ = env.reset(seed=int(test_seeds(1, offset=401)[0]))
            assert env.observation_space.contains(obs)
            goal = obs["target"] if "target" in obs else obs["goal"]
            np.testing.assert_array_equal(obs["goal_in_estimate"], GoalFeatures.features(obs["pose_estimate"], goal))
        finally:
            env.close()
    with pytest.raises(ValueError, match="wrap in LocalizerObservation first"):
        GoalInEstimatedFrame(gym.make(ENV_ID))
