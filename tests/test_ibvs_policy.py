"""The ``ibvs`` and ``ibvs-predictive`` reference policies on TrackGrasp-v0 (paper Sec. 3.2.2)."""

from __future__ import annotations

from itertools import pairwise

import gymnasium as gym
import numpy as np
import pytest
from scipy.stats import binom, binomtest

import mobimanip  # noqa: F401
from mobimanip import policies
from mobimanip.classical.ibvs import IBVSController, pointing_down
from mobimanip.geometry import back_project
from mobimanip.policies.ibvs import PHASES, TRANSITIONS, GraspParams, IBVSGraspPolicy
from mobimanip.protocol import seed_block, test_seeds
from mobimanip.training.evaluate import run_episode

ENV_ID = "mobimanip/TrackGrasp-v0"


@pytest.fixture(scope="module")
def env():
    env = gym.make("mobimanip/TrackGrasp-v0", obs_mode="detection", control="joint_velocity", object_speed=0.0,
                   target="cube")
    yield env
    env.close()


def test_needs_the_detection_observation() -> None:
    env = gym.make("mobimanip/TrackGrasp-v0", obs_mode="state")
    try:
        with pytest.raises(ValueError, match="detection"):
            policies.make("ibvs", env)
    finally:
        env.close()


def test_nan_in_a_detection_raises_a_clear_error(env) -> None:
    policy = policies.make("ibvs", env)
    obs, _ = env.reset(seed=0)
    obs["detection"] = obs["detection"].copy()
    obs["detection"][4] = np.nan
    with pytest.raises(ValueError, match="NaN or inf at index 4"):
        policy.predict(obs)


def test_top_centre_moves_the_box_centre_to_the_far_end_of_a_tall_box(env) -> None:
    policy = policies.make("ibvs", env)
    cx, cy = policy.camera.K[0, 2], policy.camera.K[1, 2]
    # A box 20 px wide and 40 px high below the principal point: the top face is its lowest 20 px.
    np.testing.assert_allclose(policy.top_centre(np.array([cx, cy + 30, 20, 40])), [cx, cy + 40])
    np.testing.assert_allclose(policy.top_centre(np.array([cx, cy - 30, 20, 40])), [cx, cy - 40])
    # Right of the centre and wide: shifted right. A square box is left alone.
    np.testing.assert_allclose(policy.top_centre(np.array([cx + 30, cy, 40, 20])), [cx + 40, cy])
    np.testing.assert_allclose(policy.top_centre(np.array([cx + 5, cy + 30, 20, 20])), [cx + 5, cy + 30])


def test_the_paper_policy_stops_and_waits_while_the_target_is_lost(env) -> None:
    policy = policies.make("ibvs", env)
    obs, _ = env.reset(seed=0)
    obs["detection"] = np.zeros(6, np.float32)
    action, _ = policy.predict(obs, episode_start=np.array([True]))
    np.testing.assert_array_equal(action[:6], 0.0)
    assert action[6] == 1.0  # gripper open


def test_pointing_down_turns_the_optical_axis_vertical_and_keeps_the_heading() -> None:
    tilt = 0.25
    R = np.array([[0.0, -np.cos(tilt), np.sin(tilt)], [-1.0, 0.0, 0.0], [0.0, -np.sin(tilt), -np.cos(tilt)]])
    R = R[:, [1, 0, 2]] * np.array([1, 1, 1])  # any rotation matrix with a tilted z column
    R[:, 1] = np.cross(R[:, 2], R[:, 0])
    down = pointing_down(R)
    np.testing.assert_allclose(down[:, 2], [0.0, 0.0, -1.0], atol=1e-12)
    np.testing.assert_allclose(down @ down.T, np.eye(3), atol=1e-12)
    assert np.degrees(np.arccos(np.clip(np.dot(down[:, 0], R[:, 0]), -1, 1))) < 15.0


def test_ee_twist_control_outputs_the_tcp_twist_of_its_joint_velocities() -> None:
    """Both control modes command the same motion: the TCP twist is ``J q_dot`` up to a uniform scale."""
    env = gym.make("mobimanip/TrackGrasp-v0", obs_mode="detection", control="ee_twist", object_speed=0.0,
                   target="cube")
    joint_env = gym.make("mobimanip/TrackGrasp-v0", obs_mode="detection", control="joint_velocity",
                         object_speed=0.0, target="cube")
    try:
        twist_policy, joint_policy = policies.make("ibvs", env), policies.make("ibvs", joint_env)
        obs, _ = env.reset(seed=3)
        twist, _ = twist_policy.predict(obs, episode_start=np.array([True]))
        q_dot, _ = joint_policy.predict(obs, episode_start=np.array([True]))
        J = twist_policy.kinematics.jacobian(obs["joint_pos"].astype(float), "tcp")
        expected = J @ q_dot[:6]
        # The same motion, each scaled as a whole into its own action box (the direction is kept).
        cosine = twist[:6] @ expected / (np.linalg.norm(twist[:6]) * np.linalg.norm(expected))
        assert cosine > 1 - 1e-5
        assert env.action_space.contains(twist) and joint_env.action_space.contains(q_dot)
    finally:
        env.close()
        joint_env.close()


def test_the_approach_stops_above_the_depth_where_a_large_box_would_reach_the_border(env) -> None:
    """A box cut by the image border has a biased centre (2 cm at the grasp, measured), so the approach keeps
    large objects whole in the view and small ones go down to ``approach_depth``."""
    policy = policies.make("ibvs", env)
    p, K, H = policy.params, policy.camera.K, policy.camera.height
    desired = np.array([K[0, 2], K[1, 2] + 30.0])  # the TCP offset puts the target 30 px below the centre
    small = policy._lowest_depth(np.array([64, 94, 10, 10, 0.3, 1.0]), desired, 0.3)
    assert small == pytest.approx(p.approach_depth)
    row = np.array([64, 94, 40, 40, 0.3, 1.0])  # 40 px high: its lower edge is 114 px of 128 now
    floor = policy._lowest_depth(row, desired, 0.3)
    assert floor > p.approach_depth
    # At the floor, the box scaled by 0.3 / floor ends exactly border_px inside the image.
    scale = 0.3 / floor
    assert K[1, 2] + (30.0 + 20.0) * scale == pytest.approx(H - p.border_px)


def test_the_paper_policy_holds_the_seen_velocity_not_its_own_converging_command(env) -> None:
    """Through the blind plunge the plain law holds the target's velocity fitted to where it saw it, which is
    zero for a target standing still however hard the servo is still correcting (its command is not)."""
    policy = policies.make("ibvs", env)
    state = policy.new_state()
    T_bc = np.eye(4)
    T_bc[:3, :3] = np.diag([1.0, -1.0, -1.0])  # optical axis straight down
    T_bc[:3, 3] = [0.5, 0.0, 1.0]
    K = policy.camera.K
    for _ in range(25):
        state.clock += policy.dt
        # The camera moves 5 cm/s in x while the target stands still at (0.52, 0.01, 0.7) in base_link.
        T_bc[0, 3] = 0.5 + 0.05 * state.clock
        in_cam = T_bc[:3, :3].T @ (np.array([0.52, 0.01, 0.7]) - T_bc[:3, 3])
        pixel = K[:2, :2] @ (in_cam[:2] / in_cam[2]) + K[:2, 2]
        policy._remember_motion(state, T_bc, pixel, float(in_cam[2]), np.zeros(3))
    np.testing.assert_allclose(state.hold_velocity, 0.0, atol=1e-9)
    # A target moving at (0.1, -0.05) m/s is fitted exactly.
    state = policy.new_state()
    for _ in range(25):
        state.clock += policy.dt
        target = np.array([0.52 + 0.1 * state.clock, 0.01 - 0.05 * state.clock, 0.7])
        in_cam = T_bc[:3, :3].T @ (target - T_bc[:3, 3])
        pixel = K[:2, :2] @ (in_cam[:2] / in_cam[2]) + K[:2, 2]
        policy._remember_motion(state, T_bc, pixel, float(in_cam[2]), np.zeros(3))
    np.testing.assert_allclose(state.hold_velocity, [0.1, -0.05, 0.0], atol=1e-9)


def test_the_desired_point_lies_straight_below_the_tcp(env) -> None:
    """The desired point back-projects to the point under the TCP at the seen point's height, also with the
    optical axis still tilted (the desk view, about 14 deg)."""
    policy = policies.make("ibvs", env)
    obs, _ = env.reset(seed=0)
    q = obs["joint_pos"].astype(float)
    T_bc = policy.kinematics.forward(q, policy.camera.frame_id)
    depth = 0.25
    desired = policy._desired_point(q, T_bc, np.array([70.0, 90.0]), depth)
    seen = policy._target_in_base(T_bc, np.array([70.0, 90.0]), depth)
    direction = T_bc[:3, :3] @ back_project(desired, 1.0, policy.camera.K)  # the ray through the desired point
    point = T_bc[:3, 3] + direction * (seen[2] - T_bc[2, 3]) / direction[2]  # the ray at the seen height
    np.testing.assert_allclose(point[:2], policy.kinematics.forward(q, "tcp")[:2, 3], atol=1e-9)


# -- the phase table, through predict ------------------------------------------------------------------
def _transitions(phases: list[str]) -> set[tuple[str, str]]:
    """The phase changes ``(from, to)`` in a per-step phase log."""
    return {(a, b) for a, b in pairwise(phases) if a != b}


ALLOWED = {(phase, target) for phase, targets in TRANSITIONS.items() for target in targets}


def test_the_phase_table_has_a_handler_for_every_phase_and_reaches_them_all() -> None:
    assert tuple(TRANSITIONS) == PHASES
    reached, frontier = {"track"}, ["track"]
    while frontier:
        for target in TRANSITIONS[frontier.pop()]:
            assert target in PHASES
            if target not in reached:
                reached.add(target)
                frontier.append(target)
    assert reached == set(PHASES)


@pytest.fixture(scope="module")
def standing_grasp(env) -> dict:
    """One ``ibvs`` episode on the standing cube, from the reset until the policy holds the cube up: every
    observation it got, and the step at which each phase began (observation ``i`` is step ``i``'s)."""
    policy = policies.make("ibvs", env)
    obs, _ = env.reset(seed=0)
    observations, starts = [obs], {"track": 0}
    for step in range(200):
        action, _ = policy.predict(obs, episode_start=np.array([step == 0]))
        starts.setdefault(policy.phase(), step + 1)
        obs, *_ = env.step(action)
        observations.append(obs)
        if policy.phase() == "hold":
            break
    return {"observations": observations, "starts": starts, "history": policy.tracking_history()}


def _replay(policy: IBVSGraspPolicy, observations: list[dict]) -> None:
    """Feed ``observations`` as one episode from its start."""
    for i, obs in enumerate(observations):
        policy.predict(obs, episode_start=np.array([i == 0]))


def _feed_until_the_phase_changes(policy: IBVSGraspPolicy, obs: dict, limit: int = 200) -> tuple[int, list]:
    """Feed ``obs`` until the policy hands over to another phase; the steps it took and the actions."""
    phase, actions = policy.phase(), []
    while policy.phase() == phase and len(actions) < limit:
        actions.append(policy.predict(obs)[0])
    return len(actions), actions


def test_a_standing_cube_is_tracked_approached_plunged_to_closed_on_lifted_and_held(standing_grasp) -> None:
    starts, history = standing_grasp["starts"], standing_grasp["history"]
    assert list(starts) == ["track", "approach", "plunge", "close", "lift", "hold"]
    assert list(starts.values()) == sorted(starts.values())
    phases = history["phase"]
    assert len(phases) == len(standing_grasp["observations"]) - 1  # one entry per step taken
    assert _transitions(phases) <= ALLOWED
    # The servo log has the track and approach steps with a detection (the detector misses 5 % of frames);
    # the last ``align_steps`` of them, settled over the cube, started the plunge.
    params = GraspParams()
    assert 0.8 * starts["plunge"] <= len(history["error_px"]) <= starts["plunge"]
    assert max(history["error_px"][-params.align_steps:]) < params.plunge_px


@pytest.mark.parametrize("in_sight", [False, True])
def test_a_missed_grasp_backs_off_then_tracks_or_searches_from_the_first_view(env, standing_grasp,
                                                                                 in_sight: bool) -> None:
    """Fingers that close on nothing (the gap below ``min_grip_gap``) open and back off along the optical axis;
    with the target in view from half-way up the policy tracks again, else it searches for it from the first
    view: the joints move straight back there, and tracking resumes when the target is seen or they arrive."""
    policy = policies.make("ibvs", env)
    p, observations, starts = policy.params, standing_grasp["observations"], standing_grasp["starts"]
    _replay(policy, observations[:starts["close"]])
    assert policy.phase() == "close"
    empty = {**observations[starts["close"]], "gripper": np.zeros(1, np.float32)}
    steps, actions = _feed_until_the_phase_changes(policy, empty)
    assert policy.phase() == "retreat"
    assert abs(steps - p.close_time / policy.dt) <= 1 and all(a[6] == -1.0 for a in actions)  # closed meanwhile
    seen = observations[starts["approach"]]["detection"]
    assert seen[5] == 1.0
    view = {**empty, "detection": seen if in_sight else np.zeros(6, np.float32)}
    steps, actions = _feed_until_the_phase_changes(policy, view)
    all_the_way = p.retreat_distance / (p.approach_speed * policy.dt)
    assert all(a[6] == 1.0 and np.any(a[:6] != 0.0) for a in actions)  # open, moving
    if in_sight:
        assert policy.phase() == "track" and abs(steps - all_the_way / 2) <= 1
        return
    assert policy.phase() == "search" and abs(steps - all_the_way) <= 1
    home = observations[0]["joint_pos"].astype(float)
    off = np.array([0.2, -0.1, 0.0, 0.0, 0.1, 0.0])
    moved = {**view, "joint_pos": (home + off).astype(np.float32)}
    action, _ = policy.predict(moved)
    assert policy.phase() == "search" and action[6] == 1.0
    np.testing.assert_allclose(action[:6] / np.linalg.norm(action[:6]), -off / np.linalg.norm(off), atol=1e-6)
    policy.predict({**view, "joint_pos": home.astype(np.float32)})  # back at the first view: track (and wait)
    assert policy.phase() == "track"


def test_search_tracks_at_once_when_the_target_comes_into_view(env, standing_grasp) -> None:
    policy = policies.make("ibvs", env)
    observations, starts = standing_grasp["observations"], standing_grasp["starts"]
    _replay(policy, observations[:starts["close"]])
    lost = {**observations[starts["close"]], "gripper": np.zeros(1, np.float32), "detection": np.zeros(6, np.float32)}
    _feed_until_the_phase_changes(policy, lost)
    _feed_until_the_phase_changes(policy, lost)
    assert policy.phase() == "search"
    off = np.array([0.2, -0.1, 0.0, 0.0, 0.1, 0.0])
    policy.predict({**lost, "joint_pos": (observations[0]["joint_pos"] + off).astype(np.float32),
                    "detection": observations[starts["approach"]]["detection"]})
    assert policy.phase() == "track"


def test_a_hold_that_does_not_end_the_episode_is_retried(env, standing_grasp) -> None:
    """TrackGrasp-v0 ends the episode after the target was held up for 1 s; holding on past ``hold_timeout``
    means the fingers hold something else, so the policy lets go and tries again."""
    policy = policies.make("ibvs", env)
    observations, starts = standing_grasp["observations"], standing_grasp["starts"]
    _replay(policy, observations[:starts["hold"]])
    assert policy.phase() == "hold"
    held = observations[starts["hold"]]
    assert held["gripper"][0] > policy.params.min_grip_gap  # the cube between the fingers
    steps, actions = _feed_until_the_phase_changes(policy, held)
    assert policy.phase() == "retreat"
    assert abs(steps - policy.params.hold_timeout / policy.dt) <= 1
    assert all(np.all(a[:6] == 0.0) and a[6] == -1.0 for a in actions)  # still, closed


def test_a_dropped_target_is_retried_at_once(env, standing_grasp) -> None:
    policy = policies.make("ibvs", env)
    observations, starts = standing_grasp["observations"], standing_grasp["starts"]
    _replay(policy, observations[:starts["hold"]])
    policy.predict({**observations[starts["hold"]], "gripper": np.zeros(1, np.float32)})
    assert policy.phase() == "retreat"


def test_tracking_history_is_a_copy_and_bad_env_indices_are_named(env, standing_grasp) -> None:
    policy = policies.make("ibvs", env)
    assert policy.phase() == "track" and policy.tracking_history() == {"phase": [], "error_px": [],
                                                                       "manipulability": []}
    _replay(policy, standing_grasp["observations"][:3])
    history = policy.tracking_history()
    assert history["phase"] == ["track"] * 3
    history["phase"].clear()
    assert len(policy.tracking_history()["phase"]) == 3
    with pytest.raises(ValueError, match=r"env_index must be an integer in 0\.\.0"):
        policy.tracking_history(1)


# -- the servo controller's log (review item 3) ---------------------------------------------------------
def test_the_servo_log_stays_flat_over_50_episodes(env) -> None:
    """The policy builds its controller once; each episode starts its log afresh."""
    policy = policies.make("ibvs", env)
    lengths = []
    for seed in range(50):
        obs, _ = env.reset(seed=seed)
        for step in range(3):
            action, _ = policy.predict(obs, episode_start=np.array([step == 0]))
            obs, *_ = env.step(action)
        lengths.append(len(policy.controller.history["error"]))
        assert len(policy.tracking_history()["phase"]) == 3
    assert max(lengths) <= 3 and sum(lengths) > 0


def test_the_servo_controller_keeps_a_bounded_log(env) -> None:
    policy = policies.make("ibvs", env)
    controller = IBVSController(policy.kinematics, policy.camera.K, camera_frame=policy.camera.frame_id,
                                history_length=5)
    q = env.reset(seed=0)[0]["joint_pos"].astype(float)
    for _ in range(8):
        controller.step(q, np.array([[60.0, 70.0]]), np.array([0.3]), np.array([[64.0, 64.0]]), 0.05)
    assert all(len(values) == 5 for values in controller.history.values())
    with pytest.raises(ValueError, match="history_length must be a whole number of steps >= 1, got 0"):
        IBVSController(policy.kinematics, policy.camera.K, camera_frame=policy.camera.frame_id, history_length=0)


# -- success rates over test seeds (review item 13) -----------------------------------------------------
#: The development block the known rates come from: seeds that tuned nothing (the gains were chosen on 0-39).
DEV_BLOCK = seed_block(40, 40)

#: Successes of each (policy, target speed m/s) over :data:`DEV_BLOCK`: TrackGrasp-v0, obs_mode="detection",
#: control="joint_velocity", linear motion, a random object each episode; measured once as the velocity sweep
#: runs them (``reproduce_tracking.run_trials``), at commit 70b9d79 (the phase table changed no action).
DEV_SUCCESSES = {("ibvs", 0.0): 40, ("ibvs", 0.1): 36, ("ibvs-predictive", 0.2): 33}

RATE_CASES = list(DEV_SUCCESSES)

#: The default run checks the moving targets (a few seconds of CPU per episode); the standing cube's grasp is
#: checked step by step above, and its rate with the rest under ``-m slow``.
DEFAULT_RATE_CASES = [("ibvs", 0.1), ("ibvs-predictive", 0.2)]


def lowest_passing(dev_successes: int, dev_episodes: int, episodes: int) -> int:
    """The fewest successes in ``episodes`` that a policy as good as the development block showed still reaches
    with 97.5 % probability: the 2.5th percentile of ``Binomial(episodes, p0)``, ``p0`` the lower end of the
    95 % Clopper-Pearson interval of the development rate. Fewer means the policy really got worse."""
    p0 = binomtest(dev_successes, dev_episodes).proportion_ci(0.95, "exact").low
    return int(binom.ppf(0.025, episodes, p0))


def _outcomes(name: str, speed: float, seeds: range) -> list[bool]:
    """Success of each episode ``reset(seed=s)``, as the velocity sweep runs them; every episode's phases
    change along :data:`TRANSITIONS` only."""
    env = gym.make(ENV_ID, obs_mode="detection", control="joint_velocity", object_speed=speed, motion="linear")
    try:
        policy = policies.make(name, env)
        outcomes = []
        for seed in seeds:
            record = run_episode(env, policy, seed)
            phases = policy.tracking_history()["phase"]
            assert len(phases) == record["length"] and _transitions(phases) <= ALLOWED, f"seed {seed}"
            outcomes.append(bool(record["is_success"]))
    finally:
        env.close()
    return outcomes


def _check_rate(name: str, speed: float, seeds: range) -> None:
    outcomes = _outcomes(name, speed, seeds)
    bound = lowest_passing(DEV_SUCCESSES[name, speed], len(DEV_BLOCK), len(seeds))
    failed = [seed for seed, ok in zip(seeds, outcomes, strict=True) if not ok]
    assert sum(outcomes) >= bound, (f"{name} at {speed} m/s grasped {sum(outcomes)} of {len(seeds)} (test seeds "
                                    f"{seeds[0]}..{seeds[-1]}; failed: {failed}); a policy as good as on the "
                                    f"development block grasps >= {bound}")


@pytest.mark.parametrize("name, speed", DEFAULT_RATE_CASES)
def test_grasp_success_rate_over_a_block_of_test_seeds(name: str, speed: float) -> None:
    _check_rate(name, speed, test_seeds(6))


@pytest.mark.slow
@pytest.mark.parametrize("name, speed", RATE_CASES)
def test_grasp_success_rate_over_40_test_seeds(name: str, speed: float) -> None:
    _check_rate(name, speed, test_seeds(40))


def _tracking_error(latency: float, compensate: bool, seed: int) -> float:
    """Mean horizontal error (m) of ``ibvs-predictive``'s target estimate now against the truth, over the tracking
    steps 15-29 of an episode with frames ``latency`` s late (a cube moving at 0.1 m/s)."""
    env = gym.make("mobimanip/TrackGrasp-v0", obs_mode="detection", object_speed=0.1, motion="linear",
                   detection_latency=latency, target="cube")
    policy = policies.make("ibvs-predictive", env, compensate_latency=compensate)
    obs, _ = env.reset(seed=seed)
    errors = []
    for k in range(30):
        action, _ = policy.predict(obs, episode_start=np.array([k == 0]))
        state = policy._states[0]
        if k >= 15 and state.phase == "track" and policy._tracked(state) is not None:
            truth = np.array(env.unwrapped.sim.base_pose(env.unwrapped.target_name)[0])  # map frame
            x, y, th = env.unwrapped.robot.pose  # the parked base
            c, s = np.cos(th), np.sin(th)
            in_base = np.array([c * (truth[0] - x) + s * (truth[1] - y), -s * (truth[0] - x) + c * (truth[1] - y)])
            errors.append(float(np.hypot(*(policy._tracked(state)[0][:2] - in_base))))
        obs, *_ = env.step(action)
    env.close()
    assert len(errors) >= 5
    return float(np.mean(errors))


def test_latency_compensation_tracks_where_the_target_is_now() -> None:
    """Frames 100 ms late on a target at 0.1 m/s: without compensation the estimate trails the target by about
    v x latency (1 cm); with it (late frames back-projected from the camera pose of their time, the tracker updated
    as of then and its estimate carried to now) it is as good as with prompt frames. Development seeds 4-7."""
    seeds = range(4, 8)
    prompt = np.mean([_tracking_error(0.0, True, s) for s in seeds])
    compensated = np.mean([_tracking_error(0.1, True, s) for s in seeds])
    raw = np.mean([_tracking_error(0.1, False, s) for s in seeds])
    assert compensated < prompt + 0.003
    assert raw > prompt + 0.005
