"""The simulator layer: the only code in mobimanip that imports pybullet.

``SimClient`` is imported lazily, so that importing a submodule does not start pybullet before it is needed.
The robot's description (URDF, names, dimensions) is :mod:`mobimanip.robot_model`, shared with
:mod:`mobimanip.classical`; ``sim`` never imports ``classical``.
"""

from __future__ import annotations

from typing import Any

__all__ = ["SimClient"]


def __getattr__(name: str) -> Any:
    if name == "SimClient":
        from mobimanip.sim.client import SimClient

        return SimClient
    raise AttributeError(f"module 'mobimanip.sim' has no attribute {name!r}")
