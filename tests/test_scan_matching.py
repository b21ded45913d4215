"""Hector-style scan-to-map matching (:mod:`mobimanip.classical.scan_matching`) on ray-cast scans.

Scans are synthesised on the packaged lobby map (0.05 m cells) by a small pure-numpy ray caster, so the
map is exactly the world the scans come from; the remaining errors are those of the matcher (grid
quantisation, blur, range noise).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from mobimanip.classical.scan_matching import (
    HectorMatcher,
    HectorPoseTracker,
    MultiResolutionMap,
    occupancy_probability,
)
from mobimanip.geometry import compose, inverse, wrap_angle
from mobimanip.maps import FREE, OCCUPIED, UNKNOWN, OccupancyMap, load_occupancy_map, packaged_map_dir

RANGE_MAX = 30.0
ANGLES = -np.pi + np.arange(1440) * 2 * np.pi / 1440  # the env's lidar bearings, base frame
LOBBY_POSES = np.array([[3.0, 5.0, 0.3], [6.0, 3.0, -1.0], [8.5, 6.5, 2.0], [4.5, 2.0, -2.5],
                        [10.0, 2.0, 1.2], [7.0, 8.0, 0.0]])


def ray_cast(occ: OccupancyMap, pose: np.ndarray, angles: np.ndarray, range_max: float = RANGE_MAX,
             chunk: int = 128) -> np.ndarray:
    """Ranges (m) from ``pose`` (map frame) along ``angles`` (base frame) to the first OCCUPIED cell.

    Marches in steps of a quarter cell and reports the middle of the step that entered the occupied
    cell (an unbiased estimate of the free/occupied boundary); ``range_max`` when nothing is hit within
    ``range_max`` or before leaving the grid.
    """
    step = occ.resolution / 4
    rows, cols = occ.grid.shape
    occupied = occ.grid == OCCUPIED
    ranges = np.full(len(angles), range_max)
    dx, dy = np.cos(pose[2] + angles) / occ.resolution, np.sin(pose[2] + angles) / occ.resolution
    u0, v0 = (pose[0] - occ.origin[0]) / occ.resolution, (pose[1] - occ.origin[1]) / occ.resolution
    active = np.arange(len(angles))
    n_steps = int(range_max / step)
    for start in range(1, n_steps + 1, chunk):  # march in chunks, dropping beams that hit or left the grid
        d = np.arange(start, min(start + chunk, n_steps + 1)) * step
        col = np.floor(u0 + dx[active, None] * d).astype(np.intp)
        row = np.floor(v0 + dy[active, None] * d).astype(np.intp)
        inside = (row >= 0) & (row < rows) & (col >= 0) & (col < cols)
        hit = inside & occupied[np.clip(row, 0, rows - 1), np.clip(col, 0, cols - 1)]
        first = hit.argmax(axis=1)
        got = hit[np.arange(len(active)), first]
        ranges[active[got]] = d[first[got]] - step / 2
        active = active[~got & inside[:, -1]]
        if len(active) == 0:
            break
    return ranges


def noisy(ranges: np.ndarray, std: float, rng: np.random.Generator) -> np.ndarray:
    """Gaussian range noise on the returns (no-return beams stay at ``RANGE_MAX``)."""
    return np.where(ranges < RANGE_MAX, ranges + std * rng.standard_normal(ranges.shape), ranges)


def offsets(distance: float, rotation: float, count: int) -> np.ndarray:
    """``count`` pose offsets at ``distance`` m in evenly spread directions, rotations +-``rotation``."""
    phi = np.arange(count) * 2 * np.pi / count + 0.3
    return np.c_[distance * np.cos(phi), distance * np.sin(phi), rotation * (-1.0) ** np.arange(count)]


def errors(pose: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    return float(np.hypot(*(pose[:2] - truth[:2]))), float(abs(wrap_angle(pose[2] - truth[2])))


@pytest.fixture(scope="module")
def occ() -> OccupancyMap:
    return load_occupancy_map(packaged_map_dir() / "map.yaml")


@pytest.fixture(scope="module")
def matcher(occ: OccupancyMap) -> HectorMatcher:
    return HectorMatcher(occ)


@pytest.fixture(scope="module")
def scans(occ: OccupancyMap) -> list[np.ndarray]:
    return [ray_cast(occ, pose, ANGLES) for pose in LOBBY_POSES]


# -- the map pyramid -------------------------------------------------------------------------------
def test_bilinear_interpolation_at_and_between_cell_centres() -> None:
    rng = np.random.default_rng(0)
    grid = rng.choice(np.array([FREE, OCCUPIED, UNKNOWN], np.int8), size=(5, 6))
    tiny = OccupancyMap(grid, 0.1, (-0.3, 0.2, 0.0))
    mmap = MultiResolutionMap(tiny, levels=2, smoothing_sigma=0.0, hide_interior=False)
    expected = np.select([grid == FREE, grid == OCCUPIED], [0.0, 1.0], 0.5)
    xs, ys = tiny.cell_centers()
    value, _ = mmap.value_and_gradient(0, np.c_[xs.ravel(), ys.ravel()])
    np.testing.assert_allclose(value.reshape(grid.shape), expected, atol=1e-12)
    # Half-way between horizontal / vertical neighbours: their average; at a shared corner: the mean of four.
    mid_x = np.c_[(xs[:, :-1] + 0.05).ravel(), ys[:, :-1].ravel()]
    np.testing.assert_allclose(mmap.value_and_gradient(0, mid_x)[0],
                               ((expected[:, :-1] + expected[:, 1:]) / 2).ravel(), atol=1e-12)
    mid_y = np.c_[xs[:-1].ravel(), (ys[:-1] + 0.05).ravel()]
    np.testing.assert_allclose(mmap.value_and_gradient(0, mid_y)[0],
                               ((expected[:-1] + expected[1:]) / 2).ravel(), atol=1e-12)
    corner = np.c_[(xs[:-1, :-1] + 0.05).ravel(), (ys[:-1, :-1] + 0.05).ravel()]
    quad = (expected[:-1, :-1] + expected[:-1, 1:] + expected[1:, :-1] + expected[1:, 1:]) / 4
    np.testing.assert_allclose(mmap.value_and_gradient(0, corner)[0], quad.ravel(), atol=1e-12)
    # A quarter of the way: the linear blend.
    quarter = np.c_[(xs[:, :-1] + 0.025).ravel(), ys[:, :-1].ravel()]
    np.testing.assert_allclose(mmap.value_and_gradient(0, quarter)[0],
                               (0.75 * expected[:, :-1] + 0.25 * expected[:, 1:]).ravel(), atol=1e-12)
    # Level 1: 0.2 m cells, each the maximum of its 2 x 2 block (the grid padded north with unknown).
    padded = np.vstack([expected, np.full((1, 6), 0.5)])
    block_max = padded.reshape(3, 2, 3, 2).max(axis=(1, 3))
    cx = tiny.origin[0] + (np.arange(3) + 0.5) * 0.2
    cy = tiny.origin[1] + (np.arange(3) + 0.5) * 0.2
    gx, gy = np.meshgrid(cx, cy)
    np.testing.assert_allclose(mmap.value_and_gradient(1, np.c_[gx.ravel(), gy.ravel()])[0], block_max.ravel(),
                               atol=1e-12)


@pytest.mark.parametrize("level", [0, 1, 2])
def test_gradient_is_the_derivative_of_the_interpolation(occ: OccupancyMap, level: int) -> None:
    mmap = MultiResolutionMap(occ, levels=3, smoothing_sigma=0.5)
    rng = np.random.default_rng(level)
    pts = rng.uniform([0.2, 0.2], [11.8, 9.8], size=(4000, 2))
    cells = (pts - mmap.origins[level]) / mmap.resolutions[level]
    frac = cells - np.floor(cells)
    pts = pts[((frac > 1e-3) & (frac < 1 - 1e-3)).all(axis=1)]  # central differences stay in one cell
    _, grad = mmap.value_and_gradient(level, pts)
    h = 1e-6
    for axis in (0, 1):
        step = np.zeros(2)
        step[axis] = h
        fd = (mmap.value_and_gradient(level, pts + step)[0] - mmap.value_and_gradient(level, pts - step)[0]) / (2 * h)
        np.testing.assert_allclose(grad[:, axis], fd, atol=1e-6)
    assert np.abs(grad).max() > 0.5 / mmap.resolutions[level]  # the points do sample the faces


def test_outside_the_map_reads_unknown_with_zero_gradient(occ: OccupancyMap) -> None:
    mmap = MultiResolutionMap(occ)
    far = np.array([[-100.0, 5.0], [50.0, 50.0], [0.0, -30.0]])
    for level in range(mmap.levels):
        value, grad = mmap.value_and_gradient(level, far)
        np.testing.assert_array_equal(value, 0.5)
        np.testing.assert_array_equal(grad, 0.0)


def test_only_the_faces_seen_from_free_space_are_occupied(occ: OccupancyMap) -> None:
    prob = occupancy_probability(occ.grid)
    assert set(np.unique(prob)) == {0.0, 0.5, 1.0}
    np.testing.assert_array_equal(prob[occ.grid == FREE], 0.0)
    # The 0.15 m lobby south wall (y in [-0.075, 0.1] m): the face row is 1, the rows behind it unknown.
    col = occ.world_to_cell(np.array([6.0, 0.0]))[1]
    rows = occ.world_to_cell(np.array([[6.0, -0.05], [6.0, 0.075], [6.0, 0.125]]))[:, 0]
    assert occ.grid[rows[0], col] == OCCUPIED
    assert prob[rows[1], col] == 1.0 and prob[rows[0], col] == 0.5 and prob[rows[2], col] == 0.0


# -- matching --------------------------------------------------------------------------------------
def test_match_converges_from_a_nearby_start(matcher: HectorMatcher, scans: list[np.ndarray]) -> None:
    """0.15 m / 0.1 rad off, 5 cm cells: measured 3.5 mm mean, 5 mm max position error, 1 mrad heading."""
    pos, rot = [], []
    for truth, ranges in zip(LOBBY_POSES, scans, strict=True):
        for off in offsets(0.15, 0.1, 4):
            e_pos, e_rot = errors(matcher.match(ranges, ANGLES, truth + off).pose, truth)
            pos.append(e_pos)
            rot.append(e_rot)
    assert max(pos) < 0.01 and np.mean(pos) < 0.005
    assert max(rot) < 0.005


def test_match_with_range_noise(matcher: HectorMatcher, scans: list[np.ndarray]) -> None:
    """2 cm range noise (seeded): measured 6 mm mean, 8 mm max (up to 11 mm with other seeds)."""
    rng = np.random.default_rng(7)
    pos, rot = [], []
    for truth, ranges in zip(LOBBY_POSES, scans, strict=True):
        scan = noisy(ranges, 0.02, rng)
        for off in offsets(0.15, 0.1, 4):
            e_pos, e_rot = errors(matcher.match(scan, ANGLES, truth + off).pose, truth)
            pos.append(e_pos)
            rot.append(e_rot)
    assert max(pos) < 0.02 and np.mean(pos) < 0.01
    assert max(rot) < 0.005


def test_basin_holds_at_0_3_m(matcher: HectorMatcher, scans: list[np.ndarray]) -> None:
    for truth, ranges in zip(LOBBY_POSES, scans, strict=True):
        for off in offsets(0.3, 0.1, 6):
            e_pos, e_rot = errors(matcher.match(ranges, ANGLES, truth + off).pose, truth)
            assert e_pos < 0.01 and e_rot < 0.005, (truth, off)


def test_far_start_does_not_claim_a_good_score(matcher: HectorMatcher, scans: list[np.ndarray]) -> None:
    """1.5 m off is outside the basin: such matches mostly end elsewhere, and then score lower."""
    lost = 0
    for truth, ranges in zip(LOBBY_POSES, scans, strict=True):
        true_score = matcher.match(ranges, ANGLES, truth).score
        assert true_score > 0.7
        for off in offsets(1.5, 0.1, 6):
            result = matcher.match(ranges, ANGLES, truth + off)
            e_pos, e_rot = errors(result.pose, truth)
            if e_pos > 0.05 or e_rot > 0.02:
                lost += 1
                assert result.score < true_score - 0.05, (truth, off, result.score, true_score)
    assert lost >= len(LOBBY_POSES) * 6 // 2


def test_covariance_is_a_small_positive_definite_matrix(matcher: HectorMatcher, scans: list[np.ndarray]) -> None:
    result = matcher.match(noisy(scans[0], 0.02, np.random.default_rng(1)), ANGLES, LOBBY_POSES[0] + [0.1, 0, 0])
    np.testing.assert_allclose(result.cov, result.cov.T, atol=1e-15)
    assert np.linalg.eigvalsh(result.cov).min() > 0
    std = np.sqrt(np.diag(result.cov))
    assert std[:2].max() < 0.01 and std[2] < 0.005
    assert result.pose.shape == (3,) and result.cov.shape == (3, 3) and result.iterations > 0


def test_invalid_beams_are_ignored(matcher: HectorMatcher, scans: list[np.ndarray]) -> None:
    rng = np.random.default_rng(3)
    ranges, angles = scans[1].copy(), ANGLES.copy()
    bad = rng.choice(len(ranges), 300, replace=False)
    ranges[bad[:60]] = np.nan
    ranges[bad[60:120]] = RANGE_MAX
    ranges[bad[120:150]] = np.inf
    ranges[bad[150:180]] = 0.0
    ranges[bad[180:210]] = 0.03
    ranges[bad[210:240]] = -1.0
    ranges[bad[240:270]] = 45.0
    angles[bad[270:]] = np.nan
    keep = np.ones(len(ranges), bool)
    keep[bad] = False
    start = LOBBY_POSES[1] + [0.1, -0.1, 0.05]
    with np.errstate(all="raise"):  # no warnings from the NaNs either
        dirty = matcher.match(ranges, angles, start)
    clean = matcher.match(ranges[keep], angles[keep], start)
    np.testing.assert_array_equal(dirty.pose, clean.pose)
    np.testing.assert_array_equal(dirty.cov, clean.cov)
    assert dirty.score == clean.score and dirty.iterations == clean.iterations
    assert errors(dirty.pose, LOBBY_POSES[1])[0] < 0.01


def test_a_scan_without_returns_keeps_the_initial_pose(matcher: HectorMatcher) -> None:
    start = np.array([3.0, 5.0, 0.3])
    result = matcher.match(np.full(1440, np.nan), ANGLES, start)
    np.testing.assert_array_equal(result.pose, start)
    assert result.score == 0.0 and result.iterations == 0 and np.isinf(np.diag(result.cov)).all()
    with pytest.raises(ValueError, match="initial_pose"):
        matcher.match(np.ones(1440), ANGLES, np.array([np.nan, 0.0, 0.0]))
    with pytest.raises(ValueError, match="differ"):
        matcher.match(np.ones(10), ANGLES, start)


def test_same_inputs_give_identical_outputs(occ: OccupancyMap, scans: list[np.ndarray]) -> None:
    scan = noisy(scans[2], 0.02, np.random.default_rng(5))
    start = LOBBY_POSES[2] + [0.12, 0.05, -0.08]
    a, b = HectorMatcher(occ).match(scan, ANGLES, start), HectorMatcher(occ).match(scan, ANGLES, start)
    np.testing.assert_array_equal(a.pose, b.pose)
    np.testing.assert_array_equal(a.cov, b.cov)
    assert a.score == b.score and a.iterations == b.iterations


# -- the localizer ---------------------------------------------------------------------------------
def driven_path() -> np.ndarray:
    """Poses every 0.1 m / 0.05 rad: 5.5 m east through the lobby, a left turn, 2.5 m north."""
    path = [np.array([2.5, 5.0, 0.0])]
    for motion, count in (([0.1, 0.0, 0.0], 55), ([0.0, 0.0, 0.05], 31), ([0.1, 0.0, 0.0], 25)):
        for _ in range(count):
            path.append(compose(path[-1], np.array(motion)))
    return np.array(path)


def biased_odometry(path: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Odometry poses (odom frame, zero at the start): translation over-read by 2 %, plus small noise."""
    odom = [np.zeros(3)]
    for a, b in itertools.pairwise(path):
        step = compose(inverse(a), b)
        step[:2] *= 1.02
        odom.append(compose(odom[-1], step + rng.normal(0.0, [0.001, 0.001, 0.001])))
    return np.array(odom)


def run_localizer(occ: OccupancyMap, seed: int, steps: int | None = None
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Truth, localizer estimates and dead reckoning (all map frame) along the first ``steps`` poses."""
    rng = np.random.default_rng(seed)
    path = driven_path()[:steps]
    odom = biased_odometry(path, rng)
    guess = path[0] + np.array([0.1, -0.1, 0.05])  # the env's initial_pose guess is this far off (1-2 sigma)
    localizer = HectorPoseTracker(occ)
    localizer.reset(guess)
    estimates = np.array([localizer.update(o, noisy(ray_cast(occ, p, ANGLES), 0.02, rng), ANGLES)
                          for p, o in zip(path, odom, strict=True)])
    dead_reckoning = np.array([compose(guess, o) for o in odom])
    return path, estimates, dead_reckoning


def test_localizer_tracks_a_driven_path_while_odometry_drifts(occ: OccupancyMap) -> None:
    path, estimates, dead_reckoning = run_localizer(occ, seed=11)
    est_err = np.hypot(*(estimates[:, :2] - path[:, :2]).T)
    odo_err = np.hypot(*(dead_reckoning[:, :2] - path[:, :2]).T)
    heading_err = np.abs(wrap_angle(estimates[:, 2] - path[:, 2]))
    assert est_err.max() < 0.02 and heading_err.max() < 0.01  # measured about 9 mm, 2 mrad at worst
    assert odo_err[-1] > 0.15  # 2 % of 8 m plus the initial error


def test_localizer_falls_back_to_the_prediction(occ: OccupancyMap, scans: list[np.ndarray]) -> None:
    localizer = HectorPoseTracker(occ)
    start = LOBBY_POSES[0]
    localizer.reset(start)
    localizer.update(np.zeros(3), scans[0], ANGLES)
    moved = np.array([0.1, 0.0, 0.02])
    # No returns: the prediction (odometry increment composed onto the estimate) is kept.
    predicted = compose(localizer.pose, moved)
    np.testing.assert_allclose(localizer.update(moved, np.full(1440, RANGE_MAX), ANGLES), predicted)
    # A scan taken elsewhere (the corridor) does not match here: the prediction is kept as well.
    corridor = ray_cast(occ, np.array([-7.0, 5.0, 0.1]), ANGLES)
    predicted = compose(localizer.pose, compose(inverse(moved), 2 * moved))
    np.testing.assert_allclose(localizer.update(2 * moved, corridor, ANGLES), predicted)
    # A non-finite odometry reading is skipped (no motion) rather than poisoning the estimate.
    before = localizer.pose.copy()
    np.testing.assert_allclose(localizer.update(np.full(3, np.nan), np.full(1440, np.nan), ANGLES), before)


def test_localizer_is_deterministic(occ: OccupancyMap) -> None:
    _, first, _ = run_localizer(occ, seed=2, steps=20)
    _, second, _ = run_localizer(occ, seed=2, steps=20)
    np.testing.assert_array_equal(first, second)
