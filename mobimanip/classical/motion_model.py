"""Odometry motion model of nav2's AMCL for a differential drive, vectorised over particles (pure numpy).

Probabilistic Robotics (Thrun, Burgard, Fox 2005) Table 5.6 ``sample_motion_model_odometry`` with the changes
of nav2's ``DifferentialMotionModel::odometryUpdate`` (``nav2_amcl/src/motion_model/differential_motion_model.cpp``):

* below 1 cm of translation the bearing of travel is meaningless, so ``rot1 = 0`` (turning on the spot);
* the noise magnitudes use ``min(|rot|, |pi - |rot||)`` instead of ``|rot|`` so that driving backwards
  (``rot1`` near ``pi``) is as noisy as driving forwards, not as noisy as a half turn.

Poses are ``(x, y, theta)`` in metres and radians; odometry poses are in the odom frame, particles in the map
frame.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from mobimanip.geometry import wrap_angle

#: Below this translation (m) nav2 sets ``rot1 = 0``.
MIN_TRANSLATION_FOR_BEARING = 0.01


def odometry_increments(odom_before: np.ndarray, odom_after: np.ndarray) -> tuple[float, float, float]:
    """``(rot1, trans, rot2)`` of the relative motion between two odom-frame poses (Table 5.6 lines 2-4).

    Args:
        odom_before: ``(3,)`` odometry pose ``(x, y, theta)`` at the previous filter update (m, rad).
        odom_after: ``(3,)`` odometry pose now (m, rad).

    Returns:
        ``rot1`` (rad, bearing of travel relative to the old heading; 0 below 1 cm of translation), ``trans``
        (m, >= 0) and ``rot2`` (rad, the rest of the heading change), with ``rot1 + rot2`` equal to the wrapped
        heading change.
    """
    dx, dy = float(odom_after[0] - odom_before[0]), float(odom_after[1] - odom_before[1])
    trans = float(np.hypot(dx, dy))
    dtheta = float(wrap_angle(odom_after[2] - odom_before[2]))
    rot1 = 0.0 if trans < MIN_TRANSLATION_FOR_BEARING else float(wrap_angle(np.arctan2(dy, dx) - odom_before[2]))
    rot2 = float(wrap_angle(dtheta - rot1))
    return rot1, trans, rot2


def noise_magnitude(rot: float) -> float:
    """nav2's direction-symmetric rotation magnitude ``min(|angle_diff(rot, 0)|, |angle_diff(rot, pi)|)`` (rad)."""
    return float(min(abs(wrap_angle(rot)), abs(wrap_angle(rot - np.pi))))


def increment_stds(rot1: float, trans: float, rot2: float, alphas: Sequence[float]) -> np.ndarray:
    """Standard deviations of the sampled ``(rot1, trans, rot2)`` (Table 5.6 lines 5-7, nav2's variant).

    ``std_rot1 = sqrt(a1 r1^2 + a2 t^2)``, ``std_trans = sqrt(a3 t^2 + a4 r1^2 + a4 r2^2)``,
    ``std_rot2 = sqrt(a1 r2^2 + a2 t^2)`` where ``r1, r2`` are :func:`noise_magnitude` of the rotations.

    Args:
        rot1: rad. trans: m. rot2: rad.
        alphas: ``(alpha1, alpha2, alpha3, alpha4)`` of nav2 (rotation from rotation, rotation from translation,
            translation from translation, translation from rotation); dimensionless.

    Returns:
        ``(3,)`` stds ``(rad, m, rad)``.
    """
    a1, a2, a3, a4 = (float(a) for a in alphas)
    r1, r2 = noise_magnitude(rot1), noise_magnitude(rot2)
    return np.sqrt([a1 * r1 * r1 + a2 * trans * trans,
                    a3 * trans * trans + a4 * r1 * r1 + a4 * r2 * r2,
                    a1 * r2 * r2 + a2 * trans * trans])


def sample_diff_drive(particles: np.ndarray, odom_before: np.ndarray, odom_after: np.ndarray,
                      alphas: Sequence[float], rng: np.random.Generator) -> np.ndarray:
    """Move every particle by the odometry increment with sampled noise (Table 5.6, nav2's differential model).

    Each particle draws its own ``rot1_hat, trans_hat, rot2_hat`` and moves by
    ``x += trans_hat cos(theta + rot1_hat)``, ``y += trans_hat sin(theta + rot1_hat)``,
    ``theta += rot1_hat + rot2_hat``. With all alphas 0 this composes the odometry's relative motion in
    each particle's own frame.

    Args:
        particles: ``(N, 3)`` poses ``(x, y, theta)`` in the map frame (m, rad).
        odom_before: ``(3,)`` odometry pose at the last filter update, odom frame.
        odom_after: ``(3,)`` odometry pose now, odom frame.
        alphas: ``(alpha1, alpha2, alpha3, alpha4)``, see :func:`increment_stds`.
        rng: source of the noise (always draws ``3 N`` standard normals).

    Returns:
        New ``(N, 3)`` float64 particles, headings wrapped to ``[-pi, pi)``.
    """
    particles = np.asarray(particles, dtype=np.float64)
    if particles.ndim != 2 or particles.shape[1] != 3:
        raise ValueError(f"particles must have shape (N, 3), got {particles.shape}")
    if len(alphas) != 4:
        raise ValueError(f"alphas must be (alpha1, alpha2, alpha3, alpha4), got {alphas!r}")
    rot1, trans, rot2 = odometry_increments(np.asarray(odom_before, float), np.asarray(odom_after, float))
    std = increment_stds(rot1, trans, rot2, alphas)
    noise = rng.standard_normal((3, len(particles)))
    rot1_hat = rot1 - std[0] * noise[0]
    trans_hat = trans - std[1] * noise[1]
    rot2_hat = rot2 - std[2] * noise[2]
    heading = particles[:, 2] + rot1_hat
    out = np.empty_like(particles)
    out[:, 0] = particles[:, 0] + trans_hat * np.cos(heading)
    out[:, 1] = particles[:, 1] + trans_hat * np.sin(heading)
    out[:, 2] = wrap_angle(heading + rot2_hat)
    return out
