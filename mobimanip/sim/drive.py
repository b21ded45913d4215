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
geometry the encoder pose.

Frames: poses ``(x, y, theta)`` of ``base_link`` in the map frame; the encoder pose in its own frame, which
coincides with the map frame at the last :meth:`WheelDrive.place`. Units: m, rad, s.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from mobimanip.geometry import unicycle_step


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
        self._commands: deque[tuple[float, np.ndarray]] = deque()  # (time it acts, wheel speeds)
        self._acting = np.zeros(2)
        self._clock = 0.0

    def step(self, command: tuple[float, float], dt: float) -> np.ndarray:
        """Command the twist ``(v, omega)`` for ``dt`` s (the controller's wheel speeds, nominal geometry); returns
        the new true pose. :attr:`twist` is the true body twist at the end, :attr:`encoder_pose` the odometry's."""
        self._commands.append((self._clock + self.motor_delay, np.array(self.nominal.wheel_speeds(*command))))
        h = dt / self.substeps
        decay = math.exp(-h / self.motor_time_constant) if self.motor_time_constant > 0 else 0.0
        for _ in range(self.substeps):
            while self._commands and self._commands[0][0] <= self._clock + 1e-12:
                self._acting = self._commands.popleft()[1]
            gap = self.wheels - self._acting
            # the lag's mean speed over the part, exactly: acting + gap * tau / h * (1 - exp(-h / tau))
            mean = self._acting + gap * (self.motor_time_constant / h * (1.0 - decay) if decay else 0.0)
            self.wheels = self._acting + gap * decay
            self.pose = unicycle_step(self.pose, self.true.body_twist(*mean), h)
            self.encoder_pose = unicycle_step(self.encoder_pose, self.nominal.body_twist(*mean), h)
            self._clock += h
        self.twist = np.array(self.true.body_twist(*self.wheels))
        return self.pose.copy()


__all__ = ["WheelDrive", "WheelGeometry"]
