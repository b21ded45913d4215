"""Gymnasium environments, one module per stage; PettingZoo variants live in :mod:`mobimanip.envs.multi`."""

from mobimanip.envs.base import MobimanipEnv, validate_action
from mobimanip.envs.localization import LocalizationEnv

__all__ = ["LocalizationEnv", "MobimanipEnv", "validate_action"]
