"""mobimanip: Gymnasium environments and reference policies for reflector-enhanced mobile manipulation.

``import mobimanip`` registers every env id with Gymnasium (``gym.make("mobimanip/Localization-v0")``);
``gym.register_envs(mobimanip)`` works as well.
"""

from __future__ import annotations

import warnings

import gymnasium as gym

__version__ = "0.1.0"

#: Every env id: (entry point, max_episode_steps, kwargs). One loop registers them all. ``-v0`` is the ideal world,
#: ``-v1`` the world with the paper's physical imperfections (``realism="paper"``, docs/realism.md).
ENV_TABLE: dict[str, tuple[str, int, dict]] = {
    "mobimanip/Localization-v0": ("mobimanip.envs.localization:LocalizationEnv", 800, {}),
    "mobimanip/Approach-v0": ("mobimanip.envs.approach:ApproachEnv", 4000, {}),
    "mobimanip/TrackGrasp-v0": ("mobimanip.envs.track_grasp:TrackGraspEnv", 400, {}),
    "mobimanip/TrackGraspGoal-v0": ("mobimanip.envs.track_grasp_goal:TrackGraspGoalEnv", 400, {}),
    "mobimanip/MobilePick-v0": ("mobimanip.envs.mobile_pick:MobilePickEnv", 6000, {}),
    "mobimanip/Localization-v1": ("mobimanip.envs.localization:LocalizationEnv", 800, {"realism": "paper"}),
    "mobimanip/Approach-v1": ("mobimanip.envs.approach:ApproachEnv", 4000, {"realism": "paper"}),
    "mobimanip/TrackGrasp-v1": ("mobimanip.envs.track_grasp:TrackGraspEnv", 400, {"realism": "paper"}),
    "mobimanip/MobilePick-v1": ("mobimanip.envs.mobile_pick:MobilePickEnv", 6000, {"realism": "paper"}),
}


def _register_all() -> None:
    for env_id, (entry_point, max_steps, kwargs) in ENV_TABLE.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry_point, max_episode_steps=max_steps, kwargs=kwargs)


_register_all()

# Gymnasium calls every version below the newest "out of date". Here v0 is not an older v1 but the ideal world,
# kept on purpose beside the paper's (v1): making it is no deprecated use, so its warning is not shown.
warnings.filterwarnings("ignore", message=r".*The environment mobimanip/\S+-v0 is out of date",
                        category=DeprecationWarning)

ENV_IDS: tuple[str, ...] = tuple(ENV_TABLE)

__all__ = ["ENV_IDS", "ENV_TABLE", "__version__"]
