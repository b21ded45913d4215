"""Every shipped config (``mobimanip/configs/*.yml``) is package data and says only what is true.

Training configs (``<algo>.yml``): a key for every registered env id and nothing else, keys that ``train``
handles or the SB3 constructor takes, hyper-parameters that differ from SB3's defaults (the rest are SB3's).
Policy configs (``<policy>.yml``): keys that are parameters of the registered policy's factory and of its
parameter dataclasses, each value equal to the default it restates (their headers say so).
"""

from __future__ import annotations

import dataclasses
import inspect
from typing import Any

import gymnasium as gym
import pytest
import yaml

import mobimanip
from mobimanip import policies
from mobimanip.classical.amcl import AMCLParams
from mobimanip.classical.reflector_amcl import ReflectorAMCLParams
from mobimanip.configs import config_path, config_text, list_configs, resolve_config
from mobimanip.policies.localizing import DOCKING_AMCL
from mobimanip.training.train import ALGORITHMS, RUN_KEYS, algorithm_class, load_train_config, validate_train_entry

POLICY_CONFIGS = [name for name in list_configs() if name not in ALGORITHMS]

#: What each section of a policy config defaults to when the config does not name it: the values the
#: policy's factory uses (DOCKING_AMCL over nav2's AMCLParams defaults; ReflectorAMCLParams' own).
SECTION_DEFAULTS: dict[str, dict[str, Any]] = {
    "amcl": dataclasses.asdict(AMCLParams.from_dict(DOCKING_AMCL)),
    "reflector": dataclasses.asdict(ReflectorAMCLParams()),
}

#: Keys that a shipped policy config sets to a value other than the default, on purpose: none today
#: (both are reference copies of the defaults). Listed here, each must really differ.
DELIBERATE_OVERRIDES: dict[str, set[str]] = {}


def _load(name: str) -> dict[str, Any]:
    return yaml.safe_load(config_text(name))


def _entries(doc: dict[str, Any]) -> list[tuple[str, str | None, dict[str, Any]]]:
    """``(env_id, variant, entry)`` for every entry of a training config."""
    out = []
    for env_id, entry in doc.items():
        if "policy" in entry:
            out.append((env_id, None, entry))
        else:
            out.extend((env_id, variant, sub) for variant, sub in entry.items())
    return out


def test_every_offered_algorithm_ships_a_config_for_every_registered_env() -> None:
    assert set(ALGORITHMS) <= set(list_configs())
    for algo in ALGORITHMS:
        doc = _load(algo)
        assert set(doc) == set(mobimanip.ENV_IDS), f"{algo}.yml: env ids {sorted(doc)}"
        for env_id, variant, entry in _entries(doc):
            assert env_id in gym.registry
            validate_train_entry(algo, entry, f"{algo}.yml: {env_id}/{variant}")
            # the entry is what load_train_config hands to train()
            assert load_train_config(None, env_id, variant, algo) == entry


@pytest.mark.parametrize("algo", ALGORITHMS)
def test_training_configs_name_only_what_differs_from_sb3s_defaults(algo: str) -> None:
    defaults = {name: p.default for name, p in inspect.signature(algorithm_class(algo).__init__).parameters.items()}
    for env_id, variant, entry in _entries(_load(algo)):
        for key, value in entry.items():
            if key in RUN_KEYS:
                continue
            assert key in defaults, f"{algo}.yml {env_id}/{variant}: {key} is no {algo.upper()} argument"
            assert value != defaults[key], (f"{algo}.yml {env_id}/{variant}: {key}={value!r} restates SB3's "
                                            f"default; drop it")


def test_training_config_variants_name_the_observation_mode_they_train_on() -> None:
    for algo in ALGORITHMS:
        for env_id, variant, entry in _entries(_load(algo)):
            if variant is not None:
                assert entry["env_kwargs"]["obs_mode"] == variant, f"{algo}.yml {env_id}/{variant}"


def test_training_config_env_kwargs_build_their_env() -> None:
    seen = set()
    for algo in ALGORITHMS:
        for env_id, _, entry in _entries(_load(algo)):
            kwargs = entry.get("env_kwargs") or {}
            key = (env_id, tuple(sorted(kwargs.items())))
            if key in seen:
                continue
            seen.add(key)
            env = gym.make(env_id, **kwargs)
            env.close()
    # Localization-v0, Approach-v0, TrackGrasp-v0 state and detection, TrackGraspGoal-v0 state and detection with
    # the sparse reward (HER) and the dense one (PPO); the v1 worlds' Localization, Approach and TrackGrasp's two;
    # MobilePick-v0 and -v1
    assert len(seen) == 14


def test_a_training_config_with_a_bad_key_names_it_and_the_close_match(tmp_path) -> None:
    bad = tmp_path / "sac.yml"
    bad.write_text("mobimanip/Localization-v0: {policy: MultiInputPolicy, learning_rat: 0.001}\n")
    with pytest.raises(ValueError, match=r"learning_rat.*did you mean 'learning_rate'"):
        load_train_config(bad, "mobimanip/Localization-v0", None, "sac")
    bad.write_text("mobimanip/Localization-v0: {policy: MultiInputPolicy, noise_type: normal}\n")
    with pytest.raises(ValueError, match="not ppo"):
        load_train_config(bad, "mobimanip/Localization-v0", None, "ppo")
    bad.write_text("mobimanip/Localization-v0: {policy: MultiInputPolicy, policy_kwargs: {net_arc: [8]}}\n")
    with pytest.raises(ValueError, match=r"net_arc.*did you mean 'net_arch'"):
        load_train_config(bad, "mobimanip/Localization-v0", None, "td3")
    bad.write_text("mobimanip/Localization-v0: {policy: MlpPolcy}\n")
    with pytest.raises(ValueError, match="policy must be one of"):
        load_train_config(bad, "mobimanip/Localization-v0", None, "sac")


@pytest.mark.parametrize("name", POLICY_CONFIGS)
def test_policy_configs_restate_the_policys_defaults_under_its_own_parameter_names(name: str) -> None:
    spec = {s.name: s for s in policies.list_policies()}.get(name)
    assert spec is not None, f"{name}.yml is neither a training config {ALGORITHMS} nor a registered policy"
    signature = inspect.signature(spec.factory).parameters
    overrides = DELIBERATE_OVERRIDES.get(name, set())
    for env_id, entry in _load(name).items():
        assert env_id in gym.registry and env_id in spec.env_ids, f"{name}.yml: {env_id}"
        for key, value in entry.items():
            assert key in signature and key != "env", f"{name}.yml: {key!r} is no parameter of {spec.factory}"
            if isinstance(value, dict):
                assert key in SECTION_DEFAULTS, f"{name}.yml: no defaults known for section {key!r}"
                defaults = SECTION_DEFAULTS[key]
                for field, setting in value.items():
                    assert field in defaults, f"{name}.yml: {key}.{field} is no parameter"
                    claim = f"{key}.{field}"
                    assert (setting != defaults[field]) == (claim in overrides), (
                        f"{name}.yml: {claim}={setting!r}, the default is {defaults[field]!r}")
            else:
                assert (value != signature[key].default) == (key in overrides), (
                    f"{name}.yml: {key}={value!r}, the default is {signature[key].default!r}")


def test_the_amcl_config_repeats_the_docking_alphas_not_weaker_ones() -> None:
    amcl = _load("amcl")["mobimanip/Localization-v0"]["amcl"]
    for alpha in ("alpha1", "alpha2", "alpha3", "alpha4"):
        assert amcl[alpha] == DOCKING_AMCL[alpha] == 0.05


def test_configs_are_package_data_found_by_name_from_any_directory(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert config_path("sac").is_file() and config_path("sac.yml") == config_path("sac")
    assert "mobimanip/Localization-v0" in config_text("ppo")
    assert resolve_config("amcl") == config_path("amcl")
    own = tmp_path / "mine.yml"
    own.write_text("{}\n")
    assert resolve_config(str(own)) == own  # a path is the override
    with pytest.raises(FileNotFoundError, match=r"acml.*did you mean 'amcl'"):
        resolve_config("acml")
    with pytest.raises(FileNotFoundError, match=r"absent\.yml"):
        resolve_config(tmp_path / "absent.yml")


def test_setup_ships_the_configs_as_package_data() -> None:
    import pathlib
    import re

    setup = (pathlib.Path(__file__).resolve().parent.parent / "setup.py").read_text()
    for pattern in ('"configs/*.yml"', '"configs/*/*.yml"'):
        assert pattern in setup
    requires = re.search(r"install_requires=\[(.*?)\n    \]", setup, re.S).group(1)  # extras hold brackets
    assert '"scipy' in requires and '"pandas' in requires
