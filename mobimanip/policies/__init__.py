"""Policies: the shared interface, the registry, the reference policies and the SB3 adapter."""

from mobimanip.policies.base import Policy
from mobimanip.policies.dead_reckoning import DeadReckoningNavigator, make_dead_reckoning
from mobimanip.policies.registry import PolicySpec, list_policies, make, register_policy

register_policy("dead-reckoning", make_dead_reckoning, ("mobimanip/Localization-v0",),
                "odometry-only navigator: start-pose guess (+) wheel odometry, turn-drive-turn docking")

__all__ = ["DeadReckoningNavigator", "Policy", "PolicySpec", "list_policies", "make", "register_policy"]
