"""Image-based visual servoing (paper Sec. 3.2.2, Eq. 9-14): interaction matrix, null space, limits, convergence."""

from __future__ import annotations

import numpy as np
import pytest

from mobimanip.classical.ibvs import (
    IBVSController,
    IBVSParams,
    damped_pinv,
    interaction_matrix,
    jacobian_in_camera,
    manipulability,
    manipulability_gradient,
    nullspace_projector,
    scale_to_velocity_limit,
    twist_to_base,
)
from mobimanip.classical.kinematics import ArmKinematics
from mobimanip.geometry import project

CAMERA = "camera_optical_frame"
K_D435 = np.array([[615.0, 0.0, 320.0], [0.0, 615.0, 240.0], [0.0, 0.0, 1.0]])  # 640x480 RealSense colour [px]
Q_GOAL = np.array([0.1, -1.7, 1.6, -1.5, -1.57, 0.2])  # camera looking down over the table [rad]
# Canned start: 0.1 rad on every joint; the four points stay in the 640x480 image all the way (e0 ~ 340 px).
Q_START = Q_GOAL + 0.1 * np.array([1.0, 1.0, -1.0, 1.0, 1.0, 1.0])
# A 10 cm square 0.4 m in front of the camera at the goal configuration, in the camera frame [m].
SQUARE_CAM = np.array([[-0.05, -0.05, 0.4], [0.05, -0.05, 0.4], [0.05, 0.05, 0.4], [-0.05, 0.05, 0.4]])
DT = 0.05  # control period [s]
TASK_5 = (0, 1, 2, 3, 4)  # rotation about the optical axis left free


@pytest.fixture(scope="module")
def kin() -> ArmKinematics:
    """Pinocchio model of the UR5e on the base."""
    return ArmKinematics()


def _points_base(kin: ArmKinematics, points_cam: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Points given in the camera frame at configuration ``q``, expressed in ``base_link`` [m]."""
    T = kin.forward(q, CAMERA)
    return points_cam @ T[:3, :3].T + T[:3, 3]


def _observe(kin: ArmKinematics, points_base: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels and depths of ``base_link`` points seen by the wrist camera at ``q``."""
    T = kin.forward(q, CAMERA)
    points_cam = (points_base - T[:3, 3]) @ T[:3, :3]
    return project(points_cam, K_D435), points_cam[:, 2]


def _rodrigues(rotvec: np.ndarray) -> np.ndarray:
    """Rotation matrix of a rotation vector [rad]."""
    angle = np.linalg.norm(rotvec)
    k = rotvec / angle
    Kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(angle) * Kx + (1.0 - np.cos(angle)) * Kx @ Kx


def _run_closed_loop(
    kin: ArmKinematics,
    controller: IBVSController,
    points_base: np.ndarray,
    desired: np.ndarray,
    q: np.ndarray,
    max_steps: int = 300,
) -> tuple[np.ndarray, int, str, float]:
    """Pure-kinematic loop ``q += q_dot dt``; returns the final q, steps taken, status and max |q_dot|."""
    status, max_speed = "running", 0.0
    for step in range(1, max_steps + 1):
        s, z = _observe(kin, points_base, q)
        cmd = controller.step(q, s, z, desired, DT)
        max_speed = max(max_speed, float(np.abs(cmd.q_dot).max()))
        status = cmd.status
        if status != "running":
            return q, step, status, max_speed
        q = q + cmd.q_dot * DT
    return q, max_steps, status, max_speed


# ------------------------------------------------------------------------------------- interaction matrix
def test_interaction_matrix_at_principal_point() -> None:
    """A point on the optical axis at Z = 2 m: only the -1/Z and the -(1+x^2), 1+y^2 terms survive."""
    K = np.array([[600.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])
    L = interaction_matrix(np.array([[320.0, 240.0]]), np.array([2.0]), K)
    assert L.shape == (2, 6)
    np.testing.assert_allclose(L[0], [-300.0, 0.0, 0.0, 0.0, -600.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(L[1], [0.0, -250.0, 0.0, 500.0, 0.0, 0.0], atol=1e-12)


def test_interaction_matrix_matches_corke_pixel_form() -> None:
    """Equals Corke's visjac_p written in centred pixels (u_bar, v_bar), fx != fy."""
    rng = np.random.default_rng(0)
    K = np.array([[610.0, 0.0, 321.0], [0.0, 590.0, 238.0], [0.0, 0.0, 1.0]])
    uv = rng.uniform([0.0, 0.0], [640.0, 480.0], size=(7, 2))
    Z = rng.uniform(0.2, 3.0, size=7)
    L = interaction_matrix(uv, Z, K)
    fx, fy = 610.0, 590.0
    for i, ((u, v), z) in enumerate(zip(uv, Z, strict=True)):
        ub, vb = u - 321.0, v - 238.0
        row_u = [-fx / z, 0.0, ub / z, ub * vb / fy, -(fx**2 + ub**2) / fx, fx * vb / fy]
        row_v = [0.0, -fy / z, vb / z, (fy**2 + vb**2) / fy, -ub * vb / fx, -fy * ub / fx]
        np.testing.assert_allclose(L[2 * i], row_u, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(L[2 * i + 1], row_v, rtol=1e-12, atol=1e-9)


def test_interaction_matrix_matches_finite_difference_of_moved_camera() -> None:
    """(u' - u) / dt of static points seen from a camera displaced by twist * dt equals L @ twist."""
    rng = np.random.default_rng(1)
    points_cam = np.column_stack([rng.uniform(-0.4, 0.4, 6), rng.uniform(-0.3, 0.3, 6), rng.uniform(0.3, 2.0, 6)])
    uv, Z = project(points_cam, K_D435), points_cam[:, 2]
    L = interaction_matrix(uv, Z, K_D435)
    dt = 1e-6
    for _ in range(5):
        twist = np.concatenate([rng.normal(0.0, 0.2, 3), rng.normal(0.0, 0.5, 3)])  # [m/s, rad/s]
        R, t = _rodrigues(twist[3:] * dt), twist[:3] * dt  # camera displacement, in the old camera frame
        moved = (points_cam - t) @ R  # p' = R^T (p - t)
        uv_moved = project(moved, K_D435)
        fd = ((uv_moved - uv) / dt).reshape(-1)
        predicted = L @ twist
        np.testing.assert_allclose(fd, predicted, rtol=1e-4, atol=1e-4 * np.linalg.norm(predicted))


@pytest.mark.parametrize(
    ("points", "depth", "match"),
    [
        (np.array([[1.0, 2.0], [np.nan, 3.0]]), np.array([1.0, 1.0]), r"points_px\[1\]"),
        (np.array([[1.0, 2.0], [3.0, 4.0]]), np.array([1.0, 0.0]), r"depth\[1\]"),
        (np.array([[1.0, 2.0], [3.0, 4.0]]), np.array([np.inf, 1.0]), r"depth\[0\]"),
        (np.array([[1.0, 2.0], [3.0, 4.0]]), np.array([1.0, 1.0, 1.0]), "shape"),
        (np.ones((2, 3)), np.array([1.0, 1.0]), "shape"),
    ],
)
def test_interaction_matrix_rejects_bad_input(points: np.ndarray, depth: np.ndarray, match: str) -> None:
    """Non-finite coordinates, Z <= 0 and bad shapes raise ValueError naming the argument and index."""
    with pytest.raises(ValueError, match=match):
        interaction_matrix(points, depth, K_D435)


# --------------------------------------------------------------------------------------- manipulability
def test_manipulability_is_product_of_singular_values(kin: ArmKinematics) -> None:
    """Omega = sqrt(det(J J^T)) = prod(sigma_i) for square and wide J; ~0 at the UR5e singularities."""
    rng = np.random.default_rng(2)
    for shape in ((6, 6), (5, 6), (2, 6)):
        J = rng.normal(size=shape)
        sigma = np.linalg.svd(J, compute_uv=False)
        assert manipulability(J) == pytest.approx(np.sqrt(np.prod(sigma**2)), rel=1e-12)
        assert manipulability(J) == pytest.approx(np.sqrt(np.linalg.det(J @ J.T)), rel=1e-9)
    assert manipulability(kin.jacobian(Q_GOAL)) == pytest.approx(kin.manipulability(Q_GOAL), rel=1e-9)
    assert manipulability(kin.jacobian(Q_GOAL)) > 0.05
    wrist = Q_GOAL.copy()
    wrist[4] = 0.0  # wrist 2 at 0: wrist-1 and wrist-3 axes parallel
    elbow = Q_GOAL.copy()
    elbow[2] = 0.0  # elbow straight
    for q in (wrist, elbow):
        assert manipulability(kin.jacobian(q)) < 1e-10


def test_manipulability_gradient_matches_finite_differences(kin: ArmKinematics) -> None:
    """d Omega / d q equals central differences of kin.manipulability; a step along it raises Omega."""
    rng = np.random.default_rng(3)
    for _ in range(3):
        q = rng.uniform(-np.pi, np.pi, 6)
        grad = manipulability_gradient(kin, q)
        eps = 1e-5
        fd = np.array(
            [(kin.manipulability(q + eps * e) - kin.manipulability(q - eps * e)) / (2 * eps) for e in np.eye(6)]
        )
        np.testing.assert_allclose(grad, fd, atol=1e-5)
        assert np.linalg.norm(grad) > 1e-3
        step = 1e-3 * grad / np.linalg.norm(grad)
        assert kin.manipulability(q + step) > kin.manipulability(q)
        # Omega of a square Jacobian does not depend on the frame on the last link.
        np.testing.assert_allclose(manipulability_gradient(kin, q, CAMERA), grad, atol=1e-6)


# ------------------------------------------------------------------------------------------- null space
def test_nullspace_projector_properties(kin: ArmKinematics) -> None:
    """With the 5-D task (optical-axis rotation free) N q0_dot never changes the task twist."""
    rng = np.random.default_rng(4)
    for _ in range(10):
        q = rng.uniform(-np.pi, np.pi, 6)
        T = kin.forward(q, CAMERA)
        J_task = jacobian_in_camera(kin.jacobian(q, CAMERA), T)[list(TASK_5)]
        N = nullspace_projector(J_task)
        q0_dot = 0.5 * manipulability_gradient(kin, q)
        assert np.linalg.norm(J_task @ (N @ q0_dot)) < 1e-9
        np.testing.assert_allclose(N @ N, N, atol=1e-9)
        np.testing.assert_allclose(N, N.T, atol=1e-12)
        assert np.trace(N) == pytest.approx(1.0, abs=1e-9)  # one-dimensional null space
    J_full = kin.jacobian(Q_GOAL, CAMERA)
    assert np.abs(nullspace_projector(J_full)).max() < 1e-9  # full 6-D task: empty null space


def test_nullspace_term_keeps_task_twist_and_raises_manipulability(kin: ArmKinematics) -> None:
    """Controller level: q_dot(k0) - q_dot(0) lies in ker(J_task) and climbs the manipulability gradient."""
    points = _points_base(kin, SQUARE_CAM[:1], Q_GOAL)
    s, z = _observe(kin, points, Q_START)
    desired = np.array([[320.0, 240.0]])
    commands = {
        k0: IBVSController(kin, K_D435, IBVSParams(task_dofs=TASK_5, nullspace_gain=k0)).step(
            Q_START, s, z, desired, DT
        )
        for k0 in (0.0, 2.0)
    }
    J_task = jacobian_in_camera(kin.jacobian(Q_START, CAMERA), kin.forward(Q_START, CAMERA))[list(TASK_5)]
    delta = commands[2.0].q_dot - commands[0.0].q_dot
    assert np.linalg.norm(delta) > 1e-3  # the null-space term does something
    assert np.linalg.norm(J_task @ delta) < 1e-9
    np.testing.assert_allclose(commands[2.0].camera_twist, commands[0.0].camera_twist, atol=1e-12)
    assert manipulability_gradient(kin, Q_START) @ delta > 0.0


def test_damped_pinv_limits() -> None:
    """Undamped = Moore-Penrose; damped stays bounded at a singular matrix (sigma / (sigma^2 + mu^2))."""
    rng = np.random.default_rng(5)
    A = rng.normal(size=(8, 6))
    np.testing.assert_allclose(damped_pinv(A), np.linalg.pinv(A), atol=1e-12)
    singular = np.diag([1.0, 1e-9, 0.0])
    np.testing.assert_allclose(np.diag(damped_pinv(singular, 1e-3)), [1.0 / (1.0 + 1e-6), 1e-9 / (1e-18 + 1e-6), 0.0])


# ------------------------------------------------------------------------------------------ convergence
def test_closed_loop_converges_exponentially(kin: ArmKinematics) -> None:
    """Four points, canned start 0.1 rad from the goal on every joint: < 1 px in <= 300 steps, ~exp(-lambda t)."""
    points = _points_base(kin, SQUARE_CAM, Q_GOAL)
    desired, _ = _observe(kin, points, Q_GOAL)
    controller = IBVSController(kin, K_D435)
    q, steps, status, max_speed = _run_closed_loop(kin, controller, points, desired, Q_START.copy())
    norms = np.array(controller.history["error_norm"])
    assert status == "converged"
    assert norms[0] > 300.0 and norms[-1] < 1.0
    assert steps <= 300 and len(controller.history["status"]) == steps
    # lambda = 0.5 1/s, dt = 0.05 s: 0.975^20 = 0.60 per 20 steps; require at least 10 % per 20 steps.
    assert np.all(norms[20:] <= 0.9 * norms[:-20])
    assert max_speed <= 0.5 * np.pi + 1e-9
    assert max(controller.history["condition"]) < 1e3
    # The camera reaches the goal pose (four coplanar points fix it).
    T_end, T_goal = kin.forward(q, CAMERA), kin.forward(Q_GOAL, CAMERA)
    assert np.linalg.norm(T_end[:3, 3] - T_goal[:3, 3]) < 2e-3
    assert np.abs(T_end[:3, :3] - T_goal[:3, :3]).max() < 5e-3
    controller.reset()
    assert all(len(v) == 0 for v in controller.history.values())


def test_single_point_reduced_task_converges_with_nullspace(kin: ArmKinematics) -> None:
    """The paper's object-centre point, 5-D task: converges and the null-space term raises Omega (Eq. 13-14)."""
    points = _points_base(kin, SQUARE_CAM[:1], Q_GOAL)
    desired = np.array([[320.0, 240.0]])
    final_omega = {}
    for k0 in (0.0, 5.0):
        controller = IBVSController(kin, K_D435, IBVSParams(task_dofs=TASK_5, nullspace_gain=k0))
        _, steps, status, _ = _run_closed_loop(kin, controller, points, desired, Q_START.copy())
        assert status == "converged" and steps <= 300
        final_omega[k0] = controller.history["manipulability"][-1]
    assert final_omega[5.0] > final_omega[0.0] + 1e-3


# ----------------------------------------------------------------------------------------------- limits
def test_joint_speed_bound_scales_uniformly(kin: ArmKinematics) -> None:
    """A huge gain saturates: max |q_dot| = 0.5 * pi rad/s exactly, same direction as the unsaturated law."""
    points = _points_base(kin, SQUARE_CAM, Q_GOAL)
    desired, _ = _observe(kin, points, Q_GOAL)
    s, z = _observe(kin, points, Q_START)
    slow = IBVSController(kin, K_D435, IBVSParams(gain=0.01)).step(Q_START, s, z, desired, DT).q_dot
    fast = IBVSController(kin, K_D435, IBVSParams(gain=100.0)).step(Q_START, s, z, desired, DT).q_dot
    bound = 0.5 * kin.v_max
    assert np.abs(slow).max() < bound.min()
    assert np.abs(fast).max() == pytest.approx(bound.max(), rel=1e-12)
    np.testing.assert_allclose(fast / np.linalg.norm(fast), slow / np.linalg.norm(slow), atol=1e-12)
    np.testing.assert_allclose(scale_to_velocity_limit(np.array([4.0, -1.0]), np.array([2.0, 2.0])), [2.0, -0.5])


def _limit_case(kin: ArmKinematics, q: np.ndarray, joint_step: float, gain: float = 0.5) -> np.ndarray:
    """Joint velocities driving towards the view from ``q`` with joint 0 moved by ``joint_step``."""
    points = _points_base(kin, SQUARE_CAM, Q_GOAL)
    q_desired = q.copy()
    q_desired[0] += joint_step
    desired, _ = _observe(kin, points, q_desired)
    s, z = _observe(kin, points, q)
    return IBVSController(kin, K_D435, IBVSParams(gain=gain)).step(q, s, z, desired, DT).q_dot


def test_motion_into_position_limit_is_stopped(kin: ArmKinematics) -> None:
    """Inside the 0.05 rad margin, motion towards the limit is zero; away from it (or without limits) is not."""
    free = ArmKinematics()
    free.q_lower, free.q_upper = kin.q_lower - 10.0, kin.q_upper + 10.0
    near_upper = Q_GOAL.copy()
    near_upper[0] = kin.q_upper[0] - 0.01  # ~ -0.01 rad geometrically
    assert _limit_case(free, near_upper, +0.1)[0] > 0.02  # the unconstrained law pushes into the limit
    q_dot = _limit_case(kin, near_upper, +0.1)
    assert q_dot[0] == 0.0
    # The other joints are re-solved with joint 0 locked: they realise the commanded camera twist better (least
    # squares over joints 1-5) than the free solution with joint 0 merely zeroed, and the image error decreases.
    J_cam = jacobian_in_camera(kin.jacobian(near_upper, CAMERA), kin.forward(near_upper, CAMERA))
    q_dot_free = _limit_case(free, near_upper, +0.1)
    twist = J_cam @ q_dot_free  # the commanded camera twist, realised exactly without the limit
    zeroed = q_dot_free.copy()
    zeroed[0] = 0.0
    assert np.linalg.norm(J_cam @ q_dot - twist) < 0.9 * np.linalg.norm(J_cam @ zeroed - twist)
    points = _points_base(kin, SQUARE_CAM, Q_GOAL)
    q_desired = near_upper.copy()
    q_desired[0] += 0.1
    s, z = _observe(kin, points, near_upper)
    error = (s - _observe(kin, points, q_desired)[0]).reshape(-1)
    assert error @ (interaction_matrix(s, z, K_D435) @ J_cam @ q_dot) < 0.0
    assert _limit_case(kin, near_upper, -0.1)[0] < -0.02  # away from the limit is allowed
    near_lower = Q_GOAL.copy()
    near_lower[0] = kin.q_lower[0] + 0.01
    assert _limit_case(kin, near_lower, -0.1)[0] == 0.0
    assert _limit_case(kin, near_lower, +0.1)[0] > 0.02


def test_one_step_never_crosses_position_limit(kin: ArmKinematics) -> None:
    """Just outside the margin, a saturated command is cut so that q + q_dot * dt stays within the limit."""
    free = ArmKinematics()
    free.q_upper = kin.q_upper + 10.0
    q = Q_GOAL.copy()
    q[0] = kin.q_upper[0] - 0.06
    assert _limit_case(free, q, +0.5, gain=20.0)[0] * DT > 0.06  # would overshoot
    q_dot = _limit_case(kin, q, +0.5, gain=20.0)
    assert q[0] + q_dot[0] * DT <= kin.q_upper[0] + 1e-12
    assert np.abs(q_dot).max() <= 0.5 * np.pi + 1e-9


# ------------------------------------------------------------------------------------------ failures
@pytest.mark.parametrize(
    ("what", "index"),
    [("features_px", 2), ("depth", 1), ("desired_px", 3)],
)
def test_nan_detection_raises(kin: ArmKinematics, what: str, index: int) -> None:
    """A NaN in a detection raises ValueError naming the argument and the point index."""
    points = _points_base(kin, SQUARE_CAM, Q_GOAL)
    s, z = _observe(kin, points, Q_START)
    args = {"features_px": s.copy(), "depth": z.copy(), "desired_px": s.copy() + 1.0}
    args[what][index] = np.nan
    controller = IBVSController(kin, K_D435)
    with pytest.raises(ValueError, match=rf"{what}\[{index}\]"):
        controller.step(Q_START, args["features_px"], args["depth"], args["desired_px"], DT)
    z_bad = z.copy()
    z_bad[0] = -0.2
    with pytest.raises(ValueError, match=r"depth\[0\]"):
        controller.step(Q_START, s, z_bad, s, DT)


@pytest.mark.parametrize("joint", [4, 2])  # wrist 2 at 0, elbow straight
def test_singular_configuration_fails_with_zero_velocity(kin: ArmKinematics, joint: int) -> None:
    """cond(J_task) > 1e6 gives status "failed", q_dot = 0 and a zero camera twist."""
    q = Q_GOAL.copy()
    q[joint] = 0.0
    points = _points_base(kin, SQUARE_CAM, q)
    s, z = _observe(kin, points, q)
    controller = IBVSController(kin, K_D435)
    cmd = controller.step(q, s, z, s + 20.0, DT)
    assert cmd.status == "failed"
    assert controller.history["condition"][-1] > 1e6
    np.testing.assert_array_equal(cmd.q_dot, np.zeros(6))
    np.testing.assert_array_equal(cmd.camera_twist, np.zeros(6))
    assert cmd.manipulability < 1e-10
    np.testing.assert_allclose(cmd.error_px, np.full(8, -20.0))


def test_twist_frame_helpers_are_consistent(kin: ArmKinematics) -> None:
    """J_cam q_dot rotated back by twist_to_base equals the LOCAL_WORLD_ALIGNED twist J_c q_dot."""
    rng = np.random.default_rng(6)
    q, q_dot = rng.uniform(-np.pi, np.pi, 6), rng.normal(size=6)
    T = kin.forward(q, CAMERA)
    J_c = kin.jacobian(q, CAMERA)
    np.testing.assert_allclose(twist_to_base(T, jacobian_in_camera(J_c, T) @ q_dot), J_c @ q_dot, atol=1e-12)


def test_params_validation() -> None:
    """Bad parameters are rejected."""
    for bad in ({"task_dofs": (0, 0)}, {"task_dofs": (6,)}, {"gain": 0.0}, {"max_joint_speed_fraction": 1.5}):
        with pytest.raises(ValueError):
            IBVSParams(**bad)


# -------------------------------------------------------------------- 2.5-D: log-depth, translation only
def test_point_and_log_depth_by_translation_reach_the_standoff_without_turning(kin: ArmKinematics) -> None:
    """feature_dofs=(0, 1, 2) + desired_depth: the point centred AND its depth at Z*, the orientation unchanged."""
    start = Q_GOAL
    target = _points_base(kin, np.array([[0.06, -0.04, 0.45]]), start)  # off-centre, 0.45 m away
    controller = IBVSController(kin, K_D435, IBVSParams(gain=1.0, feature_dofs=(0, 1, 2)))
    q = start.copy()
    R0 = kin.forward(q, CAMERA)[:3, :3]
    for _ in range(200):
        s, z = _observe(kin, target, q)
        cmd = controller.step(q, s, z, np.array([[320.0, 240.0]]), DT, desired_depth=0.30)
        assert np.allclose(cmd.camera_twist[3:], 0.0)  # no rotation from the feature law
        q = q + cmd.q_dot * DT
    s, z = _observe(kin, target, q)
    assert np.linalg.norm(s - [320.0, 240.0]) < 1.0
    assert abs(z[0] - 0.30) < 1e-3
    assert np.abs(kin.forward(q, CAMERA)[:3, :3] - R0).max() < 1e-3


def test_feature_dofs_and_desired_depth_are_validated(kin: ArmKinematics) -> None:
    with pytest.raises(ValueError, match="feature_dofs"):
        IBVSParams(feature_dofs=(0, 0))
    with pytest.raises(ValueError, match="feature_dofs"):
        IBVSParams(feature_dofs=(6,))
    controller = IBVSController(kin, K_D435)
    with pytest.raises(ValueError, match="desired_depth"):
        controller.step(Q_GOAL, np.array([[320.0, 240.0]]), np.array([0.4]), np.array([[320.0, 240.0]]), DT,
                        desired_depth=float("nan"))


def test_realise_gives_the_requested_camera_twist(kin: ArmKinematics) -> None:
    """``realise`` (Eq. 13 without an image feature): J_cam q_dot equals the twist on the task dofs."""
    controller = IBVSController(kin, K_D435, IBVSParams(max_joint_speed_fraction=1.0))
    twist = np.array([0.02, -0.01, 0.03, 0.05, -0.02, 0.01])
    q_dot, condition, omega = controller.realise(Q_GOAL, twist, DT)
    J_cam = jacobian_in_camera(kin.jacobian(Q_GOAL, CAMERA), kin.forward(Q_GOAL, CAMERA))
    assert q_dot is not None and condition < 1e3 and omega > 0
    np.testing.assert_allclose(J_cam @ q_dot, twist, atol=1e-5)
