"""The mobile base's onboard sensing, shared by the navigation stages (Localization-v0, Approach-v0).

One home for what those envs have in common: the NAV350-like contour scan and reflector returns, wheel
odometry, their observation spaces and the scanner's published geometry, and the clearance questions the
start samplers ask of the ground-truth collision grid.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable

import numpy as np
from gymnasium import spaces

from mobimanip import robot_model
from mobimanip.envs.config import LidarConfig, OdometryConfig, ReflectorSensorConfig
from mobimanip.geometry import interpolate_pose, wrap_angle, yaw_quaternion
from mobimanip.lidar_info import LidarInfo
from mobimanip.maps.clearance import ClearanceMap
from mobimanip.sim import SimClient
from mobimanip.sim.robot import MobileManipulator
from mobimanip.sim.scenario import Region, Scenario
from mobimanip.sim.sensors import BeamGrid, Lidar, ReflectorSensor, WheelOdometry

#: The flat keywords of a mobile-base env's ``base``, ``lidar``, ``reflectors`` and ``odometry`` parts (their
#: ``KwargTable`` entries), shared by Localization-v0 and Approach-v0.
BASE_SENSING_KWARGS: dict[str, tuple[str, str]] = {
    "base_model": ("base", "model"),
    "max_linear_speed": ("base", "max_linear_speed"),
    "max_angular_speed": ("base", "max_angular_speed"),
    "max_linear_accel": ("base", "max_linear_accel"),
    "max_angular_accel": ("base", "max_angular_accel"),
    "slip_std": ("base", "slip_std"),
    "motor_delay": ("base", "motor_delay"),
    "motor_time_constant": ("base", "motor_time_constant"),
    "wheel_radius_std": ("base", "wheel_radius_std"),
    "wheel_separation_std": ("base", "wheel_separation_std"),
    "lidar_beams": ("lidar", "num_beams"),
    "lidar_range_noise": ("lidar", "range_noise_std"),
    "lidar_range_max": ("lidar", "range_max"),
    "lidar_threads": ("lidar", "num_threads"),
    "lidar_motion_distortion": ("lidar", "motion_distortion"),
    "lidar_latency": ("lidar", "latency"),
    "odometry_rate": ("odometry", "rate_hz"),
    "reflector_range_noise": ("reflectors", "range_noise_std"),
    "reflector_bearing_noise": ("reflectors", "bearing_noise_std"),
    "reflector_dropout": ("reflectors", "dropout"),
    "reflector_model": ("reflectors", "model"),
    "reflector_min_spot_fraction": ("reflectors", "min_spot_fraction"),
    "reflector_spurious": ("reflectors", "spurious"),
    "odometry_alphas": ("odometry", "alphas"),
}


#: The largest commanded twist ``(|v| m/s, |omega| rad/s)`` that counts as standing still: a base stage's success
#: waits for it (Localization-v0's and Approach-v0's settling, MobilePick's stage hand-overs).
STILL_TWIST = (0.002, 0.005)


def is_still(twist: np.ndarray) -> bool:
    """Whether a commanded base twist ``(v m/s, omega rad/s)`` is within :data:`STILL_TWIST` (standing still)."""
    return abs(twist[0]) <= STILL_TWIST[0] and abs(twist[1]) <= STILL_TWIST[1]


#: The largest ``data_age`` reported, s.
DATA_AGE_MAX = 5.0


class BaseSensing:
    """Lidar, reflector returns and wheel odometry of the base, built from their config parts.

    Args:
        sim: the simulator.
        scenario: the scene (reflector posts).
        robot: the robot (lidar mounting).
        reflector_positions: ``(n, 2)`` true post centres, map frame, m.
        lidar, reflectors, odometry: the sensors' configs.
        control_dt: the env step, s (one scan per step).
    """

    def __init__(self, sim: SimClient, scenario: Scenario, robot: MobileManipulator, reflector_positions: np.ndarray,
                 lidar: LidarConfig, reflectors: ReflectorSensorConfig, odometry: OdometryConfig,
                 control_dt: float) -> None:
        self.robot = robot
        self.control_dt = control_dt
        self.lidar = Lidar(sim, num_beams=lidar.num_beams, range_max=lidar.range_max,
                           range_noise_std=lidar.range_noise_std, rate_hz=1.0 / control_dt,
                           num_threads=lidar.num_threads)
        grid = BeamGrid(self.lidar.angle_min, self.lidar.angle_increment, reflectors.spot_divergence,
                        reflectors.spot_exit_width, reflectors.min_spot_fraction)
        self.reflector_sensor = ReflectorSensor(
            reflector_positions, scenario.reflector_radius, scenario.reflector_height, range_max=lidar.range_max,
            range_std=reflectors.range_noise_std, bearing_std=reflectors.bearing_noise_std,
            dropout_prob=reflectors.dropout, blackouts=reflectors.blackouts, model=reflectors.model, beams=grid,
            glossy=scenario.glossy if reflectors.spurious else ())
        self.odometry = WheelOdometry(odometry.alphas)
        self.motion_distortion = lidar.motion_distortion
        #: Whole scans between a scan's end and its delivery (``LidarConfig.latency``).
        self.latency_scans = math.ceil(lidar.latency / control_dt - 1e-9)
        self.odometry_rate = odometry.rate_hz
        #: Whether observations carry ``data_age`` (a timing effect is on).
        self.timed = self.latency_scans > 0 or self.odometry_rate > 0
        self.reset()
        if reflectors.model == "centre":  # the beam model is occluded by the scan's own beams
            self.lidar.set_extra_targets(self.reflector_sensor.targets(float(robot.lidar_offset[2])))

    def reset(self) -> None:
        """A new episode: odometry restarts at the odom origin; no scan is under way or waiting for delivery."""
        self.odometry.reset()
        self._scan_start: tuple[np.ndarray, float] | None = None
        self._waiting: deque[dict[str, np.ndarray]] = deque(maxlen=self.latency_scans + 1)
        self._odometry_track: deque[tuple[float, np.ndarray]] = deque(maxlen=64)

    def observation_spaces(self, scenario: Scenario) -> tuple[dict[str, spaces.Space], spaces.Box]:
        """The sensor entries of the observation space, and a Box of map-frame poses within the building.

        Pose bounds are finite: the walls' extent plus 1 m (map frame); odometry's, twice the building's size
        either way.
        """
        n_ref = self.reflector_sensor.max_returns
        range_max = self.lidar.range_max
        seg = np.asarray(scenario.wall_segments)
        lo = np.minimum(seg[:, :2].min(0), seg[:, 2:].min(0)) - 1.0
        hi = np.maximum(seg[:, :2].max(0), seg[:, 2:].max(0)) + 1.0
        span = float((hi - lo).max()) * 2
        pose_box = spaces.Box(np.r_[lo, -np.pi].astype(np.float32), np.r_[hi, np.pi].astype(np.float32),
                              dtype=np.float32)
        odom_box = spaces.Box(np.array([-span, -span, -np.pi], np.float32), np.array([span, span, np.pi], np.float32),
                              dtype=np.float32)
        entries = {
            "lidar": spaces.Box(0.0, range_max, (self.lidar.num_beams,), np.float32),
            "reflectors": spaces.Box(np.tile(np.array([0.0, -np.pi], np.float32), (n_ref, 1)),
                                     np.tile(np.array([range_max + 1.0, np.pi], np.float32), (n_ref, 1)),
                                     dtype=np.float32),
            "reflector_mask": spaces.MultiBinary(n_ref),
            "odometry": odom_box,
        }
        if self.timed:
            entries["data_age"] = spaces.Box(0.0, DATA_AGE_MAX, (2,), np.float32)
        return entries, pose_box

    def lidar_info(self) -> LidarInfo:
        """The scanner's geometry as a real robot's driver publishes it (beams, range, mounting in base_link)."""
        lidar = self.lidar
        return LidarInfo(lidar.num_beams, lidar.angle_min, lidar.angle_increment, lidar.range_min, lidar.range_max,
                         self.control_dt, tuple(float(v) for v in self.robot.lidar_offset), 0.0,
                         robot_model.LIDAR_LINK,
                         self.control_dt / lidar.num_beams if self.motion_distortion else 0.0)

    def scan_replay(self, poses: np.ndarray) -> Callable[[], tuple[tuple, tuple, np.ndarray, np.ndarray]]:
        """The inputs of one step's simulator calls for each map-frame base pose of ``poses (k, 3)``, precomputed,
        handed out in turn by the returned function: ``(base position, base quaternion, ray_from, ray_to)``.
        ``raw_step_calls`` replays them so that the rays meet the scene as the env's do (one fixed pose would
        keep the same BVH nodes in cache)."""
        inputs = []
        for x, y, th in np.atleast_2d(np.asarray(poses, float)):
            ray_from, ray_to = (a.copy() for a in self.lidar.rays(self.robot.lidar_origin((x, y, th)), th))
            inputs.append(((x, y, 0.0), yaw_quaternion(th), ray_from, ray_to))
        counter = iter(range(1 << 62))
        return lambda: inputs[next(counter) % len(inputs)]

    def observe(self, time: float, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """The scan and reflector returns that reach the policy at episode time ``time`` (s), and the odometry pose.

        With the timing effects of the configs: the scan is taken over the step while the base moved
        (``motion_distortion``), delivered ``latency_scans`` steps after its rotation ended, and the odometry is
        that of its latest tick (``rate_hz``); ``data_age`` then gives the ages of both (s), as a driver's time
        stamps would.
        """
        pose = self.robot.pose
        origin = self.robot.lidar_origin()
        start = self._scan_start if self.motion_distortion else None
        ranges, los = self.lidar.scan(origin, pose[2], rng, start)
        returns, mask = self.reflector_sensor.measure(origin[:2], pose[2], origin[2], los, time, rng,
                                                      self.lidar.true_ranges, start)
        self._scan_start = (origin.copy(), float(pose[2]))
        scan = {"lidar": ranges, "reflectors": returns, "reflector_mask": mask}
        odometry = self.odometry.pose
        if not self.timed:
            return {**scan, "odometry": odometry.astype(np.float32)}
        self._waiting.append(scan)
        self._odometry_track.append((time, odometry.copy()))
        tick = math.floor(time * self.odometry_rate + 1e-9) / self.odometry_rate if self.odometry_rate else time
        scan_age = (len(self._waiting) - 1) * self.control_dt
        ages = np.array([scan_age, time - tick], np.float32).clip(0.0, DATA_AGE_MAX)
        delivered = {key: value.copy() for key, value in self._waiting[0].items()}  # it may be handed out again
        return {**delivered, "odometry": self._odometry_at(tick).astype(np.float32), "data_age": ages}

    def _odometry_at(self, t: float) -> np.ndarray:
        """The odometry pose at time ``t`` (s), interpolated between the poses of the steps around it (the wheels
        turn smoothly within a step); before the track starts, its first pose (the robot stood still)."""
        track = self._odometry_track
        if t <= track[0][0]:
            return track[0][1]
        for i in range(len(track) - 1, 0, -1):  # the tick is nearly always within the latest step
            (t0, p0), (t1, p1) = track[i - 1], track[i]
            if t0 <= t <= t1:
                pose = interpolate_pose(p0, p1, (t - t0) / (t1 - t0) if t1 > t0 else 1.0)
                pose[2] = wrap_angle(pose[2])
                return pose
        return track[-1][1]


def uniform_pose(region: Region, rng: np.random.Generator) -> np.ndarray:
    """A pose ``(x, y, theta)`` uniform in the map-frame ``region`` with uniform heading."""
    lo, hi = np.array(region.low), np.array(region.high)
    return np.r_[rng.uniform(lo, hi), rng.uniform(-np.pi, np.pi)]


def clear_disc(clearance: ClearanceMap, xy: np.ndarray, radius: float) -> bool:
    """Whether the whole disc of ``radius`` (metres) around map-frame ``xy`` is free of obstacles."""
    return bool(clearance.clearance(np.asarray(xy, float)[:2]) >= radius)


def pose_errors(pose: np.ndarray, target: np.ndarray) -> tuple[float, float]:
    """``(position error m, heading error rad)`` of a map-frame pose ``(x, y, theta)`` against a target pose."""
    x, y, th = (float(v) for v in pose)
    tx, ty, tth = (float(v) for v in target)
    return math.hypot(x - tx, y - ty), abs(wrap_angle(th - tth))


__all__ = ["BASE_SENSING_KWARGS", "BaseSensing", "clear_disc", "pose_errors", "uniform_pose"]
