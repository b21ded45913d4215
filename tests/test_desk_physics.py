"""TrackGrasp's desk solver shortcuts (``DeskPhysicsConfig``): off in v0, on in v1, and what each one keeps."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import mobimanip  # noqa: F401
from mobimanip.envs.config import ConfigError
from mobimanip.envs.track_grasp import TrackGraspEnv


def _idle(env: TrackGraspEnv) -> list[str]:
    return [name for name in env.world.object_names if name != env.target_name]


def test_v0_keeps_them_off_and_v1_turns_them_on() -> None:
    v0 = gym.make("mobimanip/TrackGrasp-v0", obs_mode="state")
    v1 = gym.make("mobimanip/TrackGrasp-v1", obs_mode="state")
    try:
        assert v0.unwrapped.config.physics.sleep_idle_objects is False
        assert v0.unwrapped.config.physics.parked_wheel_contacts is True
        assert v0.unwrapped.robot.fixed_base is False
        assert v1.unwrapped.config.physics.sleep_idle_objects is True
        assert v1.unwrapped.config.physics.parked_wheel_contacts is False
        assert v1.unwrapped.robot.fixed_base is True
    finally:
        v0.close()
        v1.close()


def _push_target_into(env: TrackGraspEnv, victim: str, speed: float = 0.3) -> None:
    """Drive the target at ``speed`` m/s along the line to ``victim`` until it has gone 5 cm past where it stood."""
    sim = env.sim
    at, start = sim.base_pose(victim)[0], sim.base_pose(env.target_name)[0]
    distance = float(np.linalg.norm(at[:2] - start[:2]))
    direction = (at[:2] - start[:2]) / distance
    for _ in range(int((distance + 0.05) / speed / sim.time_step)):
        sim.set_base_velocity(env.target_name, (*(speed * direction), 0.0), (0.0, 0.0, 0.0))
        sim.step()


def _world_trace(env: TrackGraspEnv, seed: int, steps: int = 30) -> list[bytes]:
    """Every object's pose after each of ``steps`` seeded random steps of an episode with the cube as target."""
    env.reset(seed=seed, options={"target": "cube"})
    env.action_space.seed(seed)
    trace = []
    for _ in range(steps):
        env.step(env.action_space.sample())
        trace.append(b"".join(np.r_[env.sim.base_pose(name)].tobytes() for name in env.world.object_names))
    return trace


@pytest.mark.parametrize("episode", ["first", "later"])
def test_a_sleeping_object_stays_put_until_the_target_runs_into_it(episode: str) -> None:
    env = TrackGraspEnv(obs_mode="state", sleep_idle_objects=True, object_speed=0.0)
    try:
        if episode == "later":
            env.reset(seed=2)
        env.reset(seed=3)
        sim = env.sim
        idle = _idle(env)
        before = {name: sim.base_pose(name)[0].copy() for name in idle}
        for _ in range(10):
            env.step(np.zeros(7, np.float32))
        for name in idle:  # asleep: not even the solver's resting jitter moves them
            np.testing.assert_array_equal(sim.base_pose(name)[0], before[name])
        victim = idle[0]
        _push_target_into(env, victim)  # the contact wakes it and the push moves it
        assert np.linalg.norm(sim.base_pose(victim)[0][:2] - before[victim][:2]) > 0.01
    finally:
        env.close()


def test_an_episode_is_the_same_whatever_the_ones_before_it_woke() -> None:
    fresh = TrackGraspEnv(obs_mode="state", sleep_idle_objects=True)
    used = TrackGraspEnv(obs_mode="state", sleep_idle_objects=True)
    try:
        expected = _world_trace(fresh, 7)
        assert _world_trace(fresh, 7) == expected  # its first episode and a later one alike
        for seed, target, victim in ((1, "yida_bottle", "cube"), (2, "stick", "tennis_ball"), (3, "cube", "paper_cup")):
            used.reset(seed=seed, options={"target": target})
            moved_from = used.sim.base_pose(victim)[0].copy()
            _push_target_into(used, victim)  # the victim woken and pushed away
            assert np.linalg.norm(used.sim.base_pose(victim)[0][:2] - moved_from[:2]) > 0.005
            assert _world_trace(used, 7) == expected
    finally:
        fresh.close()
        used.close()


def test_a_base_on_its_stand_has_no_floor_contacts_and_stays_where_it_is_parked() -> None:
    on_wheels = TrackGraspEnv(obs_mode="state")
    on_stand = TrackGraspEnv(obs_mode="state", parked_wheel_contacts=False)
    try:
        for env in (on_wheels, on_stand):
            env.reset(seed=1)
            for _ in range(20):
                env.step(env.action_space.sample())
        assert on_wheels.sim.contact_count("robot", "floor") > 0
        assert on_stand.sim.contact_count("robot", "floor") == 0
        pose = on_stand.sim.base_pose("robot")[0]
        np.testing.assert_allclose(pose[:2], on_stand.nominal_base_pose[:2], atol=1e-4)
    finally:
        on_wheels.close()
        on_stand.close()


def test_a_rigid_parked_base_holds_the_arm_as_the_weld_does() -> None:
    """The same Jacobian; the base does not move at all while the arm flails; a ``base_pose`` option still parks
    it there; and the same servo moves the TCP the same way to within the weld's compliance."""
    welded = TrackGraspEnv(obs_mode="state", rigid_parked_base=False)
    rigid = TrackGraspEnv(obs_mode="state", rigid_parked_base=True)
    try:
        for env in (welded, rigid):
            env.reset(seed=3)
        np.testing.assert_array_equal(rigid.robot.tcp_jacobian(), welded.robot.tcp_jacobian())
        with pytest.raises(LookupError):
            rigid.sim.fixed_base_constraint("robot")
        start = rigid.sim.base_pose("robot")
        tcp = {}
        twist = np.array([0.05, -0.03, 0.04, 0.0, 0.0, 0.2, 1.0], np.float32)  # a steady TCP twist, gripper open
        for name, env in (("welded", welded), ("rigid", rigid)):
            for _ in range(20):
                env.step(twist)
            tcp[name] = env.robot.link_pose("tcp")[0]
        np.testing.assert_array_equal(rigid.sim.base_pose("robot")[0], start[0])
        np.testing.assert_array_equal(rigid.sim.base_pose("robot")[1], start[1])
        np.testing.assert_allclose(tcp["rigid"], tcp["welded"], atol=2e-3)  # 1 s of motion: within 2 mm
        pose = rigid.nominal_base_pose + np.array([0.02, -0.01, 0.03])
        rigid.reset(seed=4, options={"base_pose": pose})
        x, y, _ = rigid.sim.base_pose("robot")[0]
        np.testing.assert_allclose((x, y), pose[:2], atol=1e-9)
    finally:
        welded.close()
        rigid.close()


def test_the_driven_base_of_base_arm_refuses_a_rigid_one() -> None:
    from mobimanip.envs.multi.base_arm import MobileTrackGraspEnv

    with pytest.raises(ValueError, match="rigid_parked_base"):
        MobileTrackGraspEnv(obs_mode="state", rigid_parked_base=True)
    env = MobileTrackGraspEnv(obs_mode="state", realism="paper")  # the preset's rigid base gives way
    try:
        assert env.robot.fixed_base is False
    finally:
        env.close()


def test_the_switches_take_booleans_only() -> None:
    with pytest.raises((ConfigError, ValueError), match="sleep_idle_objects"):
        TrackGraspEnv(obs_mode="state", sleep_idle_objects="yes")
    with pytest.raises((ConfigError, ValueError), match="rigid_parked_base"):
        TrackGraspEnv(obs_mode="state", rigid_parked_base=1)
