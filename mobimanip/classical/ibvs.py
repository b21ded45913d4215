"""Image-based visual servoing (IBVS) of the eye-in-hand camera (paper Sec. 3.2.2, Eq. 9-14).

The detector gives image points ``s`` (pixels) with their depths ``Z`` (metres, along the optical axis); the
controller drives them to the desired points ``s*`` with the classical exponential-decrease law of
Chaumette & Hutchinson, "Visual servo control, Part I: basic approaches", IEEE RAM 13(4), 2006:

* error ``e = s - s*`` (Eq. 10; the paper's object centre minus tracking point, both in the image);
* camera twist ``v_c = -lambda L^+ e (+ v_ff)`` (Eq. 11-12, with a damped pseudo-inverse and an optional
  feed-forward twist for a moving target);
* joint velocities ``q_dot = J_c^+ v_c + N q0_dot`` with ``N = I - J_c^+ J_c`` and
  ``q0_dot = k0 grad(Omega)``, ``Omega = sqrt(det(J J^T))`` (Eq. 13-14).

The paper's image Jacobian ``J_m`` (Eq. 9) is the product ``L J_c`` of the point-feature interaction matrix
``L`` (:func:`interaction_matrix`) and the camera-frame arm Jacobian ``J_c``; the controller inverts the two
factors one after the other.

Frames: the camera twist ``(v, omega)`` is the velocity of the camera (optical) frame origin and its angular
velocity, both in camera axes (REP-103 optical: x right, y down, z forward along the optical axis). Arm
Jacobians come from :class:`~mobimanip.classical.kinematics.ArmKinematics` (pinocchio, LOCAL_WORLD_ALIGNED at
the frame origin, ``base_link`` axes, linear rows first).

Pixel projection and back-projection are :func:`mobimanip.geometry.project` and
:func:`mobimanip.geometry.back_project`. This module imports numpy and pinocchio only.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from mobimanip.classical.kinematics import ArmKinematics

__all__ = [
    "STATUS_CONVERGED",
    "STATUS_FAILED",
    "STATUS_RUNNING",
    "IBVSCommand",
    "IBVSController",
    "IBVSParams",
    "damped_pinv",
    "interaction_matrix",
    "jacobian_in_camera",
    "joint_limit_blocked",
    "manipulability",
    "manipulability_gradient",
    "nullspace_projector",
    "pointing_down",
    "rotation_vector",
    "scale_to_velocity_limit",
    "twist_to_base",
]

STATUS_RUNNING = "running"
STATUS_CONVERGED = "converged"
STATUS_FAILED = "failed"

#: Steps that :attr:`IBVSController.history` keeps by default (500 s at 20 Hz: several whole episodes).
HISTORY_LENGTH = 10_000

_RCOND = 1e-12  # relative singular-value cut-off of the undamped pseudo-inverse


# ------------------------------------------------------------------------------------------ validation
def _as_points(points: np.ndarray, name: str) -> np.ndarray:
    """Validates image points.

    Args:
        points: Pixel coordinates, shape (N, 2) or flat (2N,) as ``[u0, v0, u1, v1, ...]``.
        name: Argument name used in error messages.

    Returns:
        Float array of shape (N, 2).

    Raises:
        ValueError: On a bad shape or a non-finite coordinate (the message names the point index).
    """
    arr = np.asarray(points, dtype=float)
    if arr.ndim == 1 and arr.size % 2 == 0:
        arr = arr.reshape(-1, 2)
    if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] == 0:
        raise ValueError(f"{name} must have shape (N, 2) with N >= 1, got {np.shape(points)}")
    bad = np.flatnonzero(~np.isfinite(arr).all(axis=1))
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"{name}[{i}] = {arr[i].tolist()} is not finite (point index {i})")
    return arr


def _as_depth(depth: np.ndarray, n: int, name: str = "depth") -> np.ndarray:
    """Validates point depths.

    Args:
        depth: Depths Z along the optical axis [m], shape (N,) (a scalar is broadcast).
        n: Number of points N.
        name: Argument name used in error messages.

    Returns:
        Float array of shape (N,).

    Raises:
        ValueError: On a bad shape, a non-finite depth or ``Z <= 0`` (the message names the index).
    """
    z = np.asarray(depth, dtype=float)
    if z.ndim == 0:
        z = np.full(n, float(z))
    z = z.reshape(-1) if z.ndim == 2 and 1 in z.shape else z
    if z.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {np.shape(depth)}")
    bad = np.flatnonzero(~(np.isfinite(z) & (z > 0.0)))
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"{name}[{i}] = {z[i]} must be finite and > 0 (point index {i})")
    return z


def _as_intrinsics(K: np.ndarray) -> tuple[float, float, float, float]:
    """Validates a pinhole intrinsics matrix and returns ``(fx, fy, cx, cy)`` [px]."""
    K = np.asarray(K, dtype=float)
    if K.shape != (3, 3) or not np.isfinite(K).all():
        raise ValueError(f"K must be a finite (3, 3) matrix, got shape {K.shape}")
    fx, fy, cx, cy = float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2])
    if fx <= 0.0 or fy <= 0.0:
        raise ValueError(f"K must have positive focal lengths, got fx={fx}, fy={fy}")
    return fx, fy, cx, cy


def _as_vector(x: np.ndarray, n: int, name: str) -> np.ndarray:
    """Validates a finite vector of length ``n``."""
    arr = np.asarray(x, dtype=float).reshape(-1)
    if arr.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {np.shape(x)}")
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        raise ValueError(f"{name}[{int(bad[0])}] is not finite")
    return arr


# -------------------------------------------------------------------------------------- camera model
def interaction_matrix(points_px: np.ndarray, depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Point-feature interaction matrix (image Jacobian) in pixel coordinates.

    For normalised coordinates ``x = (u - cx) / fx``, ``y = (v - cy) / fy`` and depth ``Z`` each point gives
    (Chaumette & Hutchinson 2006, Eq. 11; ViSP ``vpFeaturePoint::interaction``)::

        L_x = [[-1/Z,    0, x/Z,   x*y, -(1+x^2),  y],
               [   0, -1/Z, y/Z, 1+y^2,     -x*y, -x]]

    scaled to pixels by ``diag(fx, fy)`` as in Corke's Machine Vision Toolbox ``visjac_p`` (P. Corke,
    "Robotics, Vision and Control", 2nd ed., Eq. 15.6). It maps the camera twist ``(v, omega)`` -- velocity of
    the camera optical-frame origin [m/s] and angular velocity [rad/s], both in camera axes -- to the pixel
    velocities ``(u_dot, v_dot)`` [px/s] of static world points. Together with the camera Jacobian it forms the
    paper's ``J_m`` (Eq. 9).

    Args:
        points_px: Pixel coordinates ``(u, v)``, shape (N, 2) (or flat (2N,)) [px].
        depth: Depths ``Z`` of the points along the optical axis, shape (N,) [m].
        K: Intrinsics ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` [px].

    Returns:
        Interaction matrix of shape (2N, 6); rows ``2i`` and ``2i + 1`` are ``u_dot`` and ``v_dot`` of point
        ``i`` (the order of the flattened error ``[u0, v0, u1, v1, ...]``).

    Raises:
        ValueError: On bad shapes, a non-finite coordinate or depth, or ``Z <= 0`` (names the point index).
    """
    s = _as_points(points_px, "points_px")
    z = _as_depth(depth, s.shape[0])
    fx, fy, cx, cy = _as_intrinsics(K)
    x = (s[:, 0] - cx) / fx
    y = (s[:, 1] - cy) / fy
    inv_z = 1.0 / z
    zero = np.zeros_like(x)
    row_u = np.stack([-inv_z, zero, x * inv_z, x * y, -(1.0 + x * x), y], axis=1)
    row_v = np.stack([zero, -inv_z, y * inv_z, 1.0 + y * y, -x * y, -x], axis=1)
    L = np.empty((2 * s.shape[0], 6))
    L[0::2] = fx * row_u
    L[1::2] = fy * row_v
    return L


# ------------------------------------------------------------------------------------- linear algebra
def damped_pinv(A: np.ndarray, damping: float = 0.0) -> np.ndarray:
    """(Damped) Moore-Penrose pseudo-inverse (Eq. 12).

    ``damping = 0`` gives the exact pseudo-inverse ``(A^T A)^-1 A^T`` of Eq. 12 (generalised by SVD to any
    rank; singular values below ``1e-12 * s_max`` are treated as zero). ``damping = mu > 0`` gives the damped
    least-squares inverse ``A^T (A A^T + mu^2 I)^-1`` (Nakamura & Hanafusa 1986; Wampler 1986), which stays
    bounded near singularities: each singular value ``s`` is inverted as ``s / (s^2 + mu^2)``.

    Args:
        A: Matrix of shape (m, n).
        damping: Damping factor ``mu`` >= 0 (units of ``A``'s singular values).

    Returns:
        Pseudo-inverse of shape (n, m).
    """
    A = np.asarray(A, dtype=float)
    if damping < 0.0:
        raise ValueError(f"damping must be >= 0, got {damping}")
    U, s, Vt = np.linalg.svd(A, full_matrices=False)
    if damping > 0.0:
        s_inv = s / (s * s + damping * damping)
    else:
        cutoff = _RCOND * (s.max() if s.size else 0.0)
        s_inv = np.divide(1.0, s, out=np.zeros_like(s), where=s > cutoff)
    return (Vt.T * s_inv) @ U.T


def manipulability(J: np.ndarray) -> float:
    """Yoshikawa manipulability ``Omega = sqrt(det(J J^T))`` (Eq. 14).

    Computed as the product of the singular values of ``J`` (equal to ``sqrt(det(J J^T))`` for full row rank,
    0 at a singularity) which is better conditioned than the determinant.

    Args:
        J: Jacobian of shape (m, n), m <= n (units mix m and rad).

    Returns:
        Manipulability >= 0.
    """
    J = np.asarray(J, dtype=float)
    if J.ndim != 2 or J.shape[0] > J.shape[1]:
        raise ValueError(f"J must be a (m, n) matrix with m <= n, got shape {J.shape}")
    return float(np.prod(np.linalg.svd(J, compute_uv=False)))


def manipulability_gradient(kin: ArmKinematics, q: np.ndarray, frame: str = "tcp", eps: float = 1e-6) -> np.ndarray:
    """Gradient ``d Omega / d q`` of the arm manipulability (Eq. 14), the null-space objective of Eq. 13.

    Central differences ``(Omega(q + eps e_i) - Omega(q - eps e_i)) / (2 eps)`` of :func:`manipulability` of
    the pinocchio Jacobian ``kin.jacobian(q, frame)`` (12 Jacobian evaluations; truncation error
    ``O(eps^2)``, rounding error ``O(1e-16 / eps)``). For the square 6x6 arm Jacobian ``Omega = |det J|`` is the
    same for every frame fixed to the last link (changing the reference point multiplies ``J`` by a
    unit-determinant block-triangular matrix), so ``frame`` only matters for non-square Jacobians.

    Args:
        kin: Arm kinematics.
        q: Arm joint angles, shape (6,) [rad].
        frame: Frame whose Jacobian defines ``Omega``.
        eps: Finite-difference step [rad].

    Returns:
        Gradient, shape (6,) [Omega units / rad].
    """
    q = _as_vector(q, kin.nq, "q")
    if eps <= 0.0:
        raise ValueError(f"eps must be > 0, got {eps}")
    grad = np.empty(kin.nq)
    for i in range(kin.nq):
        dq = np.zeros(kin.nq)
        dq[i] = eps
        grad[i] = manipulability(kin.jacobian(q + dq, frame)) - manipulability(kin.jacobian(q - dq, frame))
    return grad / (2.0 * eps)


def nullspace_projector(J: np.ndarray, damping: float = 0.0) -> np.ndarray:
    """Null-space projector ``N = I - J^+ J`` of Eq. 13.

    With ``damping = 0`` (exact pseudo-inverse) ``N`` is the orthogonal projector onto ``ker(J)``: symmetric,
    idempotent and ``J N = 0``, so ``N q0_dot`` never changes the task velocity ``J q_dot``. With
    ``damping > 0`` the damped inverse of :func:`damped_pinv` is used; then ``J N = mu^2 (J J^T + mu^2 I)^-1 J``
    is only approximately zero.

    Args:
        J: Task Jacobian of shape (m, n).
        damping: Damping factor of the pseudo-inverse (0 for the exact projector).

    Returns:
        Projector of shape (n, n).
    """
    J = np.asarray(J, dtype=float)
    return np.eye(J.shape[1]) - damped_pinv(J, damping) @ J


# ----------------------------------------------------------------------------------------- frames
def _rotation_6(R: np.ndarray) -> np.ndarray:
    """Block-diagonal ``diag(R, R)`` rotating a twist (linear, angular) to another set of axes."""
    out = np.zeros((6, 6))
    out[:3, :3] = R
    out[3:, 3:] = R
    return out


def twist_to_base(T_bc: np.ndarray, twist_cam: np.ndarray) -> np.ndarray:
    """Re-expresses a camera twist in ``base_link`` axes (same point: the camera origin).

    Args:
        T_bc: Pose of the camera frame in ``base_link``, 4x4 [m].
        twist_cam: ``(v, omega)`` of the camera origin in camera axes [m/s, rad/s], shape (6,).

    Returns:
        ``(R v, R omega)`` in ``base_link`` axes, shape (6,): the quantity ``J_c q_dot`` of the
        LOCAL_WORLD_ALIGNED camera Jacobian.
    """
    return _rotation_6(np.asarray(T_bc, dtype=float)[:3, :3]) @ np.asarray(twist_cam, dtype=float)


def jacobian_in_camera(J_base: np.ndarray, T_bc: np.ndarray) -> np.ndarray:
    """Rotates a LOCAL_WORLD_ALIGNED camera Jacobian into camera axes.

    Args:
        J_base: (6, n) Jacobian of the camera origin in ``base_link`` axes (linear rows first).
        T_bc: Pose of the camera frame in ``base_link``, 4x4 [m].

    Returns:
        ``diag(R^T, R^T) J_base``, mapping joint velocities to the camera twist in camera axes (the twist
        of :func:`interaction_matrix`), shape (6, n).
    """
    return _rotation_6(np.asarray(T_bc, dtype=float)[:3, :3].T) @ np.asarray(J_base, dtype=float)


def rotation_vector(R: np.ndarray) -> np.ndarray:
    """The axis-angle vector ``theta u`` of a rotation matrix (rad, ``theta`` in ``[0, pi]``): SO(3)'s log map.

    Pinocchio's ``log3``, exact through the singular angles: near ``theta = 0`` (a Taylor expansion) and near
    ``theta = pi``, where ``theta / (2 sin theta) (R - R^T)^vee`` loses the axis (sin theta and the skew part
    both vanish) and the axis is read from the symmetric part of ``R`` instead. At exactly ``pi`` either sign
    of the axis is a valid answer.

    Args:
        R: ``(3, 3)`` rotation matrix.

    Raises:
        ValueError: for a matrix that is not a finite ``(3, 3)``.
    """
    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3) or not np.isfinite(R).all():
        raise ValueError(f"R must be a finite (3, 3) rotation matrix, got shape {R.shape}")
    return np.asarray(pin.log3(R))


#: Below this length of ``z x down`` an upward optical axis counts as straight up in :func:`pointing_down`.
_ANTIPARALLEL_TOL = 1e-6


def pointing_down(R: np.ndarray) -> np.ndarray:
    """The orientation nearest to ``R`` (base_link) whose optical axis (column z) points straight down.

    Nearest on SO(3): the smallest rotation that turns the axis ``z`` onto ``(0, 0, -1)``, a turn by their angle
    about ``z x down``, applied on the left (Rodrigues, with that angle's sine and cosine taken from the cross and
    dot products). For an axis pointing straight up every half turn about a horizontal axis is nearest and
    ``z x down`` vanishes; the half turn about the camera's own x axis is used, so x is kept and y, z flip.

    Args:
        R: ``(3, 3)`` rotation matrix of the camera in base_link.

    Raises:
        ValueError: for a matrix that is not a finite ``(3, 3)``.
    """
    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3) or not np.isfinite(R).all():
        raise ValueError(f"R must be a finite (3, 3) rotation matrix, got shape {R.shape}")
    down = np.array([0.0, 0.0, -1.0])
    z = R[:, 2]
    if z[2] > 0.0 and math.hypot(z[0], z[1]) < _ANTIPARALLEL_TOL:  # straight up: half turn about own x
        R = R * np.array([1.0, -1.0, -1.0])
        z = R[:, 2]
    axis = np.cross(z, down)
    s, c = np.linalg.norm(axis), float(np.dot(z, down))
    if s < 1e-12:
        return R.copy()
    k = axis / s
    Kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    rotation = np.eye(3) + s * Kx + (1.0 - c) * Kx @ Kx  # Rodrigues: sin = s, cos = c
    return rotation @ R


# ------------------------------------------------------------------------------------------- limits
def scale_to_velocity_limit(q_dot: np.ndarray, v_bound: np.ndarray) -> np.ndarray:
    """Uniformly scales joint velocities so that no joint exceeds its bound (the direction is kept).

    Args:
        q_dot: Joint velocities, shape (n,) [rad/s].
        v_bound: Positive velocity bounds, shape (n,) [rad/s].

    Returns:
        ``q_dot * min(1, min_i(v_bound_i / |q_dot_i|))``.
    """
    q_dot = np.asarray(q_dot, dtype=float)
    ratio = np.max(np.abs(q_dot) / np.asarray(v_bound, dtype=float))
    return q_dot / ratio if ratio > 1.0 else q_dot.copy()


def joint_limit_blocked(
    q: np.ndarray, q_dot: np.ndarray, q_lower: np.ndarray, q_upper: np.ndarray, margin: float
) -> np.ndarray:
    """Joints that are inside the position-limit margin and commanded further towards the limit.

    Args:
        q: Joint angles, shape (n,) [rad].
        q_dot: Commanded joint velocities, shape (n,) [rad/s].
        q_lower: Lower position limits, shape (n,) [rad].
        q_upper: Upper position limits, shape (n,) [rad].
        margin: Width of the margin inside each limit [rad].

    Returns:
        Boolean mask, shape (n,).
    """
    return ((q >= q_upper - margin) & (q_dot > 0.0)) | ((q <= q_lower + margin) & (q_dot < 0.0))


# --------------------------------------------------------------------------------------- controller
@dataclass
class IBVSParams:
    """Parameters of :class:`IBVSController`.

    Attributes:
        gain: ``lambda`` of Eq. 11 [1/s]: the image error decays as ``exp(-lambda t)``.
        nullspace_gain: ``k0`` of ``q0_dot = k0 grad(Omega)`` (Eq. 13-14) [rad^2/s per Omega unit].
        damping: Damping ``mu`` of the damped least-squares inverses of ``L`` [px/m] and ``J_c`` [m].
        max_joint_speed_fraction: Joint speed bound as a fraction of ``kin.v_max`` (UR5e: pi rad/s).
        converged_px: Status "converged" when ``||e||`` is below this [px].
        singular_condition: Status "failed" (and ``q_dot = 0``) when the condition number of the task
            Jacobian exceeds this.
        joint_limit_margin: Motion towards a position limit is stopped inside this margin [rad].
        task_dofs: Components of the camera twist (camera axes: 0-2 = vx, vy, vz, 3-5 = wx, wy, wz) that the
            arm realises. The default (all 6) is a full 6-D task that leaves the 6-DOF UR5e no null space, so
            the manipulability term of Eq. 13 vanishes. ``(0, 1, 2, 3, 4)`` leaves the rotation about the
            optical axis free (point features stay centred whatever the roll) and gives Eq. 13 a one-dimensional
            null space in which the arm climbs the manipulability gradient.
        manipulability_frame: Frame whose Jacobian defines ``Omega`` (Eq. 14).
        feature_dofs: Components of the camera twist that the feature law ``-lambda L^+ e`` may use (the others
            come from the feed-forward only). The default (all 6) is the classical law. ``(0, 1, 2)`` with a
            point and its depth (``desired_depth`` in :meth:`IBVSController.step`) servos by translation alone,
            so the camera keeps the orientation the feed-forward holds (a gripper that stays vertical).
    """

    gain: float = 0.5
    nullspace_gain: float = 0.5
    damping: float = 1e-3
    max_joint_speed_fraction: float = 0.5
    converged_px: float = 1.0
    singular_condition: float = 1e6
    joint_limit_margin: float = 0.05
    task_dofs: tuple[int, ...] = (0, 1, 2, 3, 4, 5)
    manipulability_frame: str = "tcp"
    feature_dofs: tuple[int, ...] = (0, 1, 2, 3, 4, 5)

    def __post_init__(self) -> None:
        """Validates the parameters."""
        self.feature_dofs = tuple(int(i) for i in self.feature_dofs)
        if not self.feature_dofs or len(set(self.feature_dofs)) != len(self.feature_dofs) or not all(
                0 <= i < 6 for i in self.feature_dofs):
            raise ValueError(f"feature_dofs must be distinct indices in 0..5, got {self.feature_dofs}")
        self.task_dofs = tuple(int(i) for i in self.task_dofs)
        if not self.task_dofs or len(set(self.task_dofs)) != len(self.task_dofs):
            raise ValueError(f"task_dofs must be distinct indices, got {self.task_dofs}")
        if not all(0 <= i < 6 for i in self.task_dofs):
            raise ValueError(f"task_dofs must lie in 0..5, got {self.task_dofs}")
        if self.gain <= 0.0:
            raise ValueError(f"gain must be > 0, got {self.gain}")
        if self.nullspace_gain < 0.0 or self.damping < 0.0 or self.joint_limit_margin < 0.0:
            raise ValueError("nullspace_gain, damping and joint_limit_margin must be >= 0")
        if not 0.0 < self.max_joint_speed_fraction <= 1.0:
            raise ValueError(f"max_joint_speed_fraction must lie in (0, 1], got {self.max_joint_speed_fraction}")
        if self.converged_px <= 0.0 or self.singular_condition <= 1.0:
            raise ValueError("converged_px must be > 0 and singular_condition > 1")


@dataclass(frozen=True)
class IBVSCommand:
    """Output of one :meth:`IBVSController.step`.

    Attributes:
        q_dot: Joint velocities [rad/s], shape (6,), within the speed bound and the position limits.
        camera_twist: Commanded camera twist ``(v, omega)`` in camera axes [m/s, rad/s], shape (6,)
            (zeros when the status is "failed").
        error_px: Image error ``e = s - s*`` (Eq. 10) [px], shape (2N,), ordered ``[u0, v0, u1, v1, ...]``.
        status: "running", "converged" (``||e|| < converged_px``) or "failed" (ill-conditioned task Jacobian).
        manipulability: ``Omega`` of the 6x6 camera Jacobian (Eq. 14).
    """

    q_dot: np.ndarray
    camera_twist: np.ndarray
    error_px: np.ndarray
    status: str
    manipulability: float


class IBVSController:
    """IBVS of the eye-in-hand camera on the UR5e (Eq. 10-14).

    Each :meth:`step`:

    1. ``e = s - s*`` (Eq. 10) and the interaction matrix ``L(s, Z)`` at the current features;
    2. camera twist ``v_c = -lambda L^+ e + v_ff`` (Eq. 11-12, damped ``L^+``);
    3. camera Jacobian ``J_c`` (LOCAL_WORLD_ALIGNED at the camera origin) rotated to camera axes with the
       camera pose ``kin.forward(q, camera_frame)`` -- equivalent to rotating ``v_c`` to ``base_link`` -- and
       restricted to ``task_dofs``: ``J_t = S diag(R^T, R^T) J_c``;
    4. status "failed" and ``q_dot = 0`` if ``cond(J_t) > singular_condition``;
    5. ``q_dot = J_t^+ S v_c + N q0_dot`` with ``N = I - J_t^+ J_t`` (exact inverse) and
       ``q0_dot = k0 grad(Omega)`` (Eq. 13-14), skipped for a 6-D task whose null space is empty;
    6. joints inside ``joint_limit_margin`` of a limit and commanded towards it are locked (their column is
       removed from ``J_t`` and step 5 is solved again for the others, so the remaining joints keep
       tracking), then ``q_dot`` is scaled uniformly to ``max_joint_speed_fraction * v_max`` and, last,
       reduced per joint so that ``q + q_dot dt`` cannot pass a position limit.

    Attributes:
        kinematics: Arm kinematics.
        K: Camera intrinsics [px], (3, 3).
        params: Controller parameters.
        camera_frame: Camera optical frame name in the URDF.
        history: Per-step logs of the last ``history_length`` steps since :meth:`reset`: "error" ((2N,) arrays
            [px]), "error_norm" [px], "condition" (of ``J_t``), "manipulability" and "status" (deques).
    """

    def __init__(
        self,
        kinematics: ArmKinematics,
        K: np.ndarray,
        params: IBVSParams | None = None,
        camera_frame: str = "camera_optical_frame",
        history_length: int = HISTORY_LENGTH,
    ) -> None:
        """Validates the arguments and clears the history.

        Args:
            kinematics: Arm kinematics (pinocchio).
            K: Camera intrinsics ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` [px].
            params: Controller parameters (defaults of :class:`IBVSParams` if None).
            camera_frame: Camera optical frame (REP-103 optical) in the URDF.
            history_length: Steps that :attr:`history` keeps (the oldest are dropped first).

        Raises:
            ValueError: On bad intrinsics, an unknown camera frame or a history length below 1.
        """
        self.kinematics = kinematics
        self.K = np.asarray(K, dtype=float).copy()
        _as_intrinsics(self.K)
        self.params = IBVSParams() if params is None else params
        if not kinematics.has_frame(camera_frame):
            raise ValueError(f"frame {camera_frame!r} not in the kinematic model")
        self.camera_frame = camera_frame
        if isinstance(history_length, bool) or int(history_length) != history_length or history_length < 1:
            raise ValueError(f"history_length must be a whole number of steps >= 1, got {history_length!r}")
        self.history_length = int(history_length)
        self.history: dict[str, deque] = {}
        self.reset()

    def reset(self) -> None:
        """Clears the history."""
        self.history = {key: deque(maxlen=self.history_length)
                        for key in ("error", "error_norm", "condition", "manipulability", "status")}

    def _log(self, error: np.ndarray, condition: float, omega: float, status: str) -> None:
        """Appends one step to :attr:`history`."""
        self.history["error"].append(error.copy())
        self.history["error_norm"].append(float(np.linalg.norm(error)))
        self.history["condition"].append(float(condition))
        self.history["manipulability"].append(float(omega))
        self.history["status"].append(status)

    def _solve(self, q: np.ndarray, J_t: np.ndarray, x_t: np.ndarray, q0_dot: np.ndarray) -> np.ndarray:
        """Eq. 13 with joint-limit locking: ``q_dot_A = J_A^+ x + N_A q0_dot_A`` over the unlocked joints A."""
        p, kin = self.params, self.kinematics
        n = J_t.shape[1]
        active = np.ones(n, dtype=bool)
        q_dot = np.zeros(n)
        for _ in range(n):
            J_a = J_t[:, active]
            q_dot = np.zeros(n)
            q_dot[active] = damped_pinv(J_a, p.damping) @ x_t + nullspace_projector(J_a) @ q0_dot[active]
            blocked = joint_limit_blocked(q, q_dot, kin.q_lower, kin.q_upper, p.joint_limit_margin)
            if not blocked.any():
                break
            active &= ~blocked
            if not active.any():
                return np.zeros(n)
        else:  # pragma: no cover - every iteration locks at least one joint, so n iterations suffice
            q_dot[~active] = 0.0
        return q_dot

    def realise(self, q: np.ndarray, camera_twist: np.ndarray, dt: float
                ) -> tuple[np.ndarray | None, float, float]:
        """Joint velocities that give a camera twist: steps 3-6 of the class docstring (Eq. 13-14).

        Args:
            q: Arm joint angles, shape (6,) [rad].
            camera_twist: ``(v, omega)`` of the camera in camera axes [m/s, rad/s], shape (6,); only the
                ``task_dofs`` components are enforced.
            dt: Control period [s].

        Returns:
            ``(q_dot, condition, manipulability)``; ``q_dot`` is None when the task Jacobian is singular.
        """
        p, kin = self.params, self.kinematics
        q = _as_vector(q, kin.nq, "q")
        v_c = _as_vector(camera_twist, 6, "camera_twist")
        T_bc = kin.forward(q, self.camera_frame)
        J_cam = jacobian_in_camera(kin.jacobian(q, self.camera_frame), T_bc)
        omega = manipulability(J_cam)
        dofs = list(p.task_dofs)
        J_t = J_cam[dofs]
        condition = float(np.linalg.cond(J_t))
        if not np.isfinite(condition) or condition > p.singular_condition:
            return None, condition, omega
        if p.nullspace_gain > 0.0 and len(dofs) < 6:
            q0_dot = p.nullspace_gain * manipulability_gradient(kin, q, p.manipulability_frame)  # Eq. 14
        else:
            q0_dot = np.zeros(kin.nq)
        q_dot = self._solve(q, J_t, v_c[dofs], q0_dot)  # Eq. 13
        q_dot = scale_to_velocity_limit(q_dot, p.max_joint_speed_fraction * kin.v_max)
        q_dot = np.clip(q_dot, np.minimum((kin.q_lower - q) / dt, 0.0), np.maximum((kin.q_upper - q) / dt, 0.0))
        q_dot = np.where(joint_limit_blocked(q, q_dot, kin.q_lower, kin.q_upper, p.joint_limit_margin), 0.0, q_dot)
        return q_dot, condition, omega

    def step(
        self,
        q: np.ndarray,
        features_px: np.ndarray,
        depth: np.ndarray,
        desired_px: np.ndarray,
        dt: float,
        velocity_ff_cam: np.ndarray | None = None,
        desired_depth: float | None = None,
    ) -> IBVSCommand:
        """One control step.

        Args:
            q: Arm joint angles, shape (6,) [rad].
            features_px: Current image points ``s``, shape (N, 2) [px].
            depth: Their depths ``Z`` along the optical axis, shape (N,) [m].
            desired_px: Desired image points ``s*``, shape (N, 2) [px].
            dt: Control period [s] (bounds the per-step joint motion at the position limits).
            velocity_ff_cam: Optional feed-forward camera twist in camera axes [m/s, rad/s], shape (6,),
                added to ``v_c`` (e.g. the twist that follows a moving target, or cancels the base motion).
            desired_depth: Optional desired depth ``Z*`` [m] of the points' centroid. It adds the log-depth
                feature ``log(Z / Z*)`` of 2.5-D visual servoing (Malis, Chaumette & Boudet, IEEE T-RA 15(2),
                1999), whose interaction row is ``[0, 0, -1/Z, -y, x, 0]`` at the centroid's normalised
                coordinates ``(x, y)``, so the camera also servos its distance to the target.

        Returns:
            The command.

        Raises:
            ValueError: On bad shapes, or non-finite features, depths or joint angles (names the index).
        """
        p, kin = self.params, self.kinematics
        q = _as_vector(q, kin.nq, "q")
        s = _as_points(features_px, "features_px")
        s_star = _as_points(desired_px, "desired_px")
        if s_star.shape != s.shape:
            raise ValueError(f"desired_px has shape {s_star.shape}, features_px {s.shape}")
        z = _as_depth(depth, s.shape[0])
        if not (np.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be finite and > 0, got {dt}")
        v_ff = np.zeros(6) if velocity_ff_cam is None else _as_vector(velocity_ff_cam, 6, "velocity_ff_cam")

        error = (s - s_star).reshape(-1)  # Eq. 10
        L = interaction_matrix(s, z, self.K)
        features, L_f = error, L
        if desired_depth is not None:
            if not (np.isfinite(desired_depth) and desired_depth > 0.0):
                raise ValueError(f"desired_depth must be finite and > 0 m, got {desired_depth}")
            fx, fy, cx, cy = _as_intrinsics(self.K)
            x, y = (np.mean(s[:, 0]) - cx) / fx, (np.mean(s[:, 1]) - cy) / fy
            z_mean = float(np.mean(z))
            features = np.r_[error, np.log(z_mean / desired_depth)]
            L_f = np.vstack([L, [0.0, 0.0, -1.0 / z_mean, -y, x, 0.0]])
        cols = list(p.feature_dofs)
        v_c = v_ff.copy()
        v_c[cols] += -p.gain * damped_pinv(L_f[:, cols], p.damping) @ features  # Eq. 11-12

        q_dot, condition, omega = self.realise(q, v_c, dt)
        if q_dot is None:
            self._log(error, condition, omega, STATUS_FAILED)
            return IBVSCommand(np.zeros(kin.nq), np.zeros(6), error, STATUS_FAILED, omega)

        status = STATUS_CONVERGED if np.linalg.norm(error) < p.converged_px else STATUS_RUNNING
        self._log(error, condition, omega, status)
        return IBVSCommand(q_dot, v_c, error, status, omega)
