"""Typed, frozen settings of the envs, validated once, and the tables that map keyword arguments onto them.

Every part of an env has its own frozen dataclass: the task, the base, each sensor's noise model, the
render view. Each is validated once, in ``__post_init__``, where the value enters: a bad value raises
:class:`ConfigError` (a ``ValueError``) naming the field, the value and what was expected. An env bundles its
parts in one composite dataclass (``LocalizationConfig``, ``TrackGraspConfig``); its defaults are the only
home of the env's defaults.

Keyword arguments reach the dataclasses BY NAME through one :class:`KwargTable` per env: each flat keyword
(``gym.make(id, lidar_range_max=8.0)``, or a key of an env-kwargs YAML file) names one field of one part,
and a part's own name (``lidar=LidarConfig(range_max=8.0)`` or ``lidar={"range_max": 8.0}``) sets several
fields of it at once. An unknown keyword raises a ``ValueError`` naming it, the env, the closest valid name
and every valid name. Nothing is forwarded by position.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Generic, TypeVar

import numpy as np

from mobimanip.sim.robot import BASE_MODELS
from mobimanip.sim.sensors import LIGHTING, REFLECTOR_MODELS, Blackout

#: The detectors TrackGrasp's ``detection`` mode can use (:class:`DetectionConfig`).
DETECTORS = ("mask", "color", "learned")


class ConfigError(ValueError):
    """A config field holds a bad value.

    Attributes:
        owner: the dataclass's name (``"LidarConfig"``).
        field: the field's name (``"range_max"``).
        value: the offending value.
        expected: what the field needs, in words (``"a number > 0 (m)"``).
    """

    def __init__(self, owner: str, field: str, value: Any, expected: str) -> None:
        self.owner, self.field, self.value, self.expected = owner, field, value, expected
        super().__init__(f"{owner}.{field} must be {expected}, got {value!r}")


# -- field checks, for __post_init__ ---------------------------------------------------------------------
def _is_real(value: Any) -> bool:
    return isinstance(value, int | float | np.integer | np.floating) and not isinstance(value, bool | np.bool_)


def fail(config: Any, name: str, expected: str) -> None:
    """Raise :class:`ConfigError` for field ``name`` of ``config``, which is not ``expected``."""
    raise ConfigError(type(config).__name__, name, getattr(config, name), expected)


def _bounds_text(low: float | None, high: float | None, low_open: bool, high_open: bool) -> str:
    if low is not None and high is not None:
        return f"in {'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
    if low is not None:
        return f"{'>' if low_open else '>='} {low:g}"
    if high is not None:
        return f"{'<' if high_open else '<='} {high:g}"
    return "finite"


def _in_bounds(value: float, low: float | None, high: float | None, low_open: bool, high_open: bool) -> bool:
    if not math.isfinite(value):
        return False
    if low is not None and (value <= low if low_open else value < low):
        return False
    return not (high is not None and (value >= high if high_open else value > high))


def check_number(config: Any, name: str, *, low: float | None = None, high: float | None = None,
                 low_open: bool = False, high_open: bool = False, unit: str = "") -> None:
    """Field ``name`` must be a finite real number within the bounds; it is stored as a ``float``."""
    value = getattr(config, name)
    suffix = f" ({unit})" if unit else ""
    if not (_is_real(value) and _in_bounds(float(value), low, high, low_open, high_open)):
        fail(config, name, f"a number {_bounds_text(low, high, low_open, high_open)}{suffix}")
    object.__setattr__(config, name, float(value))


def check_integer(config: Any, name: str, *, low: int, high: int | None = None, unit: str = "") -> None:
    """Field ``name`` must be a whole number in ``[low, high]``; it is stored as an ``int``."""
    value = getattr(config, name)
    suffix = f" ({unit})" if unit else ""
    whole = _is_real(value) and math.isfinite(float(value)) and float(value) == int(value)
    if not (whole and low <= int(value) and (high is None or int(value) <= high)):
        fail(config, name, f"an integer {_bounds_text(low, high, False, False)}{suffix}")
    object.__setattr__(config, name, int(value))


def check_numbers(config: Any, name: str, count: int, *, low: float | None = None, high: float | None = None,
                  low_open: bool = False, what: str | None = None, unit: str = "") -> None:
    """Field ``name`` must be ``count`` finite real numbers within the bounds; stored as a tuple of floats.

    ``what`` describes them in the error (default: ``"numbers"`` and the bounds).
    """
    value = getattr(config, name)
    ok = (isinstance(value, Sequence | np.ndarray) and not isinstance(value, str) and len(value) == count
          and all(_is_real(v) and _in_bounds(float(v), low, high, low_open, False) for v in value))
    if not ok:
        if what is None:
            bounds = _bounds_text(low, high, low_open, False)
            what = "numbers" if bounds == "finite" else f"numbers {bounds}"
        fail(config, name, f"{count} {what}" + (f" ({unit})" if unit else ""))
    object.__setattr__(config, name, tuple(float(v) for v in value))


def check_choice(config: Any, name: str, choices: Iterable[Any]) -> None:
    """Field ``name`` must be one of ``choices``."""
    choices = tuple(choices)
    if getattr(config, name) not in choices:
        fail(config, name, f"one of {list(choices)}")


def check_flag(config: Any, name: str) -> None:
    """``name`` must be True or False."""
    if not isinstance(getattr(config, name), bool | np.bool_):
        fail(config, name, "True or False")
    object.__setattr__(config, name, bool(getattr(config, name)))


def check_size(config: Any, name: str, *, low: int, high: int) -> None:
    """Field ``name`` must be an image size ``(width, height)``: two whole numbers of pixels in ``[low, high]``."""
    value = getattr(config, name)
    ok = (isinstance(value, Sequence | np.ndarray) and not isinstance(value, str) and len(value) == 2
          and all(_is_real(v) and math.isfinite(float(v)) and float(v) == int(v) and low <= int(v) <= high
                  for v in value))
    if not ok:
        fail(config, name, f"(width, height): two integers in [{low}, {high}] px, e.g. (128, 128)")
    object.__setattr__(config, name, (int(value[0]), int(value[1])))


# -- the parts every env is made of ---------------------------------------------------------------------
@dataclass(frozen=True)
class BaseConfig:
    """The mobile base (see :class:`~mobimanip.sim.robot.MobileManipulator`).

    Attributes:
        model: ``"kinematic"`` (unicycle integration, placed not simulated) or ``"dynamic"`` (wheel motors).
        max_linear_speed: speed limit, m/s; also the bound of a driving action.
        max_angular_speed: yaw-rate limit, rad/s.
        max_linear_accel: commands are ramped under it, m/s^2.
        max_angular_accel: rad/s^2.
        slip_std: relative wheel-slip noise ``(linear, angular)`` of the kinematic model: the executed twist
            is the commanded one times ``1 + N(0, slip_std)``.
        motor_delay: ``"wheels"``: dead time from a command to the wheel motors acting on it, s.
        motor_time_constant: ``"wheels"``: the wheel-speed loops' first-order time constant, s.
        wheel_radius_std: ``"wheels"``: relative error of each wheel's true radius against the nominal one, drawn
            per episode (left and right independently).
        wheel_separation_std: ``"wheels"``: relative error of the true track, drawn per episode.
    """

    model: str = "kinematic"
    max_linear_speed: float = 0.5
    max_angular_speed: float = 1.0
    max_linear_accel: float = 1.0
    max_angular_accel: float = 2.5
    slip_std: tuple[float, float] = (0.01, 0.01)
    motor_delay: float = 0.02
    motor_time_constant: float = 0.05
    wheel_radius_std: float = 0.002
    wheel_separation_std: float = 0.01

    def __post_init__(self) -> None:
        check_choice(self, "model", BASE_MODELS)
        check_number(self, "max_linear_speed", low=0.0, low_open=True, unit="m/s")
        check_number(self, "max_angular_speed", low=0.0, low_open=True, unit="rad/s")
        check_number(self, "max_linear_accel", low=0.0, low_open=True, unit="m/s^2")
        check_number(self, "max_angular_accel", low=0.0, low_open=True, unit="rad/s^2")
        check_numbers(self, "slip_std", 2, low=0.0, what="non-negative numbers (linear, angular)")
        check_number(self, "motor_delay", low=0.0, high=1.0, unit="s")
        check_number(self, "motor_time_constant", low=0.0, high=5.0, unit="s")
        check_number(self, "wheel_radius_std", low=0.0, high=0.1)
        check_number(self, "wheel_separation_std", low=0.0, high=0.1)

    def robot_kwargs(self) -> dict[str, Any]:
        """The :class:`~mobimanip.sim.robot.MobileManipulator` keyword arguments, by name."""
        return {"base_model": self.model, "max_linear_speed": self.max_linear_speed,
                "max_angular_speed": self.max_angular_speed, "max_linear_accel": self.max_linear_accel,
                "max_angular_accel": self.max_angular_accel, "slip_std": self.slip_std,
                "motor_delay": self.motor_delay, "motor_time_constant": self.motor_time_constant,
                "wheel_radius_std": self.wheel_radius_std, "wheel_separation_std": self.wheel_separation_std}


@dataclass(frozen=True)
class LidarConfig:
    """The SICK NAV350-like contour scan (see :class:`~mobimanip.sim.sensors.Lidar`); a full circle of beams.

    Attributes:
        num_beams: beams per revolution (1440 = 0.25 deg).
        range_max: maximum range, m: a beam with no return reads it. Also the reflector returns' range.
        range_noise_std: Gaussian range noise, m (NAV350 contour: about 2 cm).
        num_threads: pybullet ray-cast threads (0 = all cores; use 1 with several envs per core).
        motion_distortion: each scan is taken over its rotation (one env step) while the base moves, beam ``k``
            from the pose ``k / num_beams`` of the way; False: all beams from the pose at the step's end.
        latency: how long after its rotation ends a scan reaches the policy, s; it is delivered at the first step
            at least that late (a whole number of scans), and the observation gains ``data_age``.
    """

    num_beams: int = 1440
    range_max: float = 30.0
    range_noise_std: float = 0.02
    num_threads: int = 0
    motion_distortion: bool = False
    latency: float = 0.0

    def __post_init__(self) -> None:
        check_integer(self, "num_beams", low=1, high=100_000)
        check_number(self, "range_max", low=0.0, low_open=True, high=1000.0, unit="m")
        check_number(self, "range_noise_std", low=0.0, unit="m")
        check_integer(self, "num_threads", low=0, high=1024)
        check_flag(self, "motion_distortion")
        check_number(self, "latency", low=0.0, high=5.0, unit="s")


@dataclass(frozen=True)
class ReflectorSensorConfig:
    """The NAV350's reflector returns (see :class:`~mobimanip.sim.sensors.ReflectorSensor`).

    Attributes:
        range_noise_std: range noise, m.
        bearing_noise_std: bearing noise, rad.
        dropout: probability that a visible reflector is missed in a scan.
        blackouts: ``((start_s, end_s, max_visible), ...)`` intervals of episode time in which at most
            ``max_visible`` reflectors are reported (stored as :class:`~mobimanip.sim.sensors.Blackout`).
        model: ``"centre"`` (each post's exact centre; the v0 worlds) or ``"beams"`` (the centroid of the scanner
            beams that hit the post: :mod:`mobimanip.sim.reflector_beams`).
        spot_divergence: ``"beams"``: the beam spot's growth with range, rad (NAV350 operating instructions:
            5 mrad).
        spot_exit_width: ``"beams"``: the spot's width at the exit window, m (the same: 20 mm).
        min_spot_fraction: ``"beams"``: the least share of a beam's spot on the reflector for the beam to count,
            in (0, 1] (the remission threshold; see ``docs/realism.md`` for its source).
        spurious: spurious returns from the glossy faces the scenario lists (``glossy``), at a rate that falls with
            the beam's incidence (:func:`~mobimanip.sim.reflector_beams.glossy_returns`).
    """

    range_noise_std: float = 0.004
    bearing_noise_std: float = math.radians(0.1)
    dropout: float = 0.0
    blackouts: tuple[Blackout, ...] = ()
    model: str = "centre"
    spot_divergence: float = 0.005
    spot_exit_width: float = 0.02
    min_spot_fraction: float = 0.1
    spurious: bool = False

    def __post_init__(self) -> None:
        check_number(self, "range_noise_std", low=0.0, unit="m")
        check_number(self, "bearing_noise_std", low=0.0, unit="rad")
        check_number(self, "dropout", low=0.0, high=1.0)
        check_choice(self, "model", REFLECTOR_MODELS)
        check_number(self, "spot_divergence", low=0.0, high=0.1, unit="rad")
        check_number(self, "spot_exit_width", low=0.0, low_open=True, high=1.0, unit="m")
        check_number(self, "min_spot_fraction", low=0.0, low_open=True, high=1.0)
        check_flag(self, "spurious")
        blackouts = self.blackouts
        expected = "a list of (start_s, end_s, max_visible) with 0 <= start_s < end_s and max_visible >= 0"
        if isinstance(blackouts, str | bytes) or not isinstance(blackouts, Sequence | np.ndarray):
            fail(self, "blackouts", expected)
        parsed = []
        for item in blackouts:
            if not isinstance(item, Blackout):
                if (isinstance(item, str) or not isinstance(item, Sequence | np.ndarray) or len(item) not in (2, 3)
                        or not all(_is_real(v) and math.isfinite(float(v)) for v in item)
                        or not all(float(v).is_integer() for v in item[2:])):
                    fail(self, "blackouts", expected)
                item = Blackout(*(float(v) for v in item[:2]), *(int(v) for v in item[2:]))
            if not (0 <= item.start < item.end and item.max_visible >= 0):
                fail(self, "blackouts", expected)
            parsed.append(item)
        object.__setattr__(self, "blackouts", tuple(parsed))


@dataclass(frozen=True)
class OdometryConfig:
    """Wheel odometry's noise (see :class:`~mobimanip.sim.sensors.WheelOdometry`).

    Attributes:
        alphas: ``(alpha1, alpha2, alpha3, alpha4)`` of the odometry motion model (Probabilistic Robotics,
            Table 5.6), dimensionless: those of a well-calibrated differential drive.
        rate_hz: odometry's own publishing rate: the policy gets the odometry of the latest tick, up to a tick
            older than the scan (the observation gains ``data_age``); 0 reads it at each scan's end.
    """

    alphas: tuple[float, float, float, float] = (0.001, 0.0005, 0.001, 0.0005)
    rate_hz: float = 0.0

    def __post_init__(self) -> None:
        check_numbers(self, "alphas", 4, low=0.0, what="non-negative numbers (alpha1..alpha4)")
        check_number(self, "rate_hz", low=0.0, high=10_000.0, unit="Hz")


@dataclass(frozen=True)
class PeopleConfig:
    """The passers-by (see :class:`~mobimanip.sim.crowd.Crowd`).

    Attributes:
        count: how many people walk about (Approach-v0: 3; Localization-v0: none).
        speed_range: ``(min, max)`` preferred walking speed, m/s (0.8-1.4 m/s: normal indoor walking).
    """

    count: int = 3
    speed_range: tuple[float, float] = (0.8, 1.4)

    def __post_init__(self) -> None:
        check_integer(self, "count", low=0, high=50)
        check_numbers(self, "speed_range", 2, low=0.0, what="numbers (min, max) with 0 < min <= max", unit="m/s")
        if not 0.0 < self.speed_range[0] <= self.speed_range[1] <= 3.0:
            fail(self, "speed_range", "(min, max) with 0 < min <= max <= 3 (m/s)")


#: Where the robot's map and landmark file come from.
MAP_SOURCES = ("exact", "built")


@dataclass(frozen=True)
class MapConfig:
    """The map and reflector landmark file the robot is given (its prior knowledge).

    Attributes:
        source: ``"exact"`` (the scenario's own geometry, exported: the v0 worlds) or ``"built"`` (a mapping run's
            map and survey, :mod:`mobimanip.training.mapping`; ``mobimanip map`` builds it). With ``"built"``
            the map frame is the mapping run's: targets and the initial pose guess are handed to the policy in
            it, and success is judged in the world.
        seed: the mapping run's seed (``"built"``).
        landmark_survey_std: None, or a sensitivity study: the landmark file's positions are replaced by the true
            posts (in the map frame) plus ``N(0, std)`` per axis, m, drawn from ``seed``.
    """

    source: str = "exact"
    seed: int = 0
    landmark_survey_std: float | None = None

    def __post_init__(self) -> None:
        check_choice(self, "source", MAP_SOURCES)
        check_integer(self, "seed", low=0, high=2**31 - 1)
        if self.landmark_survey_std is not None:
            check_number(self, "landmark_survey_std", low=0.0, high=1.0, unit="m")


@dataclass(frozen=True)
class CameraConfig:
    """The RealSense D435i-like wrist camera (see :class:`~mobimanip.sim.sensors.WristCamera`).

    Attributes:
        size: ``(width, height)``, px.
        lighting: ``"high"``, ``"normal"`` or ``"dark"`` (the paper's Table 3).
    """

    size: tuple[int, int] = (128, 128)
    lighting: str = "normal"

    def __post_init__(self) -> None:
        check_size(self, "size", low=8, high=4096)
        check_choice(self, "lighting", LIGHTING)


@dataclass(frozen=True)
class CalibrationConfig:
    """How far the camera calibration handed to policies (``camera_info``, and the hand-eye pose in the URDF) is
    from the camera the simulator renders with. The errors are drawn once per env from ``seed``, as one robot's
    calibration is: relative focal length errors ``N(0, focal_std)`` (x and y), principal point errors
    ``N(0, principal_point_std)`` px (for a 640 px wide image, scaled to the configured width), and the camera's
    mounting in the flange frame off by ``N(0, hand_eye_position_std)`` m and ``N(0, hand_eye_rotation_std)`` rad
    per axis. All zero: policies get the simulator's own calibration.

    Attributes:
        seed: draws the errors.
        focal_std: dimensionless.
        principal_point_std: px at 640 px width.
        hand_eye_position_std: m.
        hand_eye_rotation_std: rad.
    """

    seed: int = 0
    focal_std: float = 0.0
    principal_point_std: float = 0.0
    hand_eye_position_std: float = 0.0
    hand_eye_rotation_std: float = 0.0

    def __post_init__(self) -> None:
        check_integer(self, "seed", low=0, high=2**63 - 1)
        check_number(self, "focal_std", low=0.0, high=0.2)
        check_number(self, "principal_point_std", low=0.0, high=100.0, unit="px")
        check_number(self, "hand_eye_position_std", low=0.0, high=0.1, unit="m")
        check_number(self, "hand_eye_rotation_std", low=0.0, high=0.5, unit="rad")

    @property
    def exact(self) -> bool:
        """Whether policies get the simulator's own calibration."""
        return not (self.focal_std or self.principal_point_std or self.hand_eye_position_std
                    or self.hand_eye_rotation_std)


@dataclass(frozen=True)
class DetectionConfig:
    """Which detector makes ``obs_mode="detection"``'s boxes, its noise (the mask detector's, see
    :func:`~mobimanip.sim.sensors.detect_from_mask`) and its latency.

    Attributes:
        detector: ``"mask"`` (the ground-truth segmentation mask with the noise below), ``"color"`` (the classical
            colour and contour detector, :mod:`mobimanip.classical.detection.color`) or ``"learned"`` (the
            single-shot detector, :mod:`mobimanip.classical.detection.detector`). Only the mask detector uses
            ``jitter_px``, ``miss_prob`` and ``contrast_scale``: the others make their own errors.
        weights: the learned detector's weights file or the name of shipped weights (``"detector-ssd"``, the
            default for ``None``, or ``"detector-ssd-pruned"``).
        jitter_px: std of the bounding-box jitter, px.
        miss_prob: probability that a visible target is not detected in a frame.
        contrast_scale: faint targets are missed more: the recall falls as ``1 - exp(-CNR / scale)`` with the
            target's contrast-to-noise ratio (0 turns it off).
        latency: from the frame's exposure to its detection reaching the policy, s (exposure, transfer and the
            detector's inference). The frame is taken at the physics substep nearest that long before the step
            that delivers it; 0 takes it at the end of the step it is delivered with. The camera's images
            (``obs_mode="rgbd"``) arrive as late.
    """

    detector: str = "mask"
    weights: str | None = None
    jitter_px: float = 1.5
    miss_prob: float = 0.05
    contrast_scale: float = 3.0
    latency: float = 0.0

    def __post_init__(self) -> None:
        check_choice(self, "detector", DETECTORS)
        if self.weights is not None and not isinstance(self.weights, str | Path):
            raise ValueError(f"DetectionConfig.weights must be a path or None, got {self.weights!r}")
        check_number(self, "jitter_px", low=0.0, unit="px")
        check_number(self, "miss_prob", low=0.0, high=1.0)
        check_number(self, "contrast_scale", low=0.0)
        check_number(self, "latency", low=0.0, high=2.0, unit="s")


@dataclass(frozen=True)
class RenderCamera:
    """Where ``render()`` looks from, relative to the robot's base (it follows the base).

    The camera looks at ``target`` from ``distance`` metres away, from the direction given by ``yaw`` and
    ``pitch``: with ``yaw = 0`` it stands behind the robot and looks along its heading, a positive ``yaw``
    swings it counter-clockwise (seen from above) around the target; a negative ``pitch`` looks down.

    Attributes:
        distance: from the eye to ``target``, m.
        yaw: degrees, relative to the base's heading.
        pitch: degrees above the horizontal, in ``[-89, 89]`` (negative: looking down).
        target: the point looked at: ``(x forward, y left)`` in the base frame and ``z`` above the floor, m.
        fov: vertical field of view, degrees.
    """

    distance: float
    yaw: float
    pitch: float
    target: tuple[float, float, float]
    fov: float = 60.0

    def __post_init__(self) -> None:
        check_number(self, "distance", low=0.05, high=100.0, unit="m")
        check_number(self, "yaw", low=-360.0, high=360.0, unit="degrees")
        check_number(self, "pitch", low=-89.0, high=89.0, unit="degrees")
        check_numbers(self, "target", 3, low=-100.0, high=100.0, what="numbers (x, y, z) in [-100, 100]", unit="m")
        check_number(self, "fov", low=1.0, high=170.0, unit="degrees")

    def eye_and_target(self, base_pose: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
        """World-frame eye and target points, m, for the base at ``base_pose`` ``(x, y, theta)`` (map frame)."""
        x, y, theta = (float(v) for v in base_pose)
        c, s = math.cos(theta), math.sin(theta)
        tx, ty, tz = self.target
        target = np.array([x + c * tx - s * ty, y + s * tx + c * ty, tz])
        heading, pitch = theta + math.radians(self.yaw), math.radians(self.pitch)
        look = np.array([math.cos(pitch) * math.cos(heading), math.cos(pitch) * math.sin(heading), math.sin(pitch)])
        return target - self.distance * look, target


#: The chase view of the first release: the eye 2.5 m behind and 2.2 m above ``base_link``, looking at a point
#: 1 m ahead of it and 0.4 m above the floor.
CHASE_CAMERA = RenderCamera(distance=math.hypot(3.5, 1.8), yaw=0.0, pitch=-math.degrees(math.atan2(1.8, 3.5)),
                            target=(1.0, 0.0, 0.4))


@dataclass(frozen=True)
class RenderConfig:
    """What ``render()`` returns in ``render_mode="rgb_array"``.

    Attributes:
        size: ``(width, height)`` of the frame, px.
        camera: the view (:class:`RenderCamera`; a mapping of its fields replaces only those fields).
    """

    size: tuple[int, int] = (320, 240)
    camera: RenderCamera = CHASE_CAMERA

    def __post_init__(self) -> None:
        check_size(self, "size", low=16, high=4096)
        if isinstance(self.camera, Mapping):
            object.__setattr__(self, "camera", replace_by_name(CHASE_CAMERA, self.camera, "RenderConfig.camera"))
        if not isinstance(self.camera, RenderCamera):
            fail(self, "camera", "a RenderCamera or a mapping of its fields (distance, yaw, pitch, target, fov)")


# -- keyword arguments onto configs, by name ------------------------------------------------------------
def _suggestion(name: str, valid: Iterable[str]) -> str:
    match = difflib.get_close_matches(name, list(valid), n=1)
    return f"; did you mean {match[0]!r}?" if match else ""


def replace_by_name(config: Any, changes: Mapping[str, Any], where: str) -> Any:
    """``dataclasses.replace(config, **changes)``, where a mapping given for a dataclass-valued field replaces
    fields of the current value; unknown names raise a ``ValueError`` naming ``where``, the close match and
    the valid names."""
    names = [f.name for f in dataclasses.fields(config)]
    resolved = {}
    for key, value in changes.items():
        if key not in names:
            raise ValueError(f"{where}: unknown field {key!r}{_suggestion(str(key), names)} "
                             f"(valid: {', '.join(names)})")
        current = getattr(config, key)
        if dataclasses.is_dataclass(current) and isinstance(value, Mapping):
            value = replace_by_name(current, value, f"{where}.{key}")
        resolved[key] = value
    return dataclasses.replace(config, **resolved)


C = TypeVar("C")


@dataclass(frozen=True)
class KwargTable(Generic[C]):
    """How one env's keyword arguments map onto its composite config, by name.

    Args:
        env_name: the env, for the errors (``"LocalizationEnv"``).
        config_type: the composite dataclass (its fields are the parts, its defaults the env's defaults).
        flat: ``{keyword: (part, field)}``: each flat keyword names one field of one part.
    """

    env_name: str
    config_type: type[C]
    flat: Mapping[str, tuple[str, str]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        default = self.config_type()
        for key, (part, name) in self.flat.items():
            if not hasattr(getattr(default, part, None), name):
                raise TypeError(f"{self.env_name}: keyword {key!r} maps onto {part}.{name}, which does not exist")

    def default(self, keyword: str) -> Any:
        """The default value of a flat ``keyword`` (from the config dataclasses, its only home).

        Raises:
            KeyError: when ``keyword`` is not a flat keyword of this table.
        """
        part, name = self.flat[keyword]
        return getattr(getattr(self.config_type(), part), name)

    @property
    def parts(self) -> tuple[str, ...]:
        """The parts' names, which are keywords too (a whole dataclass, or a mapping of its fields)."""
        return tuple(f.name for f in dataclasses.fields(self.config_type))

    def names(self) -> tuple[str, ...]:
        """Every valid keyword: the flat ones, then the parts."""
        return (*self.flat, *self.parts)

    def check_names(self, kwargs: Iterable[str], extra: Iterable[str] = ()) -> None:
        """Raise a ``ValueError`` for the first keyword that is neither in this table nor in ``extra``."""
        valid = (*extra, *self.names())
        for key in kwargs:
            if key not in valid:
                raise ValueError(f"{self.env_name}: unknown keyword argument {key!r}{_suggestion(str(key), valid)} "
                                 f"(valid: {', '.join(valid)})")

    def build(self, kwargs: Mapping[str, Any]) -> C:
        """The composite config: its defaults with ``kwargs`` applied by name, validated once.

        Raises:
            ValueError: for an unknown keyword, a field given twice (flat and in its part) or a bad value
                (naming the keyword the caller used, its config field, the value and what was expected).
        """
        self.check_names(kwargs)
        default = self.config_type()
        changes: dict[str, dict[str, tuple[str, Any]]] = {part: {} for part in self.parts}
        for key, value in kwargs.items():
            if key in self.flat:
                part, name = self.flat[key]
                changes[part][name] = (key, value)
        parts = {}
        for part in self.parts:
            current = getattr(default, part)
            if part in kwargs:
                current = self._whole_part(part, current, kwargs[part], changes[part])
            for name, (key, value) in changes[part].items():  # one at a time: an error names its keyword
                try:
                    inner = getattr(current, name)
                    if dataclasses.is_dataclass(inner) and isinstance(value, Mapping):
                        value = replace_by_name(inner, value, f"{self.env_name}: {key}")
                    current = replace_by_name(current, {name: value}, f"{self.env_name}: {key}")
                except ConfigError as err:
                    raise ValueError(f"{self.env_name}: {key} ({err.owner}.{err.field}) must be {err.expected}, "
                                     f"got {err.value!r}") from err
            parts[part] = current
        return self.config_type(**parts)

    def _whole_part(self, part: str, current: Any, value: Any, flat: Mapping[str, tuple[str, Any]]) -> Any:
        kind = type(current)
        if isinstance(value, Mapping):
            for name in value:
                if name in flat:
                    raise ValueError(f"{self.env_name}: {part}.{name} is given twice: in {part}= and as "
                                     f"{flat[name][0]}")
            try:
                return replace_by_name(current, value, f"{self.env_name}: {part}")
            except ConfigError as err:
                raise ValueError(f"{self.env_name}: {part} ({err.owner}.{err.field}) must be {err.expected}, "
                                 f"got {err.value!r}") from err
        if not isinstance(value, kind):
            raise ValueError(f"{self.env_name}: {part} must be a {kind.__name__} or a mapping of its fields "
                             f"({', '.join(f.name for f in dataclasses.fields(kind))}), got {value!r}")
        return value

    def describe(self) -> str:
        """A reST list of the flat keywords with their config fields and defaults (the env docstrings show it)."""
        default = self.config_type()
        return "\n".join(f"* ``{key}``: ``{part}.{name}`` = ``{getattr(getattr(default, part), name)!r}``"
                         for key, (part, name) in self.flat.items())


def document_kwargs(cls: type, table: KwargTable) -> type:
    """Put ``table``'s keyword list into ``cls``'s docstring, at its ``{kwargs_table}`` placeholder (so the
    docstring shows the defaults without keeping a copy of them)."""
    if cls.__doc__:
        cls.__doc__ = cls.__doc__.replace("{kwargs_table}", table.describe().replace("\n", "\n    "))
    return cls


__all__ = ["CHASE_CAMERA", "BaseConfig", "CameraConfig", "ConfigError", "DetectionConfig", "KwargTable",
           "LidarConfig", "OdometryConfig", "ReflectorSensorConfig", "RenderCamera", "RenderConfig",
           "check_choice", "check_integer", "check_number", "check_numbers", "check_size", "document_kwargs",
           "fail", "replace_by_name"]
