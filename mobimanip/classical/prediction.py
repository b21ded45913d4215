"""Constant-velocity Kalman prediction of a moving target, for feed-forward into visual servoing.

The paper's tracker loses a target that moves faster than about 0.1 m/s and then stops, waiting for the target
to reappear. This module estimates the target's position *and velocity* from the detector's measurements so
that the controller can feed the velocity forward (:mod:`mobimanip.classical.ibvs`, ``v_ff``) and keep
predicting through missed detections.

Model: the discrete white-noise-acceleration (DWNA, "nearly constant velocity") model of Bar-Shalom, Li &
Kirubarajan, *Estimation with Applications to Tracking and Navigation*, Wiley 2001, Sec. 6.3.2, with state
``x = (p, v)``, ``p, v in R^d``::

    x_k+1 = F x_k + G a_k,  a_k ~ N(0, q I),  F = [[I, dt I], [0, I]],  G = [dt^2/2 I, dt I]^T
    Q = G q G^T = q [[dt^4/4 I, dt^3/2 I], [dt^3/2 I, dt^2 I]]
    z_k = H x_k + w_k,      w_k ~ N(0, r^2 I),  H = [I, 0]

filtered by the Kalman filter of Thrun, Burgard & Fox, *Probabilistic Robotics*, MIT Press 2005, Table 3.1,
with the Joseph-form covariance update (Bar-Shalom Sec. 5.2) for numerical symmetry and positivity.
Measurements are validated by a chi-square gate on the normalised innovation squared (NIS), the statistic of
Bar-Shalom's filter consistency tests (Sec. 5.4).

Frames and units are the caller's: ``d = 2`` for pixel coordinates in the image, ``d = 3`` for metres in a
camera or base frame; velocities are then units/s, accelerations units/s^2, times seconds.

This module imports numpy and ``scipy.stats`` (the chi-square quantile of the gate).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.stats import chi2


def chi2_quantile(probability: float, dof: int) -> float:
    """Quantile (inverse CDF) of the chi-square distribution, exact to float precision (``scipy.stats.chi2.ppf``).

    Args:
        probability: lower-tail probability in ``(0, 1)``.
        dof: degrees of freedom, ``>= 1``.

    Returns:
        ``x`` with ``P(chi2(dof) <= x) = probability``.

    Raises:
        ValueError: for a probability outside ``(0, 1)`` or ``dof < 1``.
    """
    if not 0.0 < probability < 1.0:
        raise ValueError(f"probability must be in (0, 1), got {probability}")
    if dof < 1:
        raise ValueError(f"dof must be >= 1, got {dof}")
    return float(chi2.ppf(probability, dof))


#: Upper 99.9 % quantiles of the chi-square distribution by degrees of freedom (the default gates), from scipy.
CHI2_999: dict[int, float] = {dof: chi2_quantile(0.999, dof) for dof in range(1, 7)}


def transition_matrix(dt: float, dim: int) -> np.ndarray:
    """State transition ``F = [[I, dt I], [0, I]]`` of the constant-velocity model (Bar-Shalom Eq. 6.3.2-2).

    Args:
        dt: time step [s].
        dim: dimension ``d`` of the position.

    Returns:
        ``(2d, 2d)`` matrix acting on ``x = (p, v)``.
    """
    F = np.eye(2 * dim)
    F[:dim, dim:] = dt * np.eye(dim)
    return F


def process_noise(dt: float, dim: int, accel_std: float) -> np.ndarray:
    """DWNA process noise ``Q = q [[dt^4/4 I, dt^3/2 I], [dt^3/2 I, dt^2 I]]`` (Bar-Shalom Eq. 6.3.2-4).

    Args:
        dt: time step [s].
        dim: dimension ``d`` of the position.
        accel_std: standard deviation ``sqrt(q)`` of the piecewise-constant acceleration [units/s^2].

    Returns:
        ``(2d, 2d)`` covariance of the state increment over ``dt``.
    """
    q = accel_std**2
    block = q * np.array([[dt**4 / 4.0, dt**3 / 2.0], [dt**3 / 2.0, dt**2]])
    return np.kron(block, np.eye(dim))


def _check_std(name: str, value: float, allow_zero: bool = False) -> None:
    """Raise ValueError unless ``value`` is a finite standard deviation (> 0, or >= 0 with ``allow_zero``)."""
    if not math.isfinite(value) or value < 0.0 or (value == 0.0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be finite and {bound}, got {value}")


@dataclass
class ConstantVelocityKalman:
    """Kalman filter of a point moving at (nearly) constant velocity, state ``(p, v)`` with ``p in R^d``.

    Discrete white-noise-acceleration model (Bar-Shalom Sec. 6.3.2): ``F = [[I, dt I], [0, I]]``,
    ``Q = q [[dt^4/4 I, dt^3/2 I], [dt^3/2 I, dt^2 I]]`` with ``q = accel_std^2``, ``H = [I, 0]``,
    ``R = measurement_std^2 I``. The first measurement initialises the track at ``p = z``, ``v = 0`` with
    covariance ``diag(R, initial_velocity_std^2 I)`` (single-point initialisation with a velocity prior). A
    track that goes longer than ``max_coast`` without an accepted measurement is ``lost``; the next
    measurement then re-initialises it instead of being gated against the stale prediction.

    Units are the caller's (pixels for ``d = 2`` in the image, metres for ``d = 3`` in a camera or base
    frame); all quantities are in the frame of the measurements.

    Attributes:
        dim: dimension ``d`` of the position (2 for pixels, 3 for metres).
        accel_std: process noise ``sqrt(q)``, the standard deviation of the unmodelled acceleration
            [units/s^2]; a rule of thumb is 0.5 to 1 times the largest expected acceleration (Bar-Shalom
            Sec. 6.3.2).
        measurement_std: default per-axis measurement noise standard deviation [units].
        initial_velocity_std: per-axis standard deviation of the velocity prior at initialisation [units/s].
        max_coast: seconds a track may be predicted without accepted measurements before it is lost [s].
        gate: chi-square threshold on the NIS above which a measurement is rejected; ``None`` (the default)
            takes the 99.9 % quantile for ``dim`` degrees of freedom, ``math.inf`` disables gating.
    """

    dim: int = 3
    accel_std: float = 0.5
    measurement_std: float = 0.005
    initial_velocity_std: float = 0.5
    max_coast: float = 1.0
    gate: float | None = None
    initialized: bool = field(default=False, init=False)
    coasting_time: float = field(default=0.0, init=False)
    _x: np.ndarray = field(init=False, repr=False)
    _P: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        """Validate the parameters, resolve the default gate and clear the track."""
        if isinstance(self.dim, bool) or not isinstance(self.dim, int | np.integer) or self.dim < 1:
            raise ValueError(f"dim must be a positive integer, got {self.dim!r}")
        self.dim = int(self.dim)
        _check_std("accel_std", self.accel_std, allow_zero=True)
        _check_std("measurement_std", self.measurement_std)
        _check_std("initial_velocity_std", self.initial_velocity_std)
        if math.isnan(self.max_coast) or self.max_coast < 0.0:
            raise ValueError(f"max_coast must be >= 0, got {self.max_coast}")
        if self.gate is None:
            self.gate = chi2_quantile(0.999, self.dim)
        elif math.isnan(self.gate) or self.gate <= 0.0:
            raise ValueError(f"gate must be > 0 (math.inf disables gating), got {self.gate}")
        self.reset()

    def reset(self) -> None:
        """Forget the track: the next measurement initialises a new one."""
        self._x = np.zeros(2 * self.dim)
        self._P = np.zeros((2 * self.dim, 2 * self.dim))
        self.initialized = False
        self.coasting_time = 0.0

    @property
    def lost(self) -> bool:
        """Whether the track has coasted longer than ``max_coast`` without an accepted measurement."""
        return self.initialized and self.coasting_time > self.max_coast

    def _require_track(self) -> None:
        """Raise RuntimeError if no measurement has initialised the track yet."""
        if not self.initialized:
            raise RuntimeError("the track is not initialised: call update() with a first measurement")

    @property
    def state(self) -> np.ndarray:
        """Copy of the state estimate ``(p, v)``, shape ``(2d,)`` [units, units/s]."""
        self._require_track()
        return self._x.copy()

    @property
    def position(self) -> np.ndarray:
        """Copy of the position estimate ``p``, shape ``(d,)`` [units]."""
        self._require_track()
        return self._x[: self.dim].copy()

    @property
    def velocity(self) -> np.ndarray:
        """Copy of the velocity estimate ``v``, shape ``(d,)`` [units/s]."""
        self._require_track()
        return self._x[self.dim :].copy()

    @property
    def covariance(self) -> np.ndarray:
        """Copy of the state covariance, shape ``(2d, 2d)``, position block first [units^2, units^2/s^2]."""
        self._require_track()
        return self._P.copy()

    def predicted_position(self, horizon: float) -> np.ndarray:
        """Constant-velocity extrapolation ``p + v * horizon``, leaving the state unchanged.

        Args:
            horizon: look-ahead time [s] (e.g. the detection-to-actuation latency); may be 0 or negative.

        Returns:
            Predicted position, shape ``(d,)`` [units].

        Raises:
            ValueError: for a non-finite horizon.
            RuntimeError: before the track is initialised.
        """
        if not math.isfinite(horizon):
            raise ValueError(f"horizon must be finite, got {horizon}")
        self._require_track()
        return self._x[: self.dim] + horizon * self._x[self.dim :]

    def predict(self, dt: float) -> None:
        """Time update ``x <- F x``, ``P <- F P F^T + Q`` over ``dt`` (Probabilistic Robotics Table 3.1, l. 2-3).

        Before the track is initialised this only validates ``dt``. The coasting time grows by ``dt`` and is
        cleared by the next accepted measurement.

        Args:
            dt: time step [s], finite and > 0.

        Raises:
            ValueError: for ``dt <= 0`` or a non-finite ``dt``.
        """
        if not math.isfinite(dt) or dt <= 0.0:
            raise ValueError(f"dt must be finite and > 0, got {dt}")
        if not self.initialized:
            return
        F = transition_matrix(dt, self.dim)
        self._x = F @ self._x
        P = F @ self._P @ F.T + process_noise(dt, self.dim, self.accel_std)
        self._P = 0.5 * (P + P.T)
        self.coasting_time += dt

    def _validated(self, z: np.ndarray) -> np.ndarray:
        """``z`` as a float vector of shape ``(d,)``; ValueError naming the shape or the non-finite index."""
        z = np.asarray(z, dtype=float)
        if z.shape != (self.dim,):
            raise ValueError(f"measurement must have shape ({self.dim},), got {z.shape}")
        bad = np.flatnonzero(~np.isfinite(z))
        if bad.size:
            raise ValueError(f"measurement z[{int(bad[0])}] is not finite ({z[bad[0]]})")
        return z

    def update(self, z: np.ndarray, measurement_std: float | None = None) -> float:
        """Measurement update with a position measurement ``z`` (Probabilistic Robotics Table 3.1, l. 4-6).

        The first measurement (or the first after the track was lost) initialises the track and returns 0.
        Otherwise the innovation ``y = z - p`` with covariance ``S = P_pp + R`` gives the normalised innovation
        squared ``NIS = y^T S^-1 y`` (chi-square with ``d`` dof for a consistent filter); a measurement with
        ``NIS > gate`` is rejected and leaves the state and the coasting time unchanged.

        Args:
            z: measured position, shape ``(d,)`` [units].
            measurement_std: per-axis noise standard deviation of this measurement [units]; defaults to
                ``self.measurement_std``.

        Returns:
            The NIS of the measurement (0.0 when it initialised the track).

        Raises:
            ValueError: for a wrong shape, a NaN or infinite component (named by index) or a non-positive
                measurement_std.
        """
        z = self._validated(z)
        r = self.measurement_std if measurement_std is None else float(measurement_std)
        _check_std("measurement_std", r)
        d = self.dim
        R = r**2 * np.eye(d)
        if not self.initialized or self.lost:
            self._x = np.concatenate([z, np.zeros(d)])
            self._P = np.zeros((2 * d, 2 * d))
            self._P[:d, :d] = R
            self._P[d:, d:] = self.initial_velocity_std**2 * np.eye(d)
            self.initialized = True
            self.coasting_time = 0.0
            return 0.0
        y = z - self._x[:d]
        S = self._P[:d, :d] + R
        S_inv_y = np.linalg.solve(S, y)
        nis = float(y @ S_inv_y)
        if nis > self.gate:
            return nis
        K = np.linalg.solve(S, self._P[:d, :]).T  # P H^T S^-1 (S and P are symmetric)
        self._x = self._x + K @ y
        I_KH = np.eye(2 * d)
        I_KH[:, :d] -= K
        P = I_KH @ self._P @ I_KH.T + K @ R @ K.T  # Joseph form
        self._P = 0.5 * (P + P.T)
        self.coasting_time = 0.0
        return nis

    def step(self, dt: float, z: np.ndarray | None) -> None:
        """Predict over ``dt``, then update with ``z`` unless it is ``None`` (a missed detection: coast).

        Args:
            dt: time since the previous step [s], finite and > 0.
            z: measured position, shape ``(d,)`` [units], or ``None``.

        Raises:
            ValueError: as :meth:`predict` and :meth:`update`.
        """
        if z is not None:
            z = self._validated(z)  # reject a bad measurement before the state moves
        self.predict(dt)
        if z is not None:
            self.update(z)
