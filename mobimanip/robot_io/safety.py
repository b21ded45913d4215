"""What stands between a policy and the motors, on every backend: command limits and the watchdog.

The limits are enforced here, in the backend, whatever the policy did: a command that is not finite or has the
wrong shape never leaves the process (the backend stops instead and the error names the value), every component
is clipped to its speed limit and ramped from the previous command under its acceleration limit. The watchdog
stops the robot (zero commands) once no observation has arrived for ``timeout`` seconds.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

#: The watchdog's default: no observation for this long (s) and the robot is stopped (the issue's 200 ms).
WATCHDOG_TIMEOUT_S = 0.2


class UnsafeCommandError(ValueError):
    """A command the backend refused to send (and stopped the robot instead)."""


@dataclass(frozen=True)
class CommandLimits:
    """Per action component: the largest magnitude and the largest change per second.

    Attributes:
        max_abs: ``(n,)`` speed limit of each component, in the action's units (m/s, rad/s; gripper 0-1).
        max_rate: ``(n,)`` acceleration limit of each component, units per second; ``inf`` for none (the
            gripper's open/close command).
    """

    max_abs: tuple[float, ...]
    max_rate: tuple[float, ...]

    def __post_init__(self) -> None:
        if len(self.max_abs) != len(self.max_rate) or not self.max_abs:
            raise ValueError(f"CommandLimits: one max_abs and one max_rate per component, got {len(self.max_abs)} "
                             f"and {len(self.max_rate)}")
        for name in ("max_abs", "max_rate"):
            values = getattr(self, name)
            if any(not (v > 0) for v in values):  # also refuses NaN
                raise ValueError(f"CommandLimits.{name} must be positive, got {values}")

    @classmethod
    def for_base(cls, max_linear_speed: float, max_angular_speed: float, max_linear_accel: float,
                 max_angular_accel: float) -> CommandLimits:
        """The limits of a base twist ``(v m/s, omega rad/s)``."""
        return cls((max_linear_speed, max_angular_speed), (max_linear_accel, max_angular_accel))


class CommandFilter:
    """Checks, clips and ramps commands (:class:`CommandLimits`) for a control period of ``dt`` seconds.

    Args:
        limits: the limits.
        dt: control period, s (the time over which a command may change by ``max_rate * dt``).
    """

    def __init__(self, limits: CommandLimits, dt: float) -> None:
        if not dt > 0:
            raise ValueError(f"CommandFilter: the control period must be positive, got {dt!r} s")
        self.limits, self.dt = limits, float(dt)
        self._max_abs = np.asarray(limits.max_abs, float)
        self._max_step = np.asarray(limits.max_rate, float) * self.dt
        self.last = np.zeros(len(limits.max_abs))

    def reset(self) -> None:
        """The robot stands: the next command ramps from zero."""
        self.last = np.zeros_like(self.last)

    def __call__(self, command: Sequence[float] | np.ndarray) -> np.ndarray:
        """The command that may be sent, as float64.

        Raises:
            UnsafeCommandError: for a command of the wrong shape or with a NaN or infinite component (naming it).
        """
        arr = np.asarray(command, dtype=float)
        if arr.shape != self.last.shape:
            raise UnsafeCommandError(f"command has shape {arr.shape}, expected {self.last.shape}; not sent")
        bad = np.flatnonzero(~np.isfinite(arr))
        if len(bad):
            raise UnsafeCommandError(f"command component {int(bad[0])} is {arr[bad[0]]}; expected a finite value; "
                                     f"not sent")
        clipped = np.clip(arr, -self._max_abs, self._max_abs)
        self.last = self.last + np.clip(clipped - self.last, -self._max_step, self._max_step)
        return self.last.copy()


class Watchdog:
    """Stops the robot when observations stop arriving.

    :meth:`feed` with each observation; :meth:`check` (called by :meth:`start`'s thread every ``period`` seconds,
    or by hand with an injected clock in tests) trips once ``timeout`` seconds have passed without one, calling
    ``on_trip`` once until the next :meth:`feed`.

    Args:
        on_trip: what stops the robot (the backend's zero commands).
        timeout: seconds without an observation before it trips.
        period: seconds between the thread's checks.
        clock: a monotonic clock, s.
    """

    def __init__(self, on_trip: Callable[[], None], timeout: float = WATCHDOG_TIMEOUT_S, period: float = 0.01,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if not timeout > 0 or not period > 0 or not math.isfinite(timeout):
            raise ValueError(f"Watchdog: timeout and period must be positive, got {timeout!r}, {period!r}")
        self.on_trip, self.timeout, self.period, self.clock = on_trip, float(timeout), float(period), clock
        self.last_feed = clock()
        self.tripped = False
        #: ``clock()`` at each trip (for measuring how soon the stop went out).
        self.trips: list[float] = []
        self._lock = threading.Lock()
        self._stop_event = threading.Event()
        self._thread: threading.Thread | None = None

    def feed(self) -> None:
        """An observation arrived."""
        with self._lock:
            self.last_feed = self.clock()
            self.tripped = False

    def check(self) -> bool:
        """Trip if the observations are overdue; returns whether it is tripped."""
        with self._lock:
            overdue = not self.tripped and self.clock() - self.last_feed > self.timeout
            if overdue:
                self.tripped = True
                self.trips.append(self.clock())
        if overdue:
            self.on_trip()
        return self.tripped

    def start(self) -> Watchdog:
        """Check in a daemon thread until :meth:`close`."""
        if self._thread is None:
            self.feed()
            self._thread = threading.Thread(target=self._run, name="mobimanip-watchdog", daemon=True)
            self._thread.start()
        return self

    def _run(self) -> None:
        while not self._stop_event.wait(self.period):
            self.check()

    def close(self) -> None:
        self._stop_event.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
            self._thread = None


__all__ = ["WATCHDOG_TIMEOUT_S", "CommandFilter", "CommandLimits", "UnsafeCommandError", "Watchdog"]
