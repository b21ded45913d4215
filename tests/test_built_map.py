"""Envs on a built map (``map_source="built"``): its files, its frame, and the survey-error override."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

import mobimanip  # noqa: F401  (registers the envs)
from mobimanip.envs.config import ConfigError, MapConfig
from mobimanip.geometry import compose, wrap_angle
from mobimanip.maps import load_landmarks, load_occupancy_map, packaged_map_dir
from mobimanip.maps.built import BUILT_FILES, built_map_dir, map_key, require_built_map
from mobimanip.sim.scenario import DEFAULT_SCENARIO

SHIPPED = packaged_map_dir("paper_lobby") / "built_seed0"


def test_the_lobby_ships_its_built_map_and_other_seeds_go_to_the_cache(tmp_path, monkeypatch):
    assert all((SHIPPED / name).is_file() for name in BUILT_FILES)
    assert built_map_dir(DEFAULT_SCENARIO, "paper_lobby", 0, DEFAULT_SCENARIO) == SHIPPED
    monkeypatch.setenv("MOBIMANIP_CACHE", str(tmp_path))
    other = built_map_dir(DEFAULT_SCENARIO, "paper_lobby", 1, DEFAULT_SCENARIO)
    assert other.parent == tmp_path / "maps" and map_key(DEFAULT_SCENARIO, 1) in other.name
    assert map_key(DEFAULT_SCENARIO, 1) != map_key(DEFAULT_SCENARIO, 2)
    with pytest.raises(FileNotFoundError, match=r"mobimanip map --scenario .* --seed 1"):
        require_built_map(other, DEFAULT_SCENARIO, 1)
    with pytest.raises(FileNotFoundError, match="mobimanip map"):
        gym.make("mobimanip/Localization-v0", map_source="built", map_seed=1)


def test_a_built_map_env_hands_the_policy_the_built_files_and_poses_in_its_frame():
    env = gym.make("mobimanip/Localization-v0", map_source="built")
    files = env.unwrapped.prior_knowledge()
    assert files["map_yaml"].parent == SHIPPED and files["landmarks"].parent == SHIPPED
    record = json.loads((SHIPPED / "mapping.json").read_text())
    world_to_map, taught = (np.array(record["world_to_map"][k]) for k in ("global", "work_area"))
    exact = gym.make("mobimanip/Localization-v0", initial_pose_std=(0.0, 0.0, 0.0))
    built = gym.make("mobimanip/Localization-v0", map_source="built", initial_pose_std=(0.0, 0.0, 0.0))
    for seed in range(3):
        obs_exact, info_exact = exact.reset(seed=seed)
        obs_built, info_built = built.reset(seed=seed)
        assert info_built["true_pose"] == info_exact["true_pose"]  # the same world, the same episode
        np.testing.assert_allclose(obs_built["initial_pose"], compose(world_to_map, obs_exact["initial_pose"]),
                                   atol=1e-5)
        np.testing.assert_allclose(obs_built["target"], compose(taught, obs_exact["target"]), atol=1e-5)
        assert info_built["position_error"] == info_exact["position_error"]  # judged in the world
    # the built map is the robot's own: its frame and content are off the world's by centimetres, not metres
    assert np.hypot(*world_to_map[:2]) < 0.3 and abs(wrap_angle(world_to_map[2])) < 0.05
    built_grid = load_occupancy_map(files["map_yaml"])
    exact_grid = load_occupancy_map(exact.unwrapped.prior_knowledge()["map_yaml"])
    assert built_grid.resolution == exact_grid.resolution
    assert len(load_landmarks(files["landmarks"]).ids) == len(load_landmarks(
        exact.unwrapped.prior_knowledge()["landmarks"]).ids)


def test_a_survey_error_study_moves_each_post_by_the_drawn_error():
    env = gym.make("mobimanip/Localization-v0", landmark_survey_std=0.02, map_seed=4)
    surveyed = load_landmarks(env.unwrapped.prior_knowledge()["landmarks"]).positions
    true = np.asarray(env.unwrapped.scenario.reflector_positions)
    offsets = np.hypot(*(surveyed - true).T)
    assert 0 < offsets.mean() < 0.02 * 3 and not np.allclose(surveyed, true)
    again = gym.make("mobimanip/Localization-v0", landmark_survey_std=0.02, map_seed=4)
    np.testing.assert_array_equal(load_landmarks(again.unwrapped.prior_knowledge()["landmarks"]).positions, surveyed)


def test_map_config_is_validated():
    with pytest.raises(ConfigError, match="source"):
        MapConfig(source="drawn")
    with pytest.raises(ConfigError, match="landmark_survey_std"):
        MapConfig(landmark_survey_std=-0.01)


def test_approach_on_a_built_map_hands_the_goal_and_the_prior_in_its_frame():
    record = json.loads((SHIPPED / "mapping.json").read_text())
    world_to_map, taught = (np.array(record["world_to_map"][k]) for k in ("global", "work_area"))
    exact = gym.make("mobimanip/Approach-v0", num_people=0, num_obstacles=0)
    built = gym.make("mobimanip/Approach-v0", num_people=0, num_obstacles=0, map_source="built")
    obs_exact, info = exact.reset(seed=5)
    obs_built, _ = built.reset(seed=5)
    np.testing.assert_allclose(obs_built["goal"], compose(taught, obs_exact["goal"]), atol=1e-5)
    low, high = obs_built["start_prior"][:2], obs_built["start_prior"][2:]
    start_in_map = compose(world_to_map, np.asarray(info["true_pose"]))
    assert np.all(low <= start_in_map[:2]) and np.all(start_in_map[:2] <= high)  # the prior still holds the start
    assert np.all(high - low >= obs_exact["start_prior"][2:] - obs_exact["start_prior"][:2] - 1e-5)


def test_the_posts_frame_of_the_shipped_map_sits_a_measured_distance_from_the_taught_frame():
    # docs/realism.md quotes this floor of every localizer that trusts the landmark file: 0.94 cm at the work
    # area's centre for the shipped map. A post moved in the landmark file moves it.
    from mobimanip.sim.scenario import load_scenario
    from mobimanip.training.mapping import taught_frame_offset

    scenario = load_scenario(DEFAULT_SCENARIO)
    built = require_built_map(built_map_dir(DEFAULT_SCENARIO, scenario.name, 0, DEFAULT_SCENARIO), DEFAULT_SCENARIO, 0)
    surveyed = load_landmarks(built.directory / "reflectors.yaml").positions
    true_posts = np.asarray(scenario.reflector_positions, float)
    centre = np.asarray(scenario.work_area.center, float)
    position, heading = taught_frame_offset(surveyed, true_posts, built.work_area_to_map, centre)
    assert position == pytest.approx(0.0094, abs=0.0005)
    assert np.degrees(heading) == pytest.approx(0.058, abs=0.01)
    assert taught_frame_offset(surveyed, true_posts, built.work_area_to_map, centre)[0] == position  # deterministic
    moved = surveyed.copy()
    moved[0] += [0.05, 0.0]
    assert abs(taught_frame_offset(moved, true_posts, built.work_area_to_map, centre)[0] - position) > 0.002
