"""The shared geometry (:mod:`mobimanip.geometry`) and the IBVS feed-forward's rotations, at their singular cases."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import mobimanip
from mobimanip.classical.ibvs import pointing_down, rotation_vector
from mobimanip.geometry import (
    back_project,
    compose,
    interpolate_pose,
    inverse,
    parse_detection,
    project,
    quaternion_to_matrix,
    unicycle_step,
    wrap_angle,
    yaw_from_quaternion,
    yaw_quaternion,
)

PI = math.pi
BELOW_PI = float(np.nextafter(PI, 0.0))  # the largest float below pi
BELOW_MINUS_PI = float(np.nextafter(-PI, -4.0))  # the largest-magnitude float just below -pi
K = np.array([[615.0, 0.0, 320.5], [0.0, 610.0, 239.5], [0.0, 0.0, 1.0]])
DOWN = np.array([0.0, 0.0, -1.0])


# ------------------------------------------------------------------------------------------- wrap_angle
@pytest.mark.parametrize(("angle", "expected"), [
    (PI, -PI),  # the convention: [-pi, pi), so +pi is -pi (math.remainder gives +pi)
    (-PI, -PI),
    (3 * PI, -PI),
    (-3 * PI, -PI),
    (BELOW_PI, BELOW_PI),  # floor((a + pi) / 2 pi) rounds up here: the plain formula gave -pi - 1 ulp
    (BELOW_MINUS_PI, BELOW_PI),  # (a + pi) % 2 pi - pi gave +pi here
    (0.0, 0.0),
    (-1e-300, -1e-300),  # (a + pi) % 2 pi - pi gave 0.0
    (2 * PI, 0.0),
    (PI / 2 + 4 * PI, PI / 2),
])
def test_wrap_angle_stays_in_minus_pi_to_pi_at_the_boundaries(angle: float, expected: float) -> None:
    scalar = wrap_angle(angle)
    array = wrap_angle(np.array([angle]))[0]
    assert isinstance(scalar, float)
    assert -PI <= scalar < PI and -PI <= array < PI
    assert scalar == array  # the scalar and the array path agree bit for bit
    assert abs(scalar - expected) <= 4e-15


def test_wrap_angle_returns_in_range_angles_unchanged_and_agrees_with_remainder() -> None:
    rng = np.random.default_rng(0)
    inside = rng.uniform(-PI, PI, 10_000)
    np.testing.assert_array_equal(wrap_angle(inside), inside)  # bit for bit, no (a + pi) - pi round trip
    wide = rng.uniform(-2.9 * PI, 2.9 * PI, 10_000)
    wrapped = wrap_angle(wide)
    assert ((wrapped >= -PI) & (wrapped < PI)).all()
    np.testing.assert_array_equal(wrapped, [math.remainder(a, 2 * PI) for a in wide])
    assert [wrap_angle(float(a)) for a in wide[:200]] == wrapped[:200].tolist()
    near = np.nextafter(np.full(50, PI), 0.0) - np.arange(50) * 4e-16  # the last ulps below pi, and -pi's
    for values in (near, -near, near + 2 * PI, near - 2 * PI):
        out = wrap_angle(values)
        assert ((out >= -PI) & (out < PI)).all()
    huge = wrap_angle(np.array([1e6, -1e6, 12345.678]))
    assert ((huge >= -PI) & (huge < PI)).all()
    np.testing.assert_allclose(np.cos(huge), np.cos([1e6, -1e6, 12345.678]), atol=1e-9)
    assert math.isnan(wrap_angle(math.nan)) and math.isnan(wrap_angle(math.inf))
    with np.errstate(invalid="ignore"):
        assert np.isnan(wrap_angle(np.array([np.nan, np.inf]))).all()


def test_wrap_angle_keeps_the_shape_of_an_array() -> None:
    grid = np.linspace(-10.0, 10.0, 24).reshape(2, 3, 4)
    out = wrap_angle(grid)
    assert out.shape == grid.shape
    np.testing.assert_allclose(np.exp(1j * out), np.exp(1j * grid), atol=1e-12)


# -------------------------------------------------------------------------------------- planar poses
def test_compose_and_inverse_undo_each_other_with_the_heading_wrapped() -> None:
    a, b = np.array([1.0, -2.0, 3.0]), np.array([0.5, 0.25, 0.5])
    ab = compose(a, b)
    assert -PI <= ab[2] < PI
    np.testing.assert_allclose(compose(inverse(a), ab), b, atol=1e-12)
    np.testing.assert_allclose(compose(a, inverse(a)), [0.0, 0.0, 0.0], atol=1e-12)


def test_unicycle_step_is_the_exact_arc_of_a_constant_twist() -> None:
    np.testing.assert_allclose(unicycle_step((1.0, 2.0, 0.0), (0.5, 0.0), 2.0), (2.0, 2.0, 0.0), atol=1e-15)
    np.testing.assert_allclose(unicycle_step((0.0, 0.0, 0.0), (PI / 2, PI / 2), 1.0), (1.0, 1.0, PI / 2),
                               atol=1e-15)  # a quarter circle of radius 1
    # Against fine Euler steps of x' = v cos(theta), y' = v sin(theta), theta' = omega.
    pose, twist, dt, n = np.array([0.3, -0.4, 2.9]), (0.4, 0.7), 1.5, 200_000
    x, y, th = pose
    for _ in range(n):
        x, y, th = x + twist[0] * math.cos(th) * dt / n, y + twist[0] * math.sin(th) * dt / n, th + twist[1] * dt / n
    stepped = unicycle_step(pose, twist, dt)
    np.testing.assert_allclose(stepped[:2], (x, y), atol=1e-5)
    assert stepped[2] == wrap_angle(2.9 + 0.7 * 1.5) and -PI <= stepped[2] < 0.0  # turned past pi: wrapped
    np.testing.assert_allclose(unicycle_step((0.0, 0.0, 0.0), (1.0, 1e-12), 1.0), (1.0, 0.0, 1e-12), atol=1e-15)


# ---------------------------------------------------------------------------------------- quaternions
def test_yaw_quaternion_round_trips_and_quaternions_match_scipy() -> None:
    for theta in (-PI, -2.0, -1e-9, 0.0, 0.7, BELOW_PI):
        q = yaw_quaternion(theta)
        assert abs(wrap_angle(yaw_from_quaternion(q) - theta)) < 1e-15
        np.testing.assert_allclose(quaternion_to_matrix(q), Rotation.from_quat(q).as_matrix(), atol=1e-15)
    rng = np.random.default_rng(1)
    for q in Rotation.random(20, random_state=rng).as_quat():  # (x, y, z, w), rolled and pitched as well
        R = Rotation.from_quat(q).as_matrix()
        np.testing.assert_allclose(quaternion_to_matrix(q), R, atol=1e-14)
        assert abs(wrap_angle(yaw_from_quaternion(q) - math.atan2(R[1, 0], R[0, 0]))) < 1e-12  # heading of x


# ------------------------------------------------------------------------------------ pinhole camera
def test_project_and_back_project_are_inverse_and_vectorised() -> None:
    rng = np.random.default_rng(2)
    points = np.column_stack([rng.uniform(-0.5, 0.5, 30), rng.uniform(-0.4, 0.4, 30), rng.uniform(0.2, 3.0, 30)])
    uv = project(points, K)
    np.testing.assert_allclose(uv, (points @ K.T)[:, :2] / points[:, 2:], rtol=1e-14)  # K p / z
    np.testing.assert_allclose(back_project(uv, points[:, 2], K), points, atol=1e-12)
    np.testing.assert_allclose(project(points[0], K), uv[0], rtol=1e-15)
    np.testing.assert_allclose(back_project(uv[0], points[0, 2], K), points[0], atol=1e-12)
    assert project(points.reshape(5, 6, 3), K).shape == (5, 6, 2)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = Rotation.from_rotvec([0.3, -0.2, 1.0]).as_matrix(), (0.5, -0.1, 0.9)
    in_frame = back_project(uv, points[:, 2], K, T)
    np.testing.assert_allclose(in_frame, points @ T[:3, :3].T + T[:3, 3], atol=1e-12)
    np.testing.assert_allclose(back_project(uv[3], points[3, 2], K, T), in_frame[3], atol=1e-15)


def test_parse_detection_names_what_is_wrong() -> None:
    row = np.array([64.0, 60.0, 10.0, 12.0, 0.3, 1.0], np.float32)
    np.testing.assert_array_equal(parse_detection(row), row.astype(float))
    assert parse_detection(np.zeros(6)) is None  # the env's "nothing detected"
    assert parse_detection(np.array([64.0, 60.0, 10.0, 12.0, 0.0, 1.0])) is None  # no depth
    with pytest.raises(ValueError, match=r"6 entries .*got shape \(5,\)"):
        parse_detection(np.zeros(5))
    bad = row.copy()
    bad[4] = np.nan
    with pytest.raises(ValueError, match=r"NaN or inf at index 4 \(depth\)"):
        parse_detection(bad)


# ------------------------------------------------------------------------------ rotations (IBVS, Eq. 11)
@pytest.mark.parametrize("angle", [0.0, 1e-12, 1e-6, 0.5, 2.0, PI - 0.05, PI - 1e-3, PI - 1e-6, PI - 1e-9])
def test_rotation_vector_is_exact_up_to_pi(angle: float) -> None:
    axis = np.array([1.0, -2.0, 3.0]) / math.sqrt(14.0)
    R = Rotation.from_rotvec(angle * axis).as_matrix()
    # The hand-written theta / (2 sin theta) (R - R^T)^vee was 1.4e-4 rad off at pi - 1e-6, 0.94 rad at pi and
    # unbounded in between (sin theta of the rounded acos is 1e-16).
    np.testing.assert_allclose(rotation_vector(R), angle * axis, atol=1e-9)


def test_rotation_vector_at_exactly_pi_gives_the_axis_up_to_its_sign() -> None:
    for axis in (np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.6, 0.8]), np.array([1.0, 2.0, 2.0]) / 3.0):
        R = 2.0 * np.outer(axis, axis) - np.eye(3)  # the half turn about axis
        vector = rotation_vector(R)
        assert abs(np.linalg.norm(vector) - PI) < 1e-9
        assert min(np.linalg.norm(vector - PI * axis), np.linalg.norm(vector + PI * axis)) < 1e-7
    with pytest.raises(ValueError, match=r"\(3, 3\)"):
        rotation_vector(np.eye(4))


def _tilted(tilt: float, heading: float = 0.4) -> np.ndarray:
    """A camera rotation whose optical axis is ``tilt`` rad away from straight down (base_link)."""
    return (Rotation.from_rotvec([0.0, 0.0, heading]) * Rotation.from_rotvec([tilt, 0.0, 0.0])
            * Rotation.from_rotvec([PI, 0.0, 0.0])).as_matrix()


@pytest.mark.parametrize("tilt", [0.0, 1e-9, 0.25, 1.5, 2.5, PI - 1e-3, PI - 1e-7, PI - 1e-12, PI])
def test_pointing_down_is_the_nearest_rotation_with_the_axis_down(tilt: float) -> None:
    R = _tilted(tilt)
    assert abs(math.acos(np.clip(R[:, 2] @ DOWN, -1, 1)) - tilt) < 1e-6
    down = pointing_down(R)
    np.testing.assert_allclose(down[:, 2], DOWN, atol=1e-9)  # an upward axis (tilt pi) is turned down too
    np.testing.assert_allclose(down @ down.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(down) > 0.0
    # Nearest: the turn from R to the result is no larger than the angle between the axis and straight down.
    assert np.linalg.norm(rotation_vector(down @ R.T)) <= tilt + 1e-6


def test_pointing_down_keeps_the_camera_x_axis_of_an_upward_camera() -> None:
    up = _tilted(PI, heading=1.1)
    np.testing.assert_allclose(up[:, 2], [0.0, 0.0, 1.0], atol=1e-15)
    down = pointing_down(up)
    np.testing.assert_allclose(down[:, 0], up[:, 0], atol=1e-15)  # the half turn about the camera's own x axis
    np.testing.assert_allclose(down[:, 2], DOWN, atol=1e-15)
    untouched = _tilted(0.0)
    np.testing.assert_array_equal(pointing_down(untouched), untouched)
    with pytest.raises(ValueError, match=r"\(3, 3\)"):
        pointing_down(np.eye(2))


# -------------------------------------------------------------------------------------- one home each
#: Retyped geometry, by what it computes: the patterns find the copies that the shared functions replaced.
RETYPED = {
    "angle wrap (use mobimanip.geometry.wrap_angle)": r"remainder\(|%\s*\(?2\s*\*\s*(np|math)\.pi|%\s*TWO_PI|"
                                                       r"floor\(\s*\(\w+\s*\+\s*(np|math)\.pi\)",
    "quaternion to yaw (use yaw_from_quaternion)": r"atan2\(\s*2\s*\*",
    "pinhole projection (use project / back_project)": r"K\[0,\s*0\]\s*\*|/\s*K\[0,\s*0\]",
    "unicycle arc (use unicycle_step)": r"v\s*/\s*w\s*\*\s*\(\s*(math|np)\.sin\(",
    "DH table (use mobimanip.robot_model)": r"0\.1625\s*,",
}


@pytest.mark.parametrize("what", sorted(RETYPED))
def test_each_piece_of_geometry_has_one_home(what: str) -> None:
    package = Path(mobimanip.__file__).parent
    homes = {package / "geometry.py", package / "robot_model" / "__init__.py"}
    pattern = re.compile(RETYPED[what])
    copies = [f"{path.relative_to(package.parent)}:{number}: {line.strip()}"
              for path in sorted(package.rglob("*.py")) if path not in homes
              for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1)
              if pattern.search(line.split("#")[0])]
    assert not copies, f"{what}: retyped in\n" + "\n".join(copies)


def test_interpolate_pose_goes_straight_and_turns_the_short_way() -> None:
    a, b = np.array([0.0, 0.0, 3.0]), np.array([2.0, -4.0, -3.0])  # 0.28 rad apart across +-pi
    mid = interpolate_pose(a, b, 0.5)
    np.testing.assert_allclose(mid[:2], [1.0, -2.0])
    assert wrap_angle(mid[2]) == pytest.approx(wrap_angle(3.0 + (2 * np.pi - 6.0) / 2))
    rows = interpolate_pose(a, b, np.array([0.0, 1.0]))
    np.testing.assert_allclose(rows[0], a)
    np.testing.assert_allclose(wrap_angle(rows[1, 2]), -3.0)  # unwrapped: 3 + 0.28, the same heading as -3
