"""``mobimanip train`` as a run: every algorithm learns a trivial task, runs resume from their checkpoint (step
count and replay buffer), Ctrl-C keeps a checkpoint, the periodic evaluation uses development seeds and keeps the
best model, and subprocess envs train."""

from __future__ import annotations

import json
from pathlib import Path
from typing import ClassVar

import gymnasium as gym
import numpy as np
import pytest
import yaml
from gymnasium import spaces

from mobimanip.protocol import DEV_SEEDS
from mobimanip.training import train as train_module
from mobimanip.training.results import Interrupted
from mobimanip.training.run_dir import checkpoint_dir, read_state
from mobimanip.training.train import algorithm_class, evaluate_on_dev_seeds, make_training_env, resume_training, train

POINT_ID = "tests/Point-v0"


class PointEnv(gym.Env):
    """A point on a line that must reach a random goal: ``x' = x + 0.2 a``; reward ``-|x - g|`` per step, 20 steps.

    Trivial for every algorithm: the optimal action is ``sign(g - x)``, and a policy that has learned it earns about
    -1.5 per episode where a random one earns about -14.
    """

    metadata: ClassVar[dict] = {"render_modes": []}

    def __init__(self) -> None:
        self.observation_space = spaces.Dict({"x": spaces.Box(-2.0, 2.0, (1,), np.float32),
                                              "goal": spaces.Box(-1.0, 1.0, (1,), np.float32)})
        self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.x = self.goal = 0.0
        self.steps = 0

    def _obs(self) -> dict[str, np.ndarray]:
        return {"x": np.array([self.x], np.float32), "goal": np.array([self.goal], np.float32)}

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        super().reset(seed=seed)
        self.x, self.goal, self.steps = 0.0, float(self.np_random.uniform(-1.0, 1.0)), 0
        return self._obs(), {"is_success": False}

    def step(self, action: np.ndarray) -> tuple[dict, float, bool, bool, dict]:
        self.x = float(np.clip(self.x + 0.2 * float(np.clip(action[0], -1, 1)), -2.0, 2.0))
        self.steps += 1
        error = abs(self.x - self.goal)
        return self._obs(), -error, False, self.steps >= 20, {"is_success": error < 0.1}


if POINT_ID not in gym.registry:
    gym.register(POINT_ID, entry_point=PointEnv)


def _config(tmp_path: Path, algo: str, **entry: object) -> Path:
    base = {"policy": "MultiInputPolicy", "eval_freq": 0}
    if algo != "ppo":
        base.update(learning_starts=200, batch_size=64, buffer_size=20_000)
    else:
        base.update(n_steps=256, batch_size=64)
    base["policy_kwargs"] = {"net_arch": [32, 32]}
    base.update(entry)
    path = tmp_path / f"{algo}.yml"
    path.write_text(yaml.safe_dump({POINT_ID: base}))
    return path


def _mean_return(run: Path, algo: str) -> float:
    model = algorithm_class(algo).load(str(run / "model.zip"), device="cpu")
    venv = make_training_env(POINT_ID, {}, 1, None)
    try:
        return evaluate_on_dev_seeds(model, venv, list(DEV_SEEDS[:10]))["mean_return"]
    finally:
        venv.close()


@pytest.mark.parametrize("algo,steps", [
    pytest.param("ppo", 6000, marks=pytest.mark.slow), pytest.param("sac", 2500, marks=pytest.mark.slow),
    pytest.param("td3", 2500, marks=pytest.mark.slow), ("tqc", 2500)])  # 45-70 s each: one in the default run
def test_every_algorithm_learns_a_trivial_task(tmp_path, algo: str, steps: int) -> None:
    config = _config(tmp_path, algo)
    train(algo, POINT_ID, config, tmp_path / "early", seed=0, n_timesteps=1 if algo != "ppo" else 256,
          progress=False)
    train(algo, POINT_ID, config, tmp_path / "run", seed=0, n_timesteps=steps, progress=False)
    before, after = _mean_return(tmp_path / "early", algo), _mean_return(tmp_path / "run", algo)
    # The optimum is about -1.5 (the goal is reached in at most 5 steps); random actions give about -14.
    assert after > -4.0 and after > before + 3.0, (before, after)


def test_a_resumed_run_continues_the_step_count_and_the_replay_buffer(tmp_path) -> None:
    run = tmp_path / "run"
    train("sac", POINT_ID, _config(tmp_path, "sac"), run, n_timesteps=300, checkpoint_every=100, progress=False)
    state = read_state(checkpoint_dir(run))
    assert state["timesteps"] == 300 and state["parts"] == 1
    model = algorithm_class("sac").load(str(run / "checkpoint" / "model.zip"))
    model.load_replay_buffer(str(run / "checkpoint" / "replay_buffer.pkl"))
    assert model.replay_buffer.size() == 300
    with pytest.raises(ValueError, match="already holds a training run"):
        train("sac", POINT_ID, _config(tmp_path, "sac"), run, n_timesteps=300, progress=False)
    record = resume_training(run, n_timesteps=500, progress=False)
    assert record["timesteps"] == 500 and record["parts"] == 2
    resumed = algorithm_class("sac").load(str(run / "checkpoint" / "model.zip"))
    resumed.load_replay_buffer(str(run / "checkpoint" / "replay_buffer.pkl"))
    assert resumed.num_timesteps == 500 and resumed.replay_buffer.size() == 500
    # The first part's transitions are still in the buffer, in their places.
    np.testing.assert_array_equal(resumed.replay_buffer.actions[:300], model.replay_buffer.actions[:300])
    episodes = sum(1 for line in (run / "monitor.csv").read_text().splitlines()[2:] if line)
    assert episodes == 500 // 20  # one monitor log across both parts
    with pytest.raises(ValueError, match="holds no checkpoint"):
        resume_training(tmp_path / "nothing", progress=False)


def test_ctrl_c_keeps_a_checkpoint_that_resumes(tmp_path, monkeypatch) -> None:
    run = tmp_path / "run"
    real = train_module._budget_callback

    def interrupting(*args, **kwargs):
        callback = real(*args, **kwargs)
        on_step = callback._on_step

        def step() -> bool:
            if callback.num_timesteps == 250:
                raise KeyboardInterrupt
            return on_step()

        callback._on_step = step
        return callback

    monkeypatch.setattr(train_module, "_budget_callback", interrupting)
    with pytest.raises(Interrupted, match=r"stopped at 250 of 400 steps.*--resume"):
        train("sac", POINT_ID, _config(tmp_path, "sac"), run, n_timesteps=400, progress=False)
    assert read_state(checkpoint_dir(run))["timesteps"] == 250
    monkeypatch.setattr(train_module, "_budget_callback", real)
    assert resume_training(run, progress=False)["timesteps"] == 400


def test_a_half_written_checkpoint_is_never_taken_for_a_whole_one(tmp_path) -> None:
    run = tmp_path / "run"
    train("sac", POINT_ID, _config(tmp_path, "sac"), run, n_timesteps=250, progress=False)
    # Killed after the old checkpoint was moved aside, before the new one was renamed in:
    (run / "checkpoint").rename(run / "checkpoint.old")
    (run / "checkpoint.tmp").mkdir()
    (run / "checkpoint.tmp" / "model.zip").write_bytes(b"half")
    found = checkpoint_dir(run)
    assert found == run / "checkpoint" and read_state(found)["timesteps"] == 250
    assert not (run / "checkpoint.tmp").exists()


def test_the_periodic_evaluation_uses_dev_seeds_and_keeps_the_best_model(tmp_path) -> None:
    run = tmp_path / "run"
    train("sac", POINT_ID, _config(tmp_path, "sac", eval_freq=400, eval_episodes=3), run, n_timesteps=1200,
          progress=False)
    history = json.loads((run / "evaluations.json").read_text())
    assert [h["timesteps"] for h in history] == [400, 800, 1200]
    assert all(h["seeds"] == [0, 1, 2] for h in history)  # development seeds, never test seeds
    assert (run / "best_model.zip").is_file() and (run / "tb").is_dir()


def test_subprocess_envs_train(tmp_path) -> None:
    run = tmp_path / "run"  # a packaged env: a subprocess knows only the registered ids
    config = tmp_path / "ppo.yml"
    config.write_text(yaml.safe_dump({"mobimanip/Localization-v0": {
        "policy": "MultiInputPolicy", "n_steps": 32, "batch_size": 32, "n_epochs": 1, "eval_freq": 0,
        "policy_kwargs": {"net_arch": [16]}}}))
    record = train("ppo", "mobimanip/Localization-v0", config, run, n_timesteps=128, n_envs=2, progress=False)
    assert record["n_envs"] == 2 and record["timesteps"] == 128
    assert {p.name for p in run.glob("*.monitor.csv")} == {"0.monitor.csv", "1.monitor.csv"}


def test_her_needs_an_off_policy_algorithm_and_a_goal_env(tmp_path) -> None:
    with pytest.raises(ValueError, match="off-policy"):
        train("ppo", "mobimanip/TrackGrasp-v0", None, tmp_path / "a", "state", her=True, progress=False)
    with pytest.raises(ValueError, match="no goal-conditioned variant"):
        train("sac", "mobimanip/Localization-v0", None, tmp_path / "b", her=True, progress=False)


def test_her_trains_tqc_on_the_goal_conditioned_variant(tmp_path) -> None:
    config = tmp_path / "tqc.yml"
    config.write_text(yaml.safe_dump({"mobimanip/TrackGraspGoal-v0": {"state": {
        "env_kwargs": {"obs_mode": "state", "max_episode_steps": 50}, "policy": "MultiInputPolicy",
        "learning_starts": 120, "batch_size": 32, "buffer_size": 2000, "eval_freq": 0,
        "policy_kwargs": {"net_arch": [32, 32]},
        "replay_buffer_kwargs": {"n_sampled_goal": 4, "goal_selection_strategy": "future"}}}}))
    record = train("tqc", "mobimanip/TrackGrasp-v0", config, tmp_path / "run", "state", n_timesteps=200, her=True,
                   progress=False)
    assert record["env_id"] == "mobimanip/TrackGraspGoal-v0" and record["her"]
    assert record["observation_wrapper"] is None  # HER recomputes rewards from the stored, unscaled goals
    venv = make_training_env(record["env_id"], record["entry"], 1, None, scale=False)
    try:
        model = algorithm_class("tqc").load(str(tmp_path / "run" / "checkpoint" / "model.zip"), env=venv)
        model.load_replay_buffer(str(tmp_path / "run" / "checkpoint" / "replay_buffer.pkl"))
        assert type(model.replay_buffer).__name__ == "HerReplayBuffer" and model.replay_buffer.size() == 200
    finally:
        venv.close()
    from mobimanip import policies  # the adapter loads a HER model without its env (acting needs no buffer)

    env = gym.make("mobimanip/TrackGraspGoal-v0", obs_mode="state")
    try:
        obs, _ = env.reset(seed=100)
        assert env.action_space.contains(policies.make(str(tmp_path / "run" / "model.zip"), env).predict(obs)[0])
    finally:
        env.close()


def test_sigterm_checkpoints_like_ctrl_c(tmp_path) -> None:
    """``kill PID`` (SIGTERM) ends a run with a whole checkpoint that resumes."""
    import os
    import signal
    import subprocess
    import sys
    import time

    config = tmp_path / "ppo.yml"
    config.write_text(yaml.safe_dump({"mobimanip/Localization-v0": {
        "policy": "MultiInputPolicy", "n_steps": 32, "batch_size": 32, "n_epochs": 1, "eval_freq": 0,
        "policy_kwargs": {"net_arch": [16]}}}))
    run = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "mobimanip.cli", "train", "--algo", "ppo", "--env",
                             "mobimanip/Localization-v0", "--config", str(config), "--timesteps", "100000", "--out",
                             str(run), "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    # tb/ appears once learn() has begun, inside the block that turns SIGTERM into a checkpoint (monitor.csv is
    # written when the env is built, earlier: on a loaded machine a signal then found no handler yet).
    while not (run / "tb").is_dir() and time.monotonic() < deadline:
        time.sleep(0.5)
    time.sleep(3.0)  # some steps
    os.kill(proc.pid, signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "continue with: mobimanip train --resume" in err
    steps = read_state(checkpoint_dir(run))["timesteps"]
    assert steps > 0
    assert resume_training(run, n_timesteps=steps + 64, progress=False)["timesteps"] >= steps + 64


@pytest.mark.slow
def test_the_training_bench_reports_ppo_against_the_raw_rate_and_the_gradient_share() -> None:
    from mobimanip.training.bench_training import bench_training, format_training

    report = bench_training(ppo_steps=512, off_policy_steps=100)
    assert report["raw_vec_env_steps_per_s"] > 0 and 0 < report["ppo_fraction_of_raw"] < 1.5
    for algo in ("sac", "tqc"):
        assert report[algo]["steps_per_s"] > 0 and 0 < report[algo]["gradient_share"] < 1
    assert "% of the raw rate" in format_training(report)


def test_a_shipped_model_has_a_card_and_loads_by_name(tmp_path, monkeypatch) -> None:
    from mobimanip.policies import shipped
    from mobimanip.training.evaluate import evaluate

    config = tmp_path / "sac.yml"
    config.write_text(yaml.safe_dump({"mobimanip/TrackGrasp-v0": {"state": {
        "env_kwargs": {"obs_mode": "state"}, "policy": "MultiInputPolicy", "learning_starts": 20, "buffer_size": 500,
        "batch_size": 16, "eval_freq": 0, "policy_kwargs": {"net_arch": [16]}}}}))
    train("sac", "mobimanip/TrackGrasp-v0", config, tmp_path / "run", "state", n_timesteps=40, progress=False)
    doc = evaluate("mobimanip/TrackGrasp-v0", str(tmp_path / "run" / "model.zip"), 1, 100, progress=False)
    folder = shipped.write_model_card("tiny-sac", tmp_path / "run", doc, "test machine", target=tmp_path / "models")
    card = (folder / "MODEL_CARD.md").read_text()
    assert "`mobimanip/TrackGrasp-v0`" in card and "40 steps" in card and "test seeds 100-100" in card
    monkeypatch.setattr(shipped, "MODELS_DIR", tmp_path / "models")
    assert set(shipped.shipped_models()) == {"tiny-sac"}
    env = gym.make("mobimanip/TrackGrasp-v0", obs_mode="state")
    try:
        policy = shipped.make_shipped("tiny-sac")(env)
        obs, _ = env.reset(seed=100)
        assert env.action_space.contains(policy.predict(obs)[0])
    finally:
        env.close()


@pytest.mark.parametrize("goal_features", [False, True], ids=["estimate", "goal-in-estimate"])
def test_an_agent_trained_on_the_localizer_wrapper_evaluates_with_the_same_localizer(tmp_path, goal_features) -> None:
    """``env_wrapper: LocalizerObservation`` (and ``GoalInEstimatedFrame``) in training; ``mobimanip eval`` on the raw
    env runs the same localizer and features for the model (the adapter re-applies them), so the model sees what it
    was trained on."""
    from mobimanip import policies
    from mobimanip.envs.wrappers import ScaledObservation
    from mobimanip.policies import GoalInEstimatedFrame, LocalizerObservation
    from mobimanip.training.evaluate import evaluate

    keys = ["goal_in_estimate"] if goal_features else ["pose_estimate", "target"]
    features = ["mobimanip.policies.GoalInEstimatedFrame"] if goal_features else []

    config = tmp_path / "ppo.yml"
    config.write_text(yaml.safe_dump({"mobimanip/Localization-v0": {
        "policy": "MultiInputPolicy", "n_steps": 32, "batch_size": 32, "n_epochs": 1, "eval_freq": 0,
        "env_kwargs": {"max_episode_steps": 20}, "policy_kwargs": {"net_arch": [16]},
        "env_wrapper": [{"mobimanip.policies.LocalizerObservation": {"localizer": "reflector-amcl"}}, *features,
                        {"gymnasium.wrappers.FilterObservation": {"filter_keys": keys}}]}}))
    train("ppo", "mobimanip/Localization-v0", config, tmp_path / "run", n_timesteps=64, progress=False)
    model_path = str(tmp_path / "run" / "model.zip")
    doc = evaluate("mobimanip/Localization-v0", model_path, 1, 100, progress=False)
    assert doc["complete"] and len(doc["episodes"]) == 1
    raw = gym.make("mobimanip/Localization-v0", max_episode_steps=20)
    inner: gym.Env = LocalizerObservation(gym.make("mobimanip/Localization-v0", max_episode_steps=20), "reflector-amcl")
    inner = GoalInEstimatedFrame(inner) if goal_features else inner
    wrapped = ScaledObservation(gym.wrappers.FilterObservation(inner, keys))
    try:
        policy = policies.make(model_path, raw)
        obs, _ = raw.reset(seed=100)
        expected_obs, _ = wrapped.reset(seed=100)
        for step in range(3):
            action, _ = policy.predict(obs, episode_start=np.array([step == 0]))
            expected, _ = policy.model.predict(expected_obs, deterministic=True)
            np.testing.assert_array_equal(action, expected)
            assert list(expected_obs) == keys
            obs, *_ = raw.step(action)
            expected_obs, *_ = wrapped.step(action)
    finally:
        raw.close()
        wrapped.close()
