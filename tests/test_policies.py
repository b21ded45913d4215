"""The policy interface, the registry, the dead-reckoning reference, the SB3 adapter and evaluation."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

import mobimanip  # noqa: F401
from mobimanip import policies
from mobimanip.classical.navigation import GoToPoseController
from mobimanip.geometry import wrap_angle
from mobimanip.training.evaluate import evaluate

QUIET = {"initial_pose_std": (0, 0, 0), "odometry_alphas": (0, 0, 0, 0), "slip_std": (0, 0)}
RESULT_KEYS = {"env_id", "env_kwargs", "policy", "policy_kwargs", "seeds", "episodes", "summary", "version",
               "commit"}


def test_registry_lists_and_rejects_names() -> None:
    names = [p.name for p in policies.list_policies()]
    assert "dead-reckoning" in names
    env = gym.make("mobimanip/Localization-v0")
    with pytest.raises(KeyError, match="dead-reckoning"):  # the message lists what exists
        policies.make("no-such-policy", env)
    env.close()


def test_go_to_pose_controller_reaches_a_pose_on_a_perfect_unicycle() -> None:
    ctrl = GoToPoseController(dt=0.05)
    pose, target = np.array([0.0, 0.0, 0.0]), np.array([1.2, -0.7, 2.5])
    for _ in range(2000):
        v, w = ctrl.command(pose, target)
        pose = pose + np.array([v * np.cos(pose[2]) * 0.05, v * np.sin(pose[2]) * 0.05, w * 0.05])
        if ctrl.phase == "done":
            break
    assert ctrl.phase == "done"
    assert np.hypot(*(pose[:2] - target[:2])) < 0.004
    assert abs(wrap_angle(pose[2] - target[2])) < np.radians(0.3)
    assert np.array_equal(ctrl.command(pose, target), np.zeros(2))  # stays stopped


def test_dead_reckoning_succeeds_without_noise_and_fails_with_the_default_noise() -> None:
    quiet = evaluate("mobimanip/Localization-v0", "dead-reckoning", episodes=4, seed=0, env_kwargs=QUIET,
                     progress=False)
    assert quiet["summary"]["success_rate"] == 1.0
    assert quiet["summary"]["position_error"]["mean"] < 0.005
    noisy = evaluate("mobimanip/Localization-v0", "dead-reckoning", episodes=4, seed=0, progress=False)
    # A 10 cm start-pose guess error cannot be undone by odometry alone.
    assert noisy["summary"]["success_rate"] == 0.0
    assert noisy["summary"]["position_error"]["mean"] > 0.03


def test_classical_policy_works_with_sb3_evaluate_policy_on_a_vec_env() -> None:
    venv = DummyVecEnv([lambda: Monitor(gym.make("mobimanip/Localization-v0", **QUIET))] * 2)
    venv.seed(0)
    policy = policies.make("dead-reckoning", venv.envs[0])
    rewards, lengths = evaluate_policy(policy, venv, n_eval_episodes=4, return_episode_rewards=True)
    venv.close()
    # Each successful episode earns about its start distance (>= 1.5 m) plus the +1 success bonus.
    assert len(rewards) == 4 and min(rewards) > 2.0
    assert max(lengths) < 800


def test_evaluation_writes_the_results_file_and_is_reproducible(tmp_path) -> None:
    out = tmp_path / "res.json"
    doc = evaluate("mobimanip/Localization-v0", "dead-reckoning", episodes=3, seed=10, out=out, progress=False)
    on_disk = json.loads(out.read_text())
    assert on_disk == doc and doc.keys() >= RESULT_KEYS
    assert doc["seeds"] == [10, 11, 12] and len(doc["episodes"]) == 3
    errors = [e["position_error"] for e in doc["episodes"]]
    assert doc["summary"]["position_error"]["mean"] == pytest.approx(np.mean(errors))
    assert doc["summary"]["position_error"]["std"] == pytest.approx(np.std(errors))
    again = evaluate("mobimanip/Localization-v0", "dead-reckoning", episodes=3, seed=10, progress=False)
    assert again["episodes"] == doc["episodes"]


def test_sb3_model_runs_behind_the_same_interface(tmp_path) -> None:
    import torch
    from stable_baselines3 import PPO

    from mobimanip.policies.sb3 import SB3Policy

    torch.set_num_threads(1)
    env = gym.make("mobimanip/Localization-v0")
    model = PPO("MultiInputPolicy", env, n_steps=64, batch_size=32, n_epochs=1, seed=0, device="cpu")
    model.learn(64)
    path = tmp_path / "ppo_localization.zip"
    model.save(path)
    env.close()
    env = gym.make("mobimanip/Localization-v0")
    with pytest.raises(ValueError, match=r"no train\.json beside it names the SB3 algorithm"):
        policies.make(str(path), env)  # a zip from elsewhere: the algorithm is not guessed from its keys
    policy = policies.make(str(path), env, algo="ppo")
    assert isinstance(policy, SB3Policy)
    obs, _ = env.reset(seed=0)
    action, _ = policy.predict(obs)
    assert env.action_space.contains(action.astype(np.float32))
    np.testing.assert_array_equal(action, model.predict(obs, deterministic=True)[0])
    env.close()
    doc = evaluate("mobimanip/Localization-v0", str(path), episodes=1, seed=0, policy_kwargs={"algo": "ppo"},
                   progress=False)
    assert doc["policy"] == str(path) and len(doc["episodes"]) == 1
    with pytest.raises(ValueError, match="not a Stable-Baselines3 PPO model"):
        bad = tmp_path / "bad.zip"
        bad.write_bytes(b"not a zip")
        SB3Policy(bad, algo="ppo")


def test_policy_rejects_non_finite_observations() -> None:
    env = gym.make("mobimanip/Localization-v0")
    policy = policies.make("dead-reckoning", env)
    obs, _ = env.reset(seed=0)
    obs["odometry"][0] = np.nan
    with pytest.raises(ValueError, match="odometry"):
        policy.predict(obs)
    env.close()


@pytest.mark.parametrize(("name", "env_id"), [("dagger-localization-docking", "mobimanip/Localization-v0"),
                                              ("dagger-approach-navigation", "mobimanip/Approach-v0")])
def test_a_shipped_agent_on_a_localizer_loads_by_name_and_succeeds(name: str, env_id: str) -> None:
    """The shipped agents trained on top of reflector AMCL (0.79 and 0.64 on test seeds 100-199 per their cards)
    succeed on development seeds too, from the raw observations: the adapter runs their localizer and features."""
    from mobimanip.training.evaluate import run_episode

    env = gym.make(env_id)
    try:
        learner = policies.make(name, env)
        records = [run_episode(env, learner, seed) for seed in range(4)]
        assert sum(r["is_success"] for r in records) >= 2, records
    finally:
        env.close()
