"""The differential drive as its wheels make it move (the v1 worlds' ``base_model="wheels"``).

The kinematic base executes the commanded twist exactly (up to slip noise) and its odometry sees the true
motion. A real base does neither. Its controller turns the twist into wheel speeds with the *nominal* wheel radius
and track, the motors follow after a dead time and with a lag, the base moves as the *true* wheels (slightly
different in radius, left from right, and in track) carry it, and odometry integrates the encoders with the
nominal geometry again: the systematic drift of real odometry (Borenstein and Feng, "Measurement and correction of
systematic odometry errors in mobile robots", IEEE T-RA 12(6), 1996).

Within one env step the drive is integrated in ``substeps`` equal parts: each wheel's speed follows its command,
delayed by ``motor_delay``, as a first-order lag of time constant ``motor_time_constant`` (exact for a constant
command over the part); the body twist of the true geometry moves the pose (``unicycle_step``) and the nominal
geometry the encoder pose (:func:`~mobimanip.geometry.unicycle_arc`).

Frames: poses ``(x, y, theta)`` of ``base_link`` in the map frame; the encoder pose in its own frame, which
coincides with the map frame at the last :meth:`WheelDrive.place`. Units: m, rad, s.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from mobimanip.geometry import unicycle_arc


@dataclass(frozen=True)
class WheelGeometry:
    """Wheel radii and track, m."""

    left_radius: float
    right_radius: float
    separation: float

    def body_twist(self, left: float, right: float) -> tuple[float, float]:
        """``(v m/s, omega rad/s)`` of wheels turning at ``left``, ``right`` rad/s."""
        vl, vr = self.left_radius * left, self.right_radius * right
        return (vl + vr) / 2, (vr - vl) / self.separation

    def wheel_speeds(self, v: float, omega: float) -> tuple[float, float]:
        """The wheel speeds (rad/s) that make the twist ``(v, omega)`` with this geometry."""
        half = self.separation / 2
        return (v - omega * half) / self.left_radius, (v + omega * half) / self.right_radius


class WheelDrive:
    """Wheel-speed dynamics and encoder odometry of a differential drive.

    Args:
        nominal: the geometry the controller and the odometry assume.
        motor_delay: dead time from a command to the motors acting on it, s.
        motor_time_constant: the wheel-speed loop's first-order time constant, s.
        substeps: integration parts per step.
    """

    def __init__(self, nominal: WheelGeometry, motor_delay: float, motor_time_constant: float,
                 substeps: int = 10) -> None:
        if motor_delay < 0 or motor_time_constant < 0:
            raise ValueError(f"motor_delay and motor_time_constant must be >= 0, got {motor_delay}, "
                             f"{motor_time_constant}")
        if substeps < 1:
            raise ValueError(f"substeps must be >= 1, got {substeps}")
        self.nominal = nominal
        self.true = nominal
        self.motor_delay, self.motor_time_constant = float(motor_delay), float(motor_time_constant)
        self.substeps = int(substeps)
        self.place(np.zeros(3))

    def bump_back(self, pose: np.ndarray, encoder_pose: np.ndarray) -> None:
        """The base was stopped by a bump and put back at ``pose`` at rest; the odometry holds ``encoder_pose``."""
        self.place(pose)
        self.encoder_pose = np.asarray(encoder_pose, float).copy()

    def calibrate(self, true: WheelGeometry) -> None:
        """Set the geometry the base really has (drawn per episode by the env)."""
        self.true = true

    def place(self, pose: np.ndarray) -> None:
        """The base stands at ``pose`` at rest: wheels still, no command pending, the encoder pose there too."""
        self.pose = np.asarray(pose, float).copy()
        self.encoder_pose = self.pose.copy()
        self.wheels = np.zeros(2)
        self.twist = np.zeros(2)
        self._commands: deque[tuple[float, tuple[float, float]]] = deque()  # (time it acts, wheel speeds)
        self._acting = (0.0, 0.0)
        self._clock = 0.0

    def step(self, command: tuple[float, float], dt: float) -> np.ndarray:
        """Command the twist ``(v, omega)`` for ``dt`` s (the controller's wheel speeds, nominal geometry); returns
        the new true pose. :attr:`twist` is the true body twist at the end, :attr:`encoder_pose` the odometry's."""
        self._commands.append((self._clock + self.motor_delay, self.nominal.wheel_speeds(*command)))
        h = dt / self.substeps
        tau = self.motor_time_constant
        decay = math.exp(-h / tau) if tau > 0 else 0.0
        mean_share = tau / h * (1.0 - decay) if tau > 0 else 0.0  # of the gap, in the mean speed over a part
        left, right = float(self.wheels[0]), float(self.wheels[1])
        x, y, th = (float(v) for v in self.pose)
        ex, ey, eth = (float(v) for v in self.encoder_pose)
        true, nominal = self.true, self.nominal
        for _ in range(self.substeps):  # plain floats: an env step runs this loop on every base stage's step
            while self._commands and self._commands[0][0] <= self._clock + 1e-12:
                self._acting = self._commands.popleft()[1]
            act_left, act_right = self._acting
            # the lag's mean speed over the part, exactly: acting + gap * tau / h * (1 - exp(-h / tau))
            mean_left = act_left + (left - act_left) * mean_share
            mean_right = act_right + (right - act_right) * mean_share
            left = act_left + (left - act_left) * decay
            right = act_right + (right - act_right) * decay
            x, y, th = unicycle_arc(x, y, th, *true.body_twist(mean_left, mean_right), h)
            ex, ey, eth = unicycle_arc(ex, ey, eth, *nominal.body_twist(mean_left, mean_right), h)
            self._clock += h
        self.wheels = np.array([left, right])
        self.pose = np.array([x, y, th])
        self.encoder_pose = np.array([ex, ey, eth])
        self.twist = np.array(true.body_twist(left, right))
        return self.pose.copy()


__all__ = ["WheelDrive", "WheelGeometry"]
