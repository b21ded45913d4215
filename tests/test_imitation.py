"""Demonstrations and imitation: ``record`` writes a reference policy's episodes as a Minari dataset (metadata,
determinism, Ctrl-C), ``behaviour_clone`` fits an SB3 actor to them (and ``mobimanip eval`` runs it), and
``demonstrations_to_buffer`` puts them into an SB3 replay buffer as SB3 stores its own transitions.

One dataset serves the module: 3 episodes of ``ibvs`` on TrackGrasp-v0 (development seeds 0-2), cut at 100 steps
so that some end by termination (a grasp) and some by truncation, 5 s on 2 cores.
"""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import minari
import numpy as np
import pytest
import torch

import mobimanip
from mobimanip import policies
from mobimanip.envs.wrappers import ScaledObservation, scale_observation
from mobimanip.training import record as record_module
from mobimanip.training.evaluate import evaluate
from mobimanip.training.imitation import (
    behaviour_clone,
    dataset_transitions,
    demonstrations_to_buffer,
    scale_action,
)
from mobimanip.training.record import datasets_root, default_dataset_id, load_demonstrations, record
from mobimanip.training.results import Interrupted, git_commit

torch.set_num_threads(1)

ENV_ID = "mobimanip/TrackGrasp-v0"
ENV_KWARGS = {"max_episode_steps": 100}
SEEDS = [0, 1, 2]
DATASET_ID = "mobimanip/trackgrasp-detection/ibvs-v0"


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """``(datasets folder, dataset folder)`` of the module's dataset."""
    root = tmp_path_factory.mktemp("datasets")
    return root, record(ENV_ID, "ibvs", len(SEEDS), SEEDS[0], root, env_kwargs=ENV_KWARGS, progress=False)


def _raw_env() -> gym.Env:
    return gym.make(ENV_ID, obs_mode="detection", **ENV_KWARGS)


def test_the_dataset_id_is_derived_from_env_mode_and_policy() -> None:
    assert default_dataset_id(ENV_ID, "ibvs", "detection") == DATASET_ID
    localization = default_dataset_id("mobimanip/Localization-v0", "reflector-amcl")
    assert localization == "mobimanip/localization/reflector-amcl-v0"


def test_record_writes_a_minari_dataset_that_minari_loads_with_its_metadata(recorded) -> None:
    root, path = recorded
    assert path == root / DATASET_ID
    with datasets_root(root):
        assert DATASET_ID in minari.list_local_datasets()
        dataset = minari.load_dataset(DATASET_ID)
    assert dataset.total_episodes == len(SEEDS)
    meta = dataset.storage.metadata["mobimanip"]
    assert meta["env_id"] == ENV_ID and meta["policy"] == "ibvs" and meta["seeds"] == SEEDS
    assert meta["env_kwargs"] == {**ENV_KWARGS, "obs_mode": "detection"}  # the policy's needs applied
    assert meta["obs_mode"] == "detection" and meta["complete"] is True
    assert meta["version"] == mobimanip.__version__ and meta["commit"] == git_commit()
    # The episodes are those of `mobimanip eval` with the same arguments: same seeds, returns and successes.
    evaluated = evaluate(ENV_ID, "ibvs", len(SEEDS), SEEDS[0], env_kwargs=ENV_KWARGS, progress=False)["episodes"]
    for ours, theirs in zip(meta["episodes"], evaluated, strict=True):
        assert (ours["seed"], ours["is_success"], ours["length"]) == (theirs["seed"], theirs["is_success"],
                                                                      theirs["length"])
        assert ours["return"] == pytest.approx(theirs["return"], abs=1e-9)
    assert meta["success_rate"] == pytest.approx(np.mean([e["is_success"] for e in evaluated]))
    episode_meta = list(dataset.storage.get_episode_metadata(range(len(SEEDS))))
    assert [m["seed"] for m in episode_meta] == SEEDS
    assert [bool(m["is_success"]) for m in episode_meta] == [e["is_success"] for e in evaluated]
    # Raw observations (the env's Dict, T + 1 per episode) and the spec that rebuilds the env.
    env = _raw_env()
    assert dataset.observation_space == env.observation_space and dataset.action_space == env.action_space
    for episode, info in zip(dataset, meta["episodes"], strict=True):
        assert len(episode) == info["length"]
        assert all(len(v) == len(episode) + 1 for v in episode.observations.values())
        assert bool(episode.terminations[-1]) != bool(episode.truncations[-1])
        assert bool(episode.truncations[-1]) == info["truncated"]
    spec = dataset.recover_environment().spec
    assert (spec.id, spec.kwargs, spec.max_episode_steps) == (ENV_ID, {"obs_mode": "detection"}, 100)
    assert dataset.recover_environment(eval_env=True).spec.max_episode_steps == 100


def test_replaying_the_recorded_actions_reproduces_every_episode(recorded) -> None:
    dataset = load_demonstrations(recorded[1])
    env = dataset.recover_environment()
    returns = [e["return"] for e in dataset.storage.metadata["mobimanip"]["episodes"]]
    for episode, seed, expected_return in zip(dataset, SEEDS, returns, strict=True):
        obs, _ = env.reset(seed=seed)
        rewards, ends = [], []
        for t, action in enumerate(episode.actions):
            for key, value in obs.items():
                np.testing.assert_array_equal(value, episode.observations[key][t], err_msg=f"{key} at step {t}")
            obs, reward, terminated, truncated, _ = env.step(action)
            rewards.append(reward)
            ends.append((terminated, truncated))
        np.testing.assert_array_equal(rewards, episode.rewards)
        assert ends[-1] == (bool(episode.terminations[-1]), bool(episode.truncations[-1]))
        assert float(np.sum(episode.rewards)) == pytest.approx(expected_return, abs=1e-9)


def test_record_refuses_what_it_cannot_record(recorded, tmp_path) -> None:
    with pytest.raises(ValueError, match=r"unknown policy 'ibvz'.*did you mean 'ibvs'"):
        record(ENV_ID, "ibvz", 1, 0, tmp_path, progress=False)
    with pytest.raises(ValueError, match=r"is for mobimanip/Localization-v0.*policies for mobimanip/TrackGrasp-v0"):
        record(ENV_ID, "reflector-amcl", 1, 0, tmp_path, progress=False)
    with pytest.raises(ValueError, match="registered reference policy, not a model zip"):
        record(ENV_ID, "runs/model.zip", 1, 0, tmp_path, progress=False)
    for episodes in (0, -1, 1.5):
        with pytest.raises(ValueError, match="episodes must be an integer >= 1"):
            record(ENV_ID, "ibvs", episodes, 0, tmp_path, progress=False)
    with pytest.raises(ValueError, match="unknown env id"):
        record("mobimanip/TrackGrasp-v9", "ibvs", 1, 0, tmp_path, progress=False)
    with pytest.raises(ValueError, match="Malformed dataset ID"):
        record(ENV_ID, "ibvs", 1, 0, tmp_path, env_kwargs={"max_episode_steps": 2}, dataset_id="bad id!",
               progress=False)
    with pytest.raises(ValueError, match=r"a dataset already exists at .*overwrite=True"):
        record(ENV_ID, "ibvs", 1, 0, recorded[0], env_kwargs=ENV_KWARGS, progress=False)
    assert list(tmp_path.iterdir()) == []


def test_ctrl_c_leaves_no_dataset_and_overwrite_replaces_only_a_finished_one(tmp_path, monkeypatch) -> None:
    short = {"max_episode_steps": 3}
    path = record(ENV_ID, "ibvs", 1, 0, tmp_path, env_kwargs=short, progress=False)
    real = record_module.run_episode
    calls = []

    def interrupted_run_episode(*args, **kwargs):
        calls.append(1)
        if len(calls) % 2 == 0:  # the second episode of each call
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(record_module, "run_episode", interrupted_run_episode)
    with pytest.raises(Interrupted, match="1 of 3 episodes recorded; nothing written"):
        record(ENV_ID, "ibvs", 3, 10, tmp_path, env_kwargs=short, overwrite=True, progress=False)
    with pytest.raises(Interrupted):
        record(ENV_ID, "ibvs", 3, 10, tmp_path, env_kwargs=short, dataset_id="mobimanip/other/ibvs-v0",
               progress=False)
    assert [p.name for p in tmp_path.iterdir()] == ["mobimanip"]  # no staging folder is left behind
    assert not (tmp_path / "mobimanip/other").exists()
    assert load_demonstrations(path).storage.metadata["mobimanip"]["seeds"] == [0]  # the old one, intact
    monkeypatch.setattr(record_module, "run_episode", real)
    record(ENV_ID, "ibvs", 2, 10, tmp_path, env_kwargs=short, overwrite=True, progress=False)
    dataset = load_demonstrations(path)
    assert dataset.storage.metadata["mobimanip"]["seeds"] == [10, 11] and dataset.total_episodes == 2


def _demo_arrays(dataset) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """The dataset's raw observations (one per transition) and its actions scaled to [-1, 1]."""
    data = dataset_transitions(dataset)
    return data["observations"], scale_action(data["actions"], dataset.action_space)


def test_behaviour_cloning_fits_the_demonstrations_and_eval_runs_the_clone(recorded, tmp_path) -> None:
    from stable_baselines3 import SAC

    dataset = load_demonstrations(recorded[1])
    model_path = behaviour_clone(recorded[1], "sac", tmp_path / "bc", epochs=100, batch_size=64, seed=0,
                                 hyperparameters={"buffer_size": 1000}, progress=False)
    assert model_path == tmp_path / "bc" / "model.zip"
    doc = json.loads((tmp_path / "bc" / "train.json").read_text())
    assert {k: doc[k] for k in ("algo", "env_id", "obs_mode", "observation_wrapper", "timesteps", "init",
                                "dataset_id", "epochs", "seed")} == {
        "algo": "sac", "env_id": ENV_ID, "obs_mode": "detection", "observation_wrapper": "ScaledObservation",
        "timesteps": 0, "init": "behaviour cloning", "dataset_id": DATASET_ID, "epochs": 100, "seed": 0}
    assert doc["env_kwargs"] == {**ENV_KWARGS, "obs_mode": "detection"} and doc["commit"] == git_commit()
    assert doc["hyperparameters"] == {"buffer_size": 1000} and len(doc["bc_losses"]) == 100
    assert doc["bc_loss"] < doc["bc_loss_initial"] - 5.0  # nats per transition

    observations, demo = _demo_arrays(dataset)
    clone = policies.make(str(model_path), _raw_env())  # the adapter scales the raw observations itself
    cloned = scale_action(clone.predict(observations, deterministic=True)[0], dataset.action_space)
    untrained = SAC("MultiInputPolicy", ScaledObservation(_raw_env()), seed=0, buffer_size=1000)
    fresh = scale_action(untrained.predict(scale_observation(observations, dataset.observation_space),
                                           deterministic=True)[0], dataset.action_space)
    mse_clone, mse_fresh = np.mean((cloned - demo) ** 2), np.mean((fresh - demo) ** 2)
    mse_constant = np.mean(demo.var(axis=0))  # the best observation-blind guess: the mean demo action
    assert mse_clone < 0.25 * min(mse_fresh, mse_constant), (mse_clone, mse_fresh, mse_constant)
    assert doc["bc_action_mse"] == pytest.approx(mse_clone, rel=1e-3, abs=1e-6)
    # `mobimanip eval` runs it on the env kwargs of its train.json.
    result = evaluate(ENV_ID, str(model_path), episodes=1, seed=0, progress=False)
    assert result["env_kwargs"] == doc["env_kwargs"] and result["episodes"][0]["length"] <= 100


def test_behaviour_cloning_is_seeded_and_clones_into_tqc(recorded, tmp_path) -> None:
    small = {"buffer_size": 1000, "policy_kwargs": {"net_arch": [32, 32]}}
    runs = {}
    for name, seed in (("a", 3), ("b", 3), ("c", 4)):
        behaviour_clone(recorded[1], "tqc", tmp_path / name, epochs=3, batch_size=128, seed=seed,
                        hyperparameters=small, progress=False)
        runs[name] = json.loads((tmp_path / name / "train.json").read_text())
    assert runs["a"]["bc_losses"] == runs["b"]["bc_losses"]
    assert runs["a"]["bc_losses"] != runs["c"]["bc_losses"]
    assert runs["a"]["hyperparameters"] == small  # as given (SB3 adds use_sde to its own copy)
    clone = policies.make(str(tmp_path / "a" / "model.zip"), _raw_env())
    assert clone.algo == "tqc" and type(clone.model).__name__ == "TQC"


def test_behaviour_clone_refuses_bad_arguments(recorded, tmp_path) -> None:
    with pytest.raises(ValueError, match="behaviour cloning builds one of"):
        behaviour_clone(recorded[1], "ppo", tmp_path, epochs=1, batch_size=1, seed=0)
    for epochs, batch_size in ((0, 8), (1, 0), (True, 8)):
        with pytest.raises(ValueError, match="must be an integer >= 1"):
            behaviour_clone(recorded[1], "sac", tmp_path, epochs=epochs, batch_size=batch_size, seed=0)
    with pytest.raises(ValueError, match="learning_rate must be > 0"):
        behaviour_clone(recorded[1], "sac", tmp_path, epochs=1, batch_size=8, seed=0, learning_rate=0.0)
    with pytest.raises(ValueError, match="holds no Minari dataset"):
        behaviour_clone(tmp_path, "sac", tmp_path / "out", epochs=1, batch_size=8, seed=0)
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "model.zip").write_bytes(b"")
    with pytest.raises(ValueError, match=r"already holds model\.zip"):
        behaviour_clone(recorded[1], "sac", tmp_path / "run", epochs=1, batch_size=8, seed=0)


def test_demonstrations_fill_a_replay_buffer_as_sb3_stores_transitions(recorded) -> None:
    from stable_baselines3 import SAC
    from stable_baselines3.common.buffers import ReplayBuffer

    dataset = load_demonstrations(recorded[1])
    model = SAC("MultiInputPolicy", ScaledObservation(_raw_env()), seed=0, buffer_size=1000)
    buffer = model.replay_buffer
    added = demonstrations_to_buffer(dataset, buffer, model.env)
    data = dataset_transitions(dataset)
    n = dataset.total_steps
    assert added == n == len(data["rewards"]) and buffer.pos == n and not buffer.full
    observations = scale_observation(data["observations"], dataset.observation_space)
    next_observations = scale_observation(data["next_observations"], dataset.observation_space)
    for key in dataset.observation_space.spaces:
        np.testing.assert_array_equal(buffer.observations[key][:n, 0], observations[key])
        np.testing.assert_array_equal(buffer.next_observations[key][:n, 0], next_observations[key])
        assert np.abs(buffer.observations[key][:n]).max() <= 1.0
    np.testing.assert_array_equal(buffer.actions[:n, 0], scale_action(data["actions"], dataset.action_space))
    np.testing.assert_allclose(buffer.actions[:n, 0], model.policy.scale_action(data["actions"]), atol=1e-6)
    np.testing.assert_array_equal(buffer.rewards[:n, 0], data["rewards"].astype(np.float32))
    terminated, truncated = data["terminations"], data["truncations"]
    assert terminated.any() and truncated.any(), "the fixture should end episodes both ways (max_episode_steps)"
    np.testing.assert_array_equal(buffer.dones[:n, 0], terminated | truncated)
    np.testing.assert_array_equal(buffer.timeouts[:n, 0], truncated & ~terminated)
    assert buffer.dones[:n].sum() == dataset.total_episodes
    # Each episode's last transition leads to its final observation, the next episode starts at its reset one.
    first = dataset[1]
    np.testing.assert_array_equal(buffer.observations["joint_pos"][len(dataset[0]), 0],
                                  scale_observation(first.observations, dataset.observation_space)["joint_pos"][0])

    with pytest.raises(ValueError, match="more than the replay buffer holds"):
        small = SAC("MultiInputPolicy", ScaledObservation(_raw_env()), seed=0, buffer_size=100)
        demonstrations_to_buffer(dataset, small.replay_buffer, small.env)
    with pytest.raises(ValueError, match="wrap the env as mobimanip train does"):
        demonstrations_to_buffer(dataset, buffer, _raw_env())
    with pytest.raises(ValueError, match="was recorded on mobimanip/TrackGrasp-v0"):
        demonstrations_to_buffer(dataset, buffer, gym.make("mobimanip/Localization-v0"))
    flat = ReplayBuffer(10, gym.spaces.Box(-1, 1, (3,)), dataset.action_space)
    with pytest.raises(TypeError, match="DictReplayBuffer"):
        demonstrations_to_buffer(dataset, flat, model.env)


def test_fine_tuning_starts_from_the_cloned_actor_with_the_demos_in_the_buffer(recorded, tmp_path) -> None:
    """``train(init_from=..., demos=...)``: the actor is the clone's (the critic warm-up leaves it so), the buffer
    holds every demonstration transition, the critics have been fitted, and the clone acts from the first step."""
    import yaml
    from stable_baselines3 import SAC

    from mobimanip.training import train as train_module

    arch = {"net_arch": [32, 32]}
    clone_path = behaviour_clone(recorded[1], "sac", tmp_path / "bc", epochs=3, batch_size=64, seed=0,
                                 hyperparameters={"policy_kwargs": arch}, progress=False)
    config = tmp_path / "sac.yml"
    config.write_text(yaml.safe_dump({ENV_ID: {"detection": {
        "policy": "MultiInputPolicy", "env_kwargs": {"obs_mode": "detection", **ENV_KWARGS}, "buffer_size": 5000,
        "batch_size": 32, "policy_kwargs": arch, "eval_freq": 0, "critic_warmup_steps": 20}}}))
    seen = {}
    real = train_module._start_from_clone

    def spy(model, *args, **kwargs):
        critic_before = [p.detach().clone() for p in model.policy.critic.parameters()]
        real(model, *args, **kwargs)
        seen["actor"] = {k: v.detach().clone() for k, v in model.policy.actor.state_dict().items()}
        after = model.policy.critic.parameters()
        seen["critic_moved"] = any(not torch.equal(a, b) for a, b in zip(critic_before, after, strict=True))
        seen["buffer"] = model.replay_buffer.size()
        seen["learning_starts"] = model.learning_starts

    train_module._start_from_clone = spy
    try:
        record_doc = train_module.train("sac", ENV_ID, config, tmp_path / "ft", "detection", n_timesteps=2,
                                        init_from=tmp_path / "bc", demos=recorded[1], progress=False)
    finally:
        train_module._start_from_clone = real
    clone = SAC.load(str(clone_path), device="cpu")
    for key, value in clone.policy.actor.state_dict().items():
        assert torch.equal(seen["actor"][key], value), key
    transitions = len(dataset_transitions(load_demonstrations(recorded[1]))["rewards"])
    assert seen["buffer"] == transitions == record_doc["demo_transitions"]
    assert seen["critic_moved"] and seen["learning_starts"] == 0
    with pytest.raises(ValueError, match="off-policy agent without HER"):
        train_module.train("ppo", ENV_ID, None, tmp_path / "ppo", "detection", init_from=tmp_path / "bc")
