"""Eq. 3, 4, 6, 7, 8 of the paper's improved AMCL against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mobimanip.classical.reflector_amcl import (
    ReflectorAMCLParams,
    combined_weight,
    generate_particles,
    new_particle_probability,
    orientation_weight,
    position_weight,
)
from mobimanip.geometry import wrap_angle

C3 = (2 * math.pi) ** -1.5  # Eq. 3's constant, 0.0635


def test_eq3_position_weight_hand_values_and_angle_wrap() -> None:
    mu = np.array([1.0, 2.0, 0.5])
    scale = np.array([0.01, 0.02, 0.005])
    particles = np.array([[1.0, 2.0, 0.5],                       # at mu_G
                          [1.01, 2.0, 0.5],                      # one sigma in x
                          [1.0, 2.04, 0.5 + 0.005],              # two in y, one in theta
                          [1.0, 2.0, 0.5 + 2 * math.pi]])        # the same heading, wrapped
    d = position_weight(particles, mu, scale)
    np.testing.assert_allclose(d, [C3, C3 * math.exp(-0.5), C3 * math.exp(-0.5 * 5), C3], rtol=1e-12)
    assert pytest.approx(0.063493635934240969, rel=1e-15) == C3


def test_eq4_orientation_weight_hand_values() -> None:
    sigma = 0.01
    peak = 1 / (sigma * math.sqrt(2 * math.pi))
    landmarks = np.array([[1.0, 0.0], [0.0, 2.0]])  # seen at 0 and +pi/2 from the origin facing +x
    particles = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.01]])  # the second is turned by one sigma
    s = orientation_weight(particles, landmarks, np.array([0.0, math.pi / 2]), sigma)
    # The circular (von Mises) form differs from the Gaussian by exp(delta^4 / (24 sigma^2)) = 1 + 4e-6 here.
    np.testing.assert_allclose(s, [peak, peak * math.exp(-0.5)], rtol=1e-5)
    # One reflector off by 2 sigma, the other exact: the mean of the two densities.
    s2 = orientation_weight(particles[:1], landmarks, np.array([0.02, math.pi / 2]), sigma)
    assert s2[0] == pytest.approx(peak * (math.exp(-2.0) + 1.0) / 2, rel=1e-4)
    # Bearing residuals wrap: +pi and -pi are the same direction.
    s3 = orientation_weight(np.array([[0.0, 0.0, 0.0]]), np.array([[-1.0, 0.0]]), np.array([-math.pi]), sigma)
    assert s3[0] == pytest.approx(peak, rel=1e-9)


def test_eq6_combined_weight_hand_values() -> None:
    w = np.array([0.5, 0.5])
    s = np.array([1.0, 2.0])
    d = np.array([0.0, 1.0])
    # 154 * 1 * 0.5 + 0 = 77; 154 * 2 * 0.5 + 1 = 155; normalised.
    np.testing.assert_allclose(combined_weight(w, s, d), [77 / 232, 155 / 232], rtol=1e-12)
    np.testing.assert_allclose(combined_weight(w, s, d, alpha=0.0, beta=1.0), [0.0, 1.0])
    # Degenerate input (all zero) falls back to uniform instead of dividing by zero.
    np.testing.assert_allclose(combined_weight(np.zeros(4), np.zeros(4), np.zeros(4)), np.full(4, 0.25))


def test_eq8_new_particle_probability_threshold() -> None:
    np.testing.assert_array_equal(new_particle_probability(np.array([0.005, 0.01, 0.0101, 0.05])),
                                  [0.0, 0.0, 0.0101, 0.05])


def test_eq7_generated_particles_follow_the_scaled_normal() -> None:
    mu = np.array([3.0, -1.0, 3.1])
    scale = np.array([0.004, 0.002, 0.003])
    new = generate_particles(mu, scale, np.random.default_rng(0).standard_normal((20000, 3)))
    offset = new - mu
    offset[:, 2] = wrap_angle(offset[:, 2])  # theta wraps near pi
    np.testing.assert_allclose(offset.mean(0), 0.0, atol=4 * scale.max() / math.sqrt(20000))
    np.testing.assert_allclose(offset.std(0), scale, rtol=0.03)
    assert np.all(new[:, 2] >= -math.pi) and np.all(new[:, 2] < math.pi)
    # The acceptance rate of Eq. 8 for Eq. 7's candidates: E[C3 exp(-|Q|^2/2) 1{> 0.01}], about 2 %.
    d = position_weight(new, mu, scale)
    rate = float(new_particle_probability(d).mean())
    assert 0.015 < rate < 0.025


def test_params_validation_names_the_field() -> None:
    with pytest.raises(ValueError, match="bearing_sigma"):
        ReflectorAMCLParams(bearing_sigma=0.0)
    with pytest.raises(ValueError, match="min_scale"):
        ReflectorAMCLParams(min_scale=(0.0, 0.1, 0.1))
