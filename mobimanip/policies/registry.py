"""Registry of named policies: ``mobimanip.policies.make(name, env)``.

Each policy declares the env ids it fits and the env kwargs it needs (``ibvs`` reads the detection row, so
it needs ``obs_mode="detection"``); ``mobimanip eval``, ``demo`` and ``reproduce`` apply those kwargs.
"""

from __future__ import annotations

import difflib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym


@dataclass(frozen=True)
class PolicySpec:
    """A registered policy.

    Attributes:
        name: the registered name.
        factory: ``(env, **kwargs) -> policy``.
        env_ids: the env ids it fits.
        description: one line of help.
        env_kwargs: env kwargs it needs, e.g. ``{"obs_mode": "detection"}`` (applied by the commands; a
            user's conflicting value is an error).
    """

    name: str
    factory: Callable[..., Any]
    env_ids: tuple[str, ...]
    description: str
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)


_REGISTRY: dict[str, PolicySpec] = {}


def register_policy(name: str, factory: Callable[..., Any], env_ids: tuple[str, ...], description: str,
                    env_kwargs: Mapping[str, Any] | None = None) -> None:
    """Register ``factory`` under ``name`` for ``env_ids``; ``env_kwargs``: the env kwargs it needs."""
    if name in _REGISTRY:
        raise ValueError(f"policy {name!r} is already registered")
    _REGISTRY[name] = PolicySpec(name, factory, tuple(env_ids), description, dict(env_kwargs or {}))


def list_policies() -> list[PolicySpec]:
    """Every registered policy, sorted by name."""
    return [_REGISTRY[k] for k in sorted(_REGISTRY)]


def is_model_path(name: str) -> bool:
    """Whether ``name`` names an SB3 model zip rather than a registered policy."""
    return Path(name).suffix == ".zip"


def get_spec(name: str) -> PolicySpec:
    """The registered policy ``name``.

    Raises:
        KeyError: for an unknown name, with the closest registered name and the list of all.
    """
    if name not in _REGISTRY:
        close = difflib.get_close_matches(name, list(_REGISTRY), n=1)
        hint = f"did you mean {close[0]!r}? " if close else ""
        known = ", ".join(sorted(_REGISTRY))
        raise KeyError(f"unknown policy {name!r}; {hint}registered: {known} (or give a path to an SB3 .zip)")
    return _REGISTRY[name]


def check_fits(name: str, env_id: str) -> None:
    """Raise unless the registered policy ``name`` is for ``env_id`` (naming the policies that are).

    Raises:
        KeyError: for an unknown name.
        ValueError: when it is for other env ids.
    """
    spec = get_spec(name)
    if env_id not in spec.env_ids:
        fitting = [s.name for s in list_policies() if env_id in s.env_ids]
        raise ValueError(f"policy {name!r} is for {', '.join(spec.env_ids)}, not {env_id!r}; policies for "
                         f"{env_id}: {', '.join(fitting) or 'none'}")


def required_env_kwargs(name: str) -> dict[str, Any]:
    """The env kwargs that the registered policy ``name`` needs (``{}`` for an SB3 zip: see its train.json)."""
    return {} if is_model_path(name) else dict(get_spec(name).env_kwargs)


def make(name: str, env: gym.Env, **kwargs: Any) -> Any:
    """Build a policy for ``env`` by registered name, or load an SB3 model when ``name`` is a ``.zip`` path.

    Raises:
        KeyError: for an unknown name (listing the known ones).
        ValueError: when the policy does not fit the env (its env id, or a model's observation keys).
    """
    if is_model_path(name):
        from mobimanip.policies.sb3 import SB3Policy

        return SB3Policy.for_env(name, env, **kwargs)
    spec = get_spec(name)
    if env.spec is not None:
        check_fits(name, env.spec.id)
    return spec.factory(env, **kwargs)
