"""The ``mobimanip`` command in-process (``main([...])``): one-line user errors, ``--debug``, ``--version`` and
``--help``, Ctrl-C and ``--resume``, the env kwargs a policy declares, the packaged env-kwargs examples."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import pytest

import mobimanip
from mobimanip import policies
from mobimanip.cli import main
from mobimanip.training.evaluate import (
    accepted_env_kwargs,
    gather_env_kwargs,
    load_env_kwargs,
    make_env,
    packaged_env_kwargs,
    parse_env_kwarg,
    resolve_env_kwargs,
)

#: Short, cheap Localization-v0 episodes (about 70 steps of dead reckoning).
CHEAP = ["--env-kwarg", "distance_range=[1.5, 2.0]", "--env-kwarg", "lidar_beams=90"]


def _eval(*extra: str) -> list[str]:
    return ["eval", "--env", "mobimanip/Localization-v0", "--policy", "dead-reckoning", "--quiet", *CHEAP, *extra]


def _one_error_line(capsys, command: str = "eval") -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith(f"mobimanip {command}: error: ")
    return err[0]


# -- item 4: user errors in one line ------------------------------------------------------------------
def test_a_typo_key_in_an_env_kwargs_file_is_one_line_naming_file_key_and_suggestion(tmp_path, capsys) -> None:
    path = tmp_path / "kwargs.yml"
    path.write_text("obs_mod: detection\n")
    rc = main(["eval", "--env", "mobimanip/TrackGrasp-v0", "--policy", "ibvs", "--env-kwargs", str(path)])
    line = _one_error_line(capsys)
    assert rc == 2
    assert str(path) in line and "'obs_mod'" in line and "did you mean 'obs_mode'" in line
    assert "object_speed" in line  # the valid choices


def test_a_type_error_from_env_construction_is_one_line_naming_the_kwarg(capsys) -> None:
    rc = main([*_eval(), "--env-kwarg", "max_linear_speed=fast"])
    line = _one_error_line(capsys)
    assert rc == 2 and "max_linear_speed='fast'" in line and "--env-kwarg" in line


def test_malformed_yaml_is_one_line_naming_file_and_line(tmp_path, capsys) -> None:
    path = tmp_path / "kwargs.yml"
    path.write_text("distance_range: [1.5, 2.0]\nlidar_beams: [90\n")
    rc = main(_eval("--env-kwargs", str(path)))
    line = _one_error_line(capsys)
    assert rc == 2 and f"{path}:3" in line and "malformed YAML" in line


def test_a_model_fed_the_wrong_observation_mode_is_a_clear_message_not_a_bare_key(tmp_path, capsys) -> None:
    import torch
    from stable_baselines3 import PPO

    torch.set_num_threads(1)
    env = gym.make("mobimanip/TrackGrasp-v0", obs_mode="detection")
    PPO("MultiInputPolicy", env, n_steps=16, batch_size=16, seed=0, device="cpu").save(tmp_path / "ppo.zip")
    env.close()
    record = {"algo": "ppo", "env_id": "mobimanip/TrackGrasp-v0", "env_kwargs": {"obs_mode": "detection"},
              "obs_mode": "detection"}  # what ``mobimanip train`` writes beside the model
    (tmp_path / "train.json").write_text(json.dumps(record))
    rc = main(["eval", "--env", "mobimanip/TrackGrasp-v0", "--policy", str(tmp_path / "ppo.zip"), "--episodes", "1",
               "--env-kwarg", "obs_mode=state", "--quiet"])
    line = _one_error_line(capsys)
    assert rc == 2 and "'detection'" in line and "obs_mode" in line and "'state'" in line


def test_unknown_env_id_and_policy_get_a_close_match(capsys) -> None:
    assert main(["eval", "--env", "mobimanip/Localisation-v0", "--policy", "amcl"]) == 2
    assert "did you mean 'mobimanip/Localization-v0'" in _one_error_line(capsys)
    assert main(["eval", "--env", "mobimanip/Localization-v0", "--policy", "reflector-amlc"]) == 2
    assert "did you mean 'reflector-amcl'" in _one_error_line(capsys)
    assert main(["eval", "--env", "mobimanip/Localization-v0", "--policy", "ibvs"]) == 2
    assert "dead-reckoning" in _one_error_line(capsys)  # the policies that fit


def test_a_bad_env_kwarg_flag_names_the_form(capsys) -> None:
    assert main(_eval("--env-kwarg", "distance_range")) == 2
    assert "KEY=VALUE" in _one_error_line(capsys)


def test_debug_shows_the_traceback_instead(tmp_path) -> None:
    path = tmp_path / "kwargs.yml"
    path.write_text("obs_mod: detection\n")
    with pytest.raises(ValueError, match="obs_mod"):
        main(["--debug", "eval", "--env", "mobimanip/TrackGrasp-v0", "--policy", "ibvs", "--env-kwargs", str(path)])
    with pytest.raises(ValueError, match="obs_mod"):  # also after the command
        main(["eval", "--env", "mobimanip/TrackGrasp-v0", "--policy", "ibvs", "--env-kwargs", str(path), "--debug"])


# -- item 7: --version and --help ---------------------------------------------------------------------
def test_version_and_help_with_defaults_env_ids_and_policies(capsys) -> None:
    with pytest.raises(SystemExit) as stop:
        main(["--version"])
    assert stop.value.code == 0 and capsys.readouterr().out.strip() == f"mobimanip {mobimanip.__version__}"
    for argv in (["--help"], ["eval", "--help"]):
        with pytest.raises(SystemExit):
            main(argv)
        text = " ".join(capsys.readouterr().out.split())
        assert all(env_id in text for env_id in mobimanip.ENV_IDS)
        assert all(spec.name in text for spec in policies.list_policies())
    assert "(default: 10)" in text  # eval --episodes


# -- item 3: the env kwargs a policy needs --------------------------------------------------------------
def test_eval_ibvs_on_trackgrasp_applies_the_detection_mode_it_declares(tmp_path, capsys) -> None:
    out = tmp_path / "r.json"
    rc = main(["eval", "--env", "mobimanip/TrackGrasp-v0", "--policy", "ibvs", "--episodes", "1", "--seed", "100",
               "--env-kwarg", "object_speed=0.0", "--out", str(out), "--quiet"])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    assert "policy ibvs needs env kwargs obs_mode='detection': applied" in captured.out
    doc = json.loads(out.read_text())
    assert doc["env_kwargs"] == {"object_speed": 0.0, "obs_mode": "detection"} and doc["complete"] is True


def test_a_user_kwarg_that_conflicts_with_the_policy_is_an_error(capsys) -> None:
    rc = main(["eval", "--env", "mobimanip/TrackGrasp-v0", "--policy", "ibvs-predictive", "--env-kwarg",
               "obs_mode=state"])
    line = _one_error_line(capsys)
    assert rc == 2 and "obs_mode='detection'" in line and "obs_mode='state'" in line and "--env-kwarg" in line
    kwargs, note = resolve_env_kwargs("mobimanip/TrackGrasp-v0", "ibvs", {"obs_mode": "detection"})
    assert kwargs == {"obs_mode": "detection"} and note is None  # the same value is no conflict, nothing to say


def test_policies_lists_env_ids_and_needs(capsys) -> None:
    assert main(["policies"]) == 0
    lines = capsys.readouterr().out.splitlines()
    ibvs = next(line for line in lines if line.startswith("ibvs "))
    assert "mobimanip/TrackGrasp-v0" in ibvs and "obs_mode=detection" in ibvs
    amcl = next(line for line in lines if line.startswith("amcl "))
    assert "mobimanip/Localization-v0" in amcl and "obs_mode" not in amcl
    assert policies.get_spec("ibvs").env_kwargs == {"obs_mode": "detection"}


def test_env_kwarg_values_are_yaml_scalars(tmp_path) -> None:
    assert parse_env_kwarg("object_speed=0.1") == ("object_speed", 0.1)
    assert parse_env_kwarg("camera_size=[64, 64]") == ("camera_size", [64, 64])
    assert parse_env_kwarg("lighting=dark") == ("lighting", "dark")
    assert parse_env_kwarg("target=null") == ("target", None)
    with pytest.raises(ValueError, match="KEY=VALUE"):
        parse_env_kwarg("=3")
    path = tmp_path / "k.yml"
    path.write_text("object_speed: 0.2\nlighting: dark\n")
    kwargs, origins = gather_env_kwargs(path, ["object_speed=0.1"])
    assert kwargs == {"object_speed": 0.1, "lighting": "dark"}  # the flag wins over the file
    assert origins == {"object_speed": "--env-kwarg", "lighting": str(path)}


@pytest.mark.parametrize("name", sorted(packaged_env_kwargs()))
def test_each_packaged_env_kwargs_example_loads_builds_its_env_and_changes_only_what_it_names(name: str) -> None:
    env_id = "mobimanip/" + name.split("_", 1)[0]
    assert env_id in mobimanip.ENV_IDS, f"{name}: the file name must start with an env name, e.g. TrackGrasp-v0_"
    kwargs = load_env_kwargs(name)
    assert kwargs
    table = gym.envs.registration.load_env_creator(gym.spec(env_id).entry_point).kwargs_table
    for key, value in kwargs.items():
        assert key in accepted_env_kwargs(env_id)
        default = table.default(key)
        assert value != (list(default) if isinstance(default, tuple) else default), f"{key} repeats the default"
    env = make_env(env_id, kwargs)
    try:
        env.reset(seed=0)
    finally:
        env.close()


def test_there_are_example_files_for_every_env() -> None:
    names = packaged_env_kwargs()
    assert {"mobimanip/" + n.split("_", 1)[0] for n in names} == set(mobimanip.ENV_IDS)
    source = Path(mobimanip.__file__).parent / "configs" / "env_kwargs"
    assert sorted(p.stem for p in source.glob("*.yml")) == sorted(names)


# -- item 2: Ctrl-C keeps the finished episodes; --resume --------------------------------------------
def test_ctrl_c_from_a_policy_keeps_the_finished_episodes_and_resume_completes(tmp_path, capsys,
                                                                             monkeypatch) -> None:
    out = tmp_path / "r.json"
    real_make = policies.make

    def interrupting_make(name, env, **kwargs):
        policy = real_make(name, env, **kwargs)
        episodes = {"n": 0}

        class Interrupting:
            def predict(self, obs, state=None, episode_start=None, deterministic=True):
                if episode_start is not None and episode_start.any():
                    episodes["n"] += 1
                    if episodes["n"] == 3:
                        raise KeyboardInterrupt
                return policy.predict(obs, state, episode_start, deterministic)

        return Interrupting()

    monkeypatch.setattr(policies, "make", interrupting_make)
    assert main(_eval("--episodes", "5", "--seed", "7", "--out", str(out))) == 130
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "interrupted" in err[0] and "2 of 5 episodes" in err[0] and "--resume" in err[0]
    partial = json.loads(out.read_text())
    assert partial["complete"] is False and partial["seeds"] == [7, 8, 9, 10, 11]
    assert [e["seed"] for e in partial["episodes"]] == [7, 8]
    assert partial["summary"]["success_ci"] is not None

    monkeypatch.setattr(policies, "make", real_make)
    assert main(_eval("--episodes", "5", "--seed", "8", "--out", str(out), "--resume")) == 2  # other seeds
    line = _one_error_line(capsys)
    assert "seeds" in line and "[7, 8, 9, 10, 11]" in line
    assert main(_eval("--episodes", "5", "--seed", "7", "--out", str(out), "--resume")) == 0
    assert "2 of 5 episodes done, running the other 3" in capsys.readouterr().out
    done = json.loads(out.read_text())
    assert done["complete"] is True and [e["seed"] for e in done["episodes"]] == [7, 8, 9, 10, 11]
    assert done["episodes"][:2] == partial["episodes"]


def test_resume_needs_an_out_file(capsys, tmp_path) -> None:
    assert main(_eval("--resume")) == 2
    assert "--out" in _one_error_line(capsys)
    assert main(_eval("--resume", "--out", str(tmp_path / "none.json"))) == 2
    assert "nothing to resume" in _one_error_line(capsys)
