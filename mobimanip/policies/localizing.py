"""Navigators that dock on a localizer's estimate: one registered policy per localizer (Sec. 4.3.1).

They read only observations and the files a real robot loads (the map, the reflector landmarks and the lidar's
published geometry, from ``env.unwrapped.prior_knowledge()``): the localizers' beam bearings, maximum range and
mounting are the scanner's, never a copy of a default. Each episode gets a fresh localizer whose random
generator is seeded from the policy's ``seed`` and the episode's first observation, so the same env seed gives
the same run.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from mobimanip.classical.amcl import AMCLParams
from mobimanip.classical.localizers import (
    AMCLLocalizer,
    Localizer,
    ReflectorAMCLLocalizer,
    ScanMatchingLocalizer,
    TAMCLLocalizer,
    TrilaterationLocalizer,
)
from mobimanip.classical.reflector_amcl import ReflectorAMCLParams
from mobimanip.classical.timed_localization import TimedLocalizer
from mobimanip.lidar_info import LidarInfo, read_lidar_info
from mobimanip.maps import Landmarks, OccupancyMap, load_landmarks, load_occupancy_map
from mobimanip.policies.base import episode_rng
from mobimanip.policies.dead_reckoning import DeadReckoningNavigator, NavigatorState

#: AMCL settings of the localization policies, where they differ from nav2's defaults: filter updates
#: every 2 cm / 0.02 rad (nav2: 0.25 m / 0.2 rad, too coarse to dock within a centimetre); motion noise
#: alphas of 0.05 (nav2's 0.2 is deliberately pessimistic; 0.005, near the simulated base's true noise,
#: made AMCL overconfident: 6.4 cm mean final error over 8 runs against 2.9 cm); random-particle recovery
#: on with ROS 1's values (nav2's default 0 turns it off, and AMCL could never recover a kidnapped robot).
#: AMCL, T-AMCL and the reflector AMCL all use these, so the comparison is fair.
DOCKING_AMCL = {"update_min_d": 0.02, "update_min_a": 0.02, "alpha1": 0.05, "alpha2": 0.05, "alpha3": 0.05,
                "alpha4": 0.05, "recovery_alpha_slow": 0.001, "recovery_alpha_fast": 0.1}

#: What reflector-amcl-plus's docking adds: the final heading aligned by pulses the base settles from (the drive turns
#: on after its last command; see GoToPoseController.pulse_align).
PLUS_CONTROLLER = {"pulse_align": True}

#: Docking on a localizer: stop translating within 2 mm of the estimate, drive again beyond 4 mm (the
#: estimates jitter by a millimetre or two from scan to scan), and turn to the final heading at 0.4 rad/s
#: (fast turns spread the particle cloud and the estimate wanders by up to a centimetre).
DOCKING_CONTROLLER = {"position_tolerance": 0.002, "redrive_factor": 2.0, "heading_tolerance": math.radians(0.3),
                      "align_angular_speed": 0.4}


class LocalizingNavigator(DeadReckoningNavigator):
    """Turn-drive-turn docking on the estimate of a :class:`~mobimanip.classical.localizers.Localizer`.

    Args:
        observation_space, action_space: the env's spaces.
        make_localizer: ``rng -> Localizer``, called at the start of every episode.
        name: the registered name.
        lidar: the scanner's published geometry (``prior_knowledge()["lidar"]``); its beam bearings go with
            every scan.
        control_dt: the env step, seconds.
        seed: seeds the localizers' generators (with the episode's first observation).
        occupancy: the robot's map, to route round its obstacles (see :class:`DeadReckoningNavigator`).
        controller_kwargs: :class:`~mobimanip.classical.navigation.GoToPoseController` arguments.

    Raises:
        ValueError: if the published scanner has another number of beams than the ``lidar`` observation.
    """

    def __init__(self, observation_space: gym.Space, action_space: gym.spaces.Box,
                 make_localizer: Callable[[np.random.Generator], Localizer], name: str, *, lidar: LidarInfo,
                 control_dt: float, seed: int = 0, occupancy: OccupancyMap | None = None,
                 **controller_kwargs: Any) -> None:
        super().__init__(observation_space, action_space, control_dt, occupancy,
                         **{**DOCKING_CONTROLLER, **controller_kwargs})
        beams = observation_space["lidar"].shape[0]
        if lidar.num_beams != beams:
            raise ValueError(f"the published lidar has {lidar.num_beams} beams, the lidar observation {beams}")
        self.make_localizer = make_localizer
        self.name = name
        self.seed = int(seed)
        self.lidar = lidar
        self.angles = lidar.angles()

    def estimate(self, observation: dict[str, np.ndarray], state: NavigatorState) -> np.ndarray:
        initial = np.asarray(observation["initial_pose"], float)
        if state.localizer is None:
            state.localizer = self.make_localizer(episode_rng(self.seed, observation["initial_pose"]))
            state.localizer.reset(initial)
        mask = np.asarray(observation["reflector_mask"]).astype(bool)
        returns = np.asarray(observation["reflectors"], float)[mask]
        odometry, ranges = np.asarray(observation["odometry"], float), np.asarray(observation["lidar"], float)
        if isinstance(state.localizer, TimedLocalizer):
            ages = np.asarray(observation.get("data_age", np.zeros(2)), float)
            pose = state.localizer.update(state.clock, odometry, float(ages[1]), ranges, self.angles, returns,
                                          float(ages[0]))
            state.clock += self.dt
            return pose
        return state.localizer.update(odometry, ranges, self.angles, returns)


def _prior(env: gym.Env) -> tuple[OccupancyMap, Landmarks, LidarInfo]:
    """The map, the reflector landmarks and the lidar's geometry, from the files the env publishes."""
    files = env.unwrapped.prior_knowledge()
    return load_occupancy_map(files["map_yaml"]), load_landmarks(files["landmarks"]), read_lidar_info(files["lidar"])


def _scanner(lidar: LidarInfo) -> dict[str, Any]:
    """The localizers' keyword arguments that describe the scanner (maximum range, mounting)."""
    return {"range_max": lidar.range_max, "laser_pose": lidar.laser_pose}


def _navigator(env: gym.Env, name: str, make: Callable[[np.random.Generator], Localizer], seed: int,
               controller: dict[str, Any] | None, occupancy: OccupancyMap, lidar: LidarInfo) -> LocalizingNavigator:
    """The navigator around a localizer factory; ``occupancy`` is the map its docking controller routes on."""
    return LocalizingNavigator(env.observation_space, env.action_space, make, name, lidar=lidar,
                               control_dt=env.unwrapped.control_dt, seed=seed, occupancy=occupancy,
                               **(controller or {}))


def _amcl_params(overrides: dict[str, Any] | None) -> AMCLParams:
    return AMCLParams.from_dict({**DOCKING_AMCL, **(overrides or {})})


def make_amcl(env: gym.Env, seed: int = 0, amcl: dict[str, Any] | None = None,
              controller: dict[str, Any] | None = None) -> LocalizingNavigator:
    """AMCL on the lidar scan (``amcl``: nav2 parameter overrides)."""
    occupancy, _, lidar = _prior(env)
    params = _amcl_params(amcl)
    return _navigator(env, "amcl", lambda rng: AMCLLocalizer(occupancy, params, rng, **_scanner(lidar)), seed,
                      controller, occupancy, lidar)


def make_reflector_amcl(env: gym.Env, seed: int = 0, amcl: dict[str, Any] | None = None,
                        reflector: dict[str, Any] | None = None,
                        controller: dict[str, Any] | None = None) -> LocalizingNavigator:
    """The paper's reflector-enhanced AMCL (``reflector``: :class:`ReflectorAMCLParams` overrides)."""
    occupancy, landmarks, lidar = _prior(env)
    params, rparams = _amcl_params(amcl), ReflectorAMCLParams(**(reflector or {}))
    return _navigator(env, "reflector-amcl",
                      lambda rng: ReflectorAMCLLocalizer(occupancy, landmarks, params, rparams, rng, **_scanner(lidar)),
                      seed, controller, occupancy, lidar)


def make_reflector_amcl_plus(env: gym.Env, seed: int = 0, amcl: dict[str, Any] | None = None,
                             reflector: dict[str, Any] | None = None,
                             controller: dict[str, Any] | None = None) -> LocalizingNavigator:
    """Ours, beyond the paper: the reflector-enhanced AMCL on de-skewed scans at their own times, its estimate carried
    to now by odometry (:class:`~mobimanip.classical.timed_localization.TimedLocalizer`; the time stamps are the
    observation's ``data_age`` and the scanner's ``time_increment``). In the ideal world (no stamps, no skew) it is
    the paper's filter. Its docking aligns the final heading by pulses (:data:`PLUS_CONTROLLER`)."""
    occupancy, landmarks, lidar = _prior(env)
    params, rparams = _amcl_params(amcl), ReflectorAMCLParams(**(reflector or {}))

    def make(rng: np.random.Generator) -> TimedLocalizer:
        inner = ReflectorAMCLLocalizer(occupancy, landmarks, params, rparams, rng, **_scanner(lidar))
        return TimedLocalizer(inner, lidar.angle_min, lidar.time_increment, lidar.range_max)

    return _navigator(env, "reflector-amcl-plus", make, seed, {**PLUS_CONTROLLER, **(controller or {})}, occupancy,
                      lidar)


def make_t_amcl(env: gym.Env, seed: int = 0, amcl: dict[str, Any] | None = None,
                controller: dict[str, Any] | None = None) -> LocalizingNavigator:
    """AMCL re-initialised by trilateration when the two disagree."""
    occupancy, landmarks, lidar = _prior(env)
    params = _amcl_params(amcl)
    return _navigator(env, "t-amcl", lambda rng: TAMCLLocalizer(occupancy, landmarks, params, rng, **_scanner(lidar)),
                      seed, controller, occupancy, lidar)


def make_trilateration(env: gym.Env, seed: int = 0, controller: dict[str, Any] | None = None
                       ) -> LocalizingNavigator:
    """Reflector trilateration only (Eq. 1-2)."""
    occupancy, landmarks, lidar = _prior(env)
    return _navigator(env, "trilateration", lambda rng: TrilaterationLocalizer(landmarks), seed, controller,
                      occupancy, lidar)


def make_scan_matching(env: gym.Env, seed: int = 0, matcher: dict[str, Any] | None = None,
                       controller: dict[str, Any] | None = None) -> LocalizingNavigator:
    """Hector-SLAM-style scan-to-map matching."""
    occupancy, _, lidar = _prior(env)
    return _navigator(env, "scan-matching",
                      lambda rng: ScanMatchingLocalizer(occupancy, range_max=lidar.range_max, **(matcher or {})),
                      seed, controller, occupancy, lidar)


LOCALIZATION_POLICIES = {
    "amcl": (make_amcl, "AMCL (nav2 likelihood field, KLD sampling) + docking navigator"),
    "reflector-amcl": (make_reflector_amcl, "the paper's reflector-enhanced AMCL (Alg. 1) + docking navigator"),
    "reflector-amcl-plus": (make_reflector_amcl_plus, "ours: the reflector AMCL on de-skewed scans at their own "
                            "times, its estimate carried to now (latency compensation) + docking navigator"),
    "t-amcl": (make_t_amcl, "AMCL re-initialised by reflector trilateration + docking navigator"),
    "trilateration": (make_trilateration, "reflector trilateration only (Eq. 1-2) + docking navigator"),
    "scan-matching": (make_scan_matching, "Hector-style scan-to-map matching + docking navigator"),
}
