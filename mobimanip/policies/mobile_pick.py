"""``mobile-pick``: the reference policy of ``mobimanip/MobilePick-v0``, an explicit state machine over stage policies.

The paper's pipeline (Sec. 4.3.4, Fig. 15) as a table of phase handlers, each returning MobilePick's action and the
next phase:

* ``navigate``: the navigation policy (``navigator`` by default: global localization in the corridor, reflector AMCL,
  global and local planning among people) drives to the work-area ``goal``; it has arrived when it stands still for
  ``settle_steps`` steps with its estimate within ``arrive_tolerance`` of the goal;
* ``dock``: the docking policy (``reflector-amcl-plus``: the paper's reflector-enhanced AMCL, which in the paper's
  world runs on de-skewed scans at their own times, and turn-drive-turn docking with a pulsed final alignment; the
  paper's ``reflector-amcl`` as it is docks a v1 robot outside the arm's tolerance on development seeds 0-2),
  starting from the navigator's estimate, docks precisely on the work-area ``goal``,
  ``pre_dock_distance`` before the docking ``target`` and facing it, where the chassis has room to turn;
* ``approach``: the base creeps straight ahead onto ``target`` on the docking localizer's estimate, without turning
  (45 cm from the desk the chassis' corners sweep into it on any turn: a final alignment there struck the desk);
* ``park``: asks the env to park (the arm takes over); refused (the base is too far from the target for the desk
  view) or docked with the estimate off the target: ``back_off`` (reverse ``back_off_distance``) and dock again,
  at most ``max_docks`` times;
* ``search``: waits ``search_wait`` s for the detector to report the named object, then sweeps the camera sideways
  over the desk (``search_sweep``); nothing found: unpark and dock again (``unpark``);
* ``grasp``: the grasp policy (``ibvs``: the paper's IBVS on the detected box) until the env reports success;
  no success within ``grasp_timeout`` s: unpark, park again (the arm restarts from the desk view) and search again,
  at most ``max_grasps`` attempts;
* ``give_up``: past ``time_limit`` s, or out of retries: stand still.

Each stage policy is built by name (:func:`mobimanip.policies.make`) for the stage's env (``MobilePickEnv.
stage_env``), so a learned stage drops into the classical pipeline: ``mobile-pick`` with ``grasp="my_sac.zip"``.
It reads only observations and the files a real robot loads, never ``info`` or the simulator.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from mobimanip.envs.base_sensing import is_still, pose_errors
from mobimanip.envs.mobile_pick import PARKED_KEY, stage_observation
from mobimanip.geometry import compose, inverse
from mobimanip.policies.base import Policy

#: The straight creep onto the docking target slows down to stop at it at this deceleration, m/s^2.
APPROACH_DECEL = 0.3

#: The phases of one episode, in the order a successful one passes through them.
PHASES = ("navigate", "dock", "approach", "park", "back_off", "search", "grasp", "unpark", "give_up")


@dataclass(frozen=True)
class MobilePickParams:
    """Settings of :class:`MobilePickPolicy`.

    Attributes:
        navigation, docking, grasp: the stage policies, by registered name or SB3 ``.zip`` path.
        navigation_kwargs, docking_kwargs, grasp_kwargs: their construction keywords.
        settle_steps: still steps (``envs.base_sensing.is_still``) that end a base stage.
        arrive_tolerance: ``(m, rad)``: the navigator's estimate within it of the goal ends navigation (the env's
            navigation test is 10 cm and 5 degrees).
        park_tolerance: ``(m, rad)``: the docking estimate within it of the target asks to park (the env accepts
            5 cm and 5 degrees).
        approach_speed: the straight creep's top speed onto the target, m/s.
        approach_tolerance: the creep stops within this along-track distance of the target, m.
        back_off_distance: how far the base reverses before docking again, m.
        back_off_speed: m/s.
        max_docks: docking attempts.
        search_wait: how long the arm looks from the desk view before it sweeps, s.
        search_sweep: ``(TCP speed m/s, duration s)`` legs of the sideways sweep (base_link ``y``), back to the start.
        grasp_timeout: s per grasp attempt.
        max_grasps: grasp attempts.
        time_limit: the operator gives up after this long, s (the env's own limit is 240 s).
    """

    navigation: str = "navigator"
    docking: str = "reflector-amcl-plus"
    grasp: str = "ibvs"
    navigation_kwargs: Mapping[str, Any] = field(default_factory=dict)
    docking_kwargs: Mapping[str, Any] = field(default_factory=dict)
    grasp_kwargs: Mapping[str, Any] = field(default_factory=dict)
    settle_steps: int = 4
    arrive_tolerance: tuple[float, float] = (0.10, math.radians(5.0))
    park_tolerance: tuple[float, float] = (0.03, math.radians(3.0))
    approach_speed: float = 0.15
    approach_tolerance: float = 0.003
    back_off_distance: float = 0.3
    back_off_speed: float = 0.1
    max_docks: int = 3
    search_wait: float = 1.0
    search_sweep: tuple[tuple[float, float], ...] = ((0.1, 1.5), (-0.1, 3.0), (0.1, 1.5))
    grasp_timeout: float = 25.0
    max_grasps: int = 2
    time_limit: float = 235.0

    def __post_init__(self) -> None:
        for name in ("navigation", "docking", "grasp"):
            if not (isinstance(getattr(self, name), str) and getattr(self, name)):
                raise ValueError(f"MobilePickParams.{name} must be a policy name or .zip path, got "
                                 f"{getattr(self, name)!r}")
        for name in ("settle_steps", "max_docks", "max_grasps"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 1):
                raise ValueError(f"MobilePickParams.{name} must be an integer >= 1, got {value!r}")
        for name in ("approach_speed", "approach_tolerance", "back_off_distance", "back_off_speed", "search_wait",
                     "grasp_timeout", "time_limit"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"MobilePickParams.{name} must be a positive number, got {value!r}")


class StageRunner:
    """One stage policy's episode: a registered :class:`Policy` through ``new_state``/``act``, any other predictor
    (an SB3 model) through ``predict`` with ``episode_start`` on its first call."""

    def __init__(self, policy: Any) -> None:
        self.policy = policy
        self.state: Any = None
        self.first = True

    def start(self) -> None:
        """A fresh episode of the stage."""
        self.state = self.policy.new_state() if isinstance(self.policy, Policy) else None
        self.first = True

    def act(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        if isinstance(self.policy, Policy):
            return np.asarray(self.policy.act(observation, self.state), float)
        action, _ = self.policy.predict(observation, episode_start=np.array([self.first]), deterministic=True)
        self.first = False
        return np.asarray(action, float)

    def estimate(self) -> np.ndarray | None:
        """The stage's map-frame pose estimate, if its policy keeps one."""
        pose = getattr(self.state, "pose", None)
        return None if pose is None else np.asarray(pose, float).copy()


@dataclass
class MobilePickState:
    """Per-episode state of one env."""

    navigation: StageRunner
    docking: StageRunner
    grasp: StageRunner
    phase: str = "navigate"
    time: float = 0.0
    phase_start: float = 0.0
    still_steps: int = 0
    estimate: np.ndarray | None = None  # the base's map-frame pose estimate handed between stages
    estimate_odometry: np.ndarray | None = None  # the odometry reading the estimate belongs to
    docks: int = 0
    grasps: int = 0
    searches: int = 0
    park_asked: bool = False
    reason: str = ""
    history: list[tuple[float, str]] = field(default_factory=list)


class MobilePickPolicy(Policy):
    """The mobile-pick state machine (module docstring).

    Args:
        env: a MobilePick env (its ``stage_env`` builds the stage policies).
        params: settings.
    """

    name = "mobile-pick"

    def __init__(self, env: gym.Env, params: MobilePickParams | None = None) -> None:
        super().__init__(env.observation_space, env.action_space)
        from mobimanip.policies.registry import make

        self.params = params or MobilePickParams()
        pick = env.unwrapped
        views = {stage: pick.stage_env(stage) for stage in ("navigation", "docking", "grasp")}
        p = self.params
        self.stage_policies = {}
        for stage, name, kwargs in (("navigation", p.navigation, p.navigation_kwargs),
                                    ("docking", p.docking, p.docking_kwargs), ("grasp", p.grasp, p.grasp_kwargs)):
            try:
                self.stage_policies[stage] = make(name, views[stage], **dict(kwargs))
            except (KeyError, ValueError, TypeError) as err:
                raise ValueError(f"mobile-pick's {stage} stage ({views[stage].spec.id}): {err}") from err
        self.base_dt = views["navigation"].control_dt
        self.arm_dt = views["grasp"].control_dt
        self.arm_control = views["grasp"].control
        self.views = views
        self.base_dim = int(views["navigation"].action_space.shape[0])
        self.arm_dim = int(views["grasp"].action_space.shape[0])
        self.phases: dict[str, Callable[[dict[str, np.ndarray], MobilePickState], np.ndarray]] = {
            "navigate": self._navigate, "dock": self._dock, "approach": self._approach, "park": self._park,
            "back_off": self._back_off,
            "search": self._search, "grasp": self._grasp, "unpark": self._unpark, "give_up": self._give_up,
        }

    def new_state(self) -> MobilePickState:
        state = MobilePickState(*(StageRunner(self.stage_policies[s]) for s in ("navigation", "docking", "grasp")))
        state.navigation.start()
        state.history.append((0.0, "navigate"))
        return state

    def phase(self, env_index: int = 0) -> str | None:
        """The phase of env ``env_index``'s episode (None before its first step)."""
        return self._states[env_index].phase if env_index < len(self._states) else None

    def episode_state(self, env_index: int = 0) -> MobilePickState | None:
        """The per-episode state of env ``env_index`` (phase history, retries), for plots and the demo."""
        return self._states[env_index] if env_index < len(self._states) else None

    def pose_estimate(self, env_index: int = 0) -> np.ndarray | None:
        """The base's map-frame pose estimate ``(x, y, theta)`` of env ``env_index``'s episode: the navigator's while
        navigating, the docking localizer's while docking and creeping, else the latest one handed between the
        stages (None before any)."""
        state = self.episode_state(env_index)
        if state is None:
            return None
        runner = {"navigate": state.navigation, "dock": state.docking, "approach": state.docking}.get(state.phase)
        estimate = None if runner is None else runner.estimate()
        if estimate is None and state.estimate is not None:
            estimate = state.estimate.copy()
        return estimate

    # -- the step -----------------------------------------------------------------------------------
    def act(self, observation: dict[str, np.ndarray], state: MobilePickState) -> np.ndarray:
        if state.time >= self.params.time_limit and state.phase != "give_up":
            self._enter(state, "give_up", f"the operator's {self.params.time_limit:g} s are up")
        for _ in range(len(self.phases)):  # a handler may hand over to the next phase within the step
            before = state.phase
            action = self.phases[before](observation, state)
            if state.phase == before:
                break
        parked = bool(observation[PARKED_KEY][0] > 0.5)
        state.time += self.arm_dt if parked else self.base_dt
        return action.astype(np.float32)

    def _enter(self, state: MobilePickState, phase: str, reason: str = "") -> None:
        state.phase, state.phase_start, state.still_steps, state.reason = phase, state.time, 0, reason
        state.history.append((state.time, phase))

    def _action(self, twist: np.ndarray | None = None, arm: np.ndarray | None = None, park: float = 0.0
                ) -> np.ndarray:
        action = np.zeros(self.base_dim + self.arm_dim + 1)
        if twist is not None:
            action[:self.base_dim] = twist
        if arm is not None:
            action[self.base_dim:-1] = arm
        else:
            action[-2] = 1.0  # the gripper stays open
        action[-1] = park
        return action

    def _settled(self, twist: np.ndarray, state: MobilePickState) -> bool:
        state.still_steps = state.still_steps + 1 if is_still(twist) else 0
        return state.still_steps >= self.params.settle_steps

    def _carry_estimate(self, observation: dict[str, np.ndarray], state: MobilePickState) -> np.ndarray:
        """The handed-over estimate carried by odometry to now (map frame)."""
        odometry = np.asarray(observation["odometry"], float)
        moved = compose(inverse(state.estimate_odometry), odometry)
        return compose(state.estimate, moved)

    def _hand_over(self, observation: dict[str, np.ndarray], state: MobilePickState, pose: np.ndarray) -> None:
        state.estimate = np.asarray(pose, float).copy()
        state.estimate_odometry = np.asarray(observation["odometry"], float).copy()

    # -- phases -------------------------------------------------------------------------------------
    def _navigate(self, observation: dict[str, np.ndarray], state: MobilePickState) -> np.ndarray:
        twist = state.navigation.act(self._stage_obs("navigation", observation))
        estimate = state.navigation.estimate()
        if self._settled(twist, state) and estimate is not None:
            goal = np.asarray(observation["goal"], float)
            if _within(estimate, goal, self.params.arrive_tolerance):
                self._hand_over(observation, state, estimate)
                self._start_docking(state, "arrived in the work area")
                return self._action(np.zeros(2))
        return self._action(twist)

    def _start_docking(self, state: MobilePickState, reason: str) -> None:
        state.docks += 1
        if state.docks > self.params.max_docks:
            self._enter(state, "give_up", f"docked {self.params.max_docks} times without a park")
            return
        state.docking.start()
        self._enter(state, "dock", reason)

    def _dock(self, observation: dict[str, np.ndarray], state: MobilePickState) -> np.ndarray:
        if state.phase_start == state.time and state.still_steps == 0 and state.estimate_odometry is not None:
            self._hand_over(observation, state, self._carry_estimate(observation, state))  # where docking starts
        twist = state.docking.act(self._docking_obs(observation, state))
        if self._settled(twist, state):
            estimate = state.docking.estimate()
            if estimate is not None:
                self._hand_over(observation, state, estimate)
            goal = np.asarray(observation["goal"], float)
            if estimate is None or _within(estimate, goal, self.params.park_tolerance):
                self._enter(state, "approach", "docked before the desk")
            else:
                self._enter(state, "back_off", "docked off the pre-docking pose")
            return self._action(np.zeros(2))
        return self._action(twist)

    def _docking_obs(self, observation: dict[str, np.ndarray], state: MobilePickState) -> dict[str, np.ndarray]:
        """Localization-v0's observation for the docking policy: its ``target`` is the pre-docking ``goal``."""
        view_obs = self._stage_obs("docking", observation, initial_pose=self._initial_guess(state))
        view_obs["target"] = np.asarray(observation["goal"], np.float32).copy()
        return view_obs

    def _approach(self, observation: dict[str, np.ndarray], state: MobilePickState) -> np.ndarray:
        """Creep straight onto ``target``: the docking localizer keeps the estimate (its own command, to hold the
        pre-docking pose, is not sent), the twist is the along-track distance's, without turning."""
        state.docking.act(self._docking_obs(observation, state))
        estimate = state.docking.estimate()
        target = np.asarray(observation["target"], float)
        if estimate is None:  # a learned docking stage keeps no estimate: park where it stopped
            self._enter(state, "park", "approached (no estimate)")
            return self._action(np.zeros(2))
        offset = target[:2] - estimate[:2]
        along = float(offset @ np.array([np.cos(estimate[2]), np.sin(estimate[2])]))
        p = self.params
        if abs(along) <= p.approach_tolerance:
            self._hand_over(observation, state, estimate)
            if _within(estimate, target, p.park_tolerance):
                self._enter(state, "park", "docked")
            else:
                self._enter(state, "back_off", "docked off the target")
            return self._action(np.zeros(2))
        speed = min(p.approach_speed, abs(along) / self.base_dt, float(np.sqrt(2 * APPROACH_DECEL * abs(along))))
        return self._action(np.array([np.copysign(speed, along), 0.0]))

    def _initial_guess(self, state: MobilePickState) -> np.ndarray:
        """Localization-v0's ``initial_pose`` for the docking policy: the handed-over estimate at the docking
        episode's first observation, whose odometry it belongs to (kept for the whole docking episode)."""
        if state.estimate is None:
            return np.zeros(3)
        return state.estimate

    def _park(self, observation: dict[str, np.ndarray], state: MobilePickState) -> np.ndarray:
        if observation[PARKED_KEY][0] > 0.5:
            state.park_asked = False
            self._enter(state, "search", "parked")
            return self._search(observation, state)
        if state.park_asked:  # asked last step and still driving: refused
            state.park_asked = False
            self._enter(state, "back_off", "park refused")
            return self._action(np.zeros(2))
        state.park_asked = True
        return self._action(np.zeros(2), park=1.0)

    def _back_off(self, observation: dict[str, np.ndarray], state: MobilePickState) -> np.ndarray:
        if observation[PARKED_KEY][0] > 0.5:
            return self._action(park=-1.0)
        p = self.params
        if state.time - state.phase_start >= p.back_off_distance / p.back_off_speed:
            if state.estimate is not None:
                self._hand_over(observation, state, self._carry_estimate(observation, state))
            self._start_docking(state, "backed off")
            return self._action(np.zeros(2))
        return self._action(np.array([-p.back_off_speed, 0.0]))

    def _search(self, observation: dict[str, np.ndarray], state: MobilePickState) -> np.ndarray:
        if observation[PARKED_KEY][0] < 0.5:
            self._enter(state, "park", "searching needs the arm")
            return self._action(np.zeros(2))
        if _target_detected(observation):
            state.grasps += 1
            state.grasp.start()
            self._enter(state, "grasp", "the target is in view")
            return self._grasp(observation, state)
        elapsed = state.time - state.phase_start - self.params.search_wait
        arm = self._open_arm()
        if elapsed < 0:
            return self._action(arm=arm)
        for speed, duration in self.params.search_sweep:
            if elapsed < duration:
                if self.arm_control == "ee_twist":
                    arm[1] = speed  # sideways, base_link y
                else:
                    arm[0] = speed / 0.6  # the shoulder pans: about the same sweep at the arm's 0.6 m reach
                return self._action(arm=arm)
            elapsed -= duration
        state.searches += 1
        self._enter(state, "unpark", "the sweep found nothing: dock again")
        return self._action(park=-1.0)

    def _grasp(self, observation: dict[str, np.ndarray], state: MobilePickState) -> np.ndarray:
        if state.time - state.phase_start >= self.params.grasp_timeout:
            if state.grasps >= self.params.max_grasps:
                self._enter(state, "give_up", f"{state.grasps} grasps failed")
                return self._action(arm=self._open_arm())
            self._enter(state, "unpark", "the grasp timed out: start the arm again")
            return self._action(park=-1.0)
        arm = state.grasp.act(self._stage_obs("grasp", observation))
        return self._action(arm=arm)

    def _unpark(self, observation: dict[str, np.ndarray], state: MobilePickState) -> np.ndarray:
        if observation[PARKED_KEY][0] > 0.5:
            return self._action(park=-1.0)
        if state.reason.startswith("the sweep"):
            self._enter(state, "back_off", state.reason)
            return self._action(np.zeros(2))
        self._enter(state, "park", "park again")
        return self._action(np.zeros(2))

    def _give_up(self, observation: dict[str, np.ndarray], state: MobilePickState) -> np.ndarray:
        parked = observation[PARKED_KEY][0] > 0.5
        return self._action(arm=self._open_arm()) if parked else self._action(np.zeros(2))

    def _open_arm(self) -> np.ndarray:
        arm = np.zeros(self.arm_dim)
        arm[-1] = 1.0
        return arm

    def _stage_obs(self, stage: str, observation: dict[str, np.ndarray],
                   initial_pose: np.ndarray | None = None) -> dict[str, np.ndarray]:
        return stage_observation(self.views[stage].observation_space, observation, initial_pose)


def _within(pose: np.ndarray, target: np.ndarray, tolerance: tuple[float, float]) -> bool:
    position_error, heading_error = pose_errors(pose, target)
    return position_error <= tolerance[0] and heading_error <= tolerance[1]


def _target_detected(observation: dict[str, np.ndarray]) -> bool:
    if "detection" in observation:
        return bool(observation["detection"][5] > 0.5)
    if "target_cam" in observation:  # the privileged state mode: in front of the camera
        return bool(observation["target_cam"][2] > 0.05)
    return True  # rgbd: the grasp policy reads the images itself


def make_mobile_pick(env: gym.Env, **kwargs: Any) -> MobilePickPolicy:
    """The mobile-pick state machine; ``kwargs`` are :class:`MobilePickParams` fields (``grasp="ibvs-predictive"``)."""
    return MobilePickPolicy(env, MobilePickParams(**kwargs))


__all__ = ["PHASES", "MobilePickParams", "MobilePickPolicy", "MobilePickState", "StageRunner", "make_mobile_pick"]
