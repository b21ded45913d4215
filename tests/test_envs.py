"""Env checks parametrized over every registered id: Gymnasium's checker, rollouts, seeding, robustness."""

from __future__ import annotations

import math
import multiprocessing as mp
import pickle
import resource
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env, env_render_passive_checker

import mobimanip
from mobimanip.sim.scenario import ScenarioError

ENV_IDS = list(mobimanip.ENV_IDS)

#: The ground-truth metrics each stage's ``info`` carries (design.md: is_success plus the stage's metrics).
INFO_KEYS = {
    "mobimanip/Localization-v0": {"true_pose", "position_error", "heading_error", "collision"},
    "mobimanip/Approach-v0": {"true_pose", "position_error", "heading_error", "collision", "path_length",
                              "shortest_path_length", "spl", "time_to_goal", "min_person_distance"},
    "mobimanip/TrackGrasp-v0": {"true_pose", "tracking_error_px", "target_visible", "tracking_error_m",
                                "manipulability", "grasped"},
    "mobimanip/TrackGraspGoal-v0": {"true_pose", "tracking_error_px", "target_visible", "tracking_error_m",
                                    "manipulability", "grasped"},
    "mobimanip/MobilePick-v0": {"true_pose", "position_error", "heading_error", "collision", "navigation",
                                "localization", "detection", "grasp", "navigation_time", "localization_time",
                                "detection_time", "grasp_time", "docking_position_error", "docking_heading_error",
                                "path_length", "min_person_distance", "target", "parked"},
}


def _equal_obs(a: dict | np.ndarray, b: dict | np.ndarray) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)
    return np.array_equal(a, b)


def _all_finite(value: object) -> bool:
    """Every number in a (nested) info value is finite."""
    if isinstance(value, dict):
        return all(_all_finite(v) for v in value.values())
    if isinstance(value, tuple | list | np.ndarray):
        return all(_all_finite(v) for v in np.ravel(np.asarray(value, dtype=object)))
    return not isinstance(value, float | np.floating) or math.isfinite(value)


def _rollout(env: gym.Env, seed: int, steps: int) -> list:
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    trace = [obs]
    for _ in range(steps):
        obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
        trace.append((obs, reward, terminated, truncated))
        if terminated or truncated:
            trace.append(env.reset()[0])
    return trace


def info_keys(env_id: str) -> set[str]:
    """The ground-truth metrics of ``env_id``'s stage (the same in every version of it)."""
    return INFO_KEYS[env_id.rsplit("-v", 1)[0] + "-v0"]


def test_registry_lists_every_stage_env() -> None:
    assert {e.rsplit("-v", 1)[0] + "-v0" for e in ENV_IDS} == set(INFO_KEYS)
    assert {e for e in ENV_IDS if e.endswith("-v1")} == {"mobimanip/Localization-v1", "mobimanip/Approach-v1",
                                                            "mobimanip/TrackGrasp-v1", "mobimanip/MobilePick-v1"}
    assert "mobimanip/Localization-v0" in gym.registry
    gym.register_envs(mobimanip)  # the documented idiom works
    for env_id in ENV_IDS:
        assert gym.spec(env_id).max_episode_steps > 0


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_check_env_passes_without_warnings(env_id: str, display: str | None) -> None:
    """Gymnasium's checker, including re-making the env in every declared render mode ("human" needs X)."""
    env = gym.make(env_id, render_mode="rgb_array")
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            check_env(env.unwrapped, skip_render_check=display is None)
            if display is None:  # no X server here: at least check the offscreen mode fully
                env_render_passive_checker(env.unwrapped)
        assert [str(w.message) for w in caught] == []
    finally:
        env.close()
    if display is None:
        pytest.skip("no X display or Xvfb: render_mode='human' (PyBullet GUI) was not exercised")


#: What Stable-Baselines3's checker recommends and the envs do otherwise, on purpose: actions are in physical
#: units (m/s, rad/s; the training wrappers rescale them), and the reflector returns are a (16, 2) table.
SB3_ADVICE_DECLINED = ("symmetric and normalized Box action space", "has an unconventional shape")


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_stable_baselines3_checker_passes(env_id: str) -> None:
    """SB3's ``check_env`` raises nothing and warns only about the documented choices above."""
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make(env_id)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            sb3_check_env(env.unwrapped, warn=True, skip_render_check=True)
        unexpected = [str(w.message) for w in caught if not any(a in str(w.message) for a in SB3_ADVICE_DECLINED)]
        assert unexpected == []
    finally:
        env.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_random_rollout_of_1000_steps_stays_in_spaces(env_id: str) -> None:
    env = gym.make(env_id)
    env.action_space.seed(3)
    obs, info = env.reset(seed=3)
    episodes = 0
    try:
        for _ in range(1000):
            obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
            assert env.observation_space.contains(obs)
            assert math.isfinite(reward)
            assert isinstance(info["is_success"], bool)
            assert info_keys(env_id) <= info.keys()
            assert _all_finite(info), info  # an undefined metric is a finite placeholder plus a flag
            if terminated or truncated:
                episodes += 1
                obs, info = env.reset()
                assert env.observation_space.contains(obs)
    finally:
        env.close()
    assert episodes >= 1  # random driving in a lobby ends episodes (collisions, time limit)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_same_seed_and_actions_give_bitwise_identical_rollouts(env_id: str) -> None:
    a, b = gym.make(env_id), gym.make(env_id)
    try:
        trace_a, trace_b = _rollout(a, 11, 300), _rollout(b, 11, 300)
        trace_c = _rollout(gym.make(env_id).unwrapped, 12, 5)
    finally:
        a.close()
        b.close()
    assert len(trace_a) == len(trace_b)
    for x, y in zip(trace_a, trace_b, strict=True):
        if isinstance(x, tuple):
            assert _equal_obs(x[0], y[0]) and x[1:] == y[1:]
        else:
            assert _equal_obs(x, y)
    assert not _equal_obs(trace_a[0], trace_c[0])  # another seed is another episode


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_unseeded_reset_after_seeded_reset_is_deterministic(env_id: str) -> None:
    env = gym.make(env_id)
    try:
        env.reset(seed=5)
        first = env.reset()[0]
        env.reset(seed=5)
        second = env.reset()[0]
    finally:
        env.close()
    assert _equal_obs(first, second)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_close_twice_and_render_shape(env_id: str) -> None:
    env = gym.make(env_id, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8
    assert frame.std() > 5  # a real picture, not a blank buffer
    env.close()
    env.close()
    plain = gym.make(env_id)
    plain.reset(seed=0)
    assert plain.render() is None  # render_mode None renders nothing
    plain.close()


def _make_from_pickled_spec(payload: bytes) -> tuple[str, dict]:
    import gymnasium

    import mobimanip  # noqa: F401

    spec = pickle.loads(payload)
    env = gymnasium.make(spec)
    obs, _ = env.reset(seed=0)
    obs, *_ = env.step(env.action_space.sample() * 0)
    shapes = {k: np.shape(v) for k, v in obs.items()} if isinstance(obs, dict) else {"": np.shape(obs)}
    env.close()
    return spec.id, shapes


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_pickled_spec_makes_the_env_in_a_fresh_process(env_id: str) -> None:
    spec = gym.spec(env_id)
    with mp.get_context("spawn").Pool(1) as pool:
        made_id, shapes = pool.apply(_make_from_pickled_spec, (pickle.dumps(spec),))
    env = gym.make(env_id)
    expected = {k: s.shape for k, s in env.observation_space.items()}
    env.close()
    assert made_id == env_id and shapes == expected


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_subprocess_vector_env_steps_independent_copies(env_id: str) -> None:
    envs = gym.make_vec(env_id, num_envs=2, vectorization_mode="async",
                        vector_kwargs={"context": "spawn"})
    try:
        obs, _ = envs.reset(seed=[1, 2])
        for _ in range(10):
            obs, rewards, _terminated, _truncated, _infos = envs.step(envs.action_space.sample())
        single = envs.single_observation_space
        for key in single.spaces:
            assert obs[key].shape == (2, *single[key].shape)
        # differently seeded copies see different things (some keys, such as v1's data ages, may agree)
        assert any(not np.array_equal(obs[key][0], obs[key][1]) for key in single.spaces)
        assert rewards.shape == (2,)
    finally:
        envs.close()


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_non_finite_action_raises_and_never_reaches_the_physics(env_id: str, bad: float) -> None:
    env, twin = gym.make(env_id), gym.make(env_id)
    try:
        env.reset(seed=7)
        twin.reset(seed=7)
        good = env.action_space.sample() * 0 + env.action_space.high * 0.5
        action = good.copy()
        action[1] = bad
        with pytest.raises(ValueError, match="at index 1"):
            env.step(action)
        for _ in range(20):  # the rejected action left no trace: both envs stay identical
            obs, *_ = env.step(good)
            twin_obs, *_ = twin.step(good)
            assert _equal_obs(obs, twin_obs)
        assert all(np.isfinite(v).all() for v in obs.values())
    finally:
        env.close()
        twin.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_actions_outside_the_box_are_clipped_to_it(env_id: str) -> None:
    env, twin = gym.make(env_id), gym.make(env_id)
    try:
        env.reset(seed=2)
        twin.reset(seed=2)
        high, low = env.action_space.high, env.action_space.low
        for action, clipped in ((high * 10, high), (low * 10, low)):
            obs, *_ = env.step(action)
            twin_obs, *_ = twin.step(clipped)
            assert _equal_obs(obs, twin_obs)
        with pytest.raises(ValueError, match="shape"):
            env.step(np.zeros(env.action_space.shape[0] + 1))
    finally:
        env.close()
        twin.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_unknown_kwarg_is_a_value_error_that_names_it(env_id: str) -> None:
    with pytest.raises(ValueError, match=r"unknown keyword argument 'not_a_kwarg'.*\(valid: "):
        gym.make(env_id, not_a_kwarg=1)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_bad_scenario_files_are_named(env_id: str, tmp_path) -> None:
    missing = tmp_path / "nope.yaml"
    with pytest.raises(FileNotFoundError, match=r"nope\.yaml"):
        gym.make(env_id, scenario=missing)
    broken = tmp_path / "broken.yaml"
    broken.write_text(mobimanip.sim.scenario.DEFAULT_SCENARIO.read_text()
                       .replace("radius: 0.04 ", "radius: -0.04 "))
    with pytest.raises(ScenarioError, match=r"broken.yaml: reflectors.radius"):
        gym.make(env_id, scenario=broken)


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 2**20


#: Simulators per env: a MobilePick env runs two stage worlds, each with its own client.
WORLDS = {"mobimanip/MobilePick-v0": 2}

#: A MobilePick cycle builds two worlds: its 210 cycles (about 40 s per version) are in the slow run. The default run
#: checks each of its worlds' envs (Approach, TrackGrasp), and tests/test_mobile_pick.py that it closes both.
LEAK_IDS = [pytest.param(e, marks=pytest.mark.slow) if e.startswith("mobimanip/MobilePick") else e for e in ENV_IDS]


@pytest.mark.parametrize("env_id", LEAK_IDS)
def test_creating_and_closing_200_envs_leaks_no_client_and_no_memory(env_id: str) -> None:
    import pybullet

    def cycle() -> None:
        env = gym.make(env_id)
        env.reset(seed=0)
        env.step(env.action_space.sample())
        env.close()

    for _ in range(10):  # warm caches and allocator pools first
        cycle()
    before = _rss_mb()
    for _ in range(200):
        cycle()
    growth = _rss_mb() - before
    connected = [c for c in range(256) if pybullet.getConnectionInfo(physicsClientId=c)["isConnected"]]
    assert connected == []
    bound = 40.0 * WORLDS.get(env_id.rsplit("-v", 1)[0] + "-v0", 1)  # per simulator client
    assert growth < bound, f"resident memory grew {growth:.1f} MB over 200 envs"
