"""The gripper in the dynamic physics: close on a desk object and lift it open-loop (groundwork for TrackGrasp).

All seven desk objects of the paper's Fig. 11 survive this open-loop grasp at the default 40 N grip, also when
the grasp point is 1 cm off in x, y and z and the gripper is turned by 0, 45 or 90 degrees. What makes it
robust (see ``mobimanip.sim``): a 1 mm contact slop (the desk's penetration recovery no longer fights the
pads' static friction, which pre-loaded a clamped object against the desk with up to 75 N), 100 solver
iterations (50 leave a residual that tips the 10 g paper cup in the grasp), a 40 N default grip instead of
110 N, rubber-like 22 mm pads (friction 1.5, spinning friction, soft contact), the two fingers coupled like
the 2F-85's linkage, and the AND collision filter (the desk's ray-cast twin no longer carries the objects).

The grasp point is the object's centre, raised for tall objects until the palm (the gripper body,
``FINGER_SIZE[2]`` above the fingertips) clears the object's top by 2 cm: with the TCP at the centre of the
20 cm stick or the 21 cm water bottle the palm would be driven 5 cm into the object's top.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mobimanip import robot_model
from mobimanip.classical.kinematics import ArmKinematics
from mobimanip.sim import SimClient
from mobimanip.sim.robot import ARM_DESK_VIEW, MobileManipulator
from mobimanip.sim.scenario import load_scenario
from mobimanip.sim.world import World

#: Tool z down, fingers opening along the base x axis (base_link frame).
TOOL_DOWN = np.column_stack([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])

#: Gap between an object's top and the palm at the nominal grasp point, m.
PALM_CLEARANCE = 0.02

OBJECTS = ("yida_bottle", "yellow_glue", "tennis_ball", "cube", "water_bottle", "stick", "paper_cup")
OFFSETS = (-0.01, 0.0, 0.01)
YAWS = (0.0, 45.0, 90.0)

_KINEMATICS: list[ArmKinematics] = []


def _kinematics() -> ArmKinematics:
    if not _KINEMATICS:
        _KINEMATICS.append(ArmKinematics())
    return _KINEMATICS[0]


def _ik(kin: ArmKinematics, position: np.ndarray, q0: np.ndarray, rotation: np.ndarray = TOOL_DOWN) -> np.ndarray:
    """Damped least squares to put the TCP at ``position`` (base_link) with the tool axes ``rotation``."""
    q = np.array(q0, float)
    for _ in range(300):
        pose = kin.forward(q, "tcp")
        r = rotation @ pose[:3, :3].T
        error = np.r_[position - pose[:3, 3], 0.5 * np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])]
        if np.linalg.norm(error) < 1e-7:
            return q
        jac = kin.jacobian(q, "tcp")
        q += np.clip(jac.T @ np.linalg.solve(jac @ jac.T + 1e-4 * np.eye(6), error), -0.2, 0.2)
    raise AssertionError(f"IK did not converge for {position}")


def _grasp(name: str, offset: tuple[float, float, float] = (0.0, 0.0, 0.0), yaw_deg: float = 0.0) -> dict:
    """Open-loop grasp of a desk object; returns how far it rose, the final finger gap and the base drift.

    IK puts the TCP (tool down, turned ``yaw_deg`` about the vertical) at the nominal grasp point plus
    ``offset`` (m, map = base_link axes); the fingers close with the default force for 1 s, then the TCP
    rises 15 cm in 1 s and holds 0.5 s. The arm is position-controlled, so it sags a few mm under gravity:
    the real grasp error is the offset plus that sag.
    """
    scenario = load_scenario()
    sim = SimClient()
    try:
        World(sim, scenario)
        robot = MobileManipulator(sim, base_model="dynamic")
        base = np.array([scenario.desk.center[0] - 0.75, scenario.desk.center[1], 0.0])
        robot.set_pose(base)
        robot.park()
        robot.set_gripper(0.085)
        robot.command_gripper(0.085)
        kin = _kinematics()
        centre = sim.base_pose(name)[0]
        top = centre[2] + next(o for o in scenario.objects if o.name == name).standing_height / 2
        point = centre.copy()
        point[2] = max(centre[2], top + PALM_CLEARANCE - robot_model.FINGER_SIZE[2])  # the palm clears the top
        target = point - base + np.asarray(offset)  # the base faces +x, so map offsets are base_link offsets
        c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
        rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ TOOL_DOWN
        grasp = _ik(kin, target, np.array(ARM_DESK_VIEW), rotation)
        lift = _ik(kin, target + np.array([0.0, 0.0, 0.15]), grasp, rotation)
        robot.set_arm(grasp)  # fingers open around the object
        sim.step(60)
        robot.command_gripper(0.0)
        sim.step(240)
        z0 = sim.base_pose(name)[0][2]
        for k in range(360):  # raise the TCP 15 cm in 1 s, then hold 0.5 s
            sim.position_control("robot", robot.arm_joints, grasp + (lift - grasp) * min(1.0, (k + 1) / 240),
                                 robot.arm_max_effort)
            sim.step()
        return {"lifted": float(sim.base_pose(name)[0][2] - z0), "opening": robot.gripper_opening(),
                "drift": float(np.hypot(*(sim.base_pose("robot")[0][:2] - base[:2])))}
    finally:
        sim.close()


def _held(result: dict) -> bool:
    """Rose more than 5 cm, still between the fingers (not squeezed through), the parked base stayed put."""
    return result["lifted"] > 0.05 and result["opening"] > 0.005 and result["drift"] < 0.002


@pytest.mark.parametrize("name", OBJECTS)
def test_gripper_closes_on_an_object_and_lifts_it_five_centimetres(name: str) -> None:
    result = _grasp(name)
    assert result["lifted"] > 0.05, f"{name} rose {result['lifted']:.3f} m"
    assert result["opening"] > 0.005  # held between the fingers, not squeezed through
    assert result["drift"] < 0.002  # the parked base stayed put


def _corners(index: int) -> list[tuple[tuple[float, float, float], float]]:
    """The 8 corners of the +-1 cm offset cube, each with one of the three yaws (cycled, shifted per object)."""
    corners = [(dx, dy, dz) for dx in (-0.01, 0.01) for dy in (-0.01, 0.01) for dz in (-0.01, 0.01)]
    return [(corner, YAWS[(k + index) % 3]) for k, corner in enumerate(corners)]


@pytest.mark.parametrize("name", OBJECTS)
def test_grasp_survives_one_centimetre_offsets_and_a_turned_gripper(name: str) -> None:
    """Representative subset of the grid: the 8 corners of the +-1 cm box, each at one of 0/45/90 degrees."""
    failed = [(offset, yaw, round(r["lifted"], 3)) for offset, yaw in _corners(OBJECTS.index(name))
              if not _held(r := _grasp(name, offset, yaw))]
    assert not failed, f"{name} dropped at (offset m, yaw deg, rise m): {failed}"


@pytest.mark.slow
@pytest.mark.parametrize("yaw", YAWS)
@pytest.mark.parametrize("name", OBJECTS)
def test_grasp_survives_the_full_offset_and_yaw_grid(name: str, yaw: float) -> None:
    """All 27 offsets in {-1, 0, 1} cm cubed at each yaw (7 x 81 grasps in all)."""
    failed = [(offset, round(r["lifted"], 3)) for offset in
              ((dx, dy, dz) for dx in OFFSETS for dy in OFFSETS for dz in OFFSETS)
              if not _held(r := _grasp(name, offset, yaw))]
    assert not failed, f"{name} at {yaw} deg dropped at (offset m, rise m): {failed}"


def test_objects_stand_still_on_the_desk() -> None:
    """Without the robot the objects stay where they were put, upright (no sliding, rocking or sinking)."""
    scenario = load_scenario()
    sim = SimClient()
    try:
        world = World(sim, scenario)
        start = {n: sim.base_pose(n)[0] for n in world.object_names}
        sim.step(480)
        for obj in scenario.objects:
            position, (x, y, _, _) = sim.base_pose(obj.name)
            tilt = math.degrees(math.acos(min(1.0, 1.0 - 2.0 * (x * x + y * y))))
            assert np.hypot(*(position[:2] - start[obj.name][:2])) < 1e-3, obj.name
            assert abs(position[2] - start[obj.name][2]) < 2e-3, obj.name  # the 1 mm contact slop at most
            assert tilt < 1.0, obj.name
    finally:
        sim.close()


def test_gripper_commands_are_validated() -> None:
    sim = SimClient()
    try:
        robot = MobileManipulator(sim, base_model="dynamic")
        with pytest.raises(ValueError, match="opening"):
            robot.command_gripper(0.2)
        with pytest.raises(ValueError, match="force"):
            robot.command_gripper(0.0, force=300.0)
        with pytest.raises(ValueError, match="speed"):
            robot.command_gripper(0.0, speed=0.5)
        with pytest.raises(ValueError, match="index 2"):
            robot.command_arm_velocities([0.0, 0.0, 9.0, 0.0, 0.0, 0.0])
    finally:
        sim.close()


def test_the_fingers_move_together_like_the_linkage() -> None:
    """One actuator, one linkage: finger motors that disagree cannot make the fingers asymmetric."""
    sim = SimClient()
    try:
        robot = MobileManipulator(sim, base_model="dynamic")
        robot.set_pose((0.0, 0.0, 0.0))
        robot.park()
        robot.set_arm(ARM_DESK_VIEW)
        robot.set_gripper(0.04)
        sim.position_control("robot", robot.finger_joints, [0.04, 0.0], [40.0, 40.0])
        sim.step(120)
        left, right = sim.joint_states("robot", robot.finger_joints)[0]
        assert abs(left - right) < 5e-4
        robot.command_gripper(0.0)
        sim.step(120)
        assert robot.gripper_opening() < 1e-3  # closed on nothing: the pads meet
    finally:
        sim.close()
