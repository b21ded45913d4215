"""nav2-style AMCL (mobimanip.classical.amcl): motion model, likelihood field, KLD sampling, convergence."""

from __future__ import annotations

import itertools
import math
from statistics import NormalDist

import numpy as np
import pytest

from mobimanip.classical.amcl import (
    AMCL,
    AMCLParams,
    benchmark_update,
    cluster_bins,
    kld_bin_keys,
    kld_limit,
)
from mobimanip.classical.likelihood_field import LikelihoodField
from mobimanip.classical.motion_model import increment_stds, odometry_increments, sample_diff_drive
from mobimanip.geometry import compose, inverse, wrap_angle
from mobimanip.maps import FREE, OCCUPIED, UNKNOWN, OccupancyMap, load_occupancy_map, packaged_map_dir

NUM_BEAMS = 1440
RANGE_MAX = 30.0
ANGLES = -np.pi + np.arange(NUM_BEAMS) * (2 * np.pi / NUM_BEAMS)  # Localization-v0's lidar bearings


@pytest.fixture(scope="module")
def lobby() -> OccupancyMap:
    return load_occupancy_map(packaged_map_dir() / "map.yaml")


def ray_cast(occupancy: OccupancyMap, pose: np.ndarray, angles: np.ndarray = ANGLES,
             range_max: float = RANGE_MAX) -> np.ndarray:
    """Reference scan: march from ``pose`` along every beam in half-cell steps until an OCCUPIED cell."""
    res = occupancy.resolution
    rows, cols = occupancy.grid.shape
    ranges = np.full(len(angles), range_max)
    c, s = np.cos(pose[2] + angles), np.sin(pose[2] + angles)
    todo = np.arange(len(angles))
    all_steps = np.arange(0.5 * res, range_max, 0.5 * res)
    for chunk in np.array_split(all_steps, 12):
        if len(todo) == 0:
            break
        col = np.floor((pose[0] + chunk[:, None] * c[todo] - occupancy.origin[0]) / res).astype(int)
        row = np.floor((pose[1] + chunk[:, None] * s[todo] - occupancy.origin[1]) / res).astype(int)
        inside = (col >= 0) & (col < cols) & (row >= 0) & (row < rows)
        hit = np.zeros(col.shape, bool)
        hit[inside] = occupancy.grid[row[inside], col[inside]] == OCCUPIED
        found = hit.any(axis=0)
        ranges[todo[found]] = chunk[np.argmax(hit[:, found], axis=0)]
        todo = todo[~found]
    return ranges


def drive(start: np.ndarray, segments: list[tuple[str, float]], step: float = 0.08,
          turn_step: float = 0.1) -> list[np.ndarray]:
    """True map-frame poses of a robot that drives straight (``"fwd"``, metres) and turns on the spot
    (``"turn"``, radians), one pose per scan."""
    poses = [start.copy()]
    for kind, amount in segments:
        n = max(1, round(abs(amount) / (step if kind == "fwd" else turn_step)))
        delta = np.array([amount / n, 0.0, 0.0]) if kind == "fwd" else np.array([0.0, 0.0, amount / n])
        poses.extend(compose(poses[-1], delta) for _ in range(n))
    return poses


@pytest.fixture(scope="module")
def lobby_drive(lobby: OccupancyMap) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    """A 9 m drive through the lobby: ``(true poses, odometry poses, noisy scans)``.

    Odometry integrates the true increments with small Gaussian noise (2 mm, 2 mrad per step); scans have
    the sim's 2 cm range noise and report ``range_max`` where nothing is hit.
    """
    rng = np.random.default_rng(1234)
    truth = drive(np.array([3.5, 5.0, 0.0]), [("fwd", 4.0), ("turn", math.pi / 2), ("fwd", 2.4),
                                               ("turn", math.pi / 2), ("fwd", 3.0)])
    odom = [np.zeros(3)]
    for before, after in itertools.pairwise(truth):
        rel = compose(inverse(before), after) + rng.normal(0.0, [0.002, 0.002, 0.002])
        odom.append(compose(odom[-1], rel))
    scans = []
    for pose in truth:
        ranges = ray_cast(lobby, pose)
        hit = ranges < RANGE_MAX
        ranges[hit] += rng.normal(0.0, 0.02, hit.sum())
        scans.append(ranges.astype(np.float32))
    return truth, odom, scans


def errors(estimate: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    return float(np.hypot(*(estimate[:2] - truth[:2]))), abs(float(wrap_angle(estimate[2] - truth[2])))


def run_filter(amcl: AMCL, lobby_drive, max_updates: int) -> list[tuple[float, float]]:
    """Feed the drive to the filter; the (position, heading) error after every update that fired."""
    truth, odom, scans = lobby_drive
    errs = []
    for pose, od, scan in zip(truth, odom, scans, strict=True):
        if amcl.update(od, scan, ANGLES):
            errs.append(errors(amcl.estimate()[0], pose))
            if len(errs) == max_updates:
                break
    return errs


# -- motion model ----------------------------------------------------------------------------------
@pytest.mark.parametrize("relative", [(0.5, 0.0, 0.0), (-0.4, 0.0, 0.0), (0.0, 0.0, 0.7), (0.0, 0.0, -2.5),
                                      (0.3, 0.12, 0.4), (-0.2, 0.05, -3.0)],
                         ids=["forward", "backward", "turn-left", "turn-right", "arc", "backward-arc"])
def test_noise_free_motion_composes_the_odometry_increment_in_each_particle_frame(relative) -> None:
    rng = np.random.default_rng(0)
    particles = np.c_[rng.uniform(-5, 5, (50, 2)), rng.uniform(-np.pi, np.pi, 50)]
    before = np.array([1.0, -2.0, 0.3])
    after = compose(before, np.array(relative))
    moved = sample_diff_drive(particles, before, after, (0.0, 0.0, 0.0, 0.0), rng)
    expected = np.array([compose(p, np.array(relative)) for p in particles])
    np.testing.assert_allclose(moved[:, :2], expected[:, :2], atol=1e-12)
    np.testing.assert_allclose(wrap_angle(moved[:, 2] - expected[:, 2]), 0.0, atol=1e-12)


@pytest.mark.parametrize("direction", [1.0, -1.0], ids=["forward", "backward"])
def test_sampled_motion_spread_matches_the_model_std(direction: float) -> None:
    alphas = (0.05, 0.02, 0.04, 0.01)
    before = np.array([0.5, 0.5, 0.2])
    after = compose(before, np.array([direction * 1.0, direction * 0.2, 0.3]))
    rot1, trans, rot2 = odometry_increments(before, after)
    std = increment_stds(rot1, trans, rot2, alphas)
    start = np.array([2.0, 3.0, -1.0])
    moved = sample_diff_drive(np.tile(start, (20000, 1)), before, after, alphas, np.random.default_rng(7))
    d = moved[:, :2] - start[:2]
    trans_hat = np.hypot(d[:, 0], d[:, 1])
    rot1_hat = wrap_angle(np.arctan2(d[:, 1], d[:, 0]) - start[2] - rot1)
    rot2_hat = wrap_angle(moved[:, 2] - start[2] - rot1_hat - rot1 - rot2)
    assert trans_hat.mean() == pytest.approx(trans, rel=0.01)
    assert trans_hat.std() == pytest.approx(std[1], rel=0.10)
    assert rot1_hat.std() == pytest.approx(std[0], rel=0.10)
    assert rot2_hat.std() == pytest.approx(std[2], rel=0.10)


def test_backward_driving_is_as_noisy_as_forward_driving() -> None:
    fwd = increment_stds(*odometry_increments(np.zeros(3), np.array([1.0, 0.0, 0.0])), (0.2, 0.2, 0.2, 0.2))
    back = increment_stds(*odometry_increments(np.zeros(3), np.array([-1.0, 0.0, 0.0])), (0.2, 0.2, 0.2, 0.2))
    np.testing.assert_allclose(back, fwd, atol=1e-12)  # rot1 = pi counts as no rotation (nav2)
    assert odometry_increments(np.zeros(3), np.array([0.005, 0.004, 0.3]))[0] == 0.0  # < 1 cm: rot1 = 0


# -- likelihood field ------------------------------------------------------------------------------
def synthetic_map() -> OccupancyMap:
    grid = np.full((100, 120), FREE, dtype=np.int8)
    grid[50, 60] = OCCUPIED
    grid[:, :5] = UNKNOWN
    return OccupancyMap(grid=grid, resolution=0.05, origin=(-1.0, 2.0, 0.0))


def test_field_values_at_an_obstacle_far_away_unknown_and_off_map() -> None:
    z_hit, z_rand, sigma, max_dist, range_max = 0.6, 0.4, 0.2, 2.0, 30.0
    field = LikelihoodField(synthetic_map(), sigma, z_hit, z_rand, max_dist, range_max)
    at_hit = z_hit + z_rand / range_max
    far = z_hit * math.exp(-max_dist**2 / (2 * sigma**2)) + z_rand / range_max
    assert field.grid[50, 60] == pytest.approx(at_hit, rel=1e-6)
    assert field.grid[50, 60 + 45] == pytest.approx(far, rel=1e-6)  # 2.25 m away: capped
    assert field.grid[50, 60 + 4] == pytest.approx(z_hit * math.exp(-0.2**2 / (2 * sigma**2)) + z_rand / range_max,
                                                   rel=1e-5)  # 0.20 m away
    assert field.grid[50, 2] == pytest.approx(far, rel=1e-6)  # UNKNOWN counts as far
    assert field.off_map_value == pytest.approx(far, rel=1e-6)
    assert field.value_at(np.array([[100.0, 100.0]]))[0] == pytest.approx(far, rel=1e-6)


def test_particle_at_the_true_pose_outscores_displaced_ones(lobby: OccupancyMap) -> None:
    truth = np.array([6.3, 4.4, 0.4])
    ranges = ray_cast(lobby, truth)
    field = LikelihoodField(lobby, 0.2, 0.5, 0.5, 2.0, RANGE_MAX)
    keep = np.arange(0, NUM_BEAMS, 24)
    r, a = ranges[keep], ANGLES[keep]
    ok = r < RANGE_MAX
    endpoints = truth[:2] + r[ok, None] * np.c_[np.cos(truth[2] + a[ok]), np.sin(truth[2] + a[ok])]
    cells = lobby.world_to_cell(endpoints)
    assert (lobby.grid[cells[:, 0], cells[:, 1]] == OCCUPIED).mean() > 0.95
    offsets = np.array([[0, 0, 0], [0.3, 0, 0], [-0.3, 0, 0], [0, 0.3, 0], [0, -0.3, 0], [0.21, 0.21, 0]])
    p = field.scan_weights(truth + offsets, r[ok], a[ok])
    assert p[0] > 1.0 + 0.9 * ok.sum() * (0.5 + 0.5 / RANGE_MAX) ** 3  # nearly every beam scores a hit
    assert (p[0] > p[1:] * 1.3).all()


def slow_scan_weight(occupancy: OccupancyMap, pose, ranges, angles, laser_pose, z_hit, z_rand, sigma, max_dist,
                     range_max) -> float:
    """Reference: loops over beams, brute-force distance to the nearest occupied cell centre."""
    xs, ys = occupancy.cell_centers()
    occ = np.c_[xs[occupancy.grid == OCCUPIED], ys[occupancy.grid == OCCUPIED]]
    lx = pose[0] + math.cos(pose[2]) * laser_pose[0] - math.sin(pose[2]) * laser_pose[1]
    ly = pose[1] + math.sin(pose[2]) * laser_pose[0] + math.cos(pose[2]) * laser_pose[1]
    rows, cols = occupancy.grid.shape
    p = 1.0
    for r, a in zip(ranges, angles, strict=True):
        hx = lx + r * math.cos(pose[2] + laser_pose[2] + a)
        hy = ly + r * math.sin(pose[2] + laser_pose[2] + a)
        col = math.floor((hx - occupancy.origin[0]) / occupancy.resolution)
        row = math.floor((hy - occupancy.origin[1]) / occupancy.resolution)
        if 0 <= row < rows and 0 <= col < cols and occupancy.grid[row, col] != UNKNOWN:
            d = min(max_dist, float(np.hypot(occ[:, 0] - xs[row, col], occ[:, 1] - ys[row, col]).min()))
        else:
            d = max_dist
        pz = z_hit * math.exp(-d * d / (2 * sigma * sigma)) + z_rand / range_max
        p += pz**3
    return p


def near_cell_edge(occupancy: OccupancyMap, poses, ranges, angles, laser_pose, margin: float = 2e-3) -> bool:
    """Whether any beam endpoint lies within ``margin`` cells of a cell edge (float32 may round it across)."""
    for pose in poses:
        lx, ly, _ = compose(pose, np.asarray(laser_pose))
        heading = pose[2] + laser_pose[2] + angles
        u = (lx + ranges * np.cos(heading) - occupancy.origin[0]) / occupancy.resolution
        v = (ly + ranges * np.sin(heading) - occupancy.origin[1]) / occupancy.resolution
        frac = np.r_[u - np.floor(u), v - np.floor(v)]
        if ((frac < margin) | (frac > 1 - margin)).any():
            return True
    return False


def test_vectorised_scan_weights_equal_a_slow_reference(lobby: OccupancyMap) -> None:
    rng = np.random.default_rng(3)
    params = dict(z_hit=0.7, z_rand=0.3, sigma=0.15, max_dist=1.5, range_max=25.0)
    field = LikelihoodField(lobby, params["sigma"], params["z_hit"], params["z_rand"], params["max_dist"],
                            params["range_max"])
    laser_pose = (0.2, -0.05, 0.1)
    while True:  # draw until no endpoint sits on a cell edge, where float32 rounding may pick the neighbour
        poses = np.c_[rng.uniform(-14, 12, 5), rng.uniform(-0.5, 10.5, 5), rng.uniform(-np.pi, np.pi, 5)]
        ranges = rng.uniform(0.1, 20.0, 25)
        angles = rng.uniform(-np.pi, np.pi, 25)
        if not near_cell_edge(lobby, poses, ranges, angles, laser_pose):
            break
    fast = field.scan_weights(poses, ranges, angles, laser_pose)
    slow = [slow_scan_weight(lobby, pose, ranges, angles, laser_pose, **params) for pose in poses]
    np.testing.assert_allclose(fast, slow, rtol=1e-5)
    assert np.ptp(fast) > 0.1  # the poses really score differently


# -- KLD sampling ----------------------------------------------------------------------------------
def test_kld_limit_is_the_exact_chi_squared_bound() -> None:
    """n = ceil(chi2_{k-1, pf_z} / (2 pf_err)), checked where the quantile has a closed form (1 and 2 degrees of
    freedom) and against the Wilson-Hilferty approximation (Probabilistic Robotics Table 8.4) elsewhere."""
    # chi2 with 1 dof is a squared standard normal: its 0.99 quantile is z_{0.995}^2 = 2.5758^2 = 6.635.
    assert kld_limit(2, 0.05, 0.99, 1, 10**9) == math.ceil(NormalDist().inv_cdf(0.995) ** 2 / 0.1) == 67
    assert kld_limit(2, 0.01, 0.99, 1, 10**9) == 332  # the approximation gives 330 (0.74 % low at k = 2)
    # chi2 with 2 dof is exponential with mean 2: its p quantile is -2 ln(1 - p).
    for pf_err, pf_z in ((0.05, 0.99), (0.01, 0.99), (0.02, 0.9)):
        assert kld_limit(3, pf_err, pf_z, 1, 10**9) == math.ceil(-2 * math.log(1 - pf_z) / (2 * pf_err))
    z = NormalDist().inv_cdf(0.99)
    for k in (5, 50, 120, 400):
        b = 2 / (9 * (k - 1))
        approx = (k - 1) / (2 * 0.01) * (1 - b + math.sqrt(b) * z) ** 3
        assert abs(kld_limit(k, 0.01, 0.99, 1, 10**9) - approx) <= 0.0025 * approx + 1
    np.testing.assert_array_equal(kld_limit(np.array([1, 2, 3]), 0.05, 0.99, 80, 95), [80, 80, 93])
    assert kld_limit(400, 0.05, 0.99, 500, 2000) == 2000
    assert kld_limit(1, 0.05, 0.99, 500, 2000) == 500


@pytest.mark.parametrize(("pf_err", "pf_z", "name"), [(0.05, 2.33, "pf_z"), (0.05, 0.0, "pf_z"), (1.0, 0.99, "pf_err")])
def test_kld_limit_rejects_a_probability_out_of_range(pf_err: float, pf_z: float, name: str) -> None:
    with pytest.raises(ValueError, match=rf"{name} must be in \(0, 1\), got {pf_z if name == 'pf_z' else pf_err}"):
        kld_limit(5, pf_err, pf_z, 1, 100)


def _components_by_search(keys: np.ndarray, n_theta: int) -> np.ndarray:
    """Reference labels: breadth-first search over bins that differ by at most one in x, y and (cyclic) heading,
    clusters numbered in the order of their first bin."""
    labels = np.full(len(keys), -1)
    for start in range(len(keys)):
        if labels[start] >= 0:
            continue
        labels[start] = labels.max() + 1
        queue = [start]
        while queue:
            b = keys[queue.pop()]
            dt = np.abs(keys[:, 2] - b[2]) % n_theta
            near = (np.abs(keys[:, :2] - b[:2]).max(axis=1) <= 1) & (np.minimum(dt, n_theta - dt) <= 1)
            new = np.flatnonzero(near & (labels < 0))
            labels[new] = labels[start]
            queue.extend(new.tolist())
    return labels


@pytest.mark.parametrize(("bin_theta", "n_theta"), [(math.radians(10), 36), (math.radians(120), 3), (math.pi, 2),
                                                    (2 * math.pi, 1)])
def test_cluster_bins_are_the_connected_components_of_the_26_neighbourhood(bin_theta: float, n_theta: int) -> None:
    rng = np.random.default_rng(7)
    sizes = []
    for trial in range(40):
        m = int(rng.integers(1, 300))
        centres = rng.uniform(-4, 4, (int(rng.integers(1, 6)), 2))
        spread = rng.uniform(0.1, 1.5)
        poses = np.c_[centres[rng.integers(0, len(centres), m)] + rng.normal(0, spread, (m, 2)),
                      rng.normal(np.pi, rng.uniform(0.1, 3.0), m)]  # headings straddle +-pi
        keys = np.unique(kld_bin_keys(poses, 0.5, bin_theta), axis=0)
        keys = keys[rng.permutation(len(keys))]
        labels = cluster_bins(keys, n_theta)
        assert labels.dtype == np.int64
        np.testing.assert_array_equal(labels, _components_by_search(keys, n_theta), err_msg=f"trial {trial}")
        sizes.append(labels.max() + 1)
    assert min(sizes) == 1 and max(sizes) > 10  # single clusters and fragmented clouds were both tried
    assert len(cluster_bins(np.zeros((0, 3), np.int64), n_theta)) == 0


def test_clusters_join_across_the_heading_wrap() -> None:
    keys = np.array([[0, 0, 0], [0, 0, 35], [5, 5, 0], [5, 5, 2], [6, 6, 3]])  # 10 degree bins: 36 headings
    np.testing.assert_array_equal(cluster_bins(keys, 36), [0, 0, 1, 2, 2])


def test_a_cloud_in_one_bin_resamples_to_min_particles(lobby: OccupancyMap) -> None:
    amcl = AMCL(lobby, AMCLParams(min_particles=300, max_particles=3000), rng=np.random.default_rng(0))
    amcl.initialize([6.1, 5.1, 0.05], np.diag([0.02**2, 0.02**2, 0.01**2]))
    assert len(np.unique(kld_bin_keys(amcl.particles, 0.5, math.radians(10)), axis=0)) == 1
    amcl.resample()
    assert amcl.num_particles == 300
    np.testing.assert_allclose(amcl.weights, 1 / 300)


def test_a_cloud_spread_over_the_map_resamples_to_max_particles(lobby: OccupancyMap) -> None:
    amcl = AMCL(lobby, AMCLParams(min_particles=300, max_particles=3000), rng=np.random.default_rng(0))
    amcl.initialize_global()
    assert amcl.num_particles == 3000
    amcl.resample()
    assert amcl.num_particles == 3000


def test_recovery_replaces_draws_with_free_space_poses(lobby: OccupancyMap) -> None:
    params = AMCLParams(min_particles=2000, max_particles=2000, recovery_alpha_slow=0.001, recovery_alpha_fast=0.1)
    amcl = AMCL(lobby, params, rng=np.random.default_rng(5))
    amcl.initialize([6.0, 5.0, 0.0], np.diag([0.01, 0.01, 0.001]))
    amcl.w_slow, amcl.w_fast = 2.0, 1.0  # w_fast / w_slow = 0.5: half of the draws are random
    amcl.resample()
    far = np.hypot(amcl.particles[:, 0] - 6.0, amcl.particles[:, 1] - 5.0) > 1.0
    assert 0.40 < far.mean() < 0.55  # random poses can also land near (6, 5)
    assert amcl.w_slow == amcl.w_fast == 0.0  # nav2 resets the averages after injecting
    cells = lobby.world_to_cell(amcl.particles[far, :2])
    assert (lobby.grid[cells[:, 0], cells[:, 1]] == FREE).all()


def test_estimate_takes_the_heaviest_cluster_and_reports_the_cloud_covariance(lobby: OccupancyMap) -> None:
    amcl = AMCL(lobby, AMCLParams(min_particles=100, max_particles=1000), rng=np.random.default_rng(2))
    rng = np.random.default_rng(2)
    a = np.c_[rng.normal([4.0, 3.0], 0.05, (600, 2)), rng.normal(3.1, 0.02, 600)]  # heading straddles +-pi
    b = np.c_[rng.normal([9.0, 7.0], 0.05, (400, 2)), rng.normal(0.0, 0.02, 400)]
    amcl.particles = np.r_[a, b]
    amcl.weights = np.r_[np.full(600, 1.0), np.full(400, 1.2)]  # cluster a: 600 of 1080
    mean, cov = amcl.estimate()
    assert errors(mean, np.array([4.0, 3.0, 3.1]))[0] < 0.02
    assert abs(wrap_angle(mean[2] - 3.1)) < 0.01
    assert cov[0, 0] > 4.0 and cov[1, 1] > 2.0  # the whole bimodal cloud
    amcl.weights = np.r_[np.full(600, 1.0), np.full(400, 2.0)]  # now cluster b is heavier
    assert errors(amcl.estimate()[0], np.array([9.0, 7.0, 0.0]))[0] < 0.02


# -- filter cycle ----------------------------------------------------------------------------------
def test_predict_accumulates_odometry_until_a_threshold_then_moves_by_all_of_it(lobby: OccupancyMap) -> None:
    params = AMCLParams(alpha1=0, alpha2=0, alpha3=0, alpha4=0, update_min_d=0.2, update_min_a=0.3)
    amcl = AMCL(lobby, params, rng=np.random.default_rng(0))
    amcl.initialize([5.0, 5.0, math.pi / 2], np.diag([0.01, 0.01, 0.01]))
    start = amcl.particles.copy()
    assert amcl.predict([1.0, 1.0, 0.0])  # first call: stores the reference, no motion
    np.testing.assert_array_equal(amcl.particles, start)
    assert not amcl.predict([1.1, 1.0, 0.0])
    assert not amcl.predict([1.15, 1.0, 0.25])
    np.testing.assert_array_equal(amcl.particles, start)
    assert amcl.predict([1.25, 1.0, 0.25])  # 0.25 m along odom x since the reference
    rel = compose(inverse(np.array([1.0, 1.0, 0.0])), np.array([1.25, 1.0, 0.25]))
    expected = np.array([compose(p, rel) for p in start])
    np.testing.assert_allclose(amcl.particles, expected, atol=1e-12)
    assert not amcl.predict([1.26, 1.0, 0.25])
    assert amcl.predict([1.26, 1.0, 0.25], force_update=True)


def test_update_fires_weighs_normalises_and_resamples(lobby: OccupancyMap, lobby_drive) -> None:
    truth, odom, scans = lobby_drive
    amcl = AMCL(lobby, AMCLParams(resample_interval=2), rng=np.random.default_rng(0))
    amcl.initialize(truth[0], np.diag([0.1, 0.1, 0.05]))
    assert amcl.update(odom[0], scans[0], ANGLES)  # first scan after initialisation is used
    assert amcl.num_particles == 2000  # resample_interval=2: not resampled yet
    assert amcl.weights.sum() == pytest.approx(1.0) and np.ptp(amcl.weights) > 0
    assert amcl.w_slow > 1.0 and amcl.w_fast == amcl.w_slow
    assert not amcl.update(odom[0], scans[0], ANGLES)  # no motion, no update
    assert amcl.update(odom[0], scans[0], ANGLES, force_update=True)
    assert amcl.num_particles < 2000  # resampled, and KLD shrank the converging cloud
    np.testing.assert_allclose(amcl.weights, 1.0 / amcl.num_particles)


def test_converges_from_an_offset_gaussian_guess(lobby: OccupancyMap, lobby_drive) -> None:
    truth = lobby_drive[0]
    amcl = AMCL(lobby, AMCLParams(update_min_d=0.05, update_min_a=0.05), rng=np.random.default_rng(11))
    guess = truth[0] + np.array([0.21, -0.21, 0.2])  # 0.30 m and 0.2 rad off
    amcl.initialize(guess, np.diag([0.3**2, 0.3**2, 0.2**2]))
    errs = run_filter(amcl, lobby_drive, 40)
    assert len(errs) == 40
    assert errs[0][0] > 0.1  # it did start off
    final = np.array(errs[20:])  # over 40 seeds the error stayed in bounds from update 10 on
    assert (final[:, 0] < 0.10).all(), final[:, 0]
    assert (final[:, 1] < 0.05).all(), final[:, 1]


def test_global_localization_with_recovery_converges(lobby: OccupancyMap, lobby_drive) -> None:
    """Global localization on the drive, with 5000 particles rather than nav2's default 2000.

    The lobby is nearly symmetric under a half turn about its centre; only the corridor and the furniture tell
    a pose from its mirror. With 2000 particles spread over its 145 m^2 of free space the first resamplings
    lock onto the mirror pose for about 1 seed in 5 (24 of 30 converged), and recovery cannot undo that:
    ``w_slow`` starts at the global cloud's low likelihood, so the mirror's (lower than the truth's, still
    higher than that) keeps ``w_fast > w_slow``. nav2 behaves the same. With 5000 particles 57 of 60 seeds
    converged, most within 20 updates; this seed is one of them.
    """
    params = AMCLParams(max_particles=5000, update_min_d=0.05, update_min_a=0.05, recovery_alpha_slow=0.001,
                        recovery_alpha_fast=0.1)
    amcl = AMCL(lobby, params, rng=np.random.default_rng(4))
    amcl.initialize_global()
    errs = run_filter(amcl, lobby_drive, 150)
    final = np.array(errs[-10:])
    assert (final[:, 0] < 0.2).all(), final[:, 0]
    assert (final[:, 1] < 0.1).all(), final[:, 1]


def test_seeded_runs_are_identical_and_different_seeds_differ(lobby: OccupancyMap, lobby_drive) -> None:
    def run(seed: int) -> np.ndarray:
        amcl = AMCL(lobby, AMCLParams(update_min_d=0.05, update_min_a=0.05), rng=np.random.default_rng(seed))
        amcl.initialize(lobby_drive[0][0], np.diag([0.1, 0.1, 0.05]))
        run_filter(amcl, lobby_drive, 8)
        return amcl.particles

    first, again, other = run(21), run(21), run(22)
    np.testing.assert_array_equal(first, again)
    assert first.shape != other.shape or not np.array_equal(first, other)


# -- bad input -------------------------------------------------------------------------------------
def test_nan_ranges_count_as_no_return(lobby: OccupancyMap, lobby_drive) -> None:
    truth, _, scans = lobby_drive
    amcl = AMCL(lobby, rng=np.random.default_rng(0))
    amcl.initialize(truth[0], np.diag([0.1, 0.1, 0.05]))
    scan = scans[0].copy()
    lost = np.arange(0, NUM_BEAMS, 48)  # every other beam that AMCL uses
    with_nan, with_max, with_inf = scan.copy(), scan.copy(), scan.copy()
    with_nan[lost] = np.nan
    with_max[lost] = RANGE_MAX
    with_inf[lost] = np.inf
    p_nan = amcl.weigh_scan(with_nan, ANGLES)
    np.testing.assert_array_equal(p_nan, amcl.weigh_scan(with_max, ANGLES))
    np.testing.assert_array_equal(p_nan, amcl.weigh_scan(with_inf, ANGLES))
    assert not np.array_equal(p_nan, amcl.weigh_scan(scan, ANGLES))
    all_nan = np.full(NUM_BEAMS, np.nan, np.float32)
    np.testing.assert_array_equal(amcl.weigh_scan(all_nan, ANGLES), 1.0)
    assert amcl.update(np.zeros(3), all_nan, ANGLES)
    assert np.isfinite(amcl.particles).all() and amcl.weights.sum() == pytest.approx(1.0)


def test_invalid_params_raise_naming_the_fields() -> None:
    with pytest.raises(ValueError, match=r"max_particles.*min_particles"):
        AMCLParams(max_particles=10, min_particles=20)
    with pytest.raises(ValueError, match="sigma_hit"):
        AMCLParams(sigma_hit=-0.1)
    with pytest.raises(ValueError, match="max_beams"):
        AMCLParams(max_beams=1)
    with pytest.raises(ValueError, match="pf_z"):
        AMCLParams(pf_z=1.0)
    with pytest.raises(ValueError, match="alpha3"):
        AMCLParams(alpha3=float("nan"))
    with pytest.raises(ValueError, match="min_particles"):
        AMCLParams(min_particles=True)


def test_from_dict_loads_nav2_yaml_values_and_rejects_unknown_keys() -> None:
    nav2 = {"alpha1": 0.1, "max_particles": 3000, "base_frame_id": "base_link", "laser_model_type": "likelihood_field"}
    params = AMCLParams.from_dict(nav2)
    assert params.alpha1 == 0.1 and params.max_particles == 3000 and params.min_particles == 500
    extra = {"do_beamskip": True, "z_short": 0.05, "robot_model_type": "nav2_amcl::DifferentialMotionModel",
             "initial_pose": {"x": 1.0, "y": 2.0, "z": 0.0, "yaw": 0.5}}
    nested = AMCLParams.from_dict({"amcl": {"ros__parameters": {**nav2, **extra}}})
    assert nested == params
    with pytest.raises(ValueError, match="odom_alpha1"):
        AMCLParams.from_dict({"odom_alpha1": 0.2})
    with pytest.raises(ValueError, match="beam"):
        AMCLParams.from_dict({"laser_model_type": "beam"})
    with pytest.raises(ValueError, match="robot_model_type"):
        AMCLParams.from_dict({"robot_model_type": "nav2_amcl::OmniMotionModel"})
    with pytest.raises(ValueError, match="update_min_d"):
        AMCLParams.from_dict({"update_min_d": -1.0})


def test_benchmark_update_reports_milliseconds() -> None:
    assert 0.0 < benchmark_update(200, repeats=2) < 1000.0
