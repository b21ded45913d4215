"""Arm kinematics of the UR5e on the mobile base (numpy + pinocchio only).

Two independent models are provided:

* :func:`dh_forward_kinematics`: the closed-form product of Universal Robots' standard DH parameters
  (:data:`UR5E_DH`), giving the flange pose in the UR base frame (``ur5e_base_link``).
* :class:`ArmKinematics`: a pinocchio model built from the robot URDF and reduced to the six arm joints
  (wheels and fingers locked at 0). Poses and Jacobians are expressed in the ``base_link`` frame, the URDF
  root (on the ground at the middle of the drive-wheel axle, x forward, y left, z up).

This module deliberately imports neither pybullet nor gymnasium, nor :mod:`mobimanip.sim`: the URDF, joint names
and DH constants come from :mod:`mobimanip.robot_model`.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from mobimanip.robot_model import ARM_JOINTS, ROBOT_URDF, UR5E_DH_A, UR5E_DH_ALPHA, UR5E_DH_D

__all__ = [
    "DEFAULT_URDF",
    "UR5E_DH",
    "UR5E_JOINT_NAMES",
    "ArmKinematics",
    "DHParameters",
    "dh_forward_kinematics",
]

DEFAULT_URDF: Path = ROBOT_URDF
"""The robot URDF of the project."""

UR5E_JOINT_NAMES: tuple[str, ...] = ARM_JOINTS
"""Names of the six UR5e joints in the URDF, base to tip."""


@dataclass(frozen=True)
class DHParameters:
    """Standard (distal) Denavit-Hartenberg parameters of a serial arm.

    Link i's transform is ``Rz(theta_i + theta_offset_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``.

    Attributes:
        d: Link offsets along the previous z axis [m].
        a: Link lengths along the new x axis [m].
        alpha: Link twists about the new x axis [rad].
        theta_offset: Constant offsets added to the joint angles [rad].
    """

    d: tuple[float, ...]
    a: tuple[float, ...]
    alpha: tuple[float, ...]
    theta_offset: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        """Checks that all parameter tuples have the same length."""
        n = len(self.d)
        if not (len(self.a) == len(self.alpha) == len(self.theta_offset) == n):
            raise ValueError("DH parameter tuples must have the same length")

    @property
    def dof(self) -> int:
        """Number of joints."""
        return len(self.d)


UR5E_DH: DHParameters = DHParameters(d=UR5E_DH_D, a=UR5E_DH_A, alpha=UR5E_DH_ALPHA)
"""Universal Robots' published standard DH parameters of the UR5e (base frame = ``ur5e_base_link``,
last frame = tool ``flange``), as :mod:`mobimanip.robot_model` holds them (the URDF is built from the same)."""


def _dh_transform(theta: float, d: float, a: float, alpha: float) -> np.ndarray:
    """Closed form of ``Rz(theta) Tz(d) Tx(a) Rx(alpha)``.

    Args:
        theta: Joint angle [rad].
        d: Offset along z [m].
        a: Length along x [m].
        alpha: Twist about x [rad].

    Returns:
        4x4 homogeneous transform.
    """
    ct, st = math.cos(theta), math.sin(theta)
    ca, sa = math.cos(alpha), math.sin(alpha)
    return np.array(
        [
            [ct, -st * ca, st * sa, a * ct],
            [st, ct * ca, -ct * sa, a * st],
            [0.0, sa, ca, d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def dh_forward_kinematics(q: np.ndarray | Sequence[float], dh: DHParameters = UR5E_DH) -> np.ndarray:
    """Flange pose from the standard DH parameters.

    Args:
        q: Joint angles, shape (6,) [rad].
        dh: DH parameters (default :data:`UR5E_DH`).

    Returns:
        4x4 homogeneous pose of the flange in the UR base frame (``ur5e_base_link``) [m].
    """
    q = np.asarray(q, dtype=float).reshape(-1)
    if q.shape != (dh.dof,):
        raise ValueError(f"expected {dh.dof} joint angles, got shape {q.shape}")
    pose = np.eye(4)
    for i in range(dh.dof):
        pose = pose @ _dh_transform(float(q[i]) + dh.theta_offset[i], dh.d[i], dh.a[i], dh.alpha[i])
    return pose


class ArmKinematics:
    """Pinocchio kinematics of the arm, reduced to the six UR5e joints.

    The URDF root (``base_link``) is fixed (no free-flyer): all results are expressed in ``base_link``.
    Every joint other than the arm joints (drive wheels, fingers) is locked at its neutral value (0).

    Attributes:
        urdf_path: Loaded URDF.
        base_frame: Name of the arm base frame (``ur5e_base_link``).
        tcp_frame: Default frame of :meth:`forward`, :meth:`jacobian` and :meth:`manipulability`.
        joint_names: Arm joint names, in the order of ``q``.
        model: Reduced pinocchio model (nq = nv = 6).
        data: Pinocchio data of :attr:`model` (mutated by every query; not thread-safe).
        q_lower: Lower position limits [rad], shape (6,).
        q_upper: Upper position limits [rad], shape (6,).
        v_max: Velocity limits [rad/s], shape (6,).
        effort_max: Torque limits [N m], shape (6,).
    """

    def __init__(
        self,
        urdf_path: str | os.PathLike[str] = DEFAULT_URDF,
        base_frame: str = "ur5e_base_link",
        tcp_frame: str = "tcp",
        joint_names: Sequence[str] = UR5E_JOINT_NAMES,
    ) -> None:
        """Loads the URDF and builds the reduced model.

        Args:
            urdf_path: Robot URDF.
            base_frame: Arm base frame name.
            tcp_frame: Default end-effector frame name.
            joint_names: Joints kept in the reduced model, in the order of ``q``.

        Raises:
            ValueError: If a joint or frame does not exist in the URDF.
        """
        self.urdf_path = Path(urdf_path)
        full = pin.buildModelFromUrdf(str(self.urdf_path))
        missing = [name for name in joint_names if not full.existJointName(name)]
        if missing:
            raise ValueError(f"joints {missing} not in {self.urdf_path}")
        keep = set(joint_names)
        locked = [jid for jid in range(1, full.njoints) if full.names[jid] not in keep]
        self.model: pin.Model = pin.buildReducedModel(full, locked, pin.neutral(full))
        self.data: pin.Data = self.model.createData()
        if self.model.nq != len(joint_names) or self.model.nv != len(joint_names):
            raise ValueError("the kept joints must all be one-dof revolute or prismatic joints")
        # Map pinocchio's (depth-first) joint order to the requested order.
        self._index = np.array(
            [self.model.joints[self.model.getJointId(name)].idx_q for name in joint_names], dtype=int
        )
        self.joint_names: tuple[str, ...] = tuple(joint_names)
        self.base_frame = base_frame
        self.tcp_frame = tcp_frame
        self._frame_ids: dict[str, int] = {}
        self._frame_id(base_frame)
        self._frame_id(tcp_frame)
        self.q_lower: np.ndarray = self.model.lowerPositionLimit[self._index].copy()
        self.q_upper: np.ndarray = self.model.upperPositionLimit[self._index].copy()
        self.v_max: np.ndarray = self.model.velocityLimit[self._index].copy()
        self.effort_max: np.ndarray = self.model.effortLimit[self._index].copy()

    # ------------------------------------------------------------------------------------------ helpers
    @property
    def nq(self) -> int:
        """Number of arm joints."""
        return len(self.joint_names)

    def has_frame(self, frame: str) -> bool:
        """Whether the model has a frame (link or joint) of that name.

        Args:
            frame: Frame name.

        Returns:
            True if the frame exists.
        """
        return bool(self.model.existFrame(frame))

    def _frame_id(self, frame: str) -> int:
        """Returns the pinocchio id of a frame, preferring the link (BODY) frame of that name."""
        fid = self._frame_ids.get(frame)
        if fid is None:
            if not self.model.existFrame(frame):
                raise ValueError(f"frame {frame!r} not in {self.urdf_path}")
            if self.model.existFrame(frame, pin.FrameType.BODY):
                fid = self.model.getFrameId(frame, pin.FrameType.BODY)
            else:
                fid = self.model.getFrameId(frame)
            self._frame_ids[frame] = fid
        return fid

    def _to_pin(self, q: np.ndarray | Sequence[float]) -> np.ndarray:
        """Converts joint angles in :attr:`joint_names` order to a pinocchio configuration.

        Args:
            q: Arm joint angles, shape (6,) [rad].

        Returns:
            Pinocchio configuration vector, shape (nq,).
        """
        q = np.asarray(q, dtype=float).reshape(-1)
        if q.shape != (self.nq,):
            raise ValueError(f"expected {self.nq} joint values, got shape {q.shape}")
        q_pin = np.empty(self.nq)
        q_pin[self._index] = q
        return q_pin

    # ------------------------------------------------------------------------------------------ queries
    def forward(self, q: np.ndarray | Sequence[float], frame: str | None = None) -> np.ndarray:
        """Pose of a frame in ``base_link``.

        Args:
            q: Arm joint angles, shape (6,) [rad].
            frame: Frame name (default :attr:`tcp_frame`).

        Returns:
            4x4 homogeneous pose of ``frame`` in the ``base_link`` frame [m].
        """
        fid = self._frame_id(self.tcp_frame if frame is None else frame)
        pin.framesForwardKinematics(self.model, self.data, self._to_pin(q))
        return self.data.oMf[fid].homogeneous.copy()

    def forward_in_base(self, q: np.ndarray | Sequence[float], frame: str | None = None) -> np.ndarray:
        """Pose of a frame in the arm base frame (:attr:`base_frame`, ``ur5e_base_link``).

        Args:
            q: Arm joint angles, shape (6,) [rad].
            frame: Frame name (default :attr:`tcp_frame`).

        Returns:
            4x4 homogeneous pose of ``frame`` in :attr:`base_frame` [m].
        """
        fid = self._frame_id(self.tcp_frame if frame is None else frame)
        bid = self._frame_id(self.base_frame)
        pin.framesForwardKinematics(self.model, self.data, self._to_pin(q))
        return (self.data.oMf[bid].actInv(self.data.oMf[fid])).homogeneous.copy()

    def jacobian(self, q: np.ndarray | Sequence[float], frame: str | None = None) -> np.ndarray:
        """Geometric Jacobian of a frame, LOCAL_WORLD_ALIGNED convention.

        Args:
            q: Arm joint angles, shape (6,) [rad].
            frame: Frame name (default :attr:`tcp_frame`).

        Returns:
            (6, 6) matrix mapping arm joint velocities [rad/s] (in :attr:`joint_names` order) to the
            frame-origin linear velocity [m/s] (rows 0-2) and the angular velocity [rad/s] (rows 3-5),
            both expressed in ``base_link`` axes.
        """
        fid = self._frame_id(self.tcp_frame if frame is None else frame)
        jac = pin.computeFrameJacobian(
            self.model, self.data, self._to_pin(q), fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        )
        return np.asarray(jac)[:, self._index].copy()

    def manipulability(self, q: np.ndarray | Sequence[float], frame: str | None = None) -> float:
        """Yoshikawa manipulability ``sqrt(det(J J^T))`` of a frame.

        Args:
            q: Arm joint angles, shape (6,) [rad].
            frame: Frame name (default :attr:`tcp_frame`).

        Returns:
            Manipulability measure (0 at singularities; units mix m and rad).
        """
        jac = self.jacobian(q, frame)
        return float(math.sqrt(max(float(np.linalg.det(jac @ jac.T)), 0.0)))
