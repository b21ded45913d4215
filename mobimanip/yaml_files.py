"""Reading the YAML files the suite loads (maps, landmarks, camera info, configs), with errors that name them."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

#: libyaml's loader where PyYAML was built with it (ten times faster than the pure-Python one; an env reads its
#: scenario at every construction), else the pure-Python safe loader. Both read the same documents.
_SAFE_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def safe_load(text: str) -> Any:
    """``yaml.safe_load`` through the fastest safe loader available (raises ``yaml.YAMLError`` alike)."""
    return yaml.load(text, Loader=_SAFE_LOADER)


def read_yaml_mapping(path: str | Path, what: str, expected: str | None = None,
                      empty_ok: bool = False) -> dict[str, Any]:
    """The mapping a YAML file holds.

    Args:
        path: the file.
        what: what the file is, for the errors (``"map"``, ``"camera info"``, ``"env kwargs"``).
        expected: how the error describes the mapping it wanted (default ``"a mapping of <what>"``).
        empty_ok: an empty file reads as ``{}`` instead of raising.

    Raises:
        FileNotFoundError: ``"<what> file not found: <path>"``.
        ValueError: when the file is not valid YAML (naming the file, line and column) or holds something
            other than a mapping, naming the file and what it held.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what} file not found: {path}")
    try:
        doc = safe_load(path.read_text())
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f"{path}:{mark.line + 1}:{mark.column + 1}" if mark is not None else str(path)
        problem = getattr(err, "problem", None) or str(err)
        raise ValueError(f"{where}: malformed YAML ({' '.join(problem.split())}); expected "
                         f"{expected or f'a mapping of {what}'}") from err
    if doc is None and empty_ok:
        return {}
    if not isinstance(doc, dict):
        raise ValueError(f"{path}: expected {expected or f'a mapping of {what}'}, got {type(doc).__name__}")
    return doc
