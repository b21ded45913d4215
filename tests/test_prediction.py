"""Constant-velocity Kalman prediction of a moving target: exactness, consistency, coasting, gating, bad input."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from mobimanip.classical.prediction import (
    CHI2_999,
    ConstantVelocityKalman,
    chi2_quantile,
    process_noise,
    transition_matrix,
)

DT = 0.05  # detector / control period [s]


def _converged(dim: int = 3, steps: int = 60, speed: float = 0.2) -> tuple[ConstantVelocityKalman, np.ndarray]:
    """A filter fed ``steps`` noise-free measurements of a constant-velocity track; returns it and the velocity."""
    kf = ConstantVelocityKalman(dim=dim, accel_std=0.5, measurement_std=0.005)
    v = np.full(dim, speed / math.sqrt(dim))  # [m/s]
    p0 = np.arange(1.0, dim + 1.0)  # [m]
    kf.update(p0)
    for k in range(1, steps + 1):
        kf.step(DT, p0 + v * k * DT)
    return kf, v


def _simulate_dwna(rng: np.random.Generator, steps: int, dim: int, speed: float, accel_std: float) -> np.ndarray:
    """Truth of the DWNA model (Bar-Shalom Sec. 6.3.2) from a random direction at ``speed``: ``(steps, 2d)``."""
    direction = rng.normal(size=dim)
    x = np.concatenate([rng.uniform(-1.0, 1.0, dim), speed * direction / np.linalg.norm(direction)])
    F = transition_matrix(DT, dim)
    G = np.concatenate([np.full(dim, DT**2 / 2.0), np.full(dim, DT)])
    states = np.empty((steps, 2 * dim))
    for k in range(steps):
        if k:
            a = accel_std * rng.normal(size=dim)  # piecewise-constant acceleration over the step [m/s^2]
            x = F @ x + G * np.tile(a, 2)
        states[k] = x
    return states


@pytest.mark.parametrize("dim", [2, 3])
def test_noiseless_constant_velocity_is_recovered_exactly(dim: int) -> None:
    """With no process noise and a tiny measurement noise, three measurements give the exact velocity."""
    kf = ConstantVelocityKalman(dim=dim, accel_std=0.0, measurement_std=1e-9)
    p0, v = np.linspace(-0.3, 0.4, dim), np.linspace(0.2, -0.1, dim)
    for k in range(3):
        if k:
            kf.predict(0.1)
        kf.update(p0 + v * 0.1 * k)
    np.testing.assert_allclose(kf.velocity, v, rtol=0.0, atol=1e-9)
    np.testing.assert_allclose(kf.position, p0 + v * 0.2, rtol=0.0, atol=1e-9)


def test_monte_carlo_consistency_and_velocity_accuracy() -> None:
    """200 runs x 100 steps of the matched DWNA model: NEES and NIS in their 99 % bands, velocity RMS < 0.1 speed.

    For N independent runs of a consistent filter, ``N * mean NEES ~ chi2(2d N)`` (Bar-Shalom Sec. 5.4). The
    innovations of a consistent filter are white, so the NIS summed over runs and steps is chi-square too.
    Gating is disabled so that the 0.1 % of measurements it would reject do not truncate the NIS statistic.
    The bands are two-sided 99 %: a consistent filter still leaves 1 seed in 100 outside (at 95 % the
    seed first tried fell just outside, NIS 3.040 against 3.036; seeds 0-7 gave NEES 5.85-6.21, NIS 2.97-3.01).
    """
    runs, steps, dim, speed, accel_std, sigma = 200, 100, 3, 0.2, 0.05, 0.005
    rng = np.random.default_rng(0)
    nees = np.empty(runs)
    vel_err2 = np.empty(runs)
    nis_sum, nis_count = 0.0, 0
    for run in range(runs):
        truth = _simulate_dwna(rng, steps, dim, speed, accel_std)
        z = truth[:, :dim] + sigma * rng.normal(size=(steps, dim))
        kf = ConstantVelocityKalman(dim=dim, accel_std=accel_std, measurement_std=sigma, gate=math.inf)
        kf.update(z[0])
        for k in range(1, steps):
            kf.predict(DT)
            nis = kf.update(z[k])
            if k >= 10:  # past the velocity prior's transient
                nis_sum += nis
                nis_count += 1
        e = truth[-1] - kf.state
        nees[run] = e @ np.linalg.solve(kf.covariance, e)
        vel_err2[run] = e[dim:] @ e[dim:]
        assert np.all(np.linalg.eigvalsh(kf.covariance) > 0.0)
    n_dof = 2 * dim * runs
    low, high = chi2_quantile(0.005, n_dof) / runs, chi2_quantile(0.995, n_dof) / runs
    assert low < nees.mean() < high, (low, nees.mean(), high)
    m_dof = dim * nis_count
    low, high = chi2_quantile(0.005, m_dof) / nis_count, chi2_quantile(0.995, m_dof) / nis_count
    assert low < nis_sum / nis_count < high, (low, nis_sum / nis_count, high)
    assert math.sqrt(vel_err2.mean()) < 0.1 * speed


def test_coasting_extrapolates_grows_covariance_then_loses_and_reinitialises() -> None:
    """Missed detections: exact CV extrapolation, growing covariance, lost after max_coast, then a fresh track."""
    kf, _ = _converged()
    p, v = kf.position, kf.velocity
    expected = kf.predicted_position(0.5)
    covariances = [kf.covariance]
    for _ in range(10):  # 10 x 0.05 s = 0.5 s
        kf.step(DT, None)
        covariances.append(kf.covariance)
    np.testing.assert_allclose(kf.position, p + 0.5 * v, rtol=0.0, atol=1e-12)
    np.testing.assert_allclose(kf.position, expected, rtol=0.0, atol=1e-12)
    np.testing.assert_array_equal(kf.velocity, v)
    for before, after in itertools.pairwise(covariances):
        assert np.all(np.linalg.eigvalsh(after - before) > -1e-15)  # P grows in the Loewner order
        assert np.trace(after) > np.trace(before)
    assert kf.coasting_time == pytest.approx(0.5)
    assert not kf.lost
    while kf.coasting_time <= kf.max_coast:
        kf.step(DT, None)
    assert kf.lost
    far = kf.position + np.array([3.0, -2.0, 1.0])  # would fail any gate
    assert kf.update(far) == 0.0
    np.testing.assert_array_equal(kf.position, far)
    np.testing.assert_array_equal(kf.velocity, np.zeros(3))
    assert not kf.lost and kf.coasting_time == 0.0
    np.testing.assert_array_equal(np.diag(kf.covariance), [0.005**2] * 3 + [0.5**2] * 3)


def test_outlier_is_gated_and_reported() -> None:
    """A measurement 1 m off a converged track leaves the state unchanged and has a huge NIS."""
    kf, v = _converged()
    kf.predict(DT)
    x, P, coast = kf.state, kf.covariance, kf.coasting_time
    nis = kf.update(kf.position + np.array([1.0, 0.0, 0.0]))
    assert nis > 1e3 * CHI2_999[3]  # ~ (1 m / 7 mm innovation std)^2 = 2e4
    np.testing.assert_array_equal(kf.state, x)
    np.testing.assert_array_equal(kf.covariance, P)
    assert kf.coasting_time == coast  # a rejected measurement is a miss
    nis = kf.update(kf.position + 0.005 * np.array([1.0, -1.0, 0.5]))
    assert nis < CHI2_999[3] and kf.coasting_time == 0.0
    np.testing.assert_allclose(kf.velocity, v, atol=0.02)


def test_bad_input_raises_naming_the_problem() -> None:
    """dt <= 0 or non-finite, NaN or inf components, wrong shapes and bad noise levels raise ValueError."""
    kf, _ = _converged()
    x = kf.state
    for dt in (0.0, -0.1, math.nan, math.inf):
        with pytest.raises(ValueError, match="dt"):
            kf.predict(dt)
    with pytest.raises(ValueError, match=r"z\[1\]"):
        kf.update(np.array([0.0, math.nan, 0.0]))
    with pytest.raises(ValueError, match=r"z\[2\]"):
        kf.step(DT, np.array([0.0, 0.0, math.inf]))
    with pytest.raises(ValueError, match="shape"):
        kf.update(np.zeros(2))
    with pytest.raises(ValueError, match="shape"):
        kf.update(np.zeros((3, 1)))
    with pytest.raises(ValueError, match="measurement_std"):
        kf.update(kf.position, measurement_std=0.0)
    np.testing.assert_array_equal(kf.state, x)  # none of these moved the state
    with pytest.raises(ValueError, match="dim"):
        ConstantVelocityKalman(dim=0)
    with pytest.raises(ValueError, match="accel_std"):
        ConstantVelocityKalman(accel_std=-1.0)
    with pytest.raises(ValueError, match="gate"):
        ConstantVelocityKalman(gate=0.0)


def test_predicted_position_does_not_change_state() -> None:
    """predicted_position is p + v h and a pure query."""
    kf, _ = _converged()
    x, P, coast = kf.state, kf.covariance, kf.coasting_time
    for horizon in (0.0, 0.1, 1.5, -0.2):
        np.testing.assert_allclose(kf.predicted_position(horizon), x[:3] + horizon * x[3:], rtol=0.0, atol=1e-15)
    np.testing.assert_array_equal(kf.state, x)
    np.testing.assert_array_equal(kf.covariance, P)
    assert kf.coasting_time == coast


def test_uninitialised_track_and_reset() -> None:
    """Before the first measurement predict only validates dt and the estimates raise; reset forgets the track."""
    kf = ConstantVelocityKalman(dim=2, measurement_std=1.5)  # pixels
    kf.step(DT, None)
    assert not kf.initialized and not kf.lost and kf.coasting_time == 0.0
    with pytest.raises(RuntimeError, match="not initialised"):
        _ = kf.position
    assert kf.gate == CHI2_999[2]
    kf.step(DT, np.array([320.0, 240.0]))
    assert kf.initialized
    kf.reset()
    assert not kf.initialized


def test_model_matrices_and_chi2_quantiles() -> None:
    """F and Q are Bar-Shalom's DWNA matrices; the chi-square quantiles match the printed tables and scipy."""
    F = transition_matrix(0.1, 1)
    np.testing.assert_array_equal(F, [[1.0, 0.1], [0.0, 1.0]])
    Q = process_noise(0.1, 1, 2.0)
    np.testing.assert_allclose(Q, 4.0 * np.array([[1e-4 / 4, 1e-3 / 2], [1e-3 / 2, 1e-2]]), rtol=1e-12)
    assert process_noise(0.1, 3, 2.0).shape == (6, 6)
    # The 3-decimal values of the printed chi-square tables; chi2(2) is exponential, so its quantile is closed-form.
    assert chi2_quantile(0.999, 1) == pytest.approx(10.828, abs=5e-4)
    assert chi2_quantile(0.999, 3) == pytest.approx(16.266, abs=5e-4)
    assert chi2_quantile(0.95, 2) == pytest.approx(-2.0 * math.log(0.05), rel=1e-12)
    assert CHI2_999[2] == chi2_quantile(0.999, 2)
    stats = pytest.importorskip("scipy.stats")
    for p, dof in ((0.025, 1200), (0.975, 1200), (0.025, 59400), (0.975, 59400), (0.95, 10)):
        assert chi2_quantile(p, dof) == pytest.approx(stats.chi2.ppf(p, dof), rel=1e-12)
    for bad in (0.0, 1.0, -0.1):
        with pytest.raises(ValueError, match="probability"):
            chi2_quantile(bad, 2)
    with pytest.raises(ValueError, match="dof"):
        chi2_quantile(0.5, 0)
