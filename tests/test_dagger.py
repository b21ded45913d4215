"""DAgger (``mobimanip.training.dagger``): the teacher-student env chain, the iterations' bookkeeping, the model it
saves (run like any trained model, in the student's own env), and a resume that gives the uninterrupted run.

The runs are tiny: TrackGrasp-v0 with the ``ibvs`` expert (which needs ``obs_mode="detection"``) teaching a
student in ``obs_mode="state"``, episodes cut at 40 steps, one or two episodes per iteration.
"""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

import mobimanip  # noqa: F401  (registers the envs)
from mobimanip import policies
from mobimanip.protocol import DEV_SEEDS, TEST_SEEDS
from mobimanip.training import dagger as dagger_module
from mobimanip.training.dagger import DaggerConfig, StateView, build_envs, dagger, resume_dagger, rollout_seed
from mobimanip.training.results import Interrupted

torch.set_num_threads(1)

ENV_ID = "mobimanip/TrackGrasp-v0"
ENTRY = {"policy": "MultiInputPolicy", "env_kwargs": {"obs_mode": "state", "max_episode_steps": 40},
         "policy_kwargs": {"net_arch": [32, 32]}}
TINY = DaggerConfig(iterations=2, episodes=1, epochs=2, batch_size=64, dev_episodes=0)


def test_state_view_shows_what_the_state_mode_observes():
    """At the same seed the detection env seen through StateView and the state-mode env agree on every key."""
    teacher = StateView(gym.make(ENV_ID, obs_mode="detection"))
    student = gym.make(ENV_ID, obs_mode="state")
    try:
        assert teacher.observation_space == student.observation_space
        seen, _ = teacher.reset(seed=7)
        truth, _ = student.reset(seed=7)
        assert set(seen) == set(truth) == {"joint_pos", "joint_vel", "gripper", "target_cam"}
        for key in truth:
            np.testing.assert_array_equal(seen[key], truth[key])
        assert np.linalg.norm(truth["target_cam"]) > 0.1  # the target is in front of the camera, not at zero
    finally:
        teacher.close()
        student.close()


def test_state_view_refuses_an_env_without_a_state_observation():
    env = gym.make("mobimanip/Localization-v0")
    try:
        with pytest.raises(ValueError, match="only TrackGrasp"):
            StateView(env)
    finally:
        env.close()


def test_build_envs_gives_the_expert_its_mode_and_the_student_the_state():
    envs = build_envs(ENV_ID, "ibvs", ENTRY)
    try:
        obs, _ = envs.student.reset(seed=3)
        assert "detection" in envs.tap.observation and "target_cam" not in envs.tap.observation
        assert set(obs) == {"joint_pos", "joint_vel", "gripper", "target_cam"}
        assert all(np.all(np.abs(v) <= 1.0) for v in obs.values())  # scaled as mobimanip train scales
    finally:
        envs.close()


def test_a_privileged_teacher_sees_the_state_while_the_student_sees_the_detection():
    envs = build_envs(ENV_ID, "state-servo", {"policy": "MultiInputPolicy", "env_kwargs": {"obs_mode": "detection"}})
    try:
        obs, _ = envs.student.reset(seed=3)
        assert "detection" in obs and "target_cam" not in obs
        teacher = envs.expert_observation()
        assert set(teacher) == {"joint_pos", "joint_vel", "gripper", "target_cam"}
        assert envs.student_mode == "detection"
        expert = policies.make("state-servo", envs.expert_env)
        action, _ = expert.predict(teacher)
        assert envs.student.action_space.contains(np.asarray(action, np.float32))
    finally:
        envs.close()


def test_two_modes_neither_of_them_the_state_are_refused():
    with pytest.raises(ValueError, match="only 'state' can be derived"):
        build_envs(ENV_ID, "ibvs", {"policy": "MultiInputPolicy", "env_kwargs": {"obs_mode": "rgbd"}})


def test_rollout_seeds_are_never_development_or_test_seeds():
    seeds = {rollout_seed(s, i, j) for s in range(3) for i in range(10) for j in (0, 999)}
    assert not seeds & set(DEV_SEEDS) and not seeds & set(TEST_SEEDS)
    assert rollout_seed(0, 1, 0) != rollout_seed(1, 0, 0) != rollout_seed(0, 0, 1)


@pytest.mark.parametrize(("field", "value", "match"), [
    ("iterations", 0, "iterations must be an integer >= 1"),
    ("episodes", 1000, "episodes must be an integer in"),
    ("beta_decay", 1.5, "beta_decay must lie in"),
    ("dev_episodes", 101, "dev_episodes must be"),
    ("learning_rate", 0.0, "learning_rate must be > 0"),
])
def test_bad_settings_are_refused_with_their_value(field, value, match):
    with pytest.raises(ValueError, match=match):
        DaggerConfig(**{field: value})


def test_beta_halves_after_the_expert_only_first_iteration():
    config = DaggerConfig()
    assert [config.beta(i) for i in range(4)] == [1.0, 0.5, 0.25, 0.125]


def test_a_run_labels_the_learners_states_and_saves_a_model_that_runs_in_the_state_env(tmp_path):
    path = dagger(ENV_ID, "ibvs", tmp_path / "run", ENTRY, TINY, seed=0, progress=False, log=None)
    state = json.loads((tmp_path / "run" / "dagger.json").read_text())
    first, second = state["iterations"]
    assert first["beta"] == 1.0 and first["expert_share"] == 1.0
    assert second["beta"] == 0.5 and 0.0 < second["expert_share"] < 1.0
    assert second["total_transitions"] == first["transitions"] + second["transitions"]
    assert first["seeds"] == [rollout_seed(0, 0, 0)] * 2 and second["seeds"] == [rollout_seed(0, 1, 0)] * 2
    with np.load(tmp_path / "run" / "data_01.npz") as data:
        assert data["actions"].shape == (second["transitions"], 7)
        assert data["obs/target_cam"].shape == (second["transitions"], 3)
    assert (tmp_path / "run" / "learning_curve.png").stat().st_size > 10_000
    assert state["selected_iteration"] == 1  # without development seeds: the last iterate
    assert (tmp_path / "run" / "model.zip").read_bytes() == (tmp_path / "run" / "last_model.zip").read_bytes()
    record = json.loads((tmp_path / "run" / "train.json").read_text())
    assert record["init"] == "DAgger" and record["dataset_policy"] == "ibvs"
    assert record["env_kwargs"]["obs_mode"] == "state" and record["dagger_iterations"] == 2

    from mobimanip.policies import shipped

    evaluation = {"summary": {"success_rate": 0.5, "success_ci": [0.1, 0.9]}, "seeds": [100, 101], "commit": "abc"}
    card = shipped.write_model_card("tiny-dagger", tmp_path / "run", evaluation, "test machine",
                                    target=tmp_path / "models") / "MODEL_CARD.md"
    assert "DAgger from `ibvs` into a SAC actor" in card.read_text() and "iteration 1 of 2" in card.read_text()

    env = gym.make(ENV_ID, obs_mode="state")
    try:
        learner = policies.make(str(path), env)
        obs, _ = env.reset(seed=0)
        action, _ = learner.predict(obs)
        assert env.action_space.contains(np.asarray(action, np.float32))
    finally:
        env.close()


def test_an_interrupted_run_resumes_to_the_uninterrupted_result(tmp_path, monkeypatch):
    dagger(ENV_ID, "ibvs", tmp_path / "whole", ENTRY, TINY, seed=1, progress=False, log=None)

    real_collect, calls = dagger_module.collect, []

    def collect_then_stop(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real_collect(*args, **kwargs)

    monkeypatch.setattr(dagger_module, "collect", collect_then_stop)
    with pytest.raises(Interrupted, match="1 DAgger iteration"):
        dagger(ENV_ID, "ibvs", tmp_path / "parts", ENTRY, TINY, seed=1, progress=False, log=None)
    assert len(json.loads((tmp_path / "parts" / "dagger.json").read_text())["iterations"]) == 1
    monkeypatch.setattr(dagger_module, "collect", real_collect)
    resume_dagger(tmp_path / "parts", progress=False, log=None)

    whole = json.loads((tmp_path / "whole" / "dagger.json").read_text())["iterations"]
    parts = json.loads((tmp_path / "parts" / "dagger.json").read_text())["iterations"]
    assert [it["nll"] for it in parts] == [it["nll"] for it in whole]
    with np.load(tmp_path / "whole" / "data_01.npz") as a, np.load(tmp_path / "parts" / "data_01.npz") as b:
        np.testing.assert_array_equal(a["actions"], b["actions"])


def test_the_output_is_the_iterate_best_on_the_development_seeds(tmp_path, monkeypatch):
    successes = iter([0.5, 0.25])
    monkeypatch.setattr(dagger_module, "_dev_success", lambda *args: next(successes))
    with_dev = DaggerConfig(iterations=2, episodes=1, epochs=2, batch_size=64, dev_episodes=2)
    dagger(ENV_ID, "ibvs", tmp_path / "run", ENTRY, with_dev, seed=0, progress=False, log=None)
    state = json.loads((tmp_path / "run" / "dagger.json").read_text())
    assert state["selected_iteration"] == 0
    assert (tmp_path / "run" / "model.zip").read_bytes() != (tmp_path / "run" / "last_model.zip").read_bytes()
    record = json.loads((tmp_path / "run" / "train.json").read_text())
    assert (record["selected_iteration"], record["selected_dev_success"], record["dagger_iterations"]) == (0, 0.5, 2)
    assert record["dataset_transitions"] == state["iterations"][0]["total_transitions"]


def test_a_finished_run_goes_on_for_more_iterations(tmp_path):
    one = DaggerConfig(iterations=1, episodes=1, epochs=2, batch_size=64, dev_episodes=0)
    dagger(ENV_ID, "ibvs", tmp_path / "run", ENTRY, one, seed=2, progress=False, log=None)
    resume_dagger(tmp_path / "run", iterations=2, progress=False, log=None)
    state = json.loads((tmp_path / "run" / "dagger.json").read_text())
    assert [it["beta"] for it in state["iterations"]] == [1.0, 0.5] and state["settings"]["config"]["iterations"] == 2
    with pytest.raises(ValueError, match="may change iterations and max_minutes only"):
        dagger("", "", tmp_path / "run", {}, DaggerConfig(), 0, resume=True, progress=False, log=None,
               more={"epochs": 5})


def test_a_run_folder_is_not_overwritten_and_a_missing_run_not_resumed(tmp_path):
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "dagger.json").write_text("{}")
    with pytest.raises(ValueError, match="already holds a DAgger run"):
        dagger(ENV_ID, "ibvs", tmp_path / "run", ENTRY, TINY, seed=0, progress=False, log=None)
    with pytest.raises(ValueError, match="holds no DAgger run"):
        resume_dagger(tmp_path / "empty", progress=False, log=None)


def test_an_expert_for_another_env_is_refused(tmp_path):
    with pytest.raises(ValueError, match="policy 'navigator' is for"):
        dagger(ENV_ID, "navigator", tmp_path / "run", ENTRY, TINY, seed=0, progress=False, log=None)


def test_the_cli_trains_and_says_where(tmp_path, capsys):
    from mobimanip.cli import main

    config = tmp_path / "student.yml"
    config.write_text(f"{ENV_ID}:\n  policy: MultiInputPolicy\n"
                      "  env_kwargs: {obs_mode: state, max_episode_steps: 20}\n  policy_kwargs: {net_arch: [16]}\n")
    status = main(["dagger", "--env", ENV_ID, "--expert", "ibvs", "--config", str(config), "--iterations", "1",
                   "--episodes", "1", "--epochs", "1", "--dev-episodes", "1", "--out", str(tmp_path / "run"),
                   "--quiet"])
    assert status == 0
    assert "learned policy written" in capsys.readouterr().out
    assert Path(tmp_path / "run" / "model.zip").is_file()
    assert main(["dagger", "--env", ENV_ID, "--out", str(tmp_path / "other")]) == 2


def test_an_interrupt_while_an_iteration_is_written_waits_for_the_whole_of_it():
    import os
    import signal

    written = []
    with pytest.raises(KeyboardInterrupt, match=f"signal {int(signal.SIGTERM)}"), dagger_module._deferred_interrupts():
        os.kill(os.getpid(), signal.SIGTERM)
        written.append("data")
        written.append("state")
    assert written == ["data", "state"]


def test_the_shipped_dagger_model_loads_by_name_and_grasps():
    """``dagger-trackgrasp-state`` (0.94 on test seeds 100-199 per its card) grasps on development seeds too."""
    from mobimanip.training.evaluate import run_episode

    env = gym.make(ENV_ID, obs_mode="state")
    try:
        learner = policies.make("dagger-trackgrasp-state", env)
        successes = [run_episode(env, learner, seed)["is_success"] for seed in range(4)]
        assert sum(successes) >= 2, successes
    finally:
        env.close()


def test_the_experts_kwargs_build_it_and_are_recorded(tmp_path, monkeypatch):
    """``expert_kwargs`` go to the expert's factory, into ``dagger.json`` (a resume rebuilds the same expert) and
    into ``train.json`` (``dataset_policy_kwargs``)."""
    built = []
    make = dagger_module.policies.make

    def recording_make(name, env, **kwargs):
        built.append((name, kwargs))
        return make(name, env, **kwargs)

    monkeypatch.setattr(dagger_module.policies, "make", recording_make)
    one = DaggerConfig(iterations=1, episodes=1, epochs=1, batch_size=64, dev_episodes=0)
    dagger(ENV_ID, "ibvs", tmp_path / "run", ENTRY, one, seed=0, progress=False, log=None,
           expert_kwargs={"track_depth": 0.3})
    assert built == [("ibvs", {"track_depth": 0.3})]
    settings = json.loads((tmp_path / "run" / "dagger.json").read_text())["settings"]
    assert settings["expert_kwargs"] == {"track_depth": 0.3}
    assert json.loads((tmp_path / "run" / "train.json").read_text())["dataset_policy_kwargs"] == {"track_depth": 0.3}
    resume_dagger(tmp_path / "run", iterations=2, progress=False, log=None)
    assert built[-1] == ("ibvs", {"track_depth": 0.3})
