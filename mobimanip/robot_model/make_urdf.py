"""Deterministic generator of the mobile-manipulator URDF.

Run ``python -m mobimanip.robot_model.make_urdf`` to rewrite
``mobimanip/robot_model/mobile_manipulator.urdf`` (``--check`` only compares, ``--output PATH`` writes
elsewhere). :func:`build_urdf` returns the same text. The output depends only on the named constants of
:mod:`mobimanip.robot_model` and on this file: no randomness, no time stamps, fixed float formatting, so
it is byte-stable.

Geometry is low-poly (boxes, cylinders and spheres only). Every link has an ``<inertial>`` with a
positive mass and a diagonal, positive-definite inertia computed from a primitive solid, expressed in
axes parallel to the link frame (``rpy = 0``). The root link and the ``tcp`` link have their inertial
origin at the link origin, because pybullet reports the base pose and takes Jacobian offsets in the
centre-of-mass frame.

UR5e kinematics follow Universal Robots' standard DH parameters: joint i rotates about its own z axis
and its origin is the fixed part ``Tz(d) Tx(a) Rx(alpha)`` of DH row i-1 (identity for joint 1); the
fixed ``flange`` joint is ``Tz(d6) Tx(a6) Rx(alpha6)``. The product along the chain therefore equals the
DH product ``prod_i Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)`` exactly, expressed in ``ur5e_base_link``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from mobimanip.robot_model import (
    ARM_BASE_LINK,
    ARM_EFFORT_LIMITS,
    ARM_JOINTS,
    ARM_LINK_MASSES,
    ARM_LINKS,
    ARM_MOUNT_XYZ,
    ARM_POSITION_LIMIT,
    ARM_VELOCITY_LIMIT,
    BASE_LINK,
    CAMERA_BODY_LINK,
    CAMERA_LINK,
    CAMERA_XYZ,
    CASTER_LINK,
    CASTER_RADIUS,
    CASTER_XYZ,
    CHASSIS_GROUND_CLEARANCE,
    CHASSIS_LINK,
    CHASSIS_SIZE,
    FINGER_JOINTS,
    FINGER_LINKS,
    FINGER_PAD_DAMPING,
    FINGER_PAD_FRICTION,
    FINGER_PAD_SPINNING_FRICTION,
    FINGER_PAD_STIFFNESS,
    FINGER_SIZE,
    FINGER_STROKE,
    FINGER_VELOCITY_LIMIT,
    FLANGE_LINK,
    GRIPPER_BASE_LENGTH,
    GRIPPER_BASE_LINK,
    GRIPPER_BASE_RADIUS,
    GRIPPER_FORCE_LIMIT,
    LIDAR_LINK,
    LIDAR_XYZ,
    ROBOT_NAME,
    ROBOT_URDF,
    TCP_LINK,
    TCP_OFFSET,
    UR5E_DH_A,
    UR5E_DH_ALPHA,
    UR5E_DH_D,
    WHEEL_JOINTS,
    WHEEL_LINKS,
    WHEEL_RADIUS,
    WHEEL_SEPARATION,
    WHEEL_WIDTH,
)

__all__ = ["CAMERA_BODY_RPY", "CAMERA_OPTICAL_FROM_BODY_RPY", "build_urdf", "main", "write_urdf"]

_PI = 3.141592653589793
_HALF_PI = 0.5 * _PI

CAMERA_BODY_RPY: tuple[float, float, float] = (_PI, -_HALF_PI, 0.0)
"""Roll, pitch, yaw [rad] of ``camera_link`` w.r.t. ``gripper_base_link`` (= flange axes): camera x
(viewing direction) = flange z, camera y = flange -y, camera z = flange x."""

CAMERA_OPTICAL_FROM_BODY_RPY: tuple[float, float, float] = (-_HALF_PI, 0.0, -_HALF_PI)
"""Standard ROS body-to-optical rotation: optical z = body x, optical x = body -y, optical y = body -z.
Composed with :data:`CAMERA_BODY_RPY` it gives ``CAMERA_OPTICAL_RPY`` of :mod:`mobimanip.robot_model`."""

# Masses of the non-arm links [kg].
_BASE_LINK_MASS = 1.0
_CHASSIS_MASS = 70.0
# Behind the axle (the battery sits at the rear): the base stays on its caster with the arm reaching out.
_CHASSIS_COM = (-0.20, 0.0, 0.25)  # [m]
_WHEEL_MASS = 2.0
_CASTER_MASS = 0.5
_LIDAR_MASS = 0.1
_FLANGE_MASS = 0.01
_GRIPPER_BASE_MASS = 0.725
_FINGER_MASS = 0.1
_TCP_MASS = 0.001
_CAMERA_MASS = 0.072
_CAMERA_OPTICAL_MASS = 0.001

# Drive-wheel joint limits (continuous joints only carry effort and velocity).
_WHEEL_EFFORT = 60.0  # [N m]
_WHEEL_VELOCITY = 25.0  # [rad/s], about 2 m/s at the rim

# Contact parameters (pybullet extension, ignored by other parsers).
_WHEEL_FRICTION = 1.0
_CASTER_FRICTION = 0.0  # frictionless passive caster

# Geometry of the arm links: radius of the link tube and of the joint housings [m].
_ARM_RADII = (0.06, 0.054, 0.04, 0.045, 0.045, 0.04)
_ARM_BASE_RADIUS = 0.075
_ARM_BASE_HEIGHT = 0.06
_HOUSING_HALF_LENGTH = 0.045  # half length of the wrist joint housings [m]

# D435i-like camera housing (in camera_link axes: x forward, y left, z up) [m].
_CAMERA_BOX = (0.025, 0.09, 0.025)

_MATERIALS: tuple[tuple[str, tuple[float, float, float, float]], ...] = (
    ("chassis_dark_grey", (0.2, 0.2, 0.22, 1.0)),
    ("wheel_black", (0.05, 0.05, 0.05, 1.0)),
    ("caster_grey", (0.5, 0.5, 0.5, 1.0)),
    ("sick_yellow", (0.95, 0.75, 0.1, 1.0)),
    ("ur_silver", (0.75, 0.77, 0.8, 1.0)),
    ("ur_blue", (0.36, 0.55, 0.72, 1.0)),
    ("gripper_black", (0.12, 0.12, 0.13, 1.0)),
    ("finger_steel", (0.62, 0.63, 0.65, 1.0)),
    ("camera_grey", (0.25, 0.25, 0.28, 1.0)),
)

Vec3 = tuple[float, float, float]
_ZERO: Vec3 = (0.0, 0.0, 0.0)


def _fmt(value: float) -> str:
    """Formats a float with 12 significant digits, without negative zero.

    Args:
        value: Number to format.

    Returns:
        The shortest ``%.12g`` representation; values below 5e-13 in magnitude become ``"0"``.
    """
    if abs(value) < 5e-13:
        return "0"
    return f"{value:.12g}"


def _vec(values: Sequence[float]) -> str:
    """Formats a sequence of floats as a space separated list.

    Args:
        values: Numbers to format.

    Returns:
        The formatted numbers joined by single spaces.
    """
    return " ".join(_fmt(v) for v in values)


def _origin(xyz: Sequence[float] = _ZERO, rpy: Sequence[float] = _ZERO) -> str:
    """Returns a URDF ``<origin>`` element.

    Args:
        xyz: Translation [m].
        rpy: Fixed-axis roll, pitch, yaw [rad].

    Returns:
        The element as one line of XML.
    """
    return f'<origin xyz="{_vec(xyz)}" rpy="{_vec(rpy)}"/>'


# Rotation (rpy) that turns a URDF cylinder (axis = its z) onto the given link axis.
_AXIS_RPY: dict[str, Vec3] = {"x": (0.0, _HALF_PI, 0.0), "y": (_HALF_PI, 0.0, 0.0), "z": _ZERO}


@dataclass(frozen=True)
class _Shape:
    """One primitive solid of a link.

    Attributes:
        kind: ``"box"``, ``"cylinder"`` or ``"sphere"``.
        dims: Box size (x, y, z) [m]; cylinder (radius, length) [m]; sphere (radius,) [m].
        xyz: Centre of the solid in the link frame [m].
        axis: Link axis (``"x"``, ``"y"`` or ``"z"``) along which a cylinder's axis lies.
        material: Name of a global material of :data:`_MATERIALS`.
        collision: Whether the solid is also a collision shape.
    """

    kind: str
    dims: tuple[float, ...]
    xyz: Vec3
    axis: str = "z"
    material: str = "ur_silver"
    collision: bool = True

    def geometry(self) -> str:
        """Returns the URDF ``<geometry>`` element of the solid."""
        if self.kind == "box":
            inner = f'<box size="{_vec(self.dims)}"/>'
        elif self.kind == "cylinder":
            inner = f'<cylinder radius="{_fmt(self.dims[0])}" length="{_fmt(self.dims[1])}"/>'
        elif self.kind == "sphere":
            inner = f'<sphere radius="{_fmt(self.dims[0])}"/>'
        else:  # pragma: no cover - programming error
            raise ValueError(f"unknown shape kind {self.kind!r}")
        return f"<geometry>{inner}</geometry>"

    def rpy(self) -> Vec3:
        """Returns the rotation [rad] of the solid in the link frame (only cylinders are rotated)."""
        return _AXIS_RPY[self.axis] if self.kind == "cylinder" else _ZERO

    def inertia(self, mass: float) -> Vec3:
        """Principal moments of the solid about its centre, in link axes.

        Args:
            mass: Mass of the solid [kg].

        Returns:
            (ixx, iyy, izz) [kg m^2].
        """
        if self.kind == "box":
            sx, sy, sz = self.dims
            return (
                mass * (sy * sy + sz * sz) / 12.0,
                mass * (sx * sx + sz * sz) / 12.0,
                mass * (sx * sx + sy * sy) / 12.0,
            )
        if self.kind == "cylinder":
            radius, length = self.dims
            radial = mass * (3.0 * radius * radius + length * length) / 12.0
            axial = 0.5 * mass * radius * radius
            return (
                axial if self.axis == "x" else radial,
                axial if self.axis == "y" else radial,
                axial if self.axis == "z" else radial,
            )
        moment = 0.4 * mass * self.dims[0] * self.dims[0]
        return (moment, moment, moment)


def _tube(p0: Vec3, p1: Vec3, radius: float, material: str = "ur_silver") -> _Shape:
    """Cylinder between two points that differ along one link axis only.

    Args:
        p0: Start point in the link frame [m].
        p1: End point in the link frame [m].
        radius: Cylinder radius [m].
        material: Material name.

    Returns:
        The cylinder shape.
    """
    deltas = [abs(b - a) for a, b in zip(p0, p1, strict=True)]
    index = max(range(3), key=lambda i: deltas[i])
    centre = tuple(0.5 * (a + b) for a, b in zip(p0, p1, strict=True))
    return _Shape("cylinder", (radius, deltas[index]), centre, "xyz"[index], material)  # type: ignore[arg-type]


@dataclass(frozen=True)
class _Link:
    """A URDF link.

    Attributes:
        name: Link name.
        mass: Total mass [kg].
        com: Centre of mass in the link frame [m].
        inertia: Principal moments (ixx, iyy, izz) about the COM in link axes [kg m^2].
        shapes: Visual/collision solids.
        friction: Optional pybullet lateral friction coefficient written as ``<contact>``.
        contact: Optional further pybullet contact parameters written into that ``<contact>``:
            ``(rolling friction [m], spinning friction [m], contact stiffness [N/m], contact damping
            [N s/m])``; without it rolling and spinning friction are 0 and the contact is rigid.
    """

    name: str
    mass: float
    com: Vec3
    inertia: Vec3
    shapes: tuple[_Shape, ...] = ()
    friction: float | None = None
    contact: tuple[float, float, float, float] | None = None

    def xml(self) -> list[str]:
        """Returns the lines of the ``<link>`` element."""
        ixx, iyy, izz = self.inertia
        lines = [
            f'  <link name="{self.name}">',
            "    <inertial>",
            f"      {_origin(self.com)}",
            f'      <mass value="{_fmt(self.mass)}"/>',
            f'      <inertia ixx="{_fmt(ixx)}" ixy="0" ixz="0" iyy="{_fmt(iyy)}" iyz="0" izz="{_fmt(izz)}"/>',
            "    </inertial>",
        ]
        for shape in self.shapes:
            lines += [
                "    <visual>",
                f"      {_origin(shape.xyz, shape.rpy())}",
                f"      {shape.geometry()}",
                f'      <material name="{shape.material}"/>',
                "    </visual>",
            ]
        for shape in self.shapes:
            if shape.collision:
                lines += [
                    "    <collision>",
                    f"      {_origin(shape.xyz, shape.rpy())}",
                    f"      {shape.geometry()}",
                    "    </collision>",
                ]
        if self.friction is not None:
            rolling, spinning, stiffness, damping = self.contact or (0.0, 0.0, None, None)
            lines += [
                "    <contact>",
                f'      <lateral_friction value="{_fmt(self.friction)}"/>',
                f'      <rolling_friction value="{_fmt(rolling)}"/>',
                f'      <spinning_friction value="{_fmt(spinning)}"/>',
            ]
            if stiffness is not None and damping is not None:
                lines += [
                    f'      <stiffness value="{_fmt(stiffness)}"/>',
                    f'      <damping value="{_fmt(damping)}"/>',
                ]
            lines.append("    </contact>")
        lines.append("  </link>")
        return lines


def _solid_link(
    name: str,
    mass: float,
    shape: _Shape,
    extra: Sequence[_Shape] = (),
    friction: float | None = None,
    contact: tuple[float, float, float, float] | None = None,
) -> _Link:
    """Link whose inertia is that of ``shape`` (other solids are massless decoration).

    Args:
        name: Link name.
        mass: Link mass [kg].
        shape: Solid that carries the mass; the COM is its centre.
        extra: Further visual/collision solids.
        friction: Optional pybullet lateral friction coefficient.
        contact: Optional rolling/spinning friction and contact stiffness/damping (see :class:`_Link`).

    Returns:
        The link.
    """
    return _Link(name, mass, shape.xyz, shape.inertia(mass), (shape, *extra), friction, contact)


def _point_link(name: str, mass: float, radius: float = 0.01) -> _Link:
    """Geometry-free link with the inertia of a small sphere centred at the link origin.

    Args:
        name: Link name.
        mass: Link mass [kg].
        radius: Radius of the sphere that defines the inertia [m].

    Returns:
        The link (inertial origin = link origin).
    """
    inertia = _Shape("sphere", (radius,), _ZERO).inertia(mass)
    return _Link(name, mass, _ZERO, inertia)


@dataclass(frozen=True)
class _Joint:
    """A URDF joint.

    Attributes:
        name: Joint name.
        kind: ``fixed``, ``revolute``, ``continuous`` or ``prismatic``.
        parent: Parent link name.
        child: Child link name.
        xyz: Joint origin translation in the parent link frame [m].
        rpy: Joint origin rotation [rad].
        axis: Joint axis in the child (= joint) frame.
        limit: (lower, upper, effort, velocity); lower/upper are ignored for continuous joints.
    """

    name: str
    kind: str
    parent: str
    child: str
    xyz: Vec3 = _ZERO
    rpy: Vec3 = _ZERO
    axis: Vec3 = (0.0, 0.0, 1.0)
    limit: tuple[float, float, float, float] | None = None

    def xml(self) -> list[str]:
        """Returns the lines of the ``<joint>`` element."""
        lines = [
            f'  <joint name="{self.name}" type="{self.kind}">',
            f'    <parent link="{self.parent}"/>',
            f'    <child link="{self.child}"/>',
            f"    {_origin(self.xyz, self.rpy)}",
        ]
        if self.kind != "fixed":
            lines.append(f'    <axis xyz="{_vec(self.axis)}"/>')
        if self.limit is not None:
            lower, upper, effort, velocity = self.limit
            if self.kind == "continuous":
                lines.append(f'    <limit effort="{_fmt(effort)}" velocity="{_fmt(velocity)}"/>')
            else:
                lines.append(
                    f'    <limit lower="{_fmt(lower)}" upper="{_fmt(upper)}" effort="{_fmt(effort)}" '
                    f'velocity="{_fmt(velocity)}"/>'
                )
        lines.append("  </joint>")
        return lines


def _base_parts() -> list[tuple[_Joint | None, _Link]]:
    """Root link, chassis, wheels, caster and lidar.

    Returns:
        (joint, child link) pairs in URDF order; the root has no joint.
    """
    length, width, top = CHASSIS_SIZE
    height = top - CHASSIS_GROUND_CLEARANCE
    chassis_box = _Shape(
        "box",
        (length, width, height),
        (0.0, 0.0, CHASSIS_GROUND_CLEARANCE + 0.5 * height),
        material="chassis_dark_grey",
    )
    chassis = _Link(
        CHASSIS_LINK, _CHASSIS_MASS, _CHASSIS_COM, chassis_box.inertia(_CHASSIS_MASS), (chassis_box,)
    )
    parts: list[tuple[_Joint | None, _Link]] = [
        (None, _Link(BASE_LINK, _BASE_LINK_MASS, _ZERO, (0.01, 0.01, 0.01))),
    ]
    for joint_name, link_name, side in zip(WHEEL_JOINTS, WHEEL_LINKS, (1.0, -1.0), strict=True):
        wheel = _Shape("cylinder", (WHEEL_RADIUS, WHEEL_WIDTH), _ZERO, "y", "wheel_black")
        parts.append(
            (
                _Joint(
                    joint_name,
                    "continuous",
                    BASE_LINK,
                    link_name,
                    xyz=(0.0, side * 0.5 * WHEEL_SEPARATION, WHEEL_RADIUS),
                    axis=(0.0, 1.0, 0.0),
                    limit=(0.0, 0.0, _WHEEL_EFFORT, _WHEEL_VELOCITY),
                ),
                _solid_link(link_name, _WHEEL_MASS, wheel, friction=_WHEEL_FRICTION),
            )
        )
    parts.append((_Joint("chassis_joint", "fixed", BASE_LINK, CHASSIS_LINK), chassis))
    caster = _Shape("sphere", (CASTER_RADIUS,), _ZERO, material="caster_grey")
    parts.append(
        (
            _Joint("caster_joint", "fixed", BASE_LINK, CASTER_LINK, xyz=CASTER_XYZ),
            _solid_link(CASTER_LINK, _CASTER_MASS, caster, friction=_CASTER_FRICTION),
        )
    )
    lidar = _Shape("cylinder", (0.05, 0.08), _ZERO, "z", "sick_yellow", collision=False)
    parts.append(
        (
            _Joint("lidar_joint", "fixed", BASE_LINK, LIDAR_LINK, xyz=LIDAR_XYZ),
            _solid_link(LIDAR_LINK, _LIDAR_MASS, lidar),
        )
    )
    return parts


def _dh_fixed_part(row: int) -> tuple[Vec3, Vec3]:
    """Fixed part Tz(d) Tx(a) Rx(alpha) of a UR5e DH row as a URDF origin.

    Args:
        row: DH row index, 0-based.

    Returns:
        (xyz [m], rpy [rad]) of the transform.
    """
    return (UR5E_DH_A[row], 0.0, UR5E_DH_D[row]), (UR5E_DH_ALPHA[row], 0.0, 0.0)


def _arm_link_shapes(i: int) -> tuple[_Shape, ...]:
    """Solids of arm link i (0-based, ``shoulder_link`` .. ``wrist_3_link``) in its joint frame.

    The first solid is the tube from the link frame towards the next joint origin
    ``(a_i, 0, d_i)``; it carries the link mass. Further solids are joint housings.

    Args:
        i: Arm link index.

    Returns:
        The solids.
    """
    r = _ARM_RADII[i]
    a, d = UR5E_DH_A[i], UR5E_DH_D[i]
    h = _HOUSING_HALF_LENGTH
    if i == 0:  # shoulder: vertical tube above the base, housing of the shoulder-lift joint along -y
        return (
            _tube((0.0, 0.0, _ARM_BASE_HEIGHT), (0.0, 0.0, d), r),
            _Shape("cylinder", (r, 0.13), (0.0, 0.0, d), "y", "ur_blue"),
        )
    if i in (1, 2):  # upper arm / forearm: tube along x, housing of the next joint along z
        housing_radius = r + 0.005 if i == 1 else _ARM_RADII[3]
        housing_length = 0.12 if i == 1 else 2.0 * h
        return (
            _tube((0.0, 0.0, 0.0), (a, 0.0, 0.0), r),
            _Shape("cylinder", (housing_radius, housing_length), (a, 0.0, 0.0), "z", "ur_blue"),
        )
    if i in (3, 4):  # wrist 1 / 2: tube along z from above the previous housing, housing along y
        return (
            _tube((0.0, 0.0, h), (0.0, 0.0, d), r),
            _Shape("cylinder", (r, 2.0 * h), (0.0, 0.0, d), "y", "ur_blue"),
        )
    return (_tube((0.0, 0.0, h), (0.0, 0.0, d), r, "ur_blue"),)  # wrist 3 up to the flange


def _arm_parts() -> list[tuple[_Joint | None, _Link]]:
    """UR5e arm from ``ur5e_base_link`` to ``flange``.

    Returns:
        (joint, child link) pairs in URDF order.
    """
    base_shape = _Shape(
        "cylinder", (_ARM_BASE_RADIUS, _ARM_BASE_HEIGHT), (0.0, 0.0, 0.5 * _ARM_BASE_HEIGHT), "z", "ur_blue"
    )
    parts: list[tuple[_Joint | None, _Link]] = [
        (
            _Joint("arm_mount_joint", "fixed", BASE_LINK, ARM_BASE_LINK, xyz=ARM_MOUNT_XYZ),
            _solid_link(ARM_BASE_LINK, ARM_LINK_MASSES[0], base_shape),
        )
    ]
    parent = ARM_BASE_LINK
    for i, (joint_name, link_name) in enumerate(zip(ARM_JOINTS, ARM_LINKS, strict=True)):
        xyz, rpy = (_ZERO, _ZERO) if i == 0 else _dh_fixed_part(i - 1)
        shapes = _arm_link_shapes(i)
        limit = (-ARM_POSITION_LIMIT, ARM_POSITION_LIMIT, ARM_EFFORT_LIMITS[i], ARM_VELOCITY_LIMIT)
        parts.append(
            (
                _Joint(joint_name, "revolute", parent, link_name, xyz=xyz, rpy=rpy, limit=limit),
                _solid_link(link_name, ARM_LINK_MASSES[i + 1], shapes[0], shapes[1:]),
            )
        )
        parent = link_name
    xyz, rpy = _dh_fixed_part(5)
    parts.append(
        (
            _Joint("flange_joint", "fixed", parent, FLANGE_LINK, xyz=xyz, rpy=rpy),
            _point_link(FLANGE_LINK, _FLANGE_MASS, radius=0.03),
        )
    )
    return parts


def _tool_parts() -> list[tuple[_Joint | None, _Link]]:
    """Gripper body, fingers, TCP and wrist camera.

    Returns:
        (joint, child link) pairs in URDF order.
    """
    body = _Shape(
        "cylinder",
        (GRIPPER_BASE_RADIUS, GRIPPER_BASE_LENGTH),
        (0.0, 0.0, 0.5 * GRIPPER_BASE_LENGTH),
        "z",
        "gripper_black",
    )
    parts: list[tuple[_Joint | None, _Link]] = [
        (
            _Joint("gripper_base_joint", "fixed", FLANGE_LINK, GRIPPER_BASE_LINK),
            _solid_link(GRIPPER_BASE_LINK, _GRIPPER_BASE_MASS, body),
        )
    ]
    sx, sy, sz = FINGER_SIZE
    # Rubber pads: high friction, spinning friction for the contact patch, soft contact (see the FINGER_PAD_*
    # constants of mobimanip.robot_model for the physics).
    pad = (0.0, FINGER_PAD_SPINNING_FRICTION, FINGER_PAD_STIFFNESS, FINGER_PAD_DAMPING)
    for joint_name, link_name, side in zip(FINGER_JOINTS, FINGER_LINKS, (1.0, -1.0), strict=True):
        # Inner face at y = 0 when closed; the finger extends from the gripper body to the fingertip.
        finger = _Shape("box", (sx, sy, sz), (0.0, side * 0.5 * sy, 0.5 * sz), material="finger_steel")
        parts.append(
            (
                _Joint(
                    joint_name,
                    "prismatic",
                    GRIPPER_BASE_LINK,
                    link_name,
                    xyz=(0.0, 0.0, GRIPPER_BASE_LENGTH),
                    axis=(0.0, side, 0.0),
                    limit=(0.0, FINGER_STROKE, GRIPPER_FORCE_LIMIT, FINGER_VELOCITY_LIMIT),
                ),
                _solid_link(link_name, _FINGER_MASS, finger, friction=FINGER_PAD_FRICTION, contact=pad),
            )
        )
    parts.append(
        (
            _Joint("tcp_joint", "fixed", GRIPPER_BASE_LINK, TCP_LINK, xyz=TCP_OFFSET),
            _point_link(TCP_LINK, _TCP_MASS),
        )
    )
    # camera_link axes: x = flange z (forward), y = flange -y, z = flange x (away from the gripper axis).
    cx, _, cz = _CAMERA_BOX
    housing = _Shape("box", _CAMERA_BOX, (-0.5 * cx, 0.0, 0.0), material="camera_grey")
    bracket_length = CAMERA_XYZ[0] - 0.5 * cz - GRIPPER_BASE_RADIUS
    bracket = _Shape(
        "box",
        (0.02, 0.03, bracket_length),
        (-0.5 * cx, 0.0, -0.5 * cz - 0.5 * bracket_length),
        material="camera_grey",
        collision=False,
    )
    parts.append(
        (
            _Joint(
                "camera_joint",
                "fixed",
                GRIPPER_BASE_LINK,
                CAMERA_BODY_LINK,
                xyz=CAMERA_XYZ,
                rpy=CAMERA_BODY_RPY,
            ),
            _solid_link(CAMERA_BODY_LINK, _CAMERA_MASS, housing, (bracket,)),
        )
    )
    parts.append(
        (
            _Joint(
                "camera_optical_joint",
                "fixed",
                CAMERA_BODY_LINK,
                CAMERA_LINK,
                rpy=CAMERA_OPTICAL_FROM_BODY_RPY,
            ),
            _point_link(CAMERA_LINK, _CAMERA_OPTICAL_MASS),
        )
    )
    return parts


def build_urdf() -> str:
    """Builds the URDF text of the mobile manipulator.

    Joints are written depth first (wheels, fixed base parts, arm, gripper, camera), which is the joint
    order pybullet reports.

    Returns:
        The URDF document, ending with a newline.
    """
    lines = [
        '<?xml version="1.0"?>',
        "<!-- Generated by `python -m mobimanip.robot_model.make_urdf`; do not edit by hand. -->",
        "<!-- Differential-drive base, UR5e arm, 2F-85-like gripper, 2D lidar, wrist camera. -->",
        f'<robot name="{ROBOT_NAME}">',
    ]
    for name, rgba in _MATERIALS:
        lines.append(f'  <material name="{name}"><color rgba="{_vec(rgba)}"/></material>')
    for joint, link in [*_base_parts(), *_arm_parts(), *_tool_parts()]:
        if joint is not None:
            lines += joint.xml()
        lines += link.xml()
    lines.append("</robot>")
    return "\n".join(lines) + "\n"


def write_urdf(path: str | Path = ROBOT_URDF) -> Path:
    """Writes :func:`build_urdf` to a file (UTF-8, Unix line endings).

    Args:
        path: Destination file.

    Returns:
        The destination path.
    """
    path = Path(path)
    path.write_bytes(build_urdf().encode("utf-8"))
    return path


def main(argv: Sequence[str] | None = None) -> int:
    """Command line entry point.

    Args:
        argv: Arguments (defaults to ``sys.argv[1:]``).

    Returns:
        Exit status: 0 on success, 1 if ``--check`` finds the file out of date.
    """
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--output", type=Path, default=ROBOT_URDF, help="destination URDF file")
    parser.add_argument("--check", action="store_true", help="only check that the file is up to date")
    args = parser.parse_args(argv)
    if args.check:
        current = args.output.read_bytes() if args.output.exists() else b""
        if current != build_urdf().encode("utf-8"):
            print(
                f"{args.output} is out of date; run python -m mobimanip.robot_model.make_urdf", file=sys.stderr
            )
            return 1
        return 0
    print(write_urdf(args.output))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
