"""Gymnasium environments, one module per stage; PettingZoo variants live in :mod:`mobimanip.envs.multi`."""

from mobimanip.envs.base import MobimanipEnv, validate_action
from mobimanip.envs.localization import LocalizationEnv
from mobimanip.envs.track_grasp import TrackGraspEnv
from mobimanip.envs.track_grasp_goal import TrackGraspGoalEnv

__all__ = ["LocalizationEnv", "MobimanipEnv", "TrackGraspEnv", "TrackGraspGoalEnv", "validate_action"]
