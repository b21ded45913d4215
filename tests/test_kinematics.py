"""Consistency of the robot URDF, the DH model, pinocchio and pybullet."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Iterator

import numpy as np
import pybullet
import pytest
from pybullet_utils.bullet_client import BulletClient

from mobimanip.classical.kinematics import (
    DEFAULT_URDF,
    UR5E_DH,
    UR5E_JOINT_NAMES,
    ArmKinematics,
    dh_forward_kinematics,
)
from mobimanip.robot_model import (
    ARM_BASE_LINK,
    ARM_JOINTS,
    ARM_MOUNT_XYZ,
    CAMERA_LINK,
    CAMERA_OPTICAL_RPY,
    CAMERA_XYZ,
    FINGER_JOINTS,
    FINGER_STROKE,
    FLANGE_LINK,
    GRIPPER_FORCE_LIMIT,
    LIDAR_LINK,
    LIDAR_XYZ,
    ROBOT_URDF,
    TCP_LINK,
    TCP_OFFSET,
    UR5E_DH_A,
    UR5E_DH_ALPHA,
    UR5E_DH_D,
    WHEEL_JOINTS,
)
from mobimanip.robot_model.make_urdf import build_urdf

N_CONFIGS = 50
TOL = 1e-6
BASE_POSITION = (1.2, -0.7, 0.05)  # non-trivial base pose in the world [m]
BASE_RPY = (0.05, -0.1, 0.8)  # [rad]


def _pose(position: tuple[float, ...], quaternion: tuple[float, ...]) -> np.ndarray:
    """4x4 pose from a pybullet position and xyzw quaternion."""
    pose = np.eye(4)
    pose[:3, :3] = np.reshape(pybullet.getMatrixFromQuaternion(quaternion), (3, 3))
    pose[:3, 3] = position
    return pose


def _translation(xyz: tuple[float, ...]) -> np.ndarray:
    """4x4 pure translation [m]."""
    pose = np.eye(4)
    pose[:3, 3] = xyz
    return pose


def _rpy_matrix(rpy: tuple[float, float, float]) -> np.ndarray:
    """URDF rotation ``Rz(yaw) Ry(pitch) Rx(roll)``."""
    return np.reshape(pybullet.getMatrixFromQuaternion(pybullet.getQuaternionFromEuler(rpy)), (3, 3))


class _Robot:
    """The robot loaded in a pybullet DIRECT client, with name lookups."""

    def __init__(self, client: BulletClient) -> None:
        self.client = client
        self.body = client.loadURDF(
            str(ROBOT_URDF),
            BASE_POSITION,
            client.getQuaternionFromEuler(BASE_RPY),
            useFixedBase=False,
            flags=pybullet.URDF_USE_INERTIA_FROM_FILE,
        )
        self.joint_index: dict[str, int] = {}
        self.link_index: dict[str, int] = {}
        self.movable: list[int] = []  # pybullet joint indices of the degrees of freedom, in pybullet order
        for j in range(client.getNumJoints(self.body)):
            info = client.getJointInfo(self.body, j)
            self.joint_index[info[1].decode()] = j
            self.link_index[info[12].decode()] = j
            if info[2] != pybullet.JOINT_FIXED:
                self.movable.append(j)
        self.arm = [self.joint_index[name] for name in ARM_JOINTS]

    def set_arm(self, q: np.ndarray) -> None:
        """Resets the arm joint angles [rad]."""
        for j, value in zip(self.arm, q, strict=True):
            self.client.resetJointState(self.body, j, float(value))

    def base_pose(self) -> np.ndarray:
        """World pose of ``base_link`` (its inertial frame is its link frame)."""
        return _pose(*self.client.getBasePositionAndOrientation(self.body))

    def link_pose(self, link: str) -> np.ndarray:
        """World pose of a URDF link frame (not its centre of mass)."""
        state = self.client.getLinkState(self.body, self.link_index[link], computeForwardKinematics=True)
        return _pose(state[4], state[5])

    def in_base(self, link: str) -> np.ndarray:
        """Pose of a URDF link frame in ``base_link``."""
        return np.linalg.inv(self.base_pose()) @ self.link_pose(link)


@pytest.fixture(scope="module")
def client() -> Iterator[BulletClient]:
    """A pybullet DIRECT client, disconnected at teardown."""
    bullet = BulletClient(connection_mode=pybullet.DIRECT)
    yield bullet
    bullet.disconnect()


@pytest.fixture(scope="module")
def robot(client: BulletClient) -> _Robot:
    """The robot loaded with a floating base at a non-trivial pose."""
    return _Robot(client)


@pytest.fixture(scope="module")
def kin() -> ArmKinematics:
    """Pinocchio arm kinematics of the robot URDF."""
    return ArmKinematics(ROBOT_URDF)


@pytest.fixture(scope="module")
def configs(kin: ArmKinematics) -> np.ndarray:
    """Random arm configurations within the joint limits, shape (N_CONFIGS, 6) [rad]."""
    rng = np.random.default_rng(0)
    return rng.uniform(kin.q_lower, kin.q_upper, size=(N_CONFIGS, 6))


def _assert_pose_close(actual: np.ndarray, expected: np.ndarray, what: str) -> None:
    np.testing.assert_allclose(actual[:3, 3], expected[:3, 3], atol=TOL, rtol=0, err_msg=f"{what} position")
    np.testing.assert_allclose(actual[:3, :3], expected[:3, :3], atol=TOL, rtol=0, err_msg=f"{what} rotation")


def test_the_dh_constants_have_one_home_in_the_robot_model() -> None:
    """The kinematics reads the robot model's DH rows, joint names and URDF; it keeps no copy of its own."""
    assert UR5E_JOINT_NAMES is ARM_JOINTS
    assert UR5E_DH.d is UR5E_DH_D and UR5E_DH.a is UR5E_DH_A and UR5E_DH.alpha is UR5E_DH_ALPHA
    assert DEFAULT_URDF is ROBOT_URDF


def test_dh_zero_configuration() -> None:
    """At q = 0 the UR5e is stretched along -x of its base with the wrist offsets along y and z."""
    pose = dh_forward_kinematics(np.zeros(6))
    d, a = UR5E_DH.d, UR5E_DH.a
    np.testing.assert_allclose(pose[:3, 3], [a[1] + a[2], -(d[3] + d[5]), d[0] - d[4]], atol=1e-12)


def test_pybullet_flange_matches_dh(robot: _Robot, configs: np.ndarray) -> None:
    for q in configs:
        robot.set_arm(q)
        flange_in_arm_base = np.linalg.inv(robot.link_pose(ARM_BASE_LINK)) @ robot.link_pose(FLANGE_LINK)
        _assert_pose_close(flange_in_arm_base, dh_forward_kinematics(q), f"flange at q={q}")


@pytest.mark.parametrize("frame", [FLANGE_LINK, TCP_LINK, CAMERA_LINK, LIDAR_LINK, ARM_BASE_LINK])
def test_pinocchio_forward_matches_pybullet(
    robot: _Robot, kin: ArmKinematics, configs: np.ndarray, frame: str
) -> None:
    for q in configs:
        robot.set_arm(q)
        _assert_pose_close(kin.forward(q, frame), robot.in_base(frame), f"{frame} at q={q}")


def test_pinocchio_forward_in_base_matches_dh(kin: ArmKinematics, configs: np.ndarray) -> None:
    for q in configs[:10]:
        _assert_pose_close(kin.forward_in_base(q, FLANGE_LINK), dh_forward_kinematics(q), "flange")


def test_pinocchio_jacobian_matches_pybullet(robot: _Robot, kin: ArmKinematics, configs: np.ndarray) -> None:
    client = robot.client
    tcp = robot.link_index[TCP_LINK]
    # The tcp link's inertial frame is its link frame, so localPosition = 0 is the tcp origin.
    assert client.getDynamicsInfo(robot.body, tcp)[3] == (0.0, 0.0, 0.0)
    # Floating base: pybullet prepends 6 base columns; the joint columns follow in pybullet's dof order and,
    # for a floating base, are expressed in the base frame (= pinocchio's LOCAL_WORLD_ALIGNED in base_link).
    columns = [6 + robot.movable.index(j) for j in robot.arm]
    zeros = [0.0] * len(robot.movable)
    rng = np.random.default_rng(1)
    for q in configs:
        robot.set_arm(q)
        # Non-zero wheel and finger positions must not change the arm Jacobian.
        for name in (*WHEEL_JOINTS, *FINGER_JOINTS):
            high = FINGER_STROKE if name in FINGER_JOINTS else math.pi
            client.resetJointState(robot.body, robot.joint_index[name], float(rng.uniform(0.0, high)))
        positions = [client.getJointState(robot.body, j)[0] for j in robot.movable]
        linear, angular = client.calculateJacobian(robot.body, tcp, [0.0, 0.0, 0.0], positions, zeros, zeros)
        jac_pb = np.vstack([np.asarray(linear)[:, columns], np.asarray(angular)[:, columns]])
        np.testing.assert_allclose(kin.jacobian(q, TCP_LINK), jac_pb, atol=TOL, rtol=0, err_msg=f"q={q}")


def test_jacobian_matches_finite_differences(kin: ArmKinematics, configs: np.ndarray) -> None:
    eps = 1e-6
    for q in configs[:5]:
        jac = kin.jacobian(q)
        pose = kin.forward(q)
        for i in range(6):
            dq = np.zeros(6)
            dq[i] = eps
            plus, minus = kin.forward(q + dq), kin.forward(q - dq)
            np.testing.assert_allclose((plus[:3, 3] - minus[:3, 3]) / (2 * eps), jac[:3, i], atol=1e-6)
            skew = (plus[:3, :3] - minus[:3, :3]) / (2 * eps) @ pose[:3, :3].T
            omega = np.array([skew[2, 1], skew[0, 2], skew[1, 0]])
            np.testing.assert_allclose(omega, jac[3:, i], atol=1e-6)


def test_manipulability(kin: ArmKinematics, configs: np.ndarray) -> None:
    q = configs[0]
    assert kin.manipulability(q) == pytest.approx(abs(np.linalg.det(kin.jacobian(q))), rel=1e-9)
    # Wrist singularity: wrist_2 = 0 aligns the wrist_1 and wrist_3 axes.
    assert kin.manipulability(np.array([0.0, -1.2, 1.5, -1.0, 0.0, 0.3])) < 1e-9
    assert kin.manipulability(np.array([0.0, -1.2, 1.5, -1.0, 1.5, 0.3])) > 1e-3


def test_limits(kin: ArmKinematics) -> None:
    np.testing.assert_allclose(kin.q_lower, -6.283185)
    np.testing.assert_allclose(kin.q_upper, 6.283185)
    np.testing.assert_allclose(kin.v_max, 3.141593)
    np.testing.assert_allclose(kin.effort_max, [150, 150, 150, 28, 28, 28])


def test_tool_frames_relative_to_flange(kin: ArmKinematics, configs: np.ndarray) -> None:
    q = configs[3]
    flange = kin.forward(q, FLANGE_LINK)
    tcp = np.linalg.inv(flange) @ kin.forward(q, TCP_LINK)
    np.testing.assert_allclose(tcp, _translation(TCP_OFFSET), atol=1e-12)
    camera = np.linalg.inv(flange) @ kin.forward(q, CAMERA_LINK)
    np.testing.assert_allclose(camera[:3, 3], CAMERA_XYZ, atol=1e-12)
    np.testing.assert_allclose(camera[:3, :3], _rpy_matrix(CAMERA_OPTICAL_RPY), atol=1e-9)
    np.testing.assert_allclose(camera[:3, 2], [0.0, 0.0, 1.0], atol=1e-9)  # looks along the tool axis


def test_fixed_frames_in_base_link(kin: ArmKinematics) -> None:
    q = np.zeros(6)
    np.testing.assert_allclose(kin.forward(q, ARM_BASE_LINK)[:3, 3], ARM_MOUNT_XYZ, atol=1e-12)
    np.testing.assert_allclose(kin.forward(q, LIDAR_LINK), _translation(LIDAR_XYZ), atol=1e-12)


def test_urdf_is_up_to_date() -> None:
    assert build_urdf().encode("utf-8") == ROBOT_URDF.read_bytes()
    assert build_urdf() == build_urdf()


def test_urdf_inertials_are_valid() -> None:
    root = ET.parse(ROBOT_URDF).getroot()
    links = root.findall("link")
    assert links
    for link in links:
        inertial = link.find("inertial")
        assert inertial is not None, link.get("name")
        assert float(inertial.find("mass").get("value")) > 0.0
        attrs = inertial.find("inertia").attrib
        inertia = np.array(
            [
                [attrs["ixx"], attrs["ixy"], attrs["ixz"]],
                [attrs["ixy"], attrs["iyy"], attrs["iyz"]],
                [attrs["ixz"], attrs["iyz"], attrs["izz"]],
            ],
            dtype=float,
        )
        moments = np.linalg.eigvalsh(inertia)
        assert moments.min() > 0.0, link.get("name")
        assert 2.0 * moments.max() <= moments.sum() + 1e-15, link.get("name")  # triangle inequality
        for geometry in link.iter("geometry"):
            assert {child.tag for child in geometry} <= {"box", "cylinder", "sphere"}
    for name in ("base_link", TCP_LINK):
        origin = root.find(f"link[@name='{name}']/inertial/origin")
        assert origin.get("xyz") == "0 0 0" and origin.get("rpy") == "0 0 0"


def test_pybullet_loads_without_messages(capfd: pytest.CaptureFixture[str]) -> None:
    bullet = BulletClient(connection_mode=pybullet.DIRECT)
    try:
        capfd.readouterr()
        body = bullet.loadURDF(str(ROBOT_URDF), useFixedBase=False, flags=pybullet.URDF_USE_INERTIA_FROM_FILE)
        out, err = capfd.readouterr()
        assert body >= 0
        assert "warn" not in (out + err).lower() and "error" not in (out + err).lower(), out + err
        names = [bullet.getJointInfo(body, j)[1].decode() for j in range(bullet.getNumJoints(body))]
        assert names[:2] == list(WHEEL_JOINTS)
        assert [n for n in names if n in ARM_JOINTS] == list(ARM_JOINTS)
        fingers = [bullet.getJointInfo(body, names.index(n)) for n in FINGER_JOINTS]
        for info in fingers:
            assert info[2] == pybullet.JOINT_PRISMATIC
            assert (info[8], info[9], info[10]) == (0.0, FINGER_STROKE, GRIPPER_FORCE_LIMIT)
    finally:
        bullet.disconnect()


def test_pinocchio_loads_with_frames(capfd: pytest.CaptureFixture[str]) -> None:
    import pinocchio as pin

    capfd.readouterr()
    model = pin.buildModelFromUrdf(str(ROBOT_URDF))
    out, err = capfd.readouterr()
    assert "warn" not in (out + err).lower() and "error" not in (out + err).lower(), out + err
    for frame in (FLANGE_LINK, TCP_LINK, CAMERA_LINK, LIDAR_LINK, ARM_BASE_LINK, "base_link"):
        assert model.existFrame(frame), frame
    assert model.nv == len(ARM_JOINTS) + len(FINGER_JOINTS) + len(WHEEL_JOINTS)
