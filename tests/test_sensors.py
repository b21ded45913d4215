"""Sensor models against exact geometry and their own noise models.

Every statistical bound below follows from the configured noise: sample means within 4 (pooled) or 5
(per channel, a Bonferroni-style margin over hundreds of channels) standard errors of zero, sample
standard deviations within 10 % of the configured one with >= 2000 samples (the relative standard
error of a sample std is 1/sqrt(2n) <= 1.6 %, so 10 % is more than 6 standard errors). All RNGs are
seeded, so the tests are deterministic.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Iterator

import numpy as np
import pytest

from mobimanip.geometry import back_project, wrap_angle
from mobimanip.sim import SimClient
from mobimanip.sim.client import ALL_GROUPS, RAY_GROUP, ROBOT_GROUP
from mobimanip.sim.robot import MobileManipulator
from mobimanip.sim.scenario import parse_scenario
from mobimanip.sim.sensors import (
    LIGHTING,
    Blackout,
    Lidar,
    ReflectorSensor,
    WheelOdometry,
    WristCamera,
)
from mobimanip.sim.world import POST_SIDES, World

# A 10 m x 10 m room: wall centre lines on the square [0, 10]^2, 0.2 m thick, so the inner faces are at
# 0.1 and 9.9. Posts and desk are placed off the lines x = 4 and y = 5 through the sensor pose below.
THICKNESS = 0.2
INNER_LO, INNER_HI = THICKNESS / 2, 10.0 - THICKNESS / 2
POSTS = np.array([[2.0, 2.0], [8.0, 2.0], [7.0, 7.0], [2.0, 8.0]])
POST_RADIUS, POST_HEIGHT = 0.04, 1.2
DESK_CENTER, DESK_SIZE = (8.0, 8.0), (0.6, 1.2, 0.35)
ROOM = {
    "name": "test_room",
    "walls": {"thickness": THICKNESS, "height": 2.5,
              "segments": [[0.0, 0.0, 10.0, 0.0], [10.0, 0.0, 10.0, 10.0], [10.0, 10.0, 0.0, 10.0],
                           [0.0, 10.0, 0.0, 0.0]]},
    "desk": {"center": list(DESK_CENTER), "size": list(DESK_SIZE)},
    "reflectors": {"radius": POST_RADIUS, "height": POST_HEIGHT, "positions": POSTS.tolist()},
    "start_region": {"center": [5.0, 5.0], "size": [2.0, 2.0]},
    "work_area": {"center": [5.0, 5.0], "size": [2.0, 2.0]},
}
SENSOR = np.array([4.0, 5.0, 0.30])  # lidar origin used throughout (x, y, scan height)
#: Largest distance from a post centre to its 24-sided circumscribed prism.
POST_RADIUS_MAX = POST_RADIUS / math.cos(math.pi / POST_SIDES)


def _new_room() -> tuple[SimClient, World]:
    sim = SimClient()
    return sim, World(sim, parse_scenario(copy.deepcopy(ROOM), source="test_room"))


@pytest.fixture(scope="module")
def room() -> Iterator[tuple[SimClient, World]]:
    """The room, shared read-only by the tests of this module (tests that add bodies build their own)."""
    sim, world = _new_room()
    yield sim, world
    sim.close()


def _static_ray_box(sim: SimClient, name: str, half_extents, center) -> None:
    """A static box that the lidar's rays hit."""
    sim.add_box(name, half_extents, center)
    sim.set_collision_group(name, RAY_GROUP, ALL_GROUPS)


def _inner_square_range(origin: np.ndarray, bearings: np.ndarray) -> np.ndarray:
    """Exact distance from ``origin`` (inside) to the room's inner wall faces along world bearings."""
    c, s = np.cos(bearings), np.sin(bearings)
    with np.errstate(divide="ignore"):
        tx = np.where(c > 0, (INNER_HI - origin[0]) / c, np.where(c < 0, (INNER_LO - origin[0]) / c, np.inf))
        ty = np.where(s > 0, (INNER_HI - origin[1]) / s, np.where(s < 0, (INNER_LO - origin[1]) / s, np.inf))
    return np.minimum(tx, ty)


# ------------------------------------------------------------------------------------------------ lidar
def test_lidar_beam_angles_follow_the_documented_layout(room):
    sim, _ = room
    full = Lidar(sim, num_beams=1440)
    assert full.angles[0] == -math.pi
    assert full.angle_increment == pytest.approx(math.radians(0.25), abs=1e-15)
    np.testing.assert_allclose(np.diff(full.angles), math.radians(0.25), atol=1e-12)
    assert full.angles[-1] == pytest.approx(math.pi - math.radians(0.25), abs=1e-12)
    half = Lidar(sim, num_beams=181, fov=math.pi)  # a partial fan includes both edges
    assert half.angles[0] == pytest.approx(-math.pi / 2, abs=1e-12)
    assert half.angles[-1] == pytest.approx(math.pi / 2, abs=1e-12)
    assert half.angle_increment == pytest.approx(math.radians(1.0), abs=1e-12)


def test_lidar_noiseless_ranges_match_the_wall_geometry(room):
    sim, _ = room
    lidar = Lidar(sim, num_beams=360, range_noise_std=0.0)  # 1 degree per beam, beam k at -180 + k deg
    ranges, extra = lidar.scan(SENSOR, 0.0, np.random.default_rng(0))
    assert ranges.dtype == np.float32 and ranges.shape == (360,) and extra.shape == (0,)
    ranges = ranges.astype(float)
    # Straight ahead (+x), left (+y), behind (-x), right (-y): wall centre line minus half the thickness.
    for k, expected in ((180, 10.0 - 0.1 - 4.0), (270, 10.0 - 0.1 - 5.0), (0, 4.0 - 0.1), (90, 5.0 - 0.1)):
        assert ranges[k] == pytest.approx(expected, abs=1e-4), k
    # Every beam whose ray passes clear of the posts and the desk reads the ray/inner-square distance.
    bearings = lidar.angles
    expected = _inner_square_range(SENSOR, bearings)
    direction = np.c_[np.cos(bearings), np.sin(bearings)]
    clear = np.ones(len(bearings), bool)
    for centre, clearance in [*((p, 0.3) for p in POSTS), (np.array(DESK_CENTER), 1.0)]:
        rel = centre - SENSOR[:2]
        along = direction @ rel
        across = np.abs(direction[:, 0] * rel[1] - direction[:, 1] * rel[0])
        clear &= ~((along > 0) & (along < expected) & (across < clearance))
    assert clear.sum() > 300  # the check covers nearly the whole scan
    np.testing.assert_allclose(ranges[clear], expected[clear], atol=1e-4)


@pytest.mark.parametrize("yaw_deg", [30, -90, 180, 1])
def test_lidar_yaw_shifts_the_scan_by_whole_beams(room, yaw_deg):
    sim, _ = room
    lidar = Lidar(sim, num_beams=360, range_noise_std=0.0)
    rng = np.random.default_rng(0)
    base, _ = lidar.scan(SENSOR, 0.0, rng)
    turned, _ = lidar.scan(SENSOR, math.radians(yaw_deg), rng)
    # Beam k at heading yaw points along world bearing -180 + k + yaw degrees: beam k + yaw of the base scan.
    np.testing.assert_allclose(turned, np.roll(base, -yaw_deg), atol=1e-4)
    east = (180 - yaw_deg) % 360  # the beam that now points straight at the east wall
    assert float(turned[east]) == pytest.approx(5.9, abs=1e-4)


def test_lidar_noise_is_unbiased_gaussian_with_the_configured_std(room):
    sim, _ = room
    sigma, n_scans = 0.02, 2000
    truth, _ = Lidar(sim, num_beams=360, range_noise_std=0.0).scan(SENSOR, 0.3, np.random.default_rng(0))
    noisy = Lidar(sim, num_beams=360, range_noise_std=sigma)
    rng = np.random.default_rng(1234)
    scans = np.array([noisy.scan(SENSOR, 0.3, rng)[0] for _ in range(n_scans)], dtype=float)
    assert truth.min() > 1.0 and truth.max() < 10.0  # far from range_min/range_max: no clipping
    err = scans - truth.astype(float)
    n_total = err.size
    assert abs(err.mean()) < 4 * sigma / math.sqrt(n_total)
    assert err.std() == pytest.approx(sigma, rel=0.10)
    per_beam_mean, per_beam_std = err.mean(axis=0), err.std(axis=0, ddof=1)
    assert np.abs(per_beam_mean).max() < 5 * sigma / math.sqrt(n_scans)
    np.testing.assert_allclose(per_beam_std, sigma, rtol=0.10)
    # Independent across neighbouring beams and consecutive scans.
    across_beams = np.corrcoef(err[:, :-1].ravel(), err[:, 1:].ravel())[0, 1]
    across_scans = np.corrcoef(err[:-1].ravel(), err[1:].ravel())[0, 1]
    assert abs(across_beams) < 4 / math.sqrt(n_total)
    assert abs(across_scans) < 4 / math.sqrt(n_total)


def test_lidar_without_a_return_reads_range_max(room):
    sim, _ = room
    # From the room's centre the walls are 4.9 m away and the nearest post 2.83 m: with range_max = 2.5 m
    # nothing returns, and the noise is not added to readings without a return.
    lidar = Lidar(sim, num_beams=720, range_max=2.5, range_noise_std=0.02)
    ranges, _ = lidar.scan(np.array([5.0, 5.0, 0.30]), 0.4, np.random.default_rng(0))
    assert np.all(ranges == np.float32(2.5))


def test_lidar_open_side_and_range_min():
    sim = SimClient()
    try:
        # A single wall whose near face is 2.0 m ahead (+x) spanning y in [-1, 1]; nothing else.
        _static_ray_box(sim, "wall", [0.1, 1.0, 1.0], [2.1, 0.0, 1.0])
        # A post whose near face is 0.3 m to the left: inside range_min = 0.5 m.
        _static_ray_box(sim, "close", [0.05, 0.05, 1.0], [0.0, 0.35, 1.0])
        # A post whose near face is 0.6 m behind: just beyond range_min.
        _static_ray_box(sim, "behind", [0.05, 0.1, 1.0], [-0.65, 0.0, 1.0])
        lidar = Lidar(sim, num_beams=360, range_min=0.5, range_max=20.0, range_noise_std=0.02)
        ranges, _ = lidar.scan(np.array([0.0, 0.0, 0.3]), 0.0, np.random.default_rng(0))
        bearings = lidar.angles
        on_wall = np.abs(np.tan(bearings)) * 2.0 < 0.99
        on_wall &= np.cos(bearings) > 0
        # Readings on the wall: the wall's distance plus the 2 cm noise (within 5 sigma).
        expected = 2.0 / np.cos(bearings[on_wall])
        assert np.abs(ranges[on_wall] - expected).max() < 5 * 0.02
        # The post 0.6 m behind is measured (range_min is 0.5 m).
        behind = np.abs(wrap_angle(bearings - math.pi)) < math.atan2(0.1, 0.6) - 0.02
        assert behind.sum() >= 15
        assert np.abs(ranges[behind] - 0.6 / np.abs(np.cos(bearings[behind]))).max() < 5 * 0.02
        # The open sides (no body) and the post closer than range_min read exactly range_max.
        open_side = np.abs(np.tan(bearings)) * 2.0 > 1.01
        open_side |= np.cos(bearings) < 0
        open_side &= np.abs(wrap_angle(bearings - math.pi)) > math.atan2(0.1, 0.6) + 0.02
        assert ranges[180 + 90] == np.float32(20.0)  # the beam at +90 deg hits the close post at 0.3 m
        hit_close = np.abs(bearings - math.pi / 2) < math.atan2(0.05, 0.3) - 0.02
        assert hit_close.sum() >= 15
        assert np.all(ranges[open_side | hit_close] == np.float32(20.0))
    finally:
        sim.close()


def test_lidar_does_not_see_the_robot_at_its_own_origin(room):
    """The env's configuration: the scan from inside the robot equals the scan of the empty room. (Rays
    that start inside the chassis box would miss it anyway; the next test is the one that catches rays
    hitting robot links.)"""
    sim0, _ = room
    lidar0 = Lidar(sim0, num_beams=720, range_noise_std=0.0)
    reference, _ = lidar0.scan(SENSOR, 0.0, np.random.default_rng(0))
    sim, _ = _new_room()
    try:
        robot = MobileManipulator(sim)
        robot.set_pose([SENSOR[0], SENSOR[1], 0.0])
        np.testing.assert_allclose(robot.lidar_origin(), SENSOR, atol=1e-12)
        scan, _ = Lidar(sim, num_beams=720, range_noise_std=0.0).scan(robot.lidar_origin(), 0.0,
                                                                      np.random.default_rng(0))
        np.testing.assert_array_equal(scan, reference)
    finally:
        sim.close()


def test_lidar_rays_pass_through_a_robot_in_the_scan_plane(room):
    """A robot 2 m ahead of the sensor, its chassis crossing the scan plane: a ray that may hit robot links
    stops at its rear face (so the test can see it), the lidar's rays go through to the wall."""
    sim0, _ = room
    reference, _ = Lidar(sim0, num_beams=720, range_noise_std=0.0).scan(SENSOR, 0.0, np.random.default_rng(0))
    sim, _ = _new_room()
    try:
        robot = MobileManipulator(sim)
        robot.set_pose([SENSOR[0] + 2.0, SENSOR[1], 0.0])
        ahead = SENSOR + np.array([5.0, 0.0, 0.0])
        fraction = sim.ray_test_batch(SENSOR[None], ahead[None], mask=ROBOT_GROUP)
        assert fraction[0] * 5.0 == pytest.approx(2.0 - 0.810 / 2, abs=1e-3)  # the chassis' rear face
        lidar = Lidar(sim, num_beams=720, range_noise_std=0.0)
        # The beams that robot geometry would stop if the rays could hit it.
        ray_from, ray_to = (a.copy() for a in lidar.rays(SENSOR, 0.0))
        blocked = sim.ray_test_batch(ray_from, ray_to, mask=ROBOT_GROUP) < 1.0
        assert blocked.sum() >= 15 and np.all(np.abs(lidar.angles[blocked]) < 0.2)
        scan, _ = lidar.scan(SENSOR, 0.0, np.random.default_rng(0))
        np.testing.assert_array_equal(scan, reference)
        assert np.all(scan[blocked] > 5.8)  # the east wall (5.9 m), not the robot (1.6 m)
    finally:
        sim.close()


# ------------------------------------------------------------------------------------------- reflectors
def _exact_returns(origin_xy: np.ndarray, yaw: float, posts: np.ndarray) -> np.ndarray:
    """``(k, 2)`` exact ``(range, bearing)`` of ``posts`` sorted by bearing."""
    delta = posts - origin_xy
    ranges = np.array([math.hypot(dx, dy) for dx, dy in delta])
    bearings = np.array([float(wrap_angle(math.atan2(dy, dx) - yaw)) for dx, dy in delta])
    order = np.argsort(bearings)
    return np.c_[ranges[order], bearings[order]]


def _line_of_sight(sim: SimClient, sensor: ReflectorSensor, origin: np.ndarray, height: float) -> np.ndarray:
    lidar = Lidar(sim, num_beams=8, range_noise_std=0.0)
    lidar.set_extra_targets(sensor.targets(height))
    return lidar.scan(origin, 0.0, np.random.default_rng(0))[1]


YAW = 0.3  # sensor heading for the reflector tests: no post near bearing +-pi


def test_reflector_line_of_sight_rays_stop_on_the_post_prism(room):
    sim, _ = room
    sensor = ReflectorSensor(POSTS, POST_RADIUS, POST_HEIGHT)
    los = _line_of_sight(sim, sensor, SENSOR, SENSOR[2])
    dist = np.hypot(*(POSTS - SENSOR[:2]).T)
    # The ray to a post centre ends on the circumscribed 24-gon: between r and r / cos(pi / 24) before it.
    assert np.all(dist - los >= POST_RADIUS - 1e-6)
    assert np.all(dist - los <= POST_RADIUS_MAX + 1e-6)


def test_reflector_noiseless_returns_are_the_exact_geometry(room):
    sim, _ = room
    sensor = ReflectorSensor(POSTS, POST_RADIUS, POST_HEIGHT, range_std=0.0, bearing_std=0.0)
    los = _line_of_sight(sim, sensor, SENSOR, SENSOR[2])
    returns, mask = sensor.measure(SENSOR[:2], YAW, SENSOR[2], los, 0.0, np.random.default_rng(0))
    assert returns.shape == (16, 2) and returns.dtype == np.float32
    assert mask.shape == (16,) and mask.dtype == np.int8
    np.testing.assert_array_equal(mask, [1] * 4 + [0] * 12)
    exact = _exact_returns(SENSOR[:2], YAW, POSTS)
    # Equal to the exact geometry up to the float32 storage of the observation (half an ulp) + 1e-9.
    np.testing.assert_allclose(returns[:4].astype(float), exact, rtol=2.0**-24, atol=1e-9)
    assert np.all(np.diff(returns[:4, 1]) > 0)  # sorted by bearing
    assert np.all(returns[4:] == 0)  # padding rows are zero; there are no ids to report


def test_reflector_noise_matches_the_data_sheet_stds(room):
    sim, _ = room
    range_std, bearing_std, n = 0.004, math.radians(0.1), 3000
    sensor = ReflectorSensor(POSTS, POST_RADIUS, POST_HEIGHT, range_std=range_std, bearing_std=bearing_std)
    los = _line_of_sight(sim, sensor, SENSOR, SENSOR[2])
    exact = _exact_returns(SENSOR[:2], YAW, POSTS)
    rng = np.random.default_rng(7)
    draws = []
    for _ in range(n):
        returns, mask = sensor.measure(SENSOR[:2], YAW, SENSOR[2], los, 0.0, rng)
        assert mask.sum() == 4
        draws.append(returns[:4].astype(float))
    draws = np.array(draws)
    range_err = draws[..., 0] - exact[:, 0]
    bearing_err = wrap_angle(draws[..., 1] - exact[:, 1])
    for err, std in ((range_err, range_std), (bearing_err, bearing_std)):
        assert abs(err.mean()) < 4 * std / math.sqrt(err.size)
        assert np.abs(err.mean(axis=0)).max() < 5 * std / math.sqrt(n)
        np.testing.assert_allclose(err.std(axis=0, ddof=1), std, rtol=0.10)


def test_reflector_behind_an_obstacle_is_not_reported():
    sim, _ = _new_room()
    try:
        # A box half-way between the sensor (4, 5) and post 1 (8, 2).
        _static_ray_box(sim, "occluder", [0.1, 0.1, 1.0], [6.0, 3.5, 1.0])
        sensor = ReflectorSensor(POSTS, POST_RADIUS, POST_HEIGHT, range_std=0.0, bearing_std=0.0)
        los = _line_of_sight(sim, sensor, SENSOR, SENSOR[2])
        assert los[1] < 2.5 - 0.09  # the ray to post 1 (5 m away) stops at the box
        returns, mask = sensor.measure(SENSOR[:2], YAW, SENSOR[2], los, 0.0, np.random.default_rng(0))
        assert mask.sum() == 3
        exact = _exact_returns(SENSOR[:2], YAW, POSTS[[0, 2, 3]])
        np.testing.assert_allclose(returns[:3].astype(float), exact, rtol=2.0**-24, atol=1e-9)
    finally:
        sim.close()


@pytest.mark.parametrize(
    ("range_min", "range_max", "seen"),
    [
        (0.5, 30.0, [0, 1, 2, 3]),
        (0.5, 4.5, [0, 2, 3]),  # post 1 is 5.0 m away, the others 3.61 m
        (3.7, 30.0, [1]),
        (3.7, 4.5, []),
    ],
)
def test_reflector_range_limits(room, range_min, range_max, seen):
    sim, _ = room
    sensor = ReflectorSensor(POSTS, POST_RADIUS, POST_HEIGHT, range_min=range_min, range_max=range_max,
                             range_std=0.0, bearing_std=0.0)
    los = _line_of_sight(sim, sensor, SENSOR, SENSOR[2])
    returns, mask = sensor.measure(SENSOR[:2], YAW, SENSOR[2], los, 0.0, np.random.default_rng(0))
    assert mask.sum() == len(seen)
    if seen:
        exact = _exact_returns(SENSOR[:2], YAW, POSTS[seen])
        np.testing.assert_allclose(returns[: len(seen)].astype(float), exact, rtol=2.0**-24, atol=1e-9)


def test_reflectors_lower_than_the_scan_plane_are_not_seen(room):
    sim, _ = room
    sensor = ReflectorSensor(POSTS, POST_RADIUS, POST_HEIGHT, range_std=0.0, bearing_std=0.0)
    high = POST_HEIGHT + 0.1
    los = _line_of_sight(sim, sensor, SENSOR, high)
    returns, mask = sensor.measure(SENSOR[:2], YAW, high, los, 0.0, np.random.default_rng(0))
    assert mask.sum() == 0 and np.all(returns == 0)


def test_reflector_dropout_is_binomial(room):
    sim, _ = room
    p, n = 0.5, 2000
    sensor = ReflectorSensor(POSTS, POST_RADIUS, POST_HEIGHT, dropout_prob=p)
    los = _line_of_sight(sim, sensor, SENSOR, SENSOR[2])
    rng = np.random.default_rng(3)
    counts = np.array([sensor.measure(SENSOR[:2], YAW, SENSOR[2], los, 0.0, rng)[1].sum() for _ in range(n)])
    trials = 4 * n
    assert abs(counts.sum() - (1 - p) * trials) < 4 * math.sqrt(trials * p * (1 - p))
    # Each post is kept independently: the count per scan is Binomial(4, 1/2).
    freq = np.bincount(counts, minlength=5) / n
    pmf = np.array([math.comb(4, k) for k in range(5)]) / 16
    assert np.all(np.abs(freq - pmf) < 4 * np.sqrt(pmf * (1 - pmf) / n))
    for prob, expected in ((0.0, 4), (1.0, 0)):
        s = ReflectorSensor(POSTS, POST_RADIUS, POST_HEIGHT, dropout_prob=prob)
        assert s.measure(SENSOR[:2], YAW, SENSOR[2], los, 0.0, rng)[1].sum() == expected


@pytest.mark.parametrize("as_tuple", [False, True])
def test_reflector_blackout_caps_the_count_inside_its_interval(room, as_tuple):
    sim, _ = room
    blackout = (1.0, 2.0, 2) if as_tuple else Blackout(1.0, 2.0, max_visible=2)
    sensor = ReflectorSensor(POSTS, POST_RADIUS, POST_HEIGHT, range_std=0.0, bearing_std=0.0,
                             blackouts=[blackout])
    los = _line_of_sight(sim, sensor, SENSOR, SENSOR[2])
    exact = _exact_returns(SENSOR[:2], YAW, POSTS)
    rng = np.random.default_rng(5)
    for time, expected in ((0.0, 4), (0.999, 4), (1.0, 2), (1.5, 2), (1.999, 2), (2.0, 4), (10.0, 4)):
        returns, mask = sensor.measure(SENSOR[:2], YAW, SENSOR[2], los, time, rng)
        assert mask.sum() == expected, time
        assert np.all(np.diff(returns[:expected, 1]) > 0)
        # The reported posts are true posts, exactly.
        for row in returns[:expected].astype(float):
            assert np.min(np.abs(exact - row).max(axis=1)) < 1e-6
    # Inside the blackout the two reported posts are drawn uniformly: each shows up half of the time.
    n = 2000
    shown = np.zeros(4)
    for _ in range(n):
        returns, _ = sensor.measure(SENSOR[:2], YAW, SENSOR[2], los, 1.5, rng)
        shown += np.isin(np.round(exact[:, 1], 5), np.round(returns[:2, 1].astype(float), 5))
    np.testing.assert_allclose(shown / n, 0.5, atol=4 * math.sqrt(0.25 / n))


def test_reflector_total_blackout(room):
    sim, _ = room
    sensor = ReflectorSensor(POSTS, POST_RADIUS, POST_HEIGHT, blackouts=[(0.0, 1.0)])
    los = _line_of_sight(sim, sensor, SENSOR, SENSOR[2])
    assert sensor.measure(SENSOR[:2], YAW, SENSOR[2], los, 0.5, np.random.default_rng(0))[1].sum() == 0


@pytest.mark.parametrize(
    "kwargs",
    [
        {"dropout_prob": 1.5},
        {"dropout_prob": -0.1},
        {"blackouts": [Blackout(2.0, 1.0, 2)]},
        {"blackouts": [(1.0, 1.0, 2)]},
        {"blackouts": [(0.0, 1.0, -1)]},
        {"range_std": -0.001},
        {"bearing_std": -0.001},
        {"max_returns": 3},
    ],
)
def test_reflector_sensor_rejects_invalid_arguments(kwargs):
    with pytest.raises(ValueError):
        ReflectorSensor(POSTS, POST_RADIUS, POST_HEIGHT, **kwargs)


# ------------------------------------------------------------------------------------------- odometry
def _unicycle(pose: np.ndarray, v: float, w: float, dt: float) -> np.ndarray:
    x, y, th = pose
    if w == 0.0:
        return np.array([x + v * dt * math.cos(th), y + v * dt * math.sin(th), th])
    return np.array([x + v / w * (math.sin(th + w * dt) - math.sin(th)),
                     y - v / w * (math.cos(th + w * dt) - math.cos(th)), float(wrap_angle(th + w * dt))])


def test_noiseless_odometry_is_the_true_motion_in_the_odom_frame():
    odom = WheelOdometry((0.0, 0.0, 0.0, 0.0))
    start = np.array([2.0, -1.0, 2.9])  # odom frame = the start pose
    segments = [(0.5, 0.0, 10), (0.4, 0.6, 15), (-0.3, 0.0, 8), (-0.3, -0.5, 10), (0.0, 1.0, 12),
                (0.0, -2.0, 9), (0.5, -1.2, 30), (-0.45, 0.9, 20)]
    pose = start.copy()
    c0, s0 = math.cos(start[2]), math.sin(start[2])
    rng = np.random.default_rng(0)
    for v, w, steps in segments:
        for _ in range(steps):
            after = _unicycle(pose, v, w, 0.125)
            got = odom.update(pose, after, rng)
            pose = after
            dx, dy = pose[0] - start[0], pose[1] - start[1]
            expected = np.array([c0 * dx + s0 * dy, -s0 * dx + c0 * dy, float(wrap_angle(pose[2] - start[2]))])
            np.testing.assert_allclose(got[:2], expected[:2], atol=1e-9)
            assert abs(float(wrap_angle(got[2] - expected[2]))) < 1e-9
    np.testing.assert_array_equal(odom.pose, got)
    odom.reset()
    np.testing.assert_array_equal(odom.pose, np.zeros(3))


@pytest.mark.parametrize(
    ("alphas", "after", "trans_std", "heading_std", "lateral_std"),
    [
        # 1 m straight: translation error sqrt(a3) * 1 m, no rotation error.
        ((0.0, 0.0, 0.01, 0.0), (1.0, 0.0, 0.0), 0.1, 0.0, 0.0),
        # 1 m straight: rot1 and rot2 errors sqrt(a2) * 1 m each; the heading error is their sum.
        ((0.0, 0.0004, 0.0, 0.0), (1.0, 0.0, 0.0), 0.0, math.sqrt(2 * 0.0004), 0.02),
        # 1 rad on the spot: heading error sqrt(a1) * 1 rad, translation error sqrt(a4) * 1 rad.
        ((0.0025, 0.0, 0.0, 0.0009), (0.0, 0.0, 1.0), 0.03, 0.05, 0.0),
    ],
)
def test_odometry_noise_follows_the_alpha_model(alphas, after, trans_std, heading_std, lateral_std):
    odom = WheelOdometry(alphas)
    before, after = np.zeros(3), np.array(after)
    rng = np.random.default_rng(11)
    n = 4000
    poses = []
    for _ in range(n):
        odom.reset()
        poses.append(odom.update(before, after, rng))
    poses = np.array(poses)
    # Signed distance travelled (the motion is along +x or zero), its error, and the lateral offset.
    trans_err = np.sign(poses[:, 0]) * np.hypot(poses[:, 0], poses[:, 1]) - after[0]
    heading_err = wrap_angle(poses[:, 2] - after[2])
    lateral = poses[:, 1]
    for err, std in ((trans_err, trans_std), (heading_err, heading_std), (lateral, lateral_std)):
        if std == 0.0:
            assert np.abs(err).max() < 1e-12
        else:
            assert abs(err.mean()) < 4 * std / math.sqrt(n)
            assert err.std(ddof=1) == pytest.approx(std, rel=0.10)


@pytest.mark.parametrize("alphas", [(-0.1, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, -1e-9), (0.1, 0.1, 0.1)])
def test_odometry_rejects_invalid_alphas(alphas):
    with pytest.raises(ValueError):
        WheelOdometry(alphas)


# --------------------------------------------------------------------------------------- wrist camera
W, H = 128, 96  # not square, so fx/fy scaling and cx/cy are both exercised
CAM_HEIGHT = 1.2
DOWN = np.column_stack([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])  # optical x, y, z in world


def _tilted(axis: str, angle: float) -> np.ndarray:
    """Optical frame looking 'angle' away from straight down, tilted along image ``v`` or ``u``."""
    z = np.array([math.sin(angle), 0.0, -math.cos(angle)])
    x = np.array([0.0, -1.0, 0.0]) if axis == "v" else np.array([math.cos(angle), 0.0, math.sin(angle)])
    return np.column_stack([x, np.cross(z, x), z])


def test_wrist_camera_intrinsics():
    sim = SimClient()
    try:
        for width, height in ((W, H), (640, 480), (64, 64)):
            cam = WristCamera(sim, width, height)
            f = 615.0 * width / 640
            np.testing.assert_array_equal(cam.K, [[f, 0.0, width / 2], [0.0, f, height / 2], [0.0, 0.0, 1.0]])
    finally:
        sim.close()


@pytest.mark.parametrize("height", [CAM_HEIGHT, 0.4])
def test_wrist_camera_depth_of_the_floor_straight_below(room, height):
    sim, _ = room
    cam = WristCamera(sim, W, H, depth_noise_std=0.0)
    frame = cam.capture(np.array([5.0, 5.0, height]), DOWN, np.random.default_rng(0))
    assert frame.depth.shape == (H, W) and frame.depth.dtype == np.float32
    assert frame.rgb.shape == (H, W, 3) and frame.rgb.dtype == np.uint8
    np.testing.assert_array_equal(frame.K, cam.K)
    # The floor's surface is z = 0; depth is along the optical axis, so every pixel reads the height.
    assert abs(float(frame.depth[H // 2, W // 2]) - height) < 1e-3
    assert np.abs(frame.depth - height).max() < 1e-3


@pytest.mark.parametrize(
    "axis",
    ["u", "v"],
)
def test_wrist_camera_pixels_back_project_onto_the_floor(room, axis):
    """Back-projecting pixel ``(u, v)`` (OpenCV/ROS convention: integer pixel centres) with its depth
    through K lands on the floor, for a view whose depth varies along image ``u`` or ``v``."""
    sim, _ = room
    cam = WristCamera(sim, W, H, depth_noise_std=0.0)
    position, rotation = np.array([5.0, 5.0, CAM_HEIGHT]), _tilted(axis, math.radians(35))
    frame = cam.capture(position, rotation, np.random.default_rng(0))
    u, v = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    points = position + back_project(np.stack([u, v], -1), frame.depth.astype(float), cam.K) @ rotation.T
    assert frame.depth.max() < 3.0  # every pixel sees the floor
    assert np.abs(points[..., 2]).max() < 1e-3


def _marker_centroids(width: int, height: int, centres: list[tuple[float, float]]):
    sim = SimClient()
    try:
        sim.add_plane("floor")
        for k, (x, y) in enumerate(centres):
            sim.add_box(f"marker_{k}", [0.04, 0.04, 0.001], [x, y, 0.001], color=(0.9, 0.1, 0.1, 1.0))
        cam = WristCamera(sim, width, height, depth_noise_std=0.0)
        frame = cam.capture(np.array([0.0, 0.0, CAM_HEIGHT]), DOWN, np.random.default_rng(0))
        found, predicted = [], []
        for k, (x, y) in enumerate(centres):
            rows, cols = np.nonzero(frame.segmentation == sim.bodies[f"marker_{k}"])
            assert len(rows) > 30
            found.append((cols.mean(), rows.mean()))
            p_cam = DOWN.T @ (np.array([x, y, 0.002]) - [0.0, 0.0, CAM_HEIGHT])
            predicted.append(((cam.K @ p_cam) / p_cam[2])[:2])
        return np.array(found), np.array(predicted)
    finally:
        sim.close()


MARKERS = [(0.0, 0.0), (0.15, 0.1), (-0.31, 0.17), (0.27, -0.23), (-0.12, -0.29), (0.43, 0.05)]


def test_wrist_camera_image_axes_follow_the_optical_frame():
    found, _ = _marker_centroids(W, H, MARKERS)
    # Optical +x (world +x here) is image right, optical +y (world -y here) is image down.
    for (x, y), (u, v) in zip(MARKERS, found, strict=True):
        if abs(x) > 0.05:
            assert (u > W / 2) == (x > 0)
        if abs(y) > 0.05:
            assert (v > H / 2) == (y < 0)
    # The image scale is the focal length: marker spacing in pixels = fx * metres / depth, to the 1 px that
    # two centroids (each quantised to 0.5 px) allow.
    spread_px = np.ptp(found[:, 0])
    spread_m = np.ptp([x for x, _ in MARKERS])
    assert spread_px == pytest.approx(615.0 * W / 640 * spread_m / (CAM_HEIGHT - 0.002), abs=1.0)


@pytest.mark.parametrize(
    "axis",
    [0, 1],
    ids=["u", "v"],
)
def test_wrist_camera_marker_centroids_match_the_intrinsics(axis):
    """A flat square facing the camera images to a square centred on the projection of its centre through
    K (OpenCV convention: integer pixel centres); sampling quantises each edge by at most half a pixel, so
    the mask centroid is within 0.5 px of the prediction."""
    found, predicted = _marker_centroids(W, H, MARKERS)
    err = found[:, axis] - predicted[:, axis]
    assert np.abs(err).max() <= 0.5
    assert abs(err.mean()) < 0.25


def test_wrist_camera_lighting_presets_order_the_brightness(room):
    sim, _ = room
    position, rotation = np.array([5.0, 5.0, CAM_HEIGHT]), _tilted("v", math.radians(35))
    means = {}
    for lighting in ("dark", "normal", "high"):
        frame = WristCamera(sim, W, H, lighting=lighting).capture(position, rotation, np.random.default_rng(0))
        means[lighting] = float(frame.rgb.mean())
    # Differences many times larger than any noise effect on a 36864-value mean (< 0.1 level).
    assert means["dark"] + 20 < means["normal"] < means["high"] - 10, means
    with pytest.raises(ValueError, match="lighting"):
        WristCamera(sim, W, H, lighting="dim")
    with pytest.raises(ValueError):
        WristCamera(sim, 4, 4)


def test_wrist_camera_seeded_noise_is_reproducible(room):
    sim, _ = room
    sigma = 0.01
    cam = WristCamera(sim, W, H, lighting="dark", depth_noise_std=sigma)
    position, rotation = np.array([5.0, 5.0, CAM_HEIGHT]), _tilted("v", math.radians(35))
    a = cam.capture(position, rotation, np.random.default_rng(42))
    b = cam.capture(position, rotation, np.random.default_rng(42))
    c = cam.capture(position, rotation, np.random.default_rng(43))
    np.testing.assert_array_equal(a.rgb, b.rgb)
    np.testing.assert_array_equal(a.depth, b.depth)
    np.testing.assert_array_equal(a.segmentation, c.segmentation)  # labels carry no noise
    # Different seeds: independent noise, so the relative depth difference has std sqrt(2) sigma.
    clean = WristCamera(sim, W, H, lighting="dark", depth_noise_std=0.0).capture(
        position, rotation, np.random.default_rng(0)).depth.astype(float)
    rel = (a.depth.astype(float) - c.depth.astype(float)) / clean
    assert rel.std() == pytest.approx(math.sqrt(2) * sigma, rel=0.10)
    rgb_diff = a.rgb.astype(float) - c.rgb.astype(float)
    assert rgb_diff.std() == pytest.approx(math.sqrt(2) * LIGHTING["dark"]["noise_std"], rel=0.10)


def _flat_camera(monkeypatch, lighting: str, depth_noise_std: float, grey: int = 128, buffer=0.9):
    """A camera whose renderer returns a given frame (uniform grey, depth ``buffer``), so the depth
    conversion and the noise model are seen on their own."""
    sim = SimClient()

    def fake_image(width, height, view, projection, light, segmentation=True):
        rgba = np.full((height, width, 4), grey, np.uint8)
        depth_buffer = np.broadcast_to(np.asarray(buffer, np.float32), (height, width)).copy()
        return rgba, depth_buffer, np.zeros((height, width), np.int32)

    monkeypatch.setattr(sim, "camera_image", fake_image)
    cam = WristCamera(sim, W, H, lighting=lighting, depth_noise_std=depth_noise_std)
    return sim, cam


def test_wrist_camera_depth_buffer_linearisation(monkeypatch):
    near, far = 0.07, 5.0
    z = np.linspace(near, far, W * H).reshape(H, W)
    buffer = (1.0 / near - 1.0 / z) / (1.0 / near - 1.0 / far)  # OpenGL depth buffer of depth z
    sim, cam = _flat_camera(monkeypatch, "normal", 0.0, buffer=buffer)
    try:
        assert (cam.near, cam.far) == (near, far)
        frame = cam.capture(np.zeros(3), DOWN, np.random.default_rng(0))
        # Exact up to the float32 depth buffer (relative 6e-8, amplified by at most far / near ~ 71).
        np.testing.assert_allclose(frame.depth, z, rtol=1e-5)
    finally:
        sim.close()


@pytest.mark.parametrize("lighting", sorted(LIGHTING))
def test_wrist_camera_depth_noise(monkeypatch, lighting):
    sigma, buffer = 0.02, 0.9
    sim, cam = _flat_camera(monkeypatch, lighting, sigma, buffer=buffer)
    try:
        frame = cam.capture(np.zeros(3), DOWN, np.random.default_rng(1))
        # OpenGL depth buffer b of a point at depth z: b = (1/near - 1/z) / (1/near - 1/far).
        true_depth = 1.0 / (1.0 / cam.near - buffer * (1.0 / cam.near - 1.0 / cam.far))
        rel = frame.depth.astype(float) / true_depth - 1.0
        assert abs(rel.mean()) < 4 * sigma / math.sqrt(rel.size)
        assert rel.std() == pytest.approx(sigma, rel=0.10)
    finally:
        sim.close()


@pytest.mark.parametrize("lighting", sorted(LIGHTING))
def test_wrist_camera_rgb_noise_std(monkeypatch, lighting):
    sim, cam = _flat_camera(monkeypatch, lighting, 0.0)
    try:
        frame = cam.capture(np.zeros(3), DOWN, np.random.default_rng(2))
        err = frame.rgb.astype(float) - 128.0
        std = LIGHTING[lighting]["noise_std"]
        # Integer quantisation adds a variance of 1/12 level^2: std sqrt(sigma^2 + 1/12), within 10 % here.
        assert err.std() == pytest.approx(std, rel=0.10)
    finally:
        sim.close()


@pytest.mark.parametrize("lighting", sorted(LIGHTING))
def test_wrist_camera_rgb_noise_is_unbiased(monkeypatch, lighting):
    sim, cam = _flat_camera(monkeypatch, lighting, 0.0)
    try:
        frame = cam.capture(np.zeros(3), DOWN, np.random.default_rng(2))
        err = frame.rgb.astype(float) - 128.0
        std = math.sqrt(LIGHTING[lighting]["noise_std"] ** 2 + 1 / 12)
        assert abs(err.mean()) < 4 * std / math.sqrt(err.size)
    finally:
        sim.close()
