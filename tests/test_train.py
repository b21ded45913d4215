"""``mobimanip train``: packaged configs, short real runs, the progress bar, the learning curve, and the saved
model behind the Policy interface (which refuses an env it was not trained on)."""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml

import mobimanip  # noqa: F401
from mobimanip import policies
from mobimanip.configs import config_text
from mobimanip.envs.wrappers import ScaledObservation, scale_box
from mobimanip.training.train import RUN_KEYS, load_train_config, train


def test_the_shipped_sac_config_has_both_track_grasp_variants() -> None:
    for variant in ("state", "detection"):
        entry = load_train_config("sac", "mobimanip/TrackGrasp-v0", variant)
        assert entry["env_kwargs"]["obs_mode"] == variant and entry["policy"] == "MultiInputPolicy"


def test_config_errors_name_what_is_missing(tmp_path) -> None:
    with pytest.raises(FileNotFoundError, match=r"nope\.yml"):
        load_train_config(tmp_path / "nope.yml", "mobimanip/TrackGrasp-v0", None)
    with pytest.raises(ValueError, match="variants"):
        load_train_config("sac", "mobimanip/TrackGrasp-v0", None)
    (tmp_path / "other.yml").write_text("mobimanip/TrackGrasp-v0: {policy: MultiInputPolicy}\n")
    with pytest.raises(ValueError, match="no mapping for env id"):
        load_train_config(tmp_path / "other.yml", "mobimanip/Localization-v0", None)


def test_scaled_observation_maps_the_bounds_onto_unit_range() -> None:
    space = gym.spaces.Box(np.array([0.0, -2.0], np.float32), np.array([4.0, 2.0], np.float32))
    np.testing.assert_allclose(scale_box(np.array([0.0, 2.0]), space), [-1.0, 1.0])
    np.testing.assert_allclose(scale_box(np.array([2.0, 0.0]), space), [0.0, 0.0])
    np.testing.assert_allclose(scale_box(np.array([9.0, -9.0]), space), [1.0, -1.0])  # clipped
    env = ScaledObservation(gym.make("mobimanip/TrackGrasp-v0"))
    try:
        obs, _ = env.reset(seed=0)
        assert all(np.all(np.abs(v) <= 1.0) for v in obs.values())
        assert env.observation_space.contains(obs)
    finally:
        env.close()


def test_a_short_sac_run_saves_a_model_that_evaluates_through_the_policy_interface(tmp_path) -> None:
    config = yaml.safe_load(config_text("sac"))
    entry = config["mobimanip/TrackGrasp-v0"]["state"]
    entry.update(learning_starts=50, buffer_size=2000, batch_size=32, policy_kwargs={"net_arch": [32, 32]})
    (tmp_path / "sac.yml").write_text(yaml.safe_dump(config))
    out = tmp_path / "run"
    record = train("sac", "mobimanip/TrackGrasp-v0", tmp_path / "sac.yml", out, "state", seed=1,
                   n_timesteps=450, checkpoint_every=200, progress=False)
    assert record["timesteps"] == 450 and record["steps_per_s"] > 0
    for name in ("model.zip", "train.json", "monitor.csv", "learning_curve.png"):
        assert (out / name).is_file(), name
    saved = json.loads((out / "train.json").read_text())
    assert saved["observation_wrapper"] == "ScaledObservation" and saved["env_kwargs"]["obs_mode"] == "state"
    env = gym.make("mobimanip/TrackGrasp-v0", **saved["env_kwargs"])
    try:
        policy = policies.make(str(out / "model.zip"), env)
        obs, _ = env.reset(seed=0)
        action, _ = policy.predict(obs)
        assert env.action_space.contains(action)
        # The adapter feeds the model the scaled observation it was trained on.
        scaled = ScaledObservation(env).observation(obs)
        expected, _ = policy.model.predict(scaled, deterministic=True)
        np.testing.assert_allclose(action, expected)
    finally:
        env.close()


def test_eval_runs_a_trained_model_on_the_env_kwargs_it_was_trained_with(tmp_path) -> None:
    from mobimanip.training.evaluate import evaluate

    config = yaml.safe_load(config_text("sac"))
    entry = config["mobimanip/TrackGrasp-v0"]["detection"]
    entry.update(learning_starts=20, buffer_size=500, batch_size=16, policy_kwargs={"net_arch": [16]})
    (tmp_path / "sac.yml").write_text(yaml.safe_dump(config))
    train("sac", "mobimanip/TrackGrasp-v0", tmp_path / "sac.yml", tmp_path / "run", "detection", n_timesteps=60,
          progress=False)
    doc = evaluate("mobimanip/TrackGrasp-v0", str(tmp_path / "run" / "model.zip"), episodes=1, progress=False)
    assert doc["env_kwargs"]["obs_mode"] == "detection" and len(doc["episodes"]) == 1


def _tiny_sac_config(tmp_path: Path, variant: str) -> Path:
    """The shipped SAC config with a buffer and networks small enough for a test run."""
    config = yaml.safe_load(config_text("sac"))
    config["mobimanip/TrackGrasp-v0"][variant].update(learning_starts=20, buffer_size=500, batch_size=16,
                                                      policy_kwargs={"net_arch": [16]})
    path = tmp_path / "sac.yml"
    path.write_text(yaml.safe_dump(config))
    return path


def test_a_saved_model_refuses_an_env_id_or_observation_mode_it_was_not_trained_on(tmp_path) -> None:
    from mobimanip.training.evaluate import evaluate

    train("sac", "mobimanip/TrackGrasp-v0", _tiny_sac_config(tmp_path, "detection"), tmp_path / "run", "detection",
          n_timesteps=30, progress=False)
    model = str(tmp_path / "run" / "model.zip")
    saved = json.loads((tmp_path / "run" / "train.json").read_text())
    assert saved["env_id"] == "mobimanip/TrackGrasp-v0" and saved["obs_mode"] == "detection"
    with pytest.raises(ValueError, match=r"trained on env id 'mobimanip/TrackGrasp-v0', not 'mobimanip/Locali"):
        evaluate("mobimanip/Localization-v0", model, episodes=1, progress=False)
    with pytest.raises(ValueError, match=r"trained on observation mode obs_mode='detection'.*not 'state'"):
        evaluate("mobimanip/TrackGrasp-v0", model, episodes=1, env_kwargs={"obs_mode": "state"}, progress=False)
    env = gym.make("mobimanip/Localization-v0")
    try:
        with pytest.raises(ValueError, match="trained on env id") as info:
            policies.make(model, env)
        assert "\n" not in str(info.value)
    finally:
        env.close()


def test_the_algorithm_of_a_saved_model_comes_from_its_train_json(tmp_path) -> None:
    import shutil

    train("sac", "mobimanip/TrackGrasp-v0", _tiny_sac_config(tmp_path, "state"), tmp_path / "run", "state",
          n_timesteps=30, progress=False)
    env = gym.make("mobimanip/TrackGrasp-v0")
    try:
        assert policies.make(str(tmp_path / "run" / "model.zip"), env).algo == "sac"
        (tmp_path / "bare").mkdir()
        shutil.copy(tmp_path / "run" / "model.zip", tmp_path / "bare" / "model.zip")
        with pytest.raises(ValueError, match=r"no train\.json beside it names the SB3 algorithm"):
            policies.make(str(tmp_path / "bare" / "model.zip"), env)  # not guessed from the zip's keys
        assert policies.make(str(tmp_path / "bare" / "model.zip"), env, algo="sac").algo == "sac"
    finally:
        env.close()


def test_the_progress_bar_counts_down_the_wall_clock_budget(tmp_path, capsys) -> None:
    from mobimanip.training.train import time_left

    assert time_left(100, 1_000_000, 30.0, 60.0) == (30.0, "time budget")
    assert time_left(500, 1000, 10.0, 3600.0) == (10.0, "steps")
    assert time_left(0, 1000, 0.0, 60.0) == (60.0, "time budget")
    budget_s = 4.0
    train("sac", "mobimanip/TrackGrasp-v0", _tiny_sac_config(tmp_path, "state"), tmp_path / "run", "state",
          n_timesteps=1_000_000, max_minutes=budget_s / 60, progress=True)
    err = capsys.readouterr().err
    left = re.findall(r"left=(\d+):(\d+) \((time budget|steps)\)", err)
    assert left, err[-500:]
    seconds = [60 * int(m) + int(s) for m, s, _ in left]
    assert max(seconds) <= budget_s and {limit for *_, limit in left} == {"time budget"}


def _write_monitor(path: Path, header: str, rows: list[str]) -> None:
    path.write_text('#{"t_start": 1700000000.0, "env_id": "mobimanip/TrackGrasp-v0"}\n' + header + "\n"
                    + "".join(row + "\n" for row in rows))


def test_the_learning_curve_has_a_success_point_from_the_first_episode(tmp_path) -> None:
    from mobimanip.training.train import learning_curve, plot_learning_curve

    # is_success found by name (SB3's load_results), not by column position
    _write_monitor(tmp_path / "monitor.csv", "r,l,t,grasped,is_success",
                   ["-3.0,400,10.0,False,False", "5.0,300,20.0,True,True", "4.0,200,30.0,True,True"])
    frame = learning_curve(tmp_path)
    np.testing.assert_array_equal(frame["steps"], [400, 700, 900])
    np.testing.assert_allclose(frame["is_success"], [0.0, 1.0, 1.0])
    np.testing.assert_allclose(frame["success_mean"], [0.0, 0.5, 2 / 3])
    np.testing.assert_allclose(frame["r_mean"], [-3.0, 1.0, 2.0])
    out = plot_learning_curve(tmp_path, tmp_path / "curve.png", "test", steps_trained=1000)
    assert out.is_file()
    empty = tmp_path / "empty"
    empty.mkdir()
    _write_monitor(empty / "monitor.csv", "r,l,t,is_success", [])
    assert learning_curve(empty).empty
    assert plot_learning_curve(empty, empty / "curve.png", "no episodes").is_file()


def test_train_works_from_any_directory_with_the_packaged_configs(tmp_path, monkeypatch) -> None:
    import subprocess
    import sys

    repo = Path(__file__).resolve().parent.parent
    env = {**os.environ, "PYTHONPATH": f"{repo}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    out = subprocess.run([sys.executable, "-m", "mobimanip.cli", "train", "--algo", "ppo", "--env",
                          "mobimanip/Localization-v0", "--timesteps", "40", "--out", str(tmp_path / "ppo"), "--quiet"],
                         capture_output=True, text=True, timeout=600, cwd=tmp_path, env=env)
    assert out.returncode == 0, out.stderr
    monkeypatch.chdir(tmp_path)
    train("td3", "mobimanip/Localization-v0", None, tmp_path / "td3", n_timesteps=40, progress=False)
    for algo in ("ppo", "td3"):
        record = json.loads((tmp_path / algo / "train.json").read_text())
        assert record["algo"] == algo and record["config"] == f"{algo}.yml" and record["timesteps"] == 40
        assert record["hyperparameters"] == {k: v for k, v in load_train_config(algo, record["env_id"], None).items()
                                             if k not in RUN_KEYS}
        assert (tmp_path / algo / "model.zip").is_file()
