"""The repository's docs stand alone: every relative link resolves inside the clone."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
LINK = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)|`(\.\./[^`]+)`")


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_relative_links_resolve_inside_the_repository(doc: Path) -> None:
    for match in LINK.finditer(doc.read_text(encoding="utf-8")):
        target = match.group(1) or match.group(2)
        if re.match(r"[a-z]+://", target):
            continue
        path = (doc.parent / target).resolve()
        assert path.is_relative_to(ROOT), f"{doc.name} links {target}, outside the repository"
        assert path.exists(), f"{doc.name} links {target}, which does not exist"


def test_architecture_and_protocol_are_shipped() -> None:
    assert (ROOT / "docs" / "architecture.md").is_file() and (ROOT / "docs" / "protocol.md").is_file()


ROW = re.compile(r"^\| `(\w+Config)\.(\w+)` \| ([-0-9.e]+) ?(degree|rad|m)?\b", re.MULTILINE)


def test_realism_table_states_the_config_defaults() -> None:
    """Each `Config.field` row of docs/realism.md gives that field's default (degrees converted to radians)."""
    import math

    from mobimanip.envs import config, localization

    rows = ROW.findall((ROOT / "docs" / "realism.md").read_text(encoding="utf-8"))
    assert len(rows) >= 7
    for cls, name, value, unit in rows:
        default = getattr((getattr(config, cls, None) or getattr(localization, cls))(), name)
        stated = math.radians(float(value)) if unit == "degree" else float(value)
        assert math.isclose(default, stated, rel_tol=1e-9), f"docs/realism.md gives {cls}.{name} = {value} {unit}"
