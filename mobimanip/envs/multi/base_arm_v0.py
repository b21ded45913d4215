"""``base_arm_v0``: PettingZoo's module convention for :class:`~mobimanip.envs.multi.base_arm.BaseArmParallelEnv`.

``base_arm_v0.parallel_env(**kwargs)`` makes the ``ParallelEnv``, ``base_arm_v0.env(**kwargs)`` the same env as
an AEC env, ``base_arm_v0.raw_env`` is the class.
"""

from mobimanip.envs.multi.base_arm import BaseArmParallelEnv, env, parallel_env, raw_env

__all__ = ["BaseArmParallelEnv", "env", "parallel_env", "raw_env"]
