"""The gripper in the dynamic physics: close on a desk object with 110 N and lift it (groundwork for TrackGrasp).

The tennis ball, paper cup, stick and yellow glue do not yet survive this open-loop grasp (the ball squeezes out
of the flat fingers, the others tip or are crushed), and which objects do changes with small changes of friction
or mass: TrackGrasp-v0 work (issue 4) will have to make grasping robust.
"""

from __future__ import annotations

import numpy as np
import pytest

from mobimanip.classical.kinematics import ArmKinematics
from mobimanip.sim import SimClient
from mobimanip.sim.robot import ARM_DESK_VIEW, MobileManipulator
from mobimanip.sim.scenario import load_scenario
from mobimanip.sim.world import World

#: Tool z down, fingers opening along the base x axis (base_link frame).
TOOL_DOWN = np.column_stack([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def _ik(kin: ArmKinematics, position: np.ndarray, q0: np.ndarray) -> np.ndarray:
    """Damped least squares to put the TCP at ``position`` (base_link) with the tool pointing down."""
    q = np.array(q0, float)
    for _ in range(300):
        pose = kin.forward(q, "tcp")
        r = TOOL_DOWN @ pose[:3, :3].T
        error = np.r_[position - pose[:3, 3], 0.5 * np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])]
        if np.linalg.norm(error) < 1e-7:
            return q
        jac = kin.jacobian(q, "tcp")
        q += np.clip(jac.T @ np.linalg.solve(jac @ jac.T + 1e-4 * np.eye(6), error), -0.2, 0.2)
    raise AssertionError(f"IK did not converge for {position}")


@pytest.mark.parametrize("name", ["cube", "yida_bottle", "water_bottle"])
def test_gripper_closes_on_an_object_and_lifts_it_five_centimetres(name: str) -> None:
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
        kin = ArmKinematics()
        offset = sim.base_pose(name)[0] - base  # the base faces +x, so map offsets are base_link offsets
        grasp = _ik(kin, offset, np.array(ARM_DESK_VIEW))
        lift = _ik(kin, offset + np.array([0.0, 0.0, 0.15]), grasp)
        robot.set_arm(grasp)  # fingers open around the object
        sim.step(60)
        robot.command_gripper(0.0)
        sim.step(240)
        z0 = sim.base_pose(name)[0][2]
        for k in range(360):  # raise the TCP 15 cm in 1 s, then hold 0.5 s
            sim.position_control("robot", robot.arm_joints, grasp + (lift - grasp) * min(1.0, (k + 1) / 240),
                                 robot.arm_max_effort)
            sim.step()
        lifted = sim.base_pose(name)[0][2] - z0
        assert lifted > 0.05, f"{name} rose {lifted:.3f} m"
        assert robot.gripper_opening() > 0.005  # held between the fingers, not squeezed through
        assert np.hypot(*(sim.base_pose("robot")[0][:2] - base[:2])) < 0.002  # the parked base stayed put
    finally:
        sim.close()


def test_gripper_commands_are_validated() -> None:
    sim = SimClient()
    try:
        robot = MobileManipulator(sim, base_model="dynamic")
        with pytest.raises(ValueError, match="opening"):
            robot.command_gripper(0.2)
        with pytest.raises(ValueError, match="index 2"):
            robot.command_arm_velocities([0.0, 0.0, 9.0, 0.0, 0.0, 0.0])
    finally:
        sim.close()
