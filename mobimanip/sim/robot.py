"""The mobile manipulator: differential-drive base, UR5e arm, 2F-85-like gripper (one URDF).

Two base models (kwarg ``base_model``):

* ``"kinematic"`` (default for navigation): unicycle integration of the commanded twist under
  acceleration limits, with multiplicative wheel-slip noise; the base is placed, not simulated. Fast.
* ``"dynamic"``: wheel velocity motors in the physics at 240 Hz; contact, friction and inertia decide.
* ``"wheels"``: the drive as its wheels make it move (:mod:`mobimanip.sim.drive`): motor delay and lag, true wheel
  radii and track that differ from the nominal ones the controller and the odometry use; placed like the kinematic
  base, at a few per cent of the dynamic model's cost.

Poses are ``(x, y, theta)`` of ``base_link`` in the map frame (metres, radians).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from mobimanip import robot_model
from mobimanip.geometry import quaternion_to_matrix, unicycle_arc, yaw_from_quaternion, yaw_quaternion
from mobimanip.sim.client import ALL_GROUPS, ROBOT_GROUP, SimClient
from mobimanip.sim.drive import WheelDrive, WheelGeometry

#: The wheels the drive controller and the odometry assume (the URDF's).
NOMINAL_WHEELS = WheelGeometry(robot_model.WHEEL_RADIUS, robot_model.WHEEL_RADIUS, robot_model.WHEEL_SEPARATION)

#: Arm configuration used while driving (radians): folded over the chassis, camera looking ahead.
ARM_STOW = (0.0, -2.0, 2.2, -1.77, -1.5708, 0.0)

#: Arm joints (radians), elbow up, that put the wrist camera 0.62 m ahead of and 0.95 m above ``base_link``,
#: looking down and 14 degrees forward: with the base parked 0.75 m before the desk centre, it sees the desk.
ARM_DESK_VIEW = (2.702, -1.992, 2.4, -2.201, -1.467, -1.999)

#: Arm joints (radians) that raise the wrist camera to 0.95 m, 0.6 m ahead of ``base_link``, looking ahead and
#: 27 degrees down (the gripper then reaches 0.2 m beyond the chassis: not a driving pose).
ARM_LOOK_AHEAD = (2.282, -2.39, 2.766, -2.864, -0.826, -2.05)

BASE_MODELS = ("kinematic", "dynamic", "wheels")

#: Torque limit of each drive-wheel motor in the dynamic base model, N m.
WHEEL_TORQUE = 60.0


#: How far (rad) the arm servo's reference may run ahead of the measured joints (a following-error bound).
MAX_FOLLOWING_ERROR = 0.05

#: Most force (N) of the linkage that keeps the two fingers symmetric. The 2F-85 drives both fingers with
#: one motor through a linkage, so the pair is centred on the TCP. Two independent finger motors that both
#: saturate at the grip force leave the pair free to slide together: the object is squeezed but the common
#: mode has no stiffness, and desk friction or an off-centre contact drags the object and both fingers
#: sideways (by 2-3 cm in a second, measured). With the coupling the fingers stay within 0.3 mm of symmetric.
FINGER_COUPLING_FORCE = 500.0

#: Fraction of a finger asymmetry the coupling corrects per physics step.
FINGER_COUPLING_ERP = 0.8

#: Slowest closing speed ``command_gripper`` accepts, m/s (the 2F-85's 20 mm/s).
FINGER_MIN_SPEED = 0.02


class MobileManipulator:
    """The robot inside a :class:`SimClient`, named ``robot``.

    Args:
        sim: simulator client.
        base_model: ``"kinematic"`` or ``"dynamic"``.
        max_linear_speed: base speed limit, m/s.
        max_angular_speed: base yaw-rate limit, rad/s.
        max_linear_accel: m/s^2.
        max_angular_accel: rad/s^2.
        slip_std: ``(linear, angular)`` relative standard deviation of wheel slip per step (kinematic
            model): the executed twist is the commanded one times ``1 + N(0, slip_std)``.
        arm_stow: arm joint positions while driving, radians.
        motor_delay: ``"wheels"``: dead time from a command to the wheel motors acting on it, s.
        motor_time_constant: ``"wheels"``: the wheel-speed loops' time constant, s.
        wheel_radius_std: ``"wheels"``: relative error of each true wheel radius, drawn by :meth:`calibrate_wheels`.
        wheel_separation_std: ``"wheels"``: relative error of the true track, likewise.
        fixed_base: load the robot as a fixed-base multibody: a parked base that stands rigidly (``"dynamic"``
            only; :meth:`park` then has nothing to weld, :meth:`set_pose` still places it). The solver drops the
            floating base's six coordinates and the weld's constraint rows.
    """

    def __init__(self, sim: SimClient, base_model: str = "kinematic", max_linear_speed: float = 0.5,
                 max_angular_speed: float = 1.0, max_linear_accel: float = 1.0, max_angular_accel: float = 2.5,
                 slip_std: Sequence[float] = (0.01, 0.01), arm_stow: Sequence[float] = ARM_STOW,
                 motor_delay: float = 0.0, motor_time_constant: float = 0.0, wheel_radius_std: float = 0.0,
                 wheel_separation_std: float = 0.0, fixed_base: bool = False) -> None:
        if base_model not in BASE_MODELS:
            raise ValueError(f"base_model must be one of {BASE_MODELS}, got {base_model!r}")
        if fixed_base and base_model != "dynamic":
            raise ValueError(f"fixed_base is for a parked base_model='dynamic', got base_model={base_model!r}")
        for name, value in (("max_linear_speed", max_linear_speed), ("max_angular_speed", max_angular_speed),
                            ("max_linear_accel", max_linear_accel), ("max_angular_accel", max_angular_accel)):
            if not value > 0:
                raise ValueError(f"{name} must be > 0, got {value!r}")
        if len(slip_std) != 2 or min(slip_std) < 0:
            raise ValueError(f"slip_std must be two non-negative numbers, got {slip_std!r}")
        if len(arm_stow) != 6:
            raise ValueError(f"arm_stow must have 6 joint positions, got {len(arm_stow)}")
        self.sim = sim
        self.base_model = base_model
        self.max_linear_speed, self.max_angular_speed = float(max_linear_speed), float(max_angular_speed)
        self.max_linear_accel, self.max_angular_accel = float(max_linear_accel), float(max_angular_accel)
        self.slip_std = (float(slip_std[0]), float(slip_std[1]))
        self.arm_stow = np.asarray(arm_stow, dtype=float)
        self.fixed_base = bool(fixed_base)
        sim.load_urdf("robot", robot_model.ROBOT_URDF, fixed_base=self.fixed_base)
        sim.set_collision_group("robot", ROBOT_GROUP, ALL_GROUPS)
        joints = sim.joint_indices("robot")
        self.links = sim.link_indices("robot")
        self.arm_joints = [joints[j] for j in robot_model.ARM_JOINTS]
        self.finger_joints = [joints[j] for j in robot_model.FINGER_JOINTS]
        self.wheel_joints = [joints[j] for j in robot_model.WHEEL_JOINTS]
        # The Jacobian's joints (every movable one, in pybullet's order) and the arm's columns among them (after
        # a floating base's 6).
        self._movable_joints = sorted(self.wheel_joints + self.arm_joints + self.finger_joints)
        base_columns = 0 if self.fixed_base else 6
        self._arm_columns = [base_columns + self._movable_joints.index(j) for j in self.arm_joints]
        # One actuator and a linkage: the finger openings stay equal (see FINGER_COUPLING_FORCE).
        sim.couple_joints("robot", *self.finger_joints, ratio=-1.0, max_force=FINGER_COUPLING_FORCE,
                          erp=FINGER_COUPLING_ERP)
        limits = sim.joint_limits("robot", self.arm_joints)
        self.arm_lower, self.arm_upper = limits[:, 0], limits[:, 1]
        self.arm_max_velocity, self.arm_max_effort = limits[:, 2], limits[:, 3]
        self.lidar_offset = np.asarray(robot_model.LIDAR_XYZ, dtype=float)
        length, width, _ = robot_model.CHASSIS_SIZE
        self._footprint = self._rectangle_outline(length, width, spacing=0.04)
        #: The outline's farthest point from ``base_link``, m: a disc of this radius around the base holds it.
        self.footprint_radius = float(np.hypot(self._footprint[:, 0], self._footprint[:, 1]).max())
        self.pose = np.zeros(3)
        self.twist = np.zeros(2)
        self._command = np.zeros(2)  # the controller's ramped twist command (m/s, rad/s)
        self._encoder_before = np.zeros(3)
        self.wheel_drive = WheelDrive(NOMINAL_WHEELS, motor_delay, motor_time_constant) \
            if base_model == "wheels" else None
        self.wheel_radius_std, self.wheel_separation_std = float(wheel_radius_std), float(wheel_separation_std)
        # Motors off for every joint: the kinematic model resets joint states directly.
        sim.velocity_control("robot", self.wheel_joints + self.arm_joints + self.finger_joints,
                             [0.0] * 10, [0.0] * 10)
        self.set_arm(self.arm_stow)
        self.set_gripper(2 * robot_model.FINGER_STROKE)

    @staticmethod
    def _rectangle_outline(length: float, width: float, spacing: float) -> np.ndarray:
        nx, ny = math.ceil(length / spacing), math.ceil(width / spacing)
        xs, ys = np.linspace(-length / 2, length / 2, nx + 1), np.linspace(-width / 2, width / 2, ny + 1)
        return np.concatenate([np.c_[xs, np.full_like(xs, -width / 2)], np.c_[xs, np.full_like(xs, width / 2)],
                               np.c_[np.full_like(ys, -length / 2), ys], np.c_[np.full_like(ys, length / 2), ys]])

    # -- base ---------------------------------------------------------------------------------
    def set_pose(self, pose: Sequence[float]) -> None:
        """Place the base at ``(x, y, theta)`` (map frame) at rest."""
        self.pose = np.asarray(pose, dtype=float).copy()
        self.twist = np.zeros(2)
        self._command = np.zeros(2)
        if self.wheel_drive is not None:
            self.wheel_drive.place(self.pose)
        self.sim.set_base_pose("robot", (self.pose[0], self.pose[1], 0.0), yaw_quaternion(self.pose[2]))
        if self.base_model == "dynamic":
            self.sim.set_base_velocity("robot", (0, 0, 0), (0, 0, 0))
            self.sim.reset_joints("robot", self.wheel_joints, [0.0, 0.0])
            self.sim.velocity_control("robot", self.wheel_joints, [0.0, 0.0], [WHEEL_TORQUE] * 2)  # brakes on

    def bump_back(self, pose: Sequence[float]) -> None:
        """The bumper stopped the base during the last :meth:`drive`: put it back at ``pose`` (map frame) at rest,
        the odometry's encoder pose where it was before that step (the wheels' turning is undone with it)."""
        encoder_before = self._encoder_before.copy()
        self.set_pose(pose)
        if self.wheel_drive is not None:
            self.wheel_drive.bump_back(self.pose, encoder_before)

    @property
    def encoder_pose(self) -> np.ndarray:
        """Where the wheel encoders, integrated with the nominal geometry, put the base (``"wheels"``: in the frame
        of its last placement; the other models: the true pose, which their odometry perturbs)."""
        return self.wheel_drive.encoder_pose.copy() if self.wheel_drive is not None else self.pose.copy()

    @property
    def ground_velocity(self) -> tuple[float, float]:
        """``(vx, vy)`` of ``base_link`` in the map frame, m/s: the executed forward speed along the heading."""
        speed, heading = float(self.twist[0]), float(self.pose[2])
        return speed * math.cos(heading), speed * math.sin(heading)

    def calibrate_wheels(self, rng: np.random.Generator) -> None:
        """Draw the true wheel radii and track of ``"wheels"`` about the nominal ones: each a relative error
        ``N(0, wheel_radius_std)`` (left and right independently) or ``N(0, wheel_separation_std)``: an episode's
        base; nothing for the other models."""
        if self.wheel_drive is None:
            return
        stds = (self.wheel_radius_std, self.wheel_radius_std, self.wheel_separation_std)
        e_left, e_right, e_track = rng.normal(0.0, 1.0, 3) * stds
        n = NOMINAL_WHEELS
        self.wheel_drive.calibrate(WheelGeometry(n.left_radius * (1 + e_left), n.right_radius * (1 + e_right),
                                                 n.separation * (1 + e_track)))

    def park(self) -> None:
        """Lock the base where it stands (dynamic model): brakes on and a stand, so it neither rolls nor tips."""
        if self.base_model != "dynamic":
            raise ValueError("park() is for base_model='dynamic'; the kinematic base never moves by itself")
        if not self.fixed_base:  # a fixed-base robot stands rigidly already
            self.sim.fix_base("robot")

    def lift_onto_stand(self) -> None:
        """Parked: let the stand alone carry the base, the wheels and the caster off the floor (no contacts between
        them and the floor). :meth:`park` has locked the base in place already, so only what the solver does
        changes: three contacts fewer on the robot's 19-joint body every physics step. Dynamics change slightly,
        so v0 never calls it (TrackGrasp's ``parked_wheel_contacts``)."""
        links = self.sim.link_indices("robot")
        for name in (*robot_model.WHEEL_LINKS, robot_model.CASTER_LINK):
            self.sim.set_collision_pair("robot", links[name], "floor", -1, False)

    def footprint(self, pose: Sequence[float] | None = None) -> np.ndarray:
        """Chassis outline points ``(n, 2)`` in the map frame for ``pose`` (default: the current pose)."""
        x, y, th = self.pose if pose is None else pose
        c, s = math.cos(th), math.sin(th)
        return self._footprint @ np.array([[c, s], [-s, c]]) + (x, y)

    def lidar_origin(self, pose: Sequence[float] | None = None) -> np.ndarray:
        """World position of the lidar, metres, for the base at ``pose`` (default: the current pose)."""
        x, y, th = self.pose if pose is None else pose
        c, s = math.cos(th), math.sin(th)
        ox, oy, oz = self.lidar_offset
        return np.array([x + c * ox - s * oy, y + s * ox + c * oy, oz])

    def set_base_state(self, pose: Sequence[float], twist: Sequence[float] = (0.0, 0.0)) -> None:
        """Record the pose ``(x, y, theta)`` (map frame) and executed twist ``(v m/s, omega rad/s)`` that something
        else gave the base (a weld that the caller moves); unlike :meth:`set_pose`, nothing moves in the simulator."""
        self.pose = np.asarray(pose, dtype=float).copy()
        self.twist = np.asarray(twist, dtype=float).copy()
        self._command = self.twist

    def limit_twist(self, command: np.ndarray, dt: float) -> np.ndarray:
        """The twist ``(v m/s, omega rad/s)`` executed after ``dt`` seconds towards ``command``: the command
        clipped to the speed limits, reached from the current twist under the acceleration limits."""
        # Scalar arithmetic (the same IEEE operations as numpy's clip, at a fifth of the cost per step).
        v0, w0 = float(self._command[0]), float(self._command[1])
        v = min(max(float(command[0]), -self.max_linear_speed), self.max_linear_speed)
        w = min(max(float(command[1]), -self.max_angular_speed), self.max_angular_speed)
        dv, dw = self.max_linear_accel * dt, self.max_angular_accel * dt
        return np.array([v0 + min(max(v - v0, -dv), dv), w0 + min(max(w - w0, -dw), dw)])

    def drive(self, command: np.ndarray, dt: float, rng: np.random.Generator) -> np.ndarray:
        """Execute the twist command ``(v m/s, omega rad/s)`` for ``dt`` seconds; returns the new true pose.

        The command is clipped to the speed limits and ramped under the acceleration limits.
        """
        self._encoder_before = self.encoder_pose
        self._command = self.limit_twist(np.asarray(command, dtype=float), dt)
        if self.base_model == "wheels":
            self.pose = self.wheel_drive.step((float(self._command[0]), float(self._command[1])), dt)
            self.twist = self.wheel_drive.twist.copy()
            x, y, th = self.pose
            self.sim.set_base_pose("robot", (x, y, 0.0), yaw_quaternion(th))
            return self.pose.copy()
        self.twist = self._command
        if self.base_model == "kinematic":  # in plain floats: the same IEEE operations as numpy's, at less cost
            v, w = float(self.twist[0]), float(self.twist[1])
            if self.slip_std[0] or self.slip_std[1]:
                slip = rng.normal(0.0, 1.0, 2)
                v, w = v * (1.0 + float(slip[0]) * self.slip_std[0]), w * (1.0 + float(slip[1]) * self.slip_std[1])
            x, y, th = unicycle_arc(float(self.pose[0]), float(self.pose[1]), float(self.pose[2]), v, w, dt)
            self.pose = np.array([x, y, th])
            self.sim.set_base_pose("robot", (x, y, 0.0), yaw_quaternion(th))
        else:
            v, w = self.twist
            half = robot_model.WHEEL_SEPARATION / 2
            wheel = np.array([v - w * half, v + w * half]) / robot_model.WHEEL_RADIUS
            self.sim.velocity_control("robot", self.wheel_joints, wheel, [WHEEL_TORQUE] * 2)
            self.sim.step(max(1, round(dt / self.sim.time_step)))
            pos, quat = self.sim.base_pose("robot")
            self.pose = np.array([pos[0], pos[1], yaw_from_quaternion(quat)])
        return self.pose.copy()

    # -- arm and gripper ------------------------------------------------------------------------
    def set_arm(self, q: Sequence[float]) -> None:
        """Place the arm at joint positions ``q`` (radians), at rest."""
        q = np.asarray(q, dtype=float)
        if q.shape != (6,):
            raise ValueError(f"arm configuration must have shape (6,), got {q.shape}")
        self.sim.reset_joints("robot", self.arm_joints, q)
        self._arm_reference, self._arm_velocity = None, np.zeros(6)
        if self.base_model == "dynamic":  # the physics runs: the joint motors must hold the arm there
            self.sim.position_control("robot", self.arm_joints, q, self.arm_max_effort)

    def arm_state(self) -> tuple[np.ndarray, np.ndarray]:
        """``(positions rad, velocities rad/s)`` of the six arm joints."""
        return self.sim.joint_states("robot", self.arm_joints)

    def set_gripper(self, opening: float) -> None:
        """Place the fingers so that the gap between them is ``opening`` metres (0 = closed, 0.085 = open)."""
        if not 0.0 <= opening <= 2 * robot_model.FINGER_STROKE + 1e-9:
            raise ValueError(f"gripper opening must lie in [0, {2 * robot_model.FINGER_STROKE}] m, got {opening}")
        self.sim.reset_joints("robot", self.finger_joints, [opening / 2, opening / 2])
        if self.base_model == "dynamic":
            force = [robot_model.GRIPPER_GRASP_FORCE] * 2
            self.sim.position_control("robot", self.finger_joints, [opening / 2, opening / 2], force)

    def command_arm_velocities(self, q_dot: Sequence[float]) -> None:
        """Joint velocity motors (rad/s) with the UR5e's torque limits; needs ``base_model="dynamic"`` physics.

        Raises:
            ValueError: for a wrong shape or a velocity beyond the joints' limits.
        """
        q_dot = np.asarray(q_dot, dtype=float)
        if q_dot.shape != (6,) or not np.isfinite(q_dot).all():
            raise ValueError(f"arm joint velocities must be 6 finite numbers, got {q_dot!r}")
        if (np.abs(q_dot) > self.arm_max_velocity + 1e-9).any():
            index = int(np.argmax(np.abs(q_dot) - self.arm_max_velocity))
            raise ValueError(f"joint velocity {q_dot[index]:.3f} rad/s at index {index} exceeds the UR5e limit "
                             f"{self.arm_max_velocity[index]:.3f}")
        if self._arm_reference is None:
            self.hold_arm()
        q = self.arm_state()[0]  # bound the following error once per command (see advance_arm_servo)
        self._arm_reference = np.clip(self._arm_reference, q - MAX_FOLLOWING_ERROR, q + MAX_FOLLOWING_ERROR)
        self._arm_velocity = q_dot
        self.sim.servo_control("robot", self.arm_joints, self._arm_reference, q_dot, self.arm_max_effort)

    def hold_arm(self) -> None:
        """Make the arm's current joint positions the servo reference, at rest (after a reset or a restore)."""
        self._arm_reference = self.arm_state()[0]
        self._arm_velocity = np.zeros(6)

    def advance_arm_servo(self, dt: float) -> None:
        """Integrate the commanded joint velocities into the servo reference over ``dt`` seconds and re-send it.

        A real UR5e's ``speedj`` tracks a velocity by servoing an integrated position reference, so gravity
        does not make the arm drift as a bare velocity motor lets it (0.07 rad/s at the shoulder here). Call
        once per physics step while velocities are commanded. Each new command pulls the reference back to
        within ``MAX_FOLLOWING_ERROR`` of the measured joints, so an arm blocked by the desk does not wind up.
        """
        if self._arm_reference is None:
            return
        self._arm_reference = self._arm_reference + self._arm_velocity * dt
        self.sim.servo_control("robot", self.arm_joints, self._arm_reference, self._arm_velocity,
                               self.arm_max_effort)

    def command_gripper(self, opening: float, force: float = robot_model.GRIPPER_GRASP_FORCE,
                        speed: float = robot_model.FINGER_VELOCITY_LIMIT) -> None:
        """Drive the fingers towards a gap of ``opening`` metres, like the 2F-85's position/speed/force request.

        Args:
            opening: target gap between the pads, m (0 closed, 0.085 open).
            force: grip force of each finger, N, in ``[20, 110]``; the fingers stop on an object and press
                it with this force. The default (40 N) suits the desk objects from the 10 g paper cup to the
                0.52 kg bottle (see :data:`mobimanip.robot_model.GRIPPER_GRASP_FORCE`).
            speed: finger speed limit, m/s, in ``[0.02, 0.15]`` (each finger moves at most this fast).

        Raises:
            ValueError: for an opening, force or speed out of range.
        """
        if not 0.0 <= opening <= 2 * robot_model.FINGER_STROKE + 1e-9:
            raise ValueError(f"gripper opening must lie in [0, {2 * robot_model.FINGER_STROKE}] m, got {opening}")
        if not robot_model.GRIPPER_MIN_FORCE <= force <= robot_model.GRIPPER_FORCE_LIMIT:
            raise ValueError(f"gripper force must lie in [{robot_model.GRIPPER_MIN_FORCE}, "
                             f"{robot_model.GRIPPER_FORCE_LIMIT}] N, got {force}")
        if not FINGER_MIN_SPEED <= speed <= robot_model.FINGER_VELOCITY_LIMIT:
            raise ValueError(f"gripper speed must lie in [{FINGER_MIN_SPEED}, {robot_model.FINGER_VELOCITY_LIMIT}] m/s,"
                             f" got {speed}")
        self.sim.position_control("robot", self.finger_joints, [opening / 2, opening / 2], [float(force)] * 2,
                                  max_velocity=float(speed))

    def tcp_jacobian(self) -> np.ndarray:
        """``(6, 6)`` Jacobian of the TCP for the arm joints: linear rows first, base_link axes, at the TCP."""
        positions, _ = self.sim.joint_states("robot", self._movable_joints)
        linear, angular = self.sim.jacobian("robot", self.links[robot_model.TCP_LINK], positions)
        columns = self._arm_columns
        return np.vstack([linear[:, columns], angular[:, columns]])

    def finger_contacts(self, body: str) -> tuple[int, int]:
        """Contact points of the left and right finger with ``body``."""
        left, right = (self.links[name] for name in robot_model.FINGER_LINKS)
        return self.sim.link_contact_count("robot", left, body), self.sim.link_contact_count("robot", right, body)

    def gripper_opening(self) -> float:
        """The gap between the fingers, metres."""
        positions, _ = self.sim.joint_states("robot", self.finger_joints)
        return float(positions.sum())

    def link_pose(self, link: str) -> tuple[np.ndarray, np.ndarray]:
        """World pose ``(position, rotation matrix)`` of a named link's URDF frame."""
        if link not in self.links:
            raise KeyError(f"no link {link!r}; known: {sorted(self.links)}")
        pos, quat = self.sim.link_pose("robot", self.links[link])
        return pos, quaternion_to_matrix(quat)

    def camera_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """World pose of the wrist camera's optical frame (z forward, x right, y down)."""
        return self.link_pose(robot_model.CAMERA_LINK)
