"""The beam model of the reflector returns (mobimanip.sim.reflector_beams), measured against its own model."""

from __future__ import annotations

import itertools
import math

import gymnasium as gym
import numpy as np
import pytest

import mobimanip  # noqa: F401  (registers the envs)
from mobimanip.envs.config import ConfigError, ReflectorSensorConfig
from mobimanip.sim.reflector_beams import beam_centroids, glossy_returns, spot_on_post, spot_width
from mobimanip.sim.sensors import BeamGrid, ReflectorSensor

RADIUS = 0.04  # the paper lobby's posts
INCREMENT = math.radians(0.25)  # the NAV350's beam grid
NUM_BEAMS = 1440
ANGLE_MIN = -math.pi
DIVERGENCE, EXIT_WIDTH = 0.005, 0.02
FREE = np.full(NUM_BEAMS, 30.0)  # a contour scan that hits nothing in front of any post


def centroid(distance: float, bearing: float, contour: np.ndarray = FREE, min_share: float = 0.1
             ) -> tuple[float, float, bool]:
    r, b, seen = beam_centroids(np.array([distance]), np.array([bearing]), RADIUS, ANGLE_MIN, INCREMENT, contour,
                                DIVERGENCE, EXIT_WIDTH, min_share)
    return float(r[0]), float(b[0]), bool(seen[0])


def brute_force(distance: float, bearing: float, min_share: float = 0.1, samples: int = 4001) -> tuple[float, float]:
    """The same return by another route: every beam of the grid in a loop, its spot's share on the post and the
    depth where its axis meets the post found by sampling, not by the closed forms."""
    weights, angles, depths = [], [], []
    for k in range(NUM_BEAMS):
        angle = ANGLE_MIN + k * INCREMENT
        delta = math.remainder(angle - bearing, 2 * math.pi)
        if abs(delta) > 0.5:
            continue
        along, offset = distance * math.cos(delta), distance * math.sin(delta)
        width = along * DIVERGENCE + EXIT_WIDTH
        points = offset + np.linspace(-width / 2, width / 2, samples)
        share = float(np.mean(np.abs(points) <= RADIUS))
        if share < min_share:
            continue
        e = min(abs(offset), RADIUS)
        weights.append(share)
        angles.append(delta)
        depths.append(along - math.sqrt(RADIUS ** 2 - e ** 2))
    w = np.array(weights) / np.sum(weights)
    return float(w @ depths) + RADIUS, bearing + float(w @ angles)


def test_spot_width_is_the_data_sheets_footprint():
    assert spot_width(10.0, DIVERGENCE, EXIT_WIDTH) == pytest.approx(0.07)
    assert spot_width(0.0, DIVERGENCE, EXIT_WIDTH) == pytest.approx(0.02)


def test_spot_share_on_the_post():
    # a spot inside the silhouette lies wholly on it; centred on its edge, half; beyond it, none
    assert spot_on_post(np.array([0.0]), np.array([0.02]), RADIUS)[0] == pytest.approx(1.0)
    assert spot_on_post(np.array([RADIUS]), np.array([0.02]), RADIUS)[0] == pytest.approx(0.5)
    assert spot_on_post(np.array([RADIUS + 0.011]), np.array([0.02]), RADIUS)[0] == 0.0
    # a spot wider than the post: the post's width over the spot's
    assert spot_on_post(np.array([0.0]), np.array([0.16]), RADIUS)[0] == pytest.approx(0.5)


@pytest.mark.parametrize("distance", [1.0, 3.0, 8.0, 15.0, 25.0])
def test_centroid_matches_a_brute_force_of_the_beams(distance):
    for bearing in (0.3, 0.3 + 0.37 * INCREMENT, -2.0 + 0.5 * INCREMENT):
        r, b, seen = centroid(distance, bearing)
        r_ref, b_ref = brute_force(distance, bearing)
        assert seen
        assert r == pytest.approx(r_ref, abs=2e-4)  # the sampled share is good to 1/4000 of the spot
        assert b == pytest.approx(b_ref, abs=2e-6)


def test_bearing_bias_follows_the_beam_grid_and_averages_out():
    """Where the post falls between two beams decides the bearing's bias: never more than half a beam step, and
    over the grid's phases it averages to nothing (a symmetric spot sampled on a uniform grid)."""
    on_beam = ANGLE_MIN + 1000 * INCREMENT
    for distance in (2.0, 6.0, 12.0):
        phases = np.linspace(0.0, 1.0, 41)[:-1]
        bias = np.array([centroid(distance, on_beam + p * INCREMENT)[1] - (on_beam + p * INCREMENT) for p in phases])
        assert np.abs(bias).max() < INCREMENT / 2
        assert abs(bias.mean()) < 0.02 * INCREMENT
        # at a whole or half step the beams lie symmetric about the post: no bias there
        assert abs(bias[0]) < 1e-9 and abs(bias[20]) < 1e-9


def test_range_is_long_by_the_depth_of_the_posts_flanks():
    """The weighted surface range plus the radius reads long: the beams that meet the post off its centre line
    meet it deeper than its front. Close in, many beams cross the whole silhouette: the bias tends to the mean
    depth of a circle's front half, (1 - pi/4) r; farther out the spot outgrows the post and grazing beams (the
    silhouette's edge, r deep) take a larger share: it grows with range, and never exceeds r."""
    phases = np.linspace(0.0, 1.0, 20, endpoint=False)

    def mean_bias(d: float) -> float:
        return float(np.mean([centroid(d, 0.2 + p * INCREMENT)[0] - d for p in phases]))

    biases = [mean_bias(d) for d in (0.6, 2.0, 5.0, 10.0, 20.0)]
    assert biases[0] == pytest.approx((1 - math.pi / 4) * RADIUS, rel=0.15)
    assert all(b2 > b1 for b1, b2 in itertools.pairwise(biases))
    assert biases[-1] < RADIUS


def test_partial_occlusion_pulls_the_centroid_to_the_visible_side():
    distance, bearing = 4.0, ANGLE_MIN + 800.5 * INCREMENT  # half-way between two beams
    beams = ANGLE_MIN + np.arange(NUM_BEAMS) * INCREMENT
    contour = FREE.copy()
    contour[beams < bearing] = 1.0  # something 1 m away covers the post's clockwise half
    _, b, seen = centroid(distance, bearing, contour)
    _, b_free, _ = centroid(distance, bearing)
    assert seen and b_free == pytest.approx(bearing)
    assert b - bearing > 0.5 * INCREMENT  # the visible half's beams only
    contour[:] = 1.0
    assert not centroid(distance, bearing, contour)[2]  # wholly covered: no return


def test_a_beam_hitting_the_post_itself_is_not_occluded():
    distance, bearing = 5.0, 1.0
    beams = ANGLE_MIN + np.arange(NUM_BEAMS) * INCREMENT
    contour = FREE.copy()
    near = np.abs(beams - bearing) * distance < RADIUS
    contour[near] = distance - RADIUS + 0.001  # the post's own front face in the contour scan
    assert centroid(distance, bearing, contour) == centroid(distance, bearing)


def test_the_remission_threshold_limits_the_range():
    # all of a spot on the post is needed: beyond 12 m the spot (12 m x 5 mrad + 20 mm = 80 mm) outgrows it
    assert centroid(11.0, 0.0, min_share=1.0)[2]
    assert not centroid(13.0, 0.0, min_share=1.0)[2]


def test_sensor_model_beams_needs_its_grid_and_the_scan():
    with pytest.raises(ValueError, match="beam grid"):
        ReflectorSensor(np.zeros((1, 2)), RADIUS, 1.2, model="beams")
    with pytest.raises(ValueError, match="model must be one of"):
        ReflectorSensor(np.zeros((1, 2)), RADIUS, 1.2, model="rings")
    sensor = ReflectorSensor(np.array([[3.0, 0.0]]), RADIUS, 1.2, model="beams",
                             beams=BeamGrid(ANGLE_MIN, INCREMENT))
    with pytest.raises(ValueError, match="contour_ranges"):
        sensor.measure(np.zeros(2), 0.0, 0.3, np.zeros(1), 0.0, np.random.default_rng(0))
    returns, mask = sensor.measure(np.zeros(2), 0.0, 0.3, np.zeros(1), 0.0, np.random.default_rng(0), FREE)
    assert mask.sum() == 1 and 3.0 < returns[0, 0] < 3.0 + RADIUS


def test_config_rejects_a_bad_model_or_threshold():
    with pytest.raises(ConfigError, match="model"):
        ReflectorSensorConfig(model="rings")
    with pytest.raises(ConfigError, match="min_spot_fraction"):
        ReflectorSensorConfig(min_spot_fraction=0.0)


def test_localization_env_with_the_beam_model():
    """In the lobby every post the ideal model sees is seen, each within its bias bounds of its true centre."""
    kwargs = {"reflector_range_noise": 0.0, "reflector_bearing_noise": 0.0}
    seen = {}
    for model in ("centre", "beams"):
        env = gym.make("mobimanip/Localization-v0", reflector_model=model, **kwargs)
        obs, _ = env.reset(seed=3)
        n = int(obs["reflector_mask"].sum())
        seen[model] = obs["reflectors"][:n].astype(float)
        env.close()
    centre, beams = seen["centre"], seen["beams"]
    assert len(beams) == len(centre) >= 3
    assert np.all(beams[:, 0] - centre[:, 0] > 0) and np.all(beams[:, 0] - centre[:, 0] < RADIUS)
    assert np.all(np.abs(beams[:, 1] - centre[:, 1]) < INCREMENT / 2)


def flat_face_scan(distance: float, y_low: float, y_high: float) -> tuple[np.ndarray, np.ndarray]:
    """A scanner at the origin facing +x; a face along x = ``distance`` from ``y_low`` to ``y_high``: the beams'
    angles and their contour ranges (those that miss the face hit nothing)."""
    angles = ANGLE_MIN + np.arange(NUM_BEAMS) * INCREMENT
    contour = np.full(NUM_BEAMS, 30.0)
    with np.errstate(divide="ignore"):
        y = distance * np.tan(angles)
    on = (np.cos(angles) > 0) & (y >= y_low) & (y <= y_high)
    contour[on] = distance / np.cos(angles[on])
    return angles, contour


@pytest.mark.parametrize("incidence_in_lobes", [0.0, 1.0, 2.0])
def test_spurious_return_rate_follows_the_incidence(incidence_in_lobes):
    """A narrow glossy face seen at incidence theta gives a return in a scan unless every beam on it stays dark:
    1 - prod(1 - exp(-theta_k^2 / 2 sigma^2)). Measured over 3000 scans, within the binomial interval."""
    from statsmodels.stats.proportion import proportion_confint

    sigma = math.radians(2.0)
    distance = 5.0
    theta = incidence_in_lobes * sigma
    centre = distance * math.tan(theta)
    angles, contour = flat_face_scan(distance, centre - 0.012, centre + 0.012)  # about one beam wide at 5 m
    on = np.flatnonzero(contour < 30.0)
    assert 1 <= len(on) <= 2
    expected = 1 - np.prod(1 - np.exp(-0.5 * (np.abs(angles[on]) / sigma) ** 2))
    rng = np.random.default_rng(7)
    scans = 3000
    hits = 0
    for _ in range(scans):
        ranges, bearings = glossy_returns(angles, contour, np.zeros(2), 0.0, np.array([[distance, -3, distance, 3]]),
                                          np.array([sigma]), RADIUS, rng)
        hits += len(ranges) > 0
        if len(ranges):
            assert bearings[0] == pytest.approx(float(np.mean(angles[on])), abs=INCREMENT)
            assert ranges[0] == pytest.approx(float(contour[on].mean()) + RADIUS, abs=1e-9)
    low, high = proportion_confint(hits, scans, alpha=0.001, method="wilson")
    assert low - 1e-9 <= expected <= high + 1e-9  # (the interval of 3000 in 3000 ends a rounding below 1)


def test_glossy_face_seen_obliquely_stays_dark_and_off_the_face_gives_nothing():
    sigma = math.radians(0.5)  # glass
    angles, contour = flat_face_scan(4.0, 2.0, 3.0)  # 27-37 degrees off normal: more than 50 lobe widths
    rng = np.random.default_rng(0)
    for _ in range(200):
        assert len(glossy_returns(angles, contour, np.zeros(2), 0.0, np.array([[4.0, 2.0, 4.0, 3.0]]),
                                  np.array([sigma]), RADIUS, rng)[0]) == 0
    # a face facing the scanner squarely, but behind a nearer wall, is not hit: nothing comes back from it
    angles, contour = flat_face_scan(2.0, -1.0, 1.0)
    assert len(glossy_returns(angles, contour, np.zeros(2), 0.0, np.array([[4.0, -1.0, 4.0, 1.0]]),
                              np.array([sigma]), RADIUS, rng)[0]) == 0


def test_localization_env_sees_spurious_returns_only_when_switched_on():
    """Without spurious returns a scan never reports more than the lobby's nine posts; with them, the glass door
    and the steel cabinet add some."""
    most = {}
    for spurious in (False, True):
        env = gym.make("mobimanip/Localization-v0", reflector_model="beams", reflector_spurious=spurious)
        assert [g.name for g in env.unwrapped.scenario.glossy] == ["glass_door", "cabinet_side"]
        posts = len(env.unwrapped.scenario.reflector_positions)
        counts = []
        for seed in range(4):
            env.reset(seed=seed)
            for _ in range(10):
                obs, *_ = env.step(np.zeros(2, np.float32))
                counts.append(int(obs["reflector_mask"].sum()))
        most[spurious] = max(counts)
        env.close()
    assert most[False] <= posts < most[True]
