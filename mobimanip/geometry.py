"""The geometry every layer shares: angle wrapping, planar poses, the unicycle, quaternions, the pinhole camera.

One home for each piece (design, Style 4): :mod:`mobimanip.sim`, :mod:`mobimanip.classical`, the envs and the
policies import these functions and never retype them. This module imports only ``math`` and numpy, so any layer
may import it (it is a leaf, like :mod:`mobimanip.robot_model`).

Conventions: SI units; a planar pose is ``(x, y, theta)`` (m, m, rad) with the heading wrapped to ``[-pi, pi)``;
quaternions are ``(x, y, z, w)``; the camera optical frame is REP-103 optical (x right, y down, z forward) and
the intrinsics ``K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` are in pixels.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import overload

import numpy as np

__all__ = [
    "DETECTION_FIELDS",
    "TWO_PI",
    "back_project",
    "compose",
    "fit_rigid",
    "interpolate_pose",
    "inverse",
    "parse_detection",
    "project",
    "quaternion_to_matrix",
    "unicycle_arc",
    "unicycle_step",
    "wrap_angle",
    "yaw_from_quaternion",
    "yaw_quaternion",
]

TWO_PI = 2.0 * math.pi

#: Straight-line threshold of :func:`unicycle_step`: below this yaw rate (rad/s) the arc is a straight line.
STRAIGHT_YAW_RATE = 1e-9


# ------------------------------------------------------------------------------------------------ angles
@overload
def wrap_angle(angle: float) -> float: ...


@overload
def wrap_angle(angle: np.ndarray) -> np.ndarray: ...


def wrap_angle(angle: float | np.ndarray) -> float | np.ndarray:
    """Wrap radians to ``[-pi, pi)``: the suite's one convention (``pi`` itself becomes ``-pi``).

    ``angle - 2 pi floor((angle + pi) / 2 pi)``: an angle already in ``[-pi, pi)`` comes back bit for bit, and for
    ``|angle| < 3 pi`` the result equals ``math.remainder(angle, 2 pi)`` except at ``+pi``, where ``remainder``
    gives ``+pi``. Within a few ulps below ``pi`` the floor rounds up and the difference would land below
    ``-pi``; it is moved back up by ``2 pi``, so the result always lies in ``[-pi, pi)``. (``floor`` is about 5x
    faster than ``%`` on float arrays, and ``(a + pi) % 2 pi - pi`` also changes in-range angles by an ulp.)

    Args:
        angle: radians, a Python or numpy scalar or an array of any shape.

    Returns:
        A float for a scalar (NaN for a non-finite one), else an array of the input's shape.
    """
    if isinstance(angle, (int, float)):  # np.float64 is a float: the scalar path, 10x faster than numpy's
        if not math.isfinite(angle):
            return math.nan
        wrapped = angle - TWO_PI * math.floor((angle + math.pi) / TWO_PI)
        return float(wrapped + TWO_PI if wrapped < -math.pi else wrapped)
    angle = np.asarray(angle)
    wrapped = angle - TWO_PI * np.floor((angle + math.pi) / TWO_PI)
    low = wrapped < -math.pi
    if low.any():
        wrapped = np.where(low, wrapped + TWO_PI, wrapped)
    return wrapped


# ------------------------------------------------------------------------------------------- planar poses
def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a (+) b``: pose ``b`` given in frame ``a``, expressed in ``a``'s parent frame (heading wrapped)."""
    c, s = np.cos(a[2]), np.sin(a[2])
    return np.array([a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], wrap_angle(a[2] + b[2])])


def inverse(a: np.ndarray) -> np.ndarray:
    """``(-) a``: the pose of the parent frame in frame ``a`` (heading wrapped)."""
    c, s = np.cos(a[2]), np.sin(a[2])
    return np.array([-c * a[0] - s * a[1], s * a[0] - c * a[1], wrap_angle(-a[2])])


def fit_rigid(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """The planar rigid motion ``T = (x, y, theta)`` that best carries the points ``source (n, 2)`` onto
    ``target (n, 2)`` in the least-squares sense (Kabsch/Umeyama without scale): ``target ~ compose(T, source)``.

    Raises:
        ValueError: for fewer than two point pairs or mismatched shapes.
    """
    source, target = np.asarray(source, float).reshape(-1, 2), np.asarray(target, float).reshape(-1, 2)
    if source.shape != target.shape or len(source) < 2:
        raise ValueError(f"need two or more matched points, got shapes {source.shape} and {target.shape}")
    mu_s, mu_t = source.mean(axis=0), target.mean(axis=0)
    a, b = source - mu_s, target - mu_t
    theta = math.atan2(float(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])), float(np.sum(a * b)))
    c, s = math.cos(theta), math.sin(theta)
    shift = mu_t - np.array([c * mu_s[0] - s * mu_s[1], s * mu_s[0] + c * mu_s[1]])
    return np.array([shift[0], shift[1], theta])


def interpolate_pose(a: np.ndarray, b: np.ndarray, fraction: float | np.ndarray) -> np.ndarray:
    """Planar poses ``fraction`` of the way from ``a`` to ``b`` (``(..., 3)`` each, ``(x, y, theta)``; m, rad):
    the position on the straight line, the heading along the shorter turn. The heading is NOT wrapped (wrap it
    where a wrapped one is needed). Vectorised: ``a``, ``b`` and ``fraction (...)`` broadcast."""
    a, b, f = np.asarray(a, float), np.asarray(b, float), np.asarray(fraction, float)
    xy = a[..., :2] + f[..., None] * (b[..., :2] - a[..., :2])
    heading = a[..., 2] + f * wrap_angle(b[..., 2] - a[..., 2])
    return np.concatenate([xy, np.asarray(heading)[..., None]], axis=-1)


def unicycle_arc(x: float, y: float, th: float, v: float, w: float, dt: float) -> tuple[float, float, float]:
    """:func:`unicycle_step` for one pose and twist in plain floats (m, rad, m/s, rad/s, s): its scalar path, for
    loops that integrate many short parts."""
    if abs(w) < STRAIGHT_YAW_RATE:
        x, y = x + v * dt * math.cos(th), y + v * dt * math.sin(th)
    else:
        x += v / w * (math.sin(th + w * dt) - math.sin(th))
        y -= v / w * (math.cos(th + w * dt) - math.cos(th))
    return x, y, wrap_angle(th + w * dt)


def unicycle_step(pose: Sequence[float] | np.ndarray, twist: Sequence[float] | np.ndarray,
                  dt: float | np.ndarray) -> np.ndarray:
    """Integrate the unicycle model exactly over one step of constant twist (a straight line or a circular arc).

    ``x' = x + v/w (sin(theta + w dt) - sin theta)``, ``y' = y - v/w (cos(theta + w dt) - cos theta)``,
    ``theta' = theta + w dt``; for ``|w| < STRAIGHT_YAW_RATE`` the straight line ``x' = x + v dt cos theta``,
    ``y' = y + v dt sin theta``.

    Vectorised: ``pose (..., 3)``, ``twist (..., 2)`` and ``dt (...)`` broadcast against each other (e.g. one pose,
    ``(n, 1, 2)`` twists and ``(t,)`` durations give the ``(n, t, 3)`` poses of ``n`` constant-twist rollouts at
    ``t`` times). A single pose, twist and scalar ``dt`` take the scalar path (Python floats, as before).

    Args:
        pose: ``(x, y, theta)`` in the map frame (m, rad), or ``(..., 3)`` of them.
        twist: ``(v, omega)`` in the base frame (m/s, rad/s), constant over the step, or ``(..., 2)`` of them.
        dt: duration, s (a scalar or an array broadcasting with the batch shape).

    Returns:
        The new ``(x, y, theta)`` (or ``(..., 3)`` of them), theta wrapped to ``[-pi, pi)``.
    """
    if np.ndim(pose) == 1 and np.ndim(twist) == 1 and np.ndim(dt) == 0:
        return np.array(unicycle_arc(*(float(p) for p in pose), float(twist[0]), float(twist[1]), dt))
    pose, twist, dt = np.asarray(pose, float), np.asarray(twist, float), np.asarray(dt, float)
    x, y, th = pose[..., 0], pose[..., 1], pose[..., 2]
    v, w = twist[..., 0], twist[..., 1]
    straight = np.abs(w) < STRAIGHT_YAW_RATE
    turn = th + w * dt
    radius = v / np.where(straight, 1.0, w)  # v / w on the arcs (unused on the straight lines)
    new_x = np.where(straight, x + v * dt * np.cos(th), x + radius * (np.sin(turn) - np.sin(th)))
    new_y = np.where(straight, y + v * dt * np.sin(th), y - radius * (np.cos(turn) - np.cos(th)))
    return np.stack(np.broadcast_arrays(new_x, new_y, wrap_angle(turn)), axis=-1)


# ------------------------------------------------------------------------------------------- quaternions
def yaw_quaternion(theta: float) -> tuple[float, float, float, float]:
    """Quaternion ``(x, y, z, w)`` of a rotation by ``theta`` radians about z."""
    return (0.0, 0.0, math.sin(theta / 2), math.cos(theta / 2))


def yaw_from_quaternion(q: Sequence[float]) -> float:
    """The yaw (rad, about z, in ``[-pi, pi]``) of a unit quaternion ``(x, y, z, w)``: the heading of its x axis
    projected onto the xy plane, ``atan2(2 (w z + x y), 1 - 2 (y^2 + z^2))``."""
    x, y, z, w = (float(c) for c in q)
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def quaternion_to_matrix(q: Sequence[float]) -> np.ndarray:
    """Rotation matrix ``(3, 3)`` of a unit quaternion ``(x, y, z, w)``."""
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


# ------------------------------------------------------------------------------------------ pinhole camera
def project(points_cam: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Pinhole projection ``u = fx X / Z + cx``, ``v = fy Y / Z + cy`` of points in the camera optical frame.

    Args:
        points_cam: ``(..., 3)`` points ``(X, Y, Z)`` in the optical frame, m. Points with ``Z <= 0`` (behind
            the camera) are projected as well, without a warning: check ``Z`` where it matters.
        K: ``(3, 3)`` intrinsics, px.

    Returns:
        ``(..., 2)`` pixel coordinates ``(u, v)``.
    """
    p = np.asarray(points_cam, dtype=float)
    z = p[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.stack([K[0, 0] * p[..., 0] / z + K[0, 2], K[1, 1] * p[..., 1] / z + K[1, 2]], axis=-1)


def back_project(pixels: np.ndarray, depth: float | np.ndarray, K: np.ndarray,
                 T_frame_camera: np.ndarray | None = None) -> np.ndarray:
    """The point seen at pixel ``(u, v)`` at depth ``Z`` along the optical axis: ``Z ((u - cx) / fx,
    (v - cy) / fy, 1)`` in the camera optical frame (the inverse of :func:`project`), or in another frame.

    Args:
        pixels: ``(..., 2)`` pixel coordinates, px.
        depth: ``Z``, m, a scalar or one per pixel ``(...)``.
        K: ``(3, 3)`` intrinsics, px.
        T_frame_camera: optional ``(4, 4)`` pose of the optical frame in another frame (e.g. ``T_base_camera``);
            the points are then returned in that frame.

    Returns:
        ``(..., 3)`` points in the optical frame (or in the frame of ``T_frame_camera``), m.
    """
    uv = np.asarray(pixels, dtype=float)
    ray = np.stack([(uv[..., 0] - K[0, 2]) / K[0, 0], (uv[..., 1] - K[1, 2]) / K[1, 1],
                    np.ones(uv.shape[:-1])], axis=-1)
    points = np.asarray(depth, dtype=float)[..., None] * ray
    if T_frame_camera is None:
        return points
    T = np.asarray(T_frame_camera, dtype=float)
    if points.ndim == 1:
        return T[:3, :3] @ points + T[:3, 3]
    return points @ T[:3, :3].T + T[:3, 3]


#: The entries of one detection row, as :func:`mobimanip.sim.sensors.detect_from_mask` (and later the learned
#: detector) fills it: box centre ``u, v`` and size ``w, h`` (px), the depth at the centre (m), 1 if valid.
DETECTION_FIELDS = ("u", "v", "w", "h", "depth", "valid")


def parse_detection(row: np.ndarray) -> np.ndarray | None:
    """A detection row ``(u, v, w, h, depth, valid)`` as floats, or None when it reports no detection
    (``valid < 0.5`` or ``depth <= 0``).

    Raises:
        ValueError: for a row that does not have the 6 entries of :data:`DETECTION_FIELDS`, or holds NaN or inf
            (the message names the first bad index).
    """
    row = np.asarray(row, dtype=float).reshape(-1)
    if row.shape != (len(DETECTION_FIELDS),):
        raise ValueError(f"detection must have 6 entries {DETECTION_FIELDS}, got shape {row.shape}")
    bad = np.flatnonzero(~np.isfinite(row))
    if bad.size:
        index = int(bad[0])
        raise ValueError(f"detection contains NaN or inf at index {index} ({DETECTION_FIELDS[index]}): "
                         f"{row.tolist()}")
    if row[5] < 0.5 or row[4] <= 0.0:
        return None
    return row
