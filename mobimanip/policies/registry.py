"""Registry of named policies: ``mobimanip.policies.make(name, env)``."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym


@dataclass(frozen=True)
class PolicySpec:
    """A registered policy: its factory ``(env, **kwargs) -> policy``, the env ids it fits, one line of help."""

    name: str
    factory: Callable[..., Any]
    env_ids: tuple[str, ...]
    description: str


_REGISTRY: dict[str, PolicySpec] = {}


def register_policy(name: str, factory: Callable[..., Any], env_ids: tuple[str, ...], description: str) -> None:
    if name in _REGISTRY:
        raise ValueError(f"policy {name!r} is already registered")
    _REGISTRY[name] = PolicySpec(name, factory, env_ids, description)


def list_policies() -> list[PolicySpec]:
    """Every registered policy, sorted by name."""
    return [_REGISTRY[k] for k in sorted(_REGISTRY)]


def make(name: str, env: gym.Env, **kwargs: Any) -> Any:
    """Build a policy for ``env`` by registered name, or load an SB3 model when ``name`` is a ``.zip`` path.

    Raises:
        KeyError: for an unknown name (listing the known ones).
        ValueError: when the policy does not fit the env.
    """
    if name.endswith(".zip") or Path(name).suffix == ".zip":
        from mobimanip.policies.sb3 import SB3Policy

        return SB3Policy.for_env(name, env, **kwargs)
    if name not in _REGISTRY:
        known = ", ".join(sorted(_REGISTRY))
        raise KeyError(f"unknown policy {name!r}; registered: {known} (or give a path to an SB3 .zip)")
    spec = _REGISTRY[name]
    env_id = env.spec.id if env.spec is not None else None
    if env_id is not None and env_id not in spec.env_ids:
        raise ValueError(f"policy {name!r} is for {spec.env_ids}, not {env_id!r}")
    return spec.factory(env, **kwargs)
