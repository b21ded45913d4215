"""One policy, simulated or real: backends that produce a stage's observations and apply its commands.

* :mod:`~mobimanip.robot_io.backend`: the protocol (``start_episode``, ``observe``, ``apply``, ``stop``).
* :mod:`~mobimanip.robot_io.sim`: ``SimBackend``, the stage env as the robot.
* :mod:`~mobimanip.robot_io.env`: ``BackendEnv``, a gymnasium env over any backend.
* :mod:`~mobimanip.robot_io.safety`: the command limits and the watchdog every backend enforces.
"""

from mobimanip.robot_io.backend import Backend, StepOutcome
from mobimanip.robot_io.env import BackendEnv
from mobimanip.robot_io.safety import CommandFilter, CommandLimits, UnsafeCommandError, Watchdog
from mobimanip.robot_io.sim import SimBackend

__all__ = ["Backend", "BackendEnv", "CommandFilter", "CommandLimits", "SimBackend", "StepOutcome", "UnsafeCommandError",
           "Watchdog"]
