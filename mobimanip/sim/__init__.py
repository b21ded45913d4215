"""The simulator layer: the only code in mobimanip that imports pybullet."""

from mobimanip.sim.client import SimClient

__all__ = ["SimClient"]
