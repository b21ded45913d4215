"""PettingZoo environments, one module per env and version (``from mobimanip.envs.multi import base_arm_v0``)."""

from mobimanip.envs.multi import base_arm_v0

__all__ = ["base_arm_v0"]
