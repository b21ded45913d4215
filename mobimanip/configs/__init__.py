"""The configs shipped with the package (YAML keyed by env id, rl-baselines3-zoo style).

Training configs are named after the SB3 algorithm (``sac``, ``td3``, ``ppo``); policy configs after the
registered policy (``amcl``, ``reflector-amcl``). ``mobimanip train`` reads ``<algo>.yml`` and ``eval
--policy-kwargs`` takes a packaged name or a path, so the commands work from any directory.
"""

from __future__ import annotations

import difflib
from importlib import resources
from pathlib import Path
from typing import Any

#: The file suffix of every shipped config.
SUFFIX = ".yml"


def _root() -> Any:
    """This package's folder as an ``importlib.resources`` Traversable."""
    return resources.files(__name__)


def list_configs(subfolder: str | None = None) -> list[str]:
    """The names (without ``.yml``) of the shipped configs, sorted; ``subfolder`` lists e.g. ``env_kwargs``."""
    if subfolder is not None and subfolder not in _subfolders():
        return []
    folder = _root() if subfolder is None else _root().joinpath(subfolder)
    return sorted(item.name[: -len(SUFFIX)] for item in folder.iterdir()
                  if item.is_file() and item.name.endswith(SUFFIX))


def _split(name: str) -> tuple[str | None, str]:
    """``"env_kwargs/x.yml"`` -> ``("env_kwargs", "x")``; ``"sac"`` -> ``(None, "sac")``."""
    stem = name[: -len(SUFFIX)] if name.endswith(SUFFIX) else name
    subfolder, _, base = stem.rpartition("/")
    return subfolder or None, base


def _not_shipped(name: str) -> str:
    """Why ``name`` is no shipped config: the shipped names of its folder and a close match."""
    subfolder, base = _split(name)
    if subfolder is not None and subfolder not in _subfolders():
        return f"mobimanip/configs/ has no folder {subfolder!r} (folders: {', '.join(_subfolders()) or 'none'})"
    known = list_configs(subfolder)
    close = difflib.get_close_matches(base, known, n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    where = f"mobimanip/configs/{subfolder + '/' if subfolder else ''}"
    return f"no shipped config {name!r} in {where} (shipped: {', '.join(known) or 'none'}){hint}"


def config_path(name: str) -> Path:
    """The path of the shipped config ``name`` (``"sac"``, ``"sac.yml"`` or ``"env_kwargs/NAME"``).

    Raises:
        FileNotFoundError: naming ``name``, the shipped configs and a close match when there is one.
    """
    subfolder, base = _split(name)
    if (subfolder is not None and subfolder not in _subfolders()) or base not in list_configs(subfolder):
        raise FileNotFoundError(_not_shipped(name))
    return Path(str(_root().joinpath(*(part for part in (subfolder, base + SUFFIX) if part))))


def config_text(name: str) -> str:
    """The YAML text of the shipped config ``name`` (see :func:`config_path`)."""
    return config_path(name).read_text(encoding="utf-8")


def resolve_config(name_or_path: str | Path) -> Path:
    """A config file: ``name_or_path`` itself when it is an existing file, else the shipped config of that name.

    Raises:
        FileNotFoundError: naming the value, the shipped configs and a close match when there is one.
    """
    path = Path(name_or_path)
    if path.is_file():
        return path
    try:
        return config_path(str(name_or_path))
    except FileNotFoundError:
        raise FileNotFoundError(f"config file not found: {name_or_path}, and {_not_shipped(str(name_or_path))}"
                                ) from None


def _subfolders() -> list[str]:
    """The shipped config folders below this package (e.g. ``env_kwargs``)."""
    return sorted(item.name for item in _root().iterdir() if item.is_dir() and not item.name.startswith("_"))


__all__ = ["SUFFIX", "config_path", "config_text", "list_configs", "resolve_config"]
