"""Go-to-pose control for a differential-drive base: turn, drive, creep, turn (pure numpy).

Precise docking on an estimated pose: the controller turns towards the target, drives with a speed
profile that respects the deceleration limit, creeps the last centimetres, then turns on the spot to the
target heading and stops. It never reads ground truth: the pose it gets is the localizer's estimate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mobimanip.geometry import wrap_angle


@dataclass
class GoToPoseController:
    """Turn-drive-turn controller with a slow final approach.

    Args:
        max_linear_speed: m/s.
        max_angular_speed: rad/s.
        linear_decel: deceleration used to plan the stop, m/s^2 (below the base's limit).
        angular_decel: rad/s^2.
        dt: control period, seconds (commands never overshoot within one period).
        position_tolerance: the controller stops translating inside this radius of the estimate, metres.
        heading_tolerance: and stops turning inside this heading error, radians.
        heading_gate: turn on the spot while the bearing to the target is off by more than this, radians.
        reverse_distance: closer than this, a target behind the robot is reached by backing up, metres.
        redrive_factor: once aligning, drive again only if the estimate drifts beyond this many
            position tolerances (hysteresis against estimate jitter).
        max_redrives: at most this many such corrections per episode, so that a jittery estimate cannot
            keep the robot circling the target.
        align_angular_speed: yaw-rate limit of the final turn to the target heading and of the turns
            within ``reverse_distance`` of the target, rad/s (None: the maximum).
    """

    max_linear_speed: float = 0.5
    max_angular_speed: float = 1.0
    linear_decel: float = 0.6
    angular_decel: float = 1.5
    dt: float = 0.125
    position_tolerance: float = 0.002
    heading_tolerance: float = math.radians(0.2)
    heading_gate: float = 0.25
    reverse_distance: float = 0.4
    redrive_factor: float = 3.0
    max_redrives: int = 3
    align_angular_speed: float | None = None

    def __post_init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Forget the phase (call at the start of every episode)."""
        self.phase = "drive"
        self.redrives = 0

    def _speed(self, distance: float, limit: float, decel: float) -> float:
        """Largest speed that can still stop within ``distance`` and does not overshoot in one period."""
        return min(limit, math.sqrt(2.0 * decel * distance), distance / self.dt)

    def command(self, pose: np.ndarray, target: np.ndarray) -> np.ndarray:
        """Twist ``(v m/s, omega rad/s)`` that takes the (estimated) map-frame ``pose`` to ``target``."""
        dx, dy = target[0] - pose[0], target[1] - pose[1]
        distance = math.hypot(dx, dy)
        if self.phase == "drive" and distance <= self.position_tolerance:
            self.phase = "align"
        elif (self.phase in ("align", "done") and distance > self.redrive_factor * self.position_tolerance
              and self.redrives < self.max_redrives):
            self.phase = "drive"
            self.redrives += 1
        if self.phase == "drive":
            bearing = float(wrap_angle(math.atan2(dy, dx) - pose[2]))
            direction = 1.0
            if distance < self.reverse_distance and abs(bearing) > math.pi / 2:
                bearing, direction = float(wrap_angle(bearing + math.pi)), -1.0
            near = distance < self.reverse_distance and self.align_angular_speed is not None
            turn_limit = self.align_angular_speed if near else self.max_angular_speed
            omega = math.copysign(self._speed(abs(bearing), turn_limit, self.angular_decel), bearing)
            if abs(bearing) > self.heading_gate:
                return np.array([0.0, omega])
            v = self._speed(distance, self.max_linear_speed, self.linear_decel) * math.cos(bearing)
            return np.array([direction * v, omega if distance > 0.05 else 0.5 * omega])
        heading_error = float(wrap_angle(target[2] - pose[2]))
        if self.phase == "done" or abs(heading_error) <= self.heading_tolerance:
            self.phase = "done"
            return np.zeros(2)
        limit = self.max_angular_speed if self.align_angular_speed is None else self.align_angular_speed
        speed = self._speed(abs(heading_error), limit, self.angular_decel)
        return np.array([0.0, math.copysign(speed, heading_error)])
