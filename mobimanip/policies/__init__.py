"""Policies: the shared interface, the registry, the reference policies and the SB3 adapter."""

from mobimanip import ENV_IDS
from mobimanip.policies.base import Policy
from mobimanip.policies.dead_reckoning import DeadReckoningNavigator, make_dead_reckoning
from mobimanip.policies.ibvs import IBVSGraspPolicy, make_ibvs, make_ibvs_predictive
from mobimanip.policies.localizer_observation import GoalInEstimatedFrame, LocalizerEstimate, LocalizerObservation
from mobimanip.policies.localizing import LOCALIZATION_POLICIES, LocalizingNavigator
from mobimanip.policies.mobile_pick import MobilePickPolicy, make_mobile_pick
from mobimanip.policies.navigator import (
    Navigator,
    make_dead_reckoning_navigator,
    make_navigator,
    make_navigator_static,
)
from mobimanip.policies.random_policy import RandomPolicy, make_random
from mobimanip.policies.registry import (
    PolicySpec,
    get_spec,
    list_policies,
    make,
    register_policy,
    required_env_kwargs,
)
from mobimanip.policies.shipped import make_shipped, shipped_models
from mobimanip.policies.state_servo import StateServoPolicy, make_state_servo

#: What the IBVS grasps need of TrackGrasp-v0: the detected box of the target (they servo on it).
IBVS_ENV_KWARGS = {"obs_mode": "detection"}

#: The classical references run in both worlds of their stage: the ideal (v0) and the paper's (v1).
LOCALIZATION = ("mobimanip/Localization-v0", "mobimanip/Localization-v1")
APPROACH = ("mobimanip/Approach-v0", "mobimanip/Approach-v1")
TRACK_GRASP = ("mobimanip/TrackGrasp-v0", "mobimanip/TrackGrasp-v1")

register_policy("dead-reckoning", make_dead_reckoning, LOCALIZATION,
                "odometry-only navigator: start-pose guess (+) wheel odometry, turn-drive-turn docking")
for _name, (_factory, _help) in LOCALIZATION_POLICIES.items():
    register_policy(_name, _factory, LOCALIZATION, _help)

register_policy("navigator", make_navigator, APPROACH,
                "global localization + reflector AMCL, global path, DWB-like local planner with people prediction, "
                "docking")
register_policy("navigator-static", make_navigator_static, APPROACH,
                "the navigator with people treated as static obstacles (no prediction)")
register_policy("navigator-dead-reckoning", make_dead_reckoning_navigator, APPROACH,
                "the navigator on its global fix and wheel odometry alone (dead reckoning, for scale)")

for _model, _record in shipped_models().items():
    register_policy(_model, make_shipped(_model), (_record["env_id"],),
                    f"learned: {_record['algo'].upper()} shipped model (see its MODEL_CARD.md)",
                    _record.get("env_kwargs"))

register_policy("mobile-pick", make_mobile_pick, ("mobimanip/MobilePick-v0", "mobimanip/MobilePick-v1"),
                "the paper's whole task as a state machine: navigator, reflector-AMCL docking, search, detector, IBVS "
                "grasp (each replaceable by name), with an operator's retries")

register_policy("random", make_random, tuple(ENV_IDS),
                "uniform random actions (seeded per episode): the floor of every leaderboard table")

register_policy("ibvs", make_ibvs, TRACK_GRASP,
                "the paper's tracking grasp: IBVS on the detected box, approach along the optical axis, close, lift",
                IBVS_ENV_KWARGS)
register_policy("ibvs-predictive", make_ibvs_predictive, TRACK_GRASP,
                "ours: the IBVS grasp with a constant-velocity Kalman feed-forward of the target's motion",
                IBVS_ENV_KWARGS)
register_policy("state-servo", make_state_servo, TRACK_GRASP,
                "position-based servoing on the target's true position (obs_mode=state), close, lift: the state "
                "table's reference and the teacher of learned state agents", {"obs_mode": "state"})

__all__ = [
    "DeadReckoningNavigator",
    "GoalInEstimatedFrame",
    "IBVSGraspPolicy",
    "LocalizerEstimate",
    "LocalizerObservation",
    "LocalizingNavigator",
    "MobilePickPolicy",
    "Navigator",
    "Policy",
    "PolicySpec",
    "RandomPolicy",
    "StateServoPolicy",
    "get_spec",
    "list_policies",
    "make",
    "register_policy",
    "required_env_kwargs",
]
