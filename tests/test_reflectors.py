"""Reflector identification by triangle matching and trilateration (paper Sec. 3.1.1-3.1.3)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from mobimanip.classical.reflectors import (
    TriangleLibrary,
    crlb_position_rms,
    linear_trilateration,
    locate,
    position_crlb,
    returns_to_points,
    trilaterate,
)
from mobimanip.geometry import wrap_angle
from mobimanip.maps import Landmarks, load_landmarks, packaged_map_dir

RANGE_STD, BEARING_STD = 0.004, math.radians(0.1)  # the simulated NAV350 (mobimanip.sim.sensors)
WORK_CENTRE = np.array([7.6, 4.0])


@pytest.fixture(scope="module")
def lobby() -> Landmarks:
    return load_landmarks(packaged_map_dir() / "reflectors.yaml")


@pytest.fixture(scope="module")
def library(lobby: Landmarks) -> TriangleLibrary:
    return TriangleLibrary(lobby)


def _landmarks(positions: list[list[float]] | np.ndarray, first_id: int = 10) -> Landmarks:
    positions = np.asarray(positions, dtype=float)
    return Landmarks(ids=np.arange(first_id, first_id + len(positions)), positions=positions, radius=0.04)


def _observe(xy: np.ndarray, pose: np.ndarray, rng: np.random.Generator | None = None, range_min: float = 0.5,
             range_max: float = 30.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Returns like ReflectorSensor.measure (no occlusion): ranges, bearings sorted by bearing, landmark rows."""
    delta = np.asarray(xy, dtype=float) - pose[:2]
    dist = np.hypot(delta[:, 0], delta[:, 1])
    idx = np.flatnonzero((dist >= range_min) & (dist <= range_max))
    ranges, bearings = dist[idx], np.arctan2(delta[idx, 1], delta[idx, 0]) - pose[2]
    if rng is not None:
        ranges = ranges + rng.normal(0.0, RANGE_STD, len(idx))
        bearings = bearings + rng.normal(0.0, BEARING_STD, len(idx))
    bearings = wrap_angle(bearings)
    order = np.argsort(bearings)
    return ranges[order], bearings[order], idx[order]


def _random_pose(rng: np.random.Generator) -> np.ndarray:
    return np.array([rng.uniform(1.0, 11.0), rng.uniform(1.0, 9.0), rng.uniform(-np.pi, np.pi)])


def _sensor_points(world_xy: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Map-frame points seen from ``pose`` (sensor frame); a proper rigid motion, never a reflection."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return (np.asarray(world_xy, dtype=float) - pose[:2]) @ np.array([[c, -s], [s, c]])


# ---------------------------------------------------------------------- the template library M
def test_library_holds_every_triangle_sorted_by_longest_side(lobby: Landmarks, library: TriangleLibrary) -> None:
    assert len(library) == len(library.entries) == math.comb(9, 3) == 84
    longest = library.sides[:, 0]
    assert np.all(np.diff(longest) >= 0), "entries ascend by the longest side"
    assert np.all(np.diff(library.sides, axis=1) <= 0), "sides descend within an entry"
    assert len({frozenset(e.ids.tolist()) for e in library.entries}) == 84
    position = dict(zip(lobby.ids.tolist(), lobby.positions, strict=True))
    for e in library.entries:
        for a in range(3):  # ids[a] is opposite sides[a]; vertices are the landmark coordinates
            b, c = [v for v in range(3) if v != a]
            assert e.sides[a] == pytest.approx(np.linalg.norm(position[e.ids[b]] - position[e.ids[c]]), abs=1e-12)
            np.testing.assert_array_equal(e.vertices[a], position[e.ids[a]])


def test_min_separation_of_the_packaged_layout(library: TriangleLibrary) -> None:
    brute = min(np.abs(a.sides - b.sides).max() for a, b in itertools.combinations(library.entries, 2))
    assert library.min_separation() == pytest.approx(brute, abs=1e-12)
    assert library.min_separation() > 0.3  # the layout file's claim (0.33 m)
    assert library.min_separation() > 4 * library.tolerance


def test_candidates_search_longest_side_then_the_others(library: TriangleLibrary) -> None:
    rng = np.random.default_rng(3)
    for e in library.entries:
        noisy = rng.permutation(e.sides + rng.uniform(-0.045, 0.045, 3))
        found = library.candidates(noisy)
        assert len(found) == 1 and found[0] is e
        off = e.sides.copy()
        off[0] += 0.06  # the longest side out of tolerance
        assert all(c is not e for c in library.candidates(off))
    assert library.candidates(np.array([1.0, 1.2, 1.4])) == []  # shorter than every library triangle


# ---------------------------------------------------------------------- identification, packaged layout
def test_identifies_every_visible_reflector_from_random_poses(lobby: Landmarks, library: TriangleLibrary) -> None:
    rng = np.random.default_rng(0)
    for _ in range(200):
        pose = _random_pose(rng)
        for noise in (None, rng):
            ranges, bearings, rows = _observe(lobby.positions, pose, noise)
            points = returns_to_points(ranges.astype(np.float32), bearings.astype(np.float32))
            result = library.identify(points)
            assert result.status == "ok", pose
            np.testing.assert_array_equal(result.ids, lobby.ids[rows])
            assert result.num_identified == len(rows) >= 8


def test_identifies_random_subsets_of_three_or_four(lobby: Landmarks, library: TriangleLibrary) -> None:
    rng = np.random.default_rng(1)
    for _ in range(200):
        pose = _random_pose(rng)
        subset = rng.choice(9, size=rng.integers(3, 5), replace=False)
        ranges, bearings, rows = _observe(lobby.positions[subset], pose, rng, range_min=0.0)
        result = library.identify(returns_to_points(ranges, bearings))
        assert result.status == "ok"
        np.testing.assert_array_equal(result.ids, lobby.ids[subset[rows]])


def test_spurious_detection_gets_minus_one(lobby: Landmarks, library: TriangleLibrary) -> None:
    rng = np.random.default_rng(2)
    for trial in range(200):
        pose = _random_pose(rng)
        subset = np.arange(9) if trial % 2 else rng.choice(9, size=rng.integers(3, 5), replace=False)
        while True:  # a shiny object somewhere in the lobby, not at a reflector
            spurious = np.array([rng.uniform(0.5, 11.5), rng.uniform(0.5, 9.5)])
            if np.linalg.norm(lobby.positions - spurious, axis=1).min() > 0.5:
                break
        xy = np.vstack([lobby.positions[subset], spurious])
        truth = np.append(lobby.ids[subset], -1)
        ranges, bearings, rows = _observe(xy, pose, rng, range_min=0.0)
        result = library.identify(returns_to_points(ranges, bearings))
        assert result.status == "ok"
        np.testing.assert_array_equal(result.ids, truth[rows])
        assert result.num_identified == len(subset)


def test_too_few_and_no_match(library: TriangleLibrary) -> None:
    for k in range(3):
        result = library.identify(np.arange(2 * k, dtype=float).reshape(k, 2))
        assert result.status == "too_few" and result.ids.shape == (k,) and result.num_identified == 0
    small = np.array([[1.0, 0.0], [2.0, 0.0], [1.5, 1.2]])  # sides ~1.3 m, shorter than every library side
    result = library.identify(small)
    assert result.status == "no_match"
    np.testing.assert_array_equal(result.ids, [-1, -1, -1])


# ---------------------------------------------------------------------- symmetric and near-symmetric layouts
def _identify_from_poses(positions: np.ndarray, seed: int, n: int = 20, **kwargs: float) -> list:
    """Identify noise-free detections of all ``positions`` from random poses around them."""
    library = TriangleLibrary(_landmarks(positions), **kwargs)
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        pose = np.array([*positions.mean(axis=0) + rng.uniform(-1.5, 1.5, 2), rng.uniform(-np.pi, np.pi)])
        ranges, bearings, rows = _observe(positions, pose, range_min=0.0)
        out.append((library.identify(returns_to_points(ranges, bearings)), library.landmarks.ids[rows]))
    return out


def _triangle(a: float, b: float, c: float) -> np.ndarray:
    """Counter-clockwise vertices ``P0, P1, P2`` with ``|P0 P1| = a``, ``|P1 P2| = b``, ``|P0 P2| = c``."""
    x = (a**2 + c**2 - b**2) / (2 * a)
    return np.array([[2.0, 2.0], [2.0 + a, 2.0], [2.0 + x, 2.0 + math.sqrt(c**2 - x**2)]])


def _equilateral(side: float, deltas: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    return _triangle(side, side + deltas[0], side + deltas[1])


def _assert_all(results: list, status: str) -> None:
    for result, truth in results:
        assert result.status == status
        if status == "ok":
            np.testing.assert_array_equal(result.ids, truth)
        else:  # never a guess
            np.testing.assert_array_equal(result.ids, -1)
            assert result.num_identified == 0


@pytest.mark.parametrize("use_orientation", [True, False])
def test_equilateral_and_square_are_ambiguous(use_orientation: bool) -> None:
    # Rotational symmetry: a proper rigid motion maps the layout onto itself with the ids permuted.
    _assert_all(_identify_from_poses(_equilateral(4.0), 0, use_orientation=use_orientation), "ambiguous")
    square = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]])
    _assert_all(_identify_from_poses(square, 1, use_orientation=use_orientation), "ambiguous")


def test_near_equilateral_within_tolerance_is_ambiguous_beyond_it_is_ok() -> None:
    tol = 0.05
    # Rotating the vertices compares sides pairwise: errors (d0, d1 - d0, d1) must all be inside the gate.
    _assert_all(_identify_from_poses(_equilateral(4.0, (0.01, 0.02)), 2), "ambiguous")
    _assert_all(_identify_from_poses(_equilateral(4.0, (3 * tol, 6 * tol)), 3), "ok")


def test_isosceles_base_pair_resolved_only_by_orientation() -> None:
    isosceles = _triangle(4.0, 5.0, 5.0)
    # By side lengths alone (the paper's matching), the two base vertices are interchangeable ...
    _assert_all(_identify_from_poses(isosceles, 4, use_orientation=False), "ambiguous")
    # ... but swapping them is a reflection, which a rigid sensor-to-map motion cannot produce.
    _assert_all(_identify_from_poses(isosceles, 5), "ok")


def test_near_isosceles_by_side_lengths_alone() -> None:
    tol = 0.05
    for diff, status in ((0.02, "ambiguous"), (3 * tol, "ok")):
        triangle = _triangle(4.0, 5.0, 5.0 + diff)  # legs differ by diff
        _assert_all(_identify_from_poses(triangle, 6, use_orientation=False), status)
        _assert_all(_identify_from_poses(triangle, 7), "ok")  # orientation resolves it either way


def test_mirror_image_triangle_rejected_by_orientation() -> None:
    triangle = np.array([[0.0, 0.0], [4.0, 0.0], [1.0, 3.0]])  # scalene
    mirror = triangle * np.array([-1.0, 1.0]) + np.array([30.0, 0.0])  # its mirror image, far away
    positions = np.vstack([triangle, mirror])
    with_orientation, lengths_only = TriangleLibrary(_landmarks(positions)), TriangleLibrary(
        _landmarks(positions), use_orientation=False)
    assert with_orientation.min_separation() == pytest.approx(0.0, abs=1e-9)  # identical side lengths
    rng = np.random.default_rng(8)
    for rows in (np.arange(3), np.arange(3, 6)):
        for _ in range(20):
            pose = np.array([*positions[rows].mean(axis=0) + rng.uniform(-1, 1, 2), rng.uniform(-np.pi, np.pi)])
            points = _sensor_points(positions[rows], pose) + rng.normal(0.0, 0.003, (3, 2))
            result = with_orientation.identify(points)
            assert result.status == "ok"
            np.testing.assert_array_equal(result.ids, 10 + rows)
            assert lengths_only.identify(points).status == "ambiguous"


def test_mirrored_fourth_reflector_is_inconsistent() -> None:
    # D' is D mirrored across line AB: every distance stays within 50 mm, but triangle ABD flips.
    a, b, c, d = [0.0, 0.0], [4.0, 0.0], [2.0, 1.0], [6.0, 0.09]
    library = TriangleLibrary(_landmarks([a, b, c, d]), range_std=0.0, bearing_std=0.0)
    detected = np.array([a, b, c, [6.0, -0.09]])
    gap = np.abs(np.linalg.norm(detected[:, None] - detected[None], axis=-1) - library._dist)
    assert gap.max() < library.tolerance
    result = library.identify(_sensor_points(detected, np.array([2.0, -3.0, 0.4])))
    assert result.status == "inconsistent"
    np.testing.assert_array_equal(result.ids, -1)


# ---------------------------------------------------------------------- trilateration (Eqs. 1-2)
def test_trilateration_noise_free_is_exact(lobby: Landmarks) -> None:
    rng = np.random.default_rng(4)
    for _ in range(50):
        pose = _random_pose(rng)
        rows = rng.choice(9, size=rng.integers(3, 10), replace=False)
        ranges, bearings, seen = _observe(lobby.positions[rows], pose, range_min=0.0)
        result = trilaterate(lobby.positions[rows][seen], ranges, bearings)
        np.testing.assert_allclose(result.pose[:2], pose[:2], atol=1e-9)
        assert abs(wrap_angle(result.pose[2] - pose[2])) < 1e-9
        assert result.rms_residual < 1e-9
        np.testing.assert_allclose(linear_trilateration(lobby.positions[rows][seen], ranges), pose[:2], atol=1e-9)


def test_trilateration_is_efficient_and_its_covariance_honest(lobby: Landmarks) -> None:
    rng = np.random.default_rng(5)
    pose = np.array([*WORK_CENTRE, 0.7])
    errors, linear_errors, covs = [], [], []
    for _ in range(500):
        ranges, bearings, rows = _observe(lobby.positions, pose, rng)
        result = trilaterate(lobby.positions[rows], ranges, bearings, RANGE_STD, BEARING_STD)
        errors.append([*(result.pose[:2] - pose[:2]), wrap_angle(result.pose[2] - pose[2])])
        linear_errors.append(linear_trilateration(lobby.positions[rows], ranges) - pose[:2])
        covs.append(result.cov)
        assert result.rms_residual < 0.03
    errors, linear_errors = np.array(errors), np.array(linear_errors)
    empirical = np.cov(errors[:, :2].T)

    def whitened_eigenvalues(reference: np.ndarray) -> np.ndarray:
        w = np.linalg.inv(np.linalg.cholesky(reference))
        return np.linalg.eigvalsh(w @ empirical @ w.T)

    ratio_cov = whitened_eigenvalues(np.mean(covs, axis=0)[:2, :2])
    ratio_crlb = whitened_eigenvalues(position_crlb(lobby.positions, pose, RANGE_STD, BEARING_STD)[:2, :2])
    assert np.all((ratio_cov > 0.75) & (ratio_cov < 1.25)), ratio_cov
    assert np.all((ratio_crlb > 0.7) & (ratio_crlb < 1.3)), ratio_crlb
    assert np.linalg.norm(errors[:, :2], axis=1).mean() < 0.005
    assert np.linalg.norm(errors[:, :2].mean(axis=0)) < 0.0005  # unbiased
    assert errors[:, 2].std() < 0.002
    # The Gauss-Newton refinement with the bearings beats the paper's linear least squares.
    rms = np.sqrt((errors[:, :2] ** 2).sum(axis=1).mean())
    assert rms < np.sqrt((linear_errors**2).sum(axis=1).mean())
    assert rms == pytest.approx(crlb_position_rms(lobby.positions, pose, RANGE_STD, BEARING_STD), rel=0.15)


def test_crlb_matches_a_hand_computed_fisher_information() -> None:
    r, sr, sb = 5.0, 0.01, 0.002
    landmarks = np.array([[r, 0.0], [0.0, r], [-r, 0.0]])  # bearings 0, 90, 180 degrees from the origin
    # Per landmark at bearing a: d(range)/d(x, y, theta) = (-cos a, -sin a, 0),
    # d(bearing)/d(x, y, theta) = (sin a / r, -cos a / r, -1). Summing the outer products by hand:
    fisher = np.array([
        [2 / sr**2 + 1 / (r**2 * sb**2), 0.0, -1 / (r * sb**2)],
        [0.0, 1 / sr**2 + 2 / (r**2 * sb**2), 0.0],
        [-1 / (r * sb**2), 0.0, 3 / sb**2],
    ])
    for heading in (0.0, 1.0):  # the information does not depend on the heading
        bound = position_crlb(landmarks, np.array([0.0, 0.0, heading]), sr, sb)
        np.testing.assert_allclose(bound, np.linalg.inv(fisher), rtol=1e-12)
    expected = math.sqrt(np.linalg.inv(fisher)[0, 0] + np.linalg.inv(fisher)[1, 1])
    assert crlb_position_rms(landmarks, np.zeros(3), sr, sb) == pytest.approx(expected, rel=1e-12)
    # Invariant to moving and turning the whole scene.
    c, s = math.cos(0.8), math.sin(0.8)
    moved = landmarks @ np.array([[c, s], [-s, c]]) + [3.0, -2.0]
    assert crlb_position_rms(moved, np.array([3.0, -2.0, 0.8]), sr, sb) == pytest.approx(expected, rel=1e-9)


# ---------------------------------------------------------------------- bad input
def test_bad_input_raises_clear_errors() -> None:
    with pytest.raises(ValueError, match="at least 3 landmarks, got 2"):
        TriangleLibrary(_landmarks([[0.0, 0.0], [1.0, 0.0]]))
    with pytest.raises(ValueError, match=r"duplicate landmark ids \[4\]"):
        TriangleLibrary(Landmarks(ids=np.array([4, 4, 5]), positions=np.eye(3, 2), radius=0.04))
    with pytest.raises(ValueError, match=r"landmark positions\[1\] is not finite"):
        TriangleLibrary(_landmarks([[0.0, 0.0], [np.nan, 0.0], [0.0, 1.0]]))
    with pytest.raises(ValueError, match="tolerance"):
        TriangleLibrary(_landmarks(np.eye(3, 2)), tolerance=0.0)
    library = TriangleLibrary(_landmarks(_equilateral(4.0, (0.5, 1.0))))
    with pytest.raises(ValueError, match=r"points\[2\] is not finite"):
        library.identify(np.array([[0.0, 0.0], [1.0, 0.0], [np.inf, 1.0]]))
    with pytest.raises(ValueError, match=r"shape \(k, 2\)"):
        library.identify(np.zeros(4))
    with pytest.raises(ValueError, match=r"ranges\[1\] is not finite"):
        returns_to_points(np.array([1.0, np.nan]), np.zeros(2))

    xy = np.array([[0.0, 0.0], [4.0, 0.0], [0.0, 4.0]])
    with pytest.raises(ValueError, match=r"ranges\[1\] is not finite"):
        trilaterate(xy, np.array([1.0, np.nan, 2.0]), np.zeros(3))
    with pytest.raises(ValueError, match=r"bearings\[0\] is not finite"):
        trilaterate(xy, np.ones(3), np.array([np.nan, 0.0, 0.0]))
    with pytest.raises(ValueError, match="at least 3 identified reflectors, got 2"):
        trilaterate(xy[:2], np.ones(2), np.zeros(2))
    with pytest.raises(ValueError, match="collinear"):
        trilaterate(np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]), np.array([1.0, 1.0, 1.5]), np.zeros(3))
    with pytest.raises(ValueError, match="same length"):
        returns_to_points(np.ones(3), np.zeros(2))


def test_returns_to_points_in_sensor_frame() -> None:
    points = returns_to_points(np.array([2.0, 1.0, 3.0]), np.array([0.0, math.pi / 2, -math.pi / 2]))
    np.testing.assert_allclose(points, [[2.0, 0.0], [0.0, 1.0], [0.0, -3.0]], atol=1e-15)


def test_locate_identifies_and_trilaterates_in_one_call(lobby: Landmarks, library: TriangleLibrary) -> None:
    pose = np.array([7.6, 4.0, 0.4])
    ranges, bearings, rows = _observe(lobby.positions, pose)
    fix = locate(library, np.c_[ranges, bearings])
    assert fix is not None
    np.testing.assert_allclose(fix.landmarks_xy, lobby.positions[rows], atol=1e-12)  # in the returns' order
    np.testing.assert_allclose(fix.trilateration.pose, pose, atol=1e-9)
    assert locate(library, np.c_[ranges, bearings][:2]) is None  # two reflectors cannot give a fix
    np.testing.assert_allclose(library.positions_of(lobby.ids[[3, 0]]), lobby.positions[[3, 0]])


def test_a_survey_error_raises_the_bound_as_extra_measurement_noise():
    """With the survey error counted, the bound equals that of noise grown by it (radial survey_std, tangential
    survey_std / r), is larger than without, and tends to it as the survey error vanishes."""
    xy = np.array([[3.0, 0.0], [0.0, 4.0], [-3.0, -1.0], [1.0, -5.0]])
    pose = np.array([0.2, -0.1, 0.3])
    plain = crlb_position_rms(xy, pose)
    surveyed = crlb_position_rms(xy, pose, survey_std=0.01)
    assert surveyed > plain > 0
    assert crlb_position_rms(xy, pose, survey_std=1e-9) == pytest.approx(plain, rel=1e-9)
    # far above the noise, the survey error alone sets it: each landmark then tells the position to about 1 cm in
    # two directions, four of them to about 1 cm * sqrt(2 / 4) per axis, 1 cm RMS in the plane
    assert 0.006 < crlb_position_rms(xy, pose, 1e-6, 1e-8, survey_std=0.01) < 0.014
    with pytest.raises(ValueError, match="survey_std"):
        crlb_position_rms(xy, pose, survey_std=-1.0)
