"""MobilePick-v0 and the ``mobile-pick`` state machine: the two worlds' hand-over, the stage outcomes, the operator's
retries and time limit, replaceable stages, and bad input."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import mobimanip  # noqa: F401  (registers the envs)
from mobimanip import policies
from mobimanip.envs import mobile_pick
from mobimanip.envs.mobile_pick import STAGES, MobilePickEnv
from mobimanip.policies.mobile_pick import MobilePickParams, MobilePickPolicy
from mobimanip.training.evaluate import run_episode


@pytest.fixture(scope="module")
def env():
    env = gym.make("mobimanip/MobilePick-v0")
    yield env
    env.close()


def _park_action(env: gym.Env, park: float) -> np.ndarray:
    action = np.zeros(env.action_space.shape, np.float32)
    action[-1] = park
    action[-2] = 1.0  # gripper open
    return action


def _teleport_to(env: gym.Env, pose: np.ndarray) -> None:
    """Put the lobby's robot at ``pose`` (world frame), as a docking would have."""
    env.unwrapped.base_world.robot.set_pose(np.asarray(pose, float))


def test_the_observation_is_the_union_of_the_stages_and_says_which_world_acts(env) -> None:
    obs, info = env.reset(seed=3)
    for key in ("lidar", "reflectors", "reflector_mask", "odometry", "goal", "start_prior", "target", "joint_pos",
                "joint_vel", "gripper", "detection", "parked"):
        assert key in obs
    assert obs["parked"][0] == 0.0 and not obs["detection"][5]  # driving: the arm sees nothing yet
    assert set(STAGES) <= set(info) and not any(info[s] for s in STAGES)
    u = env.unwrapped
    # goal: pre_dock_distance before the docking target, facing the same way (the desk)
    np.testing.assert_allclose(obs["target"][:2] - obs["goal"][:2], [u.config.task.pre_dock_distance, 0.0],
                               atol=1e-5)
    assert env.action_space.shape == (10,)


def test_a_park_far_from_the_docking_target_is_refused_and_the_base_keeps_driving(env) -> None:
    env.reset(seed=3)
    obs, reward, _, _, info = env.step(_park_action(env, 1.0))
    assert info["park_refused"] and not info["parked"] and obs["parked"][0] == 0.0
    assert info["park_attempts"] == 1 and not info["localization"] and reward == 0.0


def test_a_park_at_the_docking_target_hands_the_true_pose_to_the_desk_world_and_unpark_stows_the_arm(env) -> None:
    env.reset(seed=3)
    u = env.unwrapped
    docked = u.dock_target + np.array([0.02, -0.01, 0.03])  # 2.2 cm and 1.7 degrees off: inside 5 cm and 5 deg
    _teleport_to(env, docked)
    obs, reward, _, _, info = env.step(_park_action(env, 1.0))
    assert info["parked"] and info["localization"] and info["navigation"] and reward == mobile_pick.PARK_BONUS
    np.testing.assert_allclose(u.arm_world.base_pose, docked)  # the arm starts where the base stopped
    assert info["docking_position_error"] == pytest.approx(np.hypot(0.02, 0.01))
    assert obs["detection"][5] == 1.0 and info["detection"]  # the named object is in the desk view
    assert info["target"] == u.arm_world.target_name
    # while parked, the twist does not move the base, the arm does move
    q0 = obs["joint_pos"].copy()
    action = _park_action(env, 0.0)
    action[0] = 0.5
    action[2 + 2] = 0.05  # TCP up
    for _ in range(5):
        obs, _, _, _, info = env.step(action)
    np.testing.assert_allclose(info["true_pose"], docked)
    assert np.abs(obs["joint_pos"] - q0).max() > 1e-3
    assert info["time"] == pytest.approx(5 * 0.05 + info["localization_time"], abs=1e-9)
    obs, reward, _, _, info = env.step(_park_action(env, -1.0))
    assert not info["parked"] and obs["parked"][0] == 0.0 and not obs["detection"][5]
    np.testing.assert_array_equal(obs["joint_pos"], u._stowed["joint_pos"])
    back_off = _park_action(env, 0.0)
    back_off[0] = -0.2
    for _ in range(4):  # driving again: the docking errors stay the last accepted park's
        obs, _, _, _, info = env.step(back_off)
    assert info["position_error"] > 0.05 and info["docking_position_error"] == pytest.approx(np.hypot(0.02, 0.01))


def test_target_object_names_the_object_and_a_missing_one_is_a_clear_error(env) -> None:
    _, info = env.reset(seed=3, options={"target_object": "tennis_ball"})
    assert info["target"] == "tennis_ball"
    with pytest.raises(ValueError, match=r"target_object.*yida_bottle.*got 'teapot'"):
        env.reset(seed=3, options={"target_object": "teapot"})
    with pytest.raises(ValueError, match=r"unknown options \['colour'\]"):
        env.reset(seed=3, options={"colour": "red"})
    with pytest.raises(ValueError, match=r"target must be one of .*'teapot'"):
        MobilePickEnv(target="teapot")


def test_bad_keywords_name_the_world_they_belong_to() -> None:
    with pytest.raises(ValueError, match=r"ApproachEnv: unknown keyword argument 'num_peple'"):
        MobilePickEnv(base_world={"num_peple": 2})
    with pytest.raises(ValueError, match=r"TrackGraspEnv: .*lighting"):
        MobilePickEnv(lighting="moonlight")
    with pytest.raises(ValueError, match=r"MobilePickEnv: unknown keyword argument 'time_limt'"):
        MobilePickEnv(time_limt=10.0)
    with pytest.raises(ValueError, match=r"without \['goal'\]"):
        MobilePickEnv(base_world={"goal": (0.0, 0.0, 0.0)})


def test_the_stage_views_build_the_stage_policies_by_their_stage_env_ids(env) -> None:
    u = env.unwrapped
    assert u.stage_env("navigation").spec.id == "mobimanip/Approach-v0"
    assert u.stage_env("docking").spec.id == "mobimanip/Localization-v0"
    assert u.stage_env("grasp").spec.id == "mobimanip/TrackGrasp-v0"
    wrong = r"grasp stage \(mobimanip/TrackGrasp-v0\): policy 'navigator' is for mobimanip/Approach"
    with pytest.raises(ValueError, match=wrong):
        policies.make("mobile-pick", env, grasp="navigator")
    with pytest.raises(ValueError, match=r"stage must be one of"):
        u.stage_env("dance")
    with pytest.raises(TypeError, match="only builds policies"):
        u.stage_env("grasp").step(np.zeros(7))


def test_the_time_limit_ends_the_operators_attempt_in_give_up(env) -> None:
    policy = MobilePickPolicy(env, MobilePickParams(time_limit=2.0))
    record = run_episode(gym.wrappers.TimeLimit(env.unwrapped, max_episode_steps=40), policy, seed=5)
    state = policy.episode_state()
    assert state.phase == "give_up" and "2 s are up" in state.reason
    assert not record["is_success"] and record["time"] == pytest.approx(40 * 0.125)


def test_refused_parks_are_retried_by_backing_off_and_docking_again_then_given_up(env, monkeypatch) -> None:
    """Every park is refused (a tolerance no docking meets): the state machine backs off and docks again,
    max_docks times, then gives up; the base never parks and nothing collides."""
    monkeypatch.setattr(mobile_pick, "BASE_POSE_TOLERANCE", (1e-6, 1e-6))
    policy = MobilePickPolicy(env, MobilePickParams(max_docks=2))
    record = run_episode(env, policy, seed=2)
    phases = [phase for _, phase in policy.episode_state().history]
    assert phases[:4] == ["navigate", "dock", "approach", "park"]
    assert phases.count("dock") == 2 and phases.count("back_off") == 2 and phases[-1] == "give_up"
    assert record["park_attempts"] == 2 and not record["localization"] and record["collision"] == "none"
    assert record["navigation"] and record["truncated"]


def test_a_grasp_that_times_out_restarts_the_arm_then_gives_up(env) -> None:
    policy = MobilePickPolicy(env, MobilePickParams(grasp_timeout=0.3, max_grasps=2))
    env.reset(seed=3)
    u = env.unwrapped
    obs, *_ = env.step(np.zeros(10, np.float32))
    _teleport_to(env, u.dock_target)
    policy.reset()
    state = policy.new_state()
    state.phase = "park"  # as if docking had just ended at the target
    phases = []
    for _ in range(40):
        action = policy.act(obs, state)
        obs, _, _, _, info = env.step(action)
        if not phases or phases[-1] != state.phase:
            phases.append(state.phase)
        if state.phase == "give_up":
            break
    assert phases[:2] == ["park", "grasp"] or phases[:3] == ["park", "search", "grasp"]
    assert "unpark" in phases and phases.count("grasp") == 2 and phases[-1] == "give_up"
    assert info["park_attempts"] == 2 and info["detection"] and not info["grasp"]


def test_mobile_pick_does_the_whole_task_on_a_seed_with_every_stage_timed(env) -> None:
    policy = policies.make("mobile-pick", env)
    record = run_episode(env, policy, seed=100)
    assert record["is_success"], record
    times = [record[f"{s}_time"] for s in STAGES]
    assert all(record[s] for s in STAGES) and times == sorted(times) and 0 < times[0] < times[-1] == record["time"]
    assert record["docking_position_error"] < 0.011  # the paper's 1.1 cm docking
    assert [p for _, p in policy.episode_state().history] == ["navigate", "dock", "approach", "park", "search",
                                                               "grasp"]


def test_a_stage_is_replaced_by_name_the_state_servo_grasp_after_classical_navigation() -> None:
    env = gym.make("mobimanip/MobilePick-v0", obs_mode="state", target="tennis_ball")
    try:
        policy = policies.make("mobile-pick", env, grasp="state-servo")
        assert type(policy.stage_policies["grasp"]).__name__ == "StateServoPolicy"
        record = run_episode(env, policy, seed=101)
        assert record["is_success"] and record["target"] == "tennis_ball"
    finally:
        env.close()


def test_close_closes_both_worlds_and_is_safe_twice() -> None:
    import pybullet

    def connected() -> int:
        return sum(pybullet.getConnectionInfo(physicsClientId=c)["isConnected"] for c in range(256))

    before = connected()
    env = MobilePickEnv()
    assert connected() == before + 2  # the lobby and the desk
    env.close()
    env.close()
    assert connected() == before and env.base_world is None and env.arm_world is None


def test_mobile_pick_through_the_sim_backend_runs_the_episode_of_the_env(env) -> None:
    """``mobimanip run --backend sim``: the policy is built from the backend's stage views and its commands pass the
    safety filter, which ramps the base twist under the acceleration limits (the docking controller's steps are
    ramped: the run differs from the bare env's by a few steps), to the same outcome; the reported time is the
    episode's clock, not steps x 0.125 s."""
    from mobimanip.training.run_robot import run_policy

    direct = run_episode(env, policies.make("mobile-pick", env), seed=3)
    [record] = run_policy("mobimanip/MobilePick-v0", "mobile-pick", "sim", seed=3, progress=False)
    assert record["is_success"] == direct["is_success"] is True
    assert abs(record["steps"] - direct["length"]) < 0.05 * direct["length"]
    assert record["seconds"] < 0.125 * record["steps"] - 1.0  # parked steps are 0.05 s


def test_the_table4_analogue_counts_each_stage_among_the_runs_that_reached_it() -> None:
    """The paper's yida row read as conditional rates: 17 of 20 navigated (0.85), 15 of those detected (0.88), 14 of
    those grasped (0.93), 14 of 20 overall (0.70); a docking collision fails docking, not detection."""
    from mobimanip.training.reproduce_pick import PAPER_TABLE4, markdown, stage_rates

    def episode(nav: bool, dock: bool, det: bool, grasp: bool, collision: str = "none") -> dict:
        return {"navigation": nav, "localization": dock, "detection": det, "grasp": grasp, "is_success": grasp,
                "collision": collision, "time": 50.0, "docking_position_error": 0.003, "truncated": False}

    runs = ([episode(True, True, True, True)] * 14 + [episode(True, True, True, False)]
            + [episode(True, True, False, False)] * 2 + [episode(False, False, False, False, "person")] * 3)
    row = stage_rates(runs)
    assert [(row[s]["wins"], row[s]["n"]) for s in ("navigation", "docking", "detection", "grasping")] == [
        (17, 20), (17, 17), (15, 17), (14, 15)]
    assert row["overall"]["rate"] == pytest.approx(0.70) and row["failures"]["collision"] == 3
    assert row["navigation"]["rate"] == PAPER_TABLE4["yida_bottle"]["navigation"]
    assert round(row["detection"]["rate"], 2) == PAPER_TABLE4["yida_bottle"]["detection"]
    assert round(row["grasping"]["rate"], 2) == PAPER_TABLE4["yida_bottle"]["grasping"]
    docked_into_desk = stage_rates([episode(True, False, False, False, "static")])
    assert docked_into_desk["docking"]["wins"] == 0 and docked_into_desk["detection"]["n"] == 0
    assert "0.70 [" in markdown({"yida_bottle": row}, list(range(100, 120))) and "(paper 0.70)" in markdown(
        {"yida_bottle": row}, list(range(100, 120)))
