"""The simulator layer: the only code in mobimanip that imports pybullet.

``SimClient`` is imported lazily, so that ``mobimanip.sim.assets`` (names and dimensions of the robot,
standard library only) can be used by pybullet-free code such as :mod:`mobimanip.classical`.
"""

from __future__ import annotations

from typing import Any

__all__ = ["SimClient"]


def __getattr__(name: str) -> Any:
    if name == "SimClient":
        from mobimanip.sim.client import SimClient

        return SimClient
    raise AttributeError(f"module 'mobimanip.sim' has no attribute {name!r}")
