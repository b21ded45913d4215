"""Adaptive Monte Carlo Localization as ROS 2 nav2's ``nav2_amcl``, vectorised over particles (pure numpy).

The filter is nav2's: the differential odometry motion model (:mod:`mobimanip.classical.motion_model`), the
likelihood-field laser model with nav2's ``1 + sum pz^3`` beam combination
(:mod:`mobimanip.classical.likelihood_field`), augmented MCL recovery (Probabilistic Robotics, Thrun, Burgard,
Fox 2005, Table 8.3) and KLD-sampling (Fox 2003; Probabilistic Robotics Table 8.4). Parameter names and
defaults are those of nav2's ``amcl`` node so that the values of a nav2 YAML carry over (:meth:`AMCLParams.from_dict`).

Where this module knowingly differs from nav2 (``nav2_amcl/src/pf/pf.c``, ``amcl_node.cpp``):

* The KLD bound is Fox 2003's ``chi2_{k-1, pf_z} / (2 pf_err)`` with the exact chi-squared quantile
  (``scipy.stats.chi2``), not the Wilson-Hilferty approximation of it (Fox 2003 eq. 9, Probabilistic Robotics
  Table 8.4 line 16) that nav2 evaluates; the approximation is 0.74 % low at ``k = 2`` bins and within 0.22 %
  beyond (at ``pf_err = 0.01``, ``pf_z = 0.99``: at most 2 particles apart for ``k <= 50``). nav2 also
  plugs ``pf_z`` into that approximation as the normal quantile ``z`` itself (``pf_->pop_z = pf_z_``) where
  Fox 2003 means ``z_{pf_z}`` (2.33 for 0.99), so with the same YAML this filter keeps more particles.
* A cloud in a single KLD bin resamples to ``min_particles`` (the closed form gives 0); nav2 returns
  ``max_samples`` for ``k <= 1``. Sampling stops at the first count ``>= limit`` (nav2: ``> limit``).
* Resampling is systematic (low-variance) over ``max_particles`` draws, randomly permuted before the KLD
  stopping rule so that the kept prefix is not ordered by particle index; nav2 draws i.i.d. (multinomial).
* ``w_avg`` for the recovery averages is ``sum(w_prior * p) / sum(w_prior)``, Table 8.3's mean likelihood;
  nav2 divides the same sum by the particle count as well, which makes it depend on the KLD sample size.
* Random (recovery / global) poses are uniform inside a uniformly chosen FREE cell, not at its centre.
* KLD bins and clusters treat heading cyclically (headings are wrapped to ``[-pi, pi)``).

Frames: particles and estimates are ``(x, y, theta)`` in the map frame; odometry poses are in the odom
frame; scan bearings are in the robot base frame. Units are metres and radians throughout.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from scipy.sparse import coo_array
from scipy.sparse.csgraph import connected_components
from scipy.stats import chi2

from mobimanip.classical.likelihood_field import LikelihoodField
from mobimanip.classical.motion_model import sample_diff_drive
from mobimanip.geometry import wrap_angle
from mobimanip.maps.io import FREE, OCCUPIED, OccupancyMap

_INT_FIELDS = frozenset({"min_particles", "max_particles", "max_beams", "resample_interval"})

#: nav2 ``amcl`` parameters that have no meaning here; :meth:`AMCLParams.from_dict` accepts and ignores them.
NAV2_IGNORED_KEYS = frozenset({
    "always_reset_initial_pose", "base_frame_id", "beam_skip_distance", "beam_skip_error_threshold",
    "beam_skip_threshold", "bond_heartbeat_period", "do_beamskip", "first_map_only", "global_frame_id",
    "initial_pose", "introspection_mode", "lambda_short", "map_topic", "odom_frame_id", "save_pose_rate",
    "scan_topic", "service_introspection_mode", "set_initial_pose", "tf_broadcast", "transform_tolerance",
    "use_sim_time", "z_max", "z_short",
})


@dataclass
class AMCLParams:
    """nav2 ``amcl`` parameters (names, meanings and defaults of nav2's ``amcl_node.cpp``).

    Attributes:
        min_particles: lower bound of the KLD sample size.
        max_particles: upper bound of the KLD sample size; (re)initialisation draws this many.
        pf_err: KLD error bound ``epsilon`` between the true and the sampled distribution.
        pf_z: probability ``1 - delta`` that the KLD error stays below ``pf_err`` (see the module notes).
        alpha1: rotation noise from rotation (motion model).
        alpha2: rotation noise from translation.
        alpha3: translation noise from translation.
        alpha4: translation noise from rotation.
        alpha5: omni-drive only; kept for YAML compatibility, unused by the differential model.
        recovery_alpha_slow: decay rate of the long-term average likelihood (0 = recovery off; ROS 1 used 0.001).
        recovery_alpha_fast: decay rate of the short-term average likelihood (0 = off; ROS 1 used 0.1).
        z_hit: weight of the hit component of the likelihood field.
        z_rand: weight of the random component.
        sigma_hit: std of the hit Gaussian, metres.
        laser_likelihood_max_dist: distance cap of the likelihood field, metres.
        laser_max_range: beams at or beyond ``min(this, sensor range_max)`` are skipped; <= 0 uses the sensor's.
        laser_min_range: beams at or below ``max(this, sensor range_min)`` are skipped; <= 0 uses the sensor's.
        max_beams: beams used per scan (every ``(n - 1) // (max_beams - 1)``-th beam, nav2's step); >= 2.
        update_min_d: odometry translation along odom x or y (m) that triggers a filter update.
        update_min_a: odometry rotation (rad) that triggers a filter update.
        resample_interval: filter updates between resamplings.
        kld_bin_xy: KLD histogram bin size in x and y, metres (nav2's kd-tree: 0.5 m).
        kld_bin_theta: KLD histogram bin size in heading, radians (nav2: 10 degrees).
    """

    min_particles: int = 500
    max_particles: int = 2000
    pf_err: float = 0.05
    pf_z: float = 0.99
    alpha1: float = 0.2
    alpha2: float = 0.2
    alpha3: float = 0.2
    alpha4: float = 0.2
    alpha5: float = 0.2
    recovery_alpha_slow: float = 0.0
    recovery_alpha_fast: float = 0.0
    z_hit: float = 0.5
    z_rand: float = 0.5
    sigma_hit: float = 0.2
    laser_likelihood_max_dist: float = 2.0
    laser_max_range: float = 100.0
    laser_min_range: float = -1.0
    max_beams: int = 60
    update_min_d: float = 0.25
    update_min_a: float = 0.2
    resample_interval: int = 1
    kld_bin_xy: float = 0.5
    kld_bin_theta: float = math.radians(10)

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
                raise ValueError(f"AMCLParams.{f.name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"AMCLParams.{f.name} must be finite, got {value!r}")
            if f.name in _INT_FIELDS:
                if float(value) != int(value):
                    raise ValueError(f"AMCLParams.{f.name} must be an integer, got {value!r}")
                setattr(self, f.name, int(value))
            else:
                setattr(self, f.name, float(value))
        checks = [
            ("min_particles", self.min_particles >= 1, ">= 1"),
            ("pf_err", 0.0 < self.pf_err < 1.0, "in (0, 1)"),
            ("pf_z", 0.0 < self.pf_z < 1.0, "in (0, 1)"),
            *((name, getattr(self, name) >= 0.0, ">= 0") for name in ("alpha1", "alpha2", "alpha3", "alpha4",
                                                                        "alpha5", "z_hit", "z_rand",
                                                                        "update_min_d", "update_min_a")),
            ("recovery_alpha_slow", 0.0 <= self.recovery_alpha_slow <= 1.0, "in [0, 1]"),
            ("recovery_alpha_fast", 0.0 <= self.recovery_alpha_fast <= 1.0, "in [0, 1]"),
            ("sigma_hit", self.sigma_hit > 0.0, "> 0"),
            ("laser_likelihood_max_dist", self.laser_likelihood_max_dist > 0.0, "> 0"),
            ("max_beams", self.max_beams >= 2, ">= 2 (nav2 skips the laser update below 2)"),
            ("resample_interval", self.resample_interval >= 1, ">= 1"),
            ("kld_bin_xy", self.kld_bin_xy > 0.0, "> 0"),
            ("kld_bin_theta", 0.0 < self.kld_bin_theta <= 2 * math.pi, "in (0, 2 pi]"),
        ]
        for name, ok, rule in checks:
            if not ok:
                raise ValueError(f"AMCLParams.{name} must be {rule}, got {getattr(self, name)!r}")
        if self.max_particles < self.min_particles:
            raise ValueError(f"AMCLParams.max_particles ({self.max_particles}) must be >= "
                             f"AMCLParams.min_particles ({self.min_particles})")
        if self.z_hit + self.z_rand <= 0.0:
            raise ValueError(f"AMCLParams.z_hit + z_rand must be > 0, got z_hit={self.z_hit}, z_rand={self.z_rand}")

    @property
    def alphas(self) -> tuple[float, float, float, float]:
        """``(alpha1, alpha2, alpha3, alpha4)`` of the differential motion model."""
        return (self.alpha1, self.alpha2, self.alpha3, self.alpha4)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> AMCLParams:
        """Parameters from a nav2 ``amcl`` ``ros__parameters`` mapping (or ``{amcl: {ros__parameters: ...}}``).

        nav2 keys without meaning here (frames, topics, beam skipping, ``z_short``/``z_max`` of the beam model,
        ``initial_pose*``, ...; see :data:`NAV2_IGNORED_KEYS`) are accepted and ignored.

        Raises:
            ValueError: naming an unknown key, a ``laser_model_type`` other than ``likelihood_field``, an omni
                ``robot_model_type`` (only the differential model is implemented), or an invalid value.
        """
        if not isinstance(d, Mapping):
            raise ValueError(f"AMCL parameters must be a mapping, got {type(d).__name__}")
        if set(d) == {"amcl"} and isinstance(d["amcl"], Mapping):
            d = d["amcl"]
        if set(d) == {"ros__parameters"} and isinstance(d["ros__parameters"], Mapping):
            d = d["ros__parameters"]
        names = {f.name for f in fields(cls)}
        kwargs: dict[str, Any] = {}
        for key, value in d.items():
            if key in names:
                kwargs[key] = value
            elif key == "laser_model_type":
                if value != "likelihood_field":
                    raise ValueError(f"laser_model_type {value!r} is not supported; only 'likelihood_field' is")
            elif key == "robot_model_type":
                if not (isinstance(value, str) and "differential" in value.lower()):
                    raise ValueError(f"robot_model_type {value!r} is not supported; only the differential model "
                                     "('nav2_amcl::DifferentialMotionModel') is")
            elif key in NAV2_IGNORED_KEYS or (isinstance(key, str) and key.startswith("initial_pose.")):
                continue
            else:
                raise ValueError(f"unknown AMCL parameter {key!r}")
        return cls(**kwargs)


def kld_limit(k: np.ndarray | int, pf_err: float, pf_z: float, min_particles: int,
              max_particles: int) -> np.ndarray:
    """KLD-sampling bound on the sample count for ``k`` occupied bins (Fox 2003; Probabilistic Robotics Table 8.4).

    ``n = ceil(chi2_{k-1, pf_z} / (2 pf_err))``, the upper ``pf_z`` quantile of the chi-squared distribution with
    ``k - 1`` degrees of freedom (``scipy.stats.chi2.ppf``), 0 for ``k <= 1``, clipped to
    ``[min_particles, max_particles]``. With ``n`` samples the KL divergence between the sample-based maximum
    likelihood estimate and the true distribution stays below ``pf_err`` with probability ``pf_z``.

    Args:
        k: number(s) of histogram bins holding at least one sample.
        pf_err: error bound ``epsilon`` in (0, 1).
        pf_z: probability ``1 - delta`` in (0, 1).
        min_particles, max_particles: bounds.

    Returns:
        Integer array of the shape of ``k``.

    Raises:
        ValueError: if ``pf_err`` or ``pf_z`` lies outside (0, 1).
    """
    for name, value in (("pf_err", pf_err), ("pf_z", pf_z)):
        if not 0.0 < value < 1.0:
            raise ValueError(f"kld_limit: {name} must be in (0, 1), got {value!r}")
    k = np.asarray(k, dtype=np.float64)
    quantile = chi2.ppf(pf_z, np.maximum(k - 1.0, 1.0))
    n = np.where(k > 1, np.ceil(quantile / (2.0 * pf_err)), 0.0)
    return np.clip(n, min_particles, max_particles).astype(np.int64)


def kld_bin_keys(poses: np.ndarray, bin_xy: float, bin_theta: float) -> np.ndarray:
    """Integer histogram bin ``(ix, iy, itheta)`` of every pose ``(N, 3)`` (m, m, rad); ``itheta`` is cyclic.

    ``itheta`` lies in ``[0, ceil(2 pi / bin_theta))`` for headings wrapped to ``[-pi, pi)``.
    """
    poses = np.asarray(poses, dtype=np.float64)
    n_theta = _num_theta_bins(bin_theta)
    keys = np.empty((len(poses), 3), dtype=np.int64)
    keys[:, 0] = np.floor(poses[:, 0] / bin_xy)
    keys[:, 1] = np.floor(poses[:, 1] / bin_xy)
    keys[:, 2] = np.clip(np.floor((wrap_angle(poses[:, 2]) + np.pi) / bin_theta), 0, n_theta - 1)
    return keys


def _num_theta_bins(bin_theta: float) -> int:
    return max(1, math.ceil(2 * math.pi / bin_theta - 1e-9))


def _encode(keys: np.ndarray, lo: np.ndarray, ny: int, n_theta: int) -> np.ndarray:
    """Injective int64 code of bins ``keys (M, 3)`` offset by ``lo`` (x and y are shifted by +1 for neighbours)."""
    return ((keys[:, 0] - lo[0] + 1) * ny + (keys[:, 1] - lo[1] + 1)) * n_theta + keys[:, 2]


def _bin_codes(keys: np.ndarray, n_theta: int) -> np.ndarray:
    """Injective int64 code of every bin row of ``keys (M, 3)`` (for counting distinct bins)."""
    lo = keys[:, :2].min(axis=0)
    return _encode(keys, lo, int(keys[:, 1].max() - lo[1]) + 3, n_theta)


#: The 13 bin offsets ``(dx, dy, dtheta)`` after ``(0, 0, 0)`` in lexicographic order: with their negatives they
#: make the 26-neighbourhood, and an undirected graph needs each edge once.
_FORWARD_NEIGHBOURS = np.array([(dx, dy, dt) for dx in (-1, 0, 1) for dy in (-1, 0, 1) for dt in (-1, 0, 1)
                                if (dx, dy, dt) > (0, 0, 0)], dtype=np.int64)


def cluster_bins(keys: np.ndarray, n_theta: int) -> np.ndarray:
    """Connected components of occupied bins ``keys (K, 3)`` (unique rows), 26-connected, heading cyclic.

    nav2 clusters the leaves of its KLD kd-tree the same way (``pf_kdtree_cluster``: neighbours differ by at
    most one bin in every dimension). Neighbour pairs are found by looking up each bin's 13 forward neighbours
    in the sorted bin codes; ``scipy.sparse.csgraph.connected_components`` labels the graph.

    Returns:
        ``(K,)`` int64 cluster labels ``0..C-1``, numbered in the order of each cluster's first bin in ``keys``.
    """
    keys = np.asarray(keys, dtype=np.int64)
    k = len(keys)
    if k == 0:
        return np.zeros(0, np.int64)
    lo = keys[:, :2].min(axis=0)
    ny = int(keys[:, 1].max() - lo[1]) + 3
    codes = _encode(keys, lo, ny, n_theta)
    order = np.argsort(codes)
    sorted_codes = codes[order]
    nb = keys[None, :, :] + _FORWARD_NEIGHBOURS[:, None, :]  # (13, K, 3)
    nb[..., 2] %= n_theta
    nb_codes = _encode(nb.reshape(-1, 3), lo, ny, n_theta)
    pos = np.minimum(np.searchsorted(sorted_codes, nb_codes), k - 1)
    hit = sorted_codes[pos] == nb_codes
    i, j = np.flatnonzero(hit) % k, order[pos[hit]]  # bin i has occupied neighbour j
    graph = coo_array((np.ones(len(i), np.int8), (i, j)), shape=(k, k))
    # Undirected components are numbered by a search from node 0, then from the lowest unlabelled node, ...
    return connected_components(graph, directed=False)[1].astype(np.int64)


def systematic_resample(weights: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of ``n`` low-variance draws from normalised ``weights`` (Probabilistic Robotics Table 4.4).

    One uniform offset ``u ~ U[0, 1/n)``; draw ``m`` takes the particle whose cumulative weight first exceeds
    ``u + m / n``. The indices come out sorted.
    """
    cdf = np.cumsum(weights, dtype=np.float64)
    cdf /= cdf[-1]
    positions = (rng.random() + np.arange(n)) / n
    return np.minimum(np.searchsorted(cdf, positions, side="right"), len(weights) - 1)


def weighted_pose_stats(poses: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weighted mean (circular for heading) and 3x3 covariance (heading residuals wrapped) of poses ``(N, 3)``.

    Args:
        poses: ``(N, 3)`` poses (m, m, rad).
        weights: ``(N,)`` non-negative weights (normalised here).

    Returns:
        ``(mean (3,), cov (3, 3))`` in m and rad.
    """
    w = np.asarray(weights, dtype=np.float64)
    w = w / w.sum()
    mean = np.array([w @ poses[:, 0], w @ poses[:, 1],
                     math.atan2(w @ np.sin(poses[:, 2]), w @ np.cos(poses[:, 2]))])
    residual = poses - mean
    residual[:, 2] = wrap_angle(residual[:, 2])
    cov = (residual * w[:, None]).T @ residual
    return mean, cov


class AMCL:
    """nav2's AMCL particle filter on an occupancy map.

    A cycle is :meth:`update` (odometry pose + scan): the motion model runs and the scan is weighed only once
    odometry has moved ``update_min_d`` along odom x or y or turned ``update_min_a`` since the last filter update
    (or when forced), then the filter resamples every ``resample_interval`` updates.

    ``particles`` and ``weights`` are public and writable between cycles, so a caller can reweight particles or
    inject new ones (keep ``len(weights) == len(particles)``; the weights need not be normalised).

    Args:
        occupancy: the map (FREE cells are where global initialisation and recovery put particles).
        params: filter parameters; None for nav2's defaults.
        rng: the only source of randomness; None for a fresh unseeded ``np.random.default_rng()``.
        laser_pose: ``(x, y, yaw)`` of the laser in the base frame (m, rad).
        range_max: the sensor's maximum range, metres (a no-return reads this).
        range_min: the sensor's minimum range, metres.

    Attributes:
        particles: ``(N, 3)`` float64 poses in the map frame.
        weights: ``(N,)`` float64, summing to 1 after every filter step.
        w_slow, w_fast: the long- and short-term average likelihoods of augmented MCL (0 = not yet set).
        field: the :class:`LikelihoodField`.
        free_cells: ``(F, 2)`` map-frame centres of the FREE cells, metres.

    Not thread-safe: the likelihood field reuses its work arrays between calls.

    Raises:
        ValueError: if the map has no FREE cell or an argument is malformed.
    """

    def __init__(self, occupancy: OccupancyMap, params: AMCLParams | None = None,
                 rng: np.random.Generator | None = None, laser_pose: Sequence[float] = (0.0, 0.0, 0.0),
                 range_max: float = 30.0, range_min: float = 0.0) -> None:
        self.params = params if params is not None else AMCLParams()
        if not isinstance(self.params, AMCLParams):
            raise ValueError(f"params must be an AMCLParams, got {type(self.params).__name__}")
        self.rng = rng if rng is not None else np.random.default_rng()
        self.laser_pose = np.asarray(laser_pose, dtype=np.float64)
        if self.laser_pose.shape != (3,) or not np.isfinite(self.laser_pose).all():
            raise ValueError(f"laser_pose must be a finite (x, y, yaw), got {laser_pose!r}")
        if not (math.isfinite(range_max) and range_max > 0 and math.isfinite(range_min) and range_min < range_max):
            raise ValueError(f"need finite 0 <= range_min < range_max, got {range_min!r}, {range_max!r}")
        p = self.params
        # nav2 amcl_node updateFilter(): the model's range limits combine the scan's and the parameters'.
        self.range_max = min(float(range_max), p.laser_max_range) if p.laser_max_range > 0 else float(range_max)
        self.range_min = max(float(range_min), p.laser_min_range) if p.laser_min_range > 0 else float(range_min)
        self.occupancy = occupancy
        self.resolution = float(occupancy.resolution)
        self.field = LikelihoodField(occupancy, p.sigma_hit, p.z_hit, p.z_rand, p.laser_likelihood_max_dist,
                                     self.range_max)
        xs, ys = occupancy.cell_centers()
        free = occupancy.grid == FREE
        self.free_cells = np.stack([xs[free], ys[free]], axis=1)
        if len(self.free_cells) == 0:
            raise ValueError("the occupancy map has no FREE cell to put particles in")
        self._limits = kld_limit(np.arange(1, p.max_particles + 1), p.pf_err, p.pf_z, p.min_particles,
                                 p.max_particles)
        self._n_theta = _num_theta_bins(p.kld_bin_theta)
        self.w_slow = 0.0
        self.w_fast = 0.0
        self._odom_ref: np.ndarray | None = None
        self._resample_count = 0
        self.initialize_global()

    # -- initialisation ------------------------------------------------------------------------
    @property
    def num_particles(self) -> int:
        """Current number of particles."""
        return len(self.particles)

    def uniform_poses(self, n: int) -> np.ndarray:
        """``(n, 3)`` poses uniform over the FREE space of the map with uniform heading in ``[-pi, pi)``.

        nav2's ``uniformPoseGenerator`` picks a FREE cell uniformly; here the pose is also uniform inside it.
        """
        cells = self.rng.integers(0, len(self.free_cells), size=n)
        out = np.empty((n, 3))
        out[:, :2] = self.free_cells[cells] + self.rng.uniform(-0.5, 0.5, size=(n, 2)) * self.resolution
        out[:, 2] = self.rng.uniform(-np.pi, np.pi, size=n)
        return out

    def _reset(self, particles: np.ndarray) -> None:
        """New cloud with uniform weights; forget the recovery averages and the odometry reference (nav2 pf_init)."""
        self.particles = particles
        self.weights = np.full(len(particles), 1.0 / len(particles))
        self.w_slow = self.w_fast = 0.0
        self._odom_ref = None
        self._resample_count = 0

    def initialize(self, mean: Sequence[float], cov: np.ndarray) -> None:
        """Gaussian cloud of ``max_particles`` around a map-frame pose (nav2 ``pf_init`` / ``initialpose``).

        Args:
            mean: ``(3,)`` pose ``(x, y, theta)`` (m, rad).
            cov: ``(3, 3)`` symmetric positive semi-definite covariance (m^2, rad^2).

        Raises:
            ValueError: on a non-finite mean or a covariance that is not symmetric PSD.
        """
        mean = np.asarray(mean, dtype=np.float64)
        cov = np.asarray(cov, dtype=np.float64)
        if mean.shape != (3,) or not np.isfinite(mean).all():
            raise ValueError(f"mean must be a finite (x, y, theta), got {mean!r}")
        if cov.shape != (3, 3) or not np.isfinite(cov).all() or not np.allclose(cov, cov.T, atol=1e-12):
            raise ValueError(f"cov must be a finite symmetric 3x3 matrix, got {cov!r}")
        eigval, eigvec = np.linalg.eigh(cov)
        if eigval.min() < -1e-9 * max(1.0, abs(eigval).max()):
            raise ValueError(f"cov must be positive semi-definite, has eigenvalue {eigval.min()!r}")
        n = self.params.max_particles
        samples = mean + (self.rng.standard_normal((n, 3)) * np.sqrt(np.clip(eigval, 0.0, None))) @ eigvec.T
        samples[:, 2] = wrap_angle(samples[:, 2])
        self._reset(samples)

    def initialize_global(self) -> None:
        """``max_particles`` poses uniform over the FREE space (nav2's ``reinitialize_global_localization``)."""
        self._reset(self.uniform_poses(self.params.max_particles))

    # -- filter steps --------------------------------------------------------------------------
    def predict(self, odom_pose: Sequence[float], force_update: bool = False) -> bool:
        """Motion update when the odometry has moved enough since the last filter update.

        The first call after (re)initialisation only stores the odometry pose and returns True: nav2
        incorporates the first scan after initialisation without motion. Afterwards the update fires when
        ``|dx| > update_min_d`` or ``|dy| > update_min_d`` (odom-frame axes, as nav2 tests them) or
        ``|dtheta| > update_min_a``, or when ``force_update``; the particles then move by the whole motion
        accumulated since the last update, and that pose becomes the new reference.

        Args:
            odom_pose: ``(3,)`` odometry pose ``(x, y, theta)`` in the odom frame (m, rad).
            force_update: update even if the robot has not moved (nav2's ``request_nomotion_update``).

        Returns:
            Whether a filter update fires (the caller then weighs the scan).
        """
        odom = np.asarray(odom_pose, dtype=np.float64).reshape(-1)
        if odom.shape != (3,) or not np.isfinite(odom).all():
            raise ValueError(f"odom_pose must be a finite (x, y, theta), got {odom_pose!r}")
        if self._odom_ref is None:
            self._odom_ref = odom.copy()
            return True
        p = self.params
        delta = odom - self._odom_ref
        moved = (abs(delta[0]) > p.update_min_d or abs(delta[1]) > p.update_min_d
                 or abs(float(wrap_angle(delta[2]))) > p.update_min_a)
        if not (moved or force_update):
            return False
        self.particles = sample_diff_drive(self.particles, self._odom_ref, odom, p.alphas, self.rng)
        self._odom_ref = odom.copy()
        return True

    def select_beams(self, ranges: np.ndarray, angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The beams nav2's likelihood field uses: every ``step``-th beam, minus invalid readings.

        ``step = max(1, (n - 1) // (max_beams - 1))`` (integer division, as nav2); of those, beams with a
        non-finite range or bearing (NaN = no return), a range ``>= range_max`` or ``<= range_min`` are dropped.

        Returns:
            ``(ranges, angles)`` of the used beams (m, rad, base frame).
        """
        ranges = np.asarray(ranges, dtype=np.float64).ravel()
        angles = np.asarray(angles, dtype=np.float64).ravel()
        if ranges.shape != angles.shape:
            raise ValueError(f"ranges and angles must have the same length, got {ranges.shape} and {angles.shape}")
        step = max(1, (len(ranges) - 1) // (self.params.max_beams - 1))
        r, a = ranges[::step], angles[::step]
        with np.errstate(invalid="ignore"):
            ok = np.isfinite(r) & np.isfinite(a) & (r < self.range_max) & (r > self.range_min)
        return r[ok], a[ok]

    def weigh_scan(self, ranges: np.ndarray, angles: np.ndarray) -> np.ndarray:
        """Unnormalised likelihood ``p = 1 + sum pz^3`` of every particle for one scan (nav2's likelihood field).

        Args:
            ranges: ``(n,)`` ranges, metres (NaN, inf, ``>= range_max`` = no return).
            angles: ``(n,)`` bearings in the base frame, radians.

        Returns:
            ``(N,)`` float64 ``p >= 1``.
        """
        return self.weigh_scan_at(self.particles, ranges, angles)

    def weigh_scan_at(self, particles: np.ndarray, ranges: np.ndarray, angles: np.ndarray) -> np.ndarray:
        """:meth:`weigh_scan` for arbitrary map-frame poses ``(M, 3)`` (e.g. candidates before injecting them)."""
        r, a = self.select_beams(ranges, angles)
        return self.field.scan_weights(particles, r, a, self.laser_pose)

    def _check_cloud(self) -> None:
        self.particles = np.asarray(self.particles, dtype=np.float64)
        self.weights = np.asarray(self.weights, dtype=np.float64)
        if self.particles.ndim != 2 or self.particles.shape[1] != 3 or len(self.particles) == 0:
            raise ValueError(f"particles must have shape (N, 3) with N >= 1, got {self.particles.shape}")
        if self.weights.shape != (len(self.particles),):
            raise ValueError(f"weights must have shape ({len(self.particles)},), got {self.weights.shape}")
        if not (np.isfinite(self.weights).all() and (self.weights >= 0).all()):
            raise ValueError("weights must be finite and non-negative")
        if not np.isfinite(self.particles).all():
            raise ValueError("particles must be finite")

    def sensor_update(self, ranges: np.ndarray, angles: np.ndarray) -> None:
        """Multiply the weights by the scan likelihood, update ``w_slow``/``w_fast``, normalise (nav2 pf_update_sensor).

        ``w_avg = sum(w * p) / sum(w)`` feeds ``w_slow += alpha_slow (w_avg - w_slow)`` and likewise ``w_fast``
        (Probabilistic Robotics Table 8.3 lines 5-10; nav2 sets an average directly the first time, when it is 0).
        A zero or non-finite total resets the weights to uniform.
        """
        self._check_cloud()
        p = self.weigh_scan(ranges, angles)
        prior = float(self.weights.sum())
        w = self.weights * p
        total = float(w.sum())
        if not (total > 0.0 and math.isfinite(total) and prior > 0.0):
            self.weights = np.full(len(w), 1.0 / len(w))
            return
        w_avg = total / prior
        a_slow, a_fast = self.params.recovery_alpha_slow, self.params.recovery_alpha_fast
        self.w_slow = w_avg if self.w_slow == 0.0 else self.w_slow + a_slow * (w_avg - self.w_slow)
        self.w_fast = w_avg if self.w_fast == 0.0 else self.w_fast + a_fast * (w_avg - self.w_fast)
        self.weights = w / total

    def update(self, odom_pose: Sequence[float], ranges: np.ndarray, angles: np.ndarray,
               force_update: bool = False) -> bool:
        """One nav2 laser callback: :meth:`predict`; if it fires, :meth:`sensor_update` and maybe :meth:`resample`.

        Args:
            odom_pose: ``(3,)`` odometry pose when the scan was taken, odom frame (m, rad).
            ranges: ``(n,)`` scan ranges, metres.
            angles: ``(n,)`` scan bearings, base frame, radians.
            force_update: update without motion.

        Returns:
            Whether the filter updated.
        """
        if not self.predict(odom_pose, force_update):
            return False
        self.sensor_update(ranges, angles)
        self._resample_count += 1
        if self._resample_count % self.params.resample_interval == 0:
            self.resample()
        return True

    def recovery_probability(self) -> float:
        """``max(0, 1 - w_fast / w_slow)``: the probability that a resampled particle is a random pose."""
        if not self.w_slow > 0.0:
            return 0.0
        return max(0.0, 1.0 - self.w_fast / self.w_slow)

    def _kld_count(self, drawn: np.ndarray) -> int:
        """Smallest prefix length ``n`` of ``drawn`` with ``n >= kld_limit(bins occupied by the prefix)``."""
        p = self.params
        keys = kld_bin_keys(drawn, p.kld_bin_xy, p.kld_bin_theta)
        first = np.unique(_bin_codes(keys, self._n_theta), return_index=True)[1]
        new_bin = np.zeros(len(drawn), dtype=np.int64)
        new_bin[first] = 1
        occupied = np.cumsum(new_bin)
        enough = np.arange(1, len(drawn) + 1) >= self._limits[occupied - 1]
        return int(np.argmax(enough)) + 1 if enough.any() else len(drawn)

    def resample(self) -> None:
        """KLD-sampling resampling with augmented-MCL recovery (Fox 2003; Probabilistic Robotics Tables 8.3, 8.4).

        ``max_particles`` systematic draws from the weights are put in random order; each is replaced by a
        uniform FREE-space pose with probability :meth:`recovery_probability`; the first ``n`` are kept, ``n``
        the first count that reaches the KLD bound of the bins they occupy (within ``[min_particles,
        max_particles]``). Weights become uniform; after an injection ``w_slow`` and ``w_fast`` reset to 0
        (nav2: "to avoid spiraling off into complete randomness").
        """
        self._check_cloud()
        m = self.params.max_particles
        w_diff = self.recovery_probability()
        weights = self.weights if self.weights.sum() > 0 else np.ones(len(self.weights))
        idx = systematic_resample(weights, m, self.rng)
        drawn = self.particles[idx[self.rng.permutation(m)]]
        if w_diff > 0.0:
            inject = self.rng.random(m) < w_diff
            drawn[inject] = self.uniform_poses(int(inject.sum()))
            self.w_slow = self.w_fast = 0.0
        n = self._kld_count(drawn)
        self.particles = drawn[:n].copy()
        self.weights = np.full(n, 1.0 / n)

    # -- output --------------------------------------------------------------------------------
    def estimate(self) -> tuple[np.ndarray, np.ndarray]:
        """Pose estimate and covariance, as nav2 publishes them on ``amcl_pose``.

        The mean is the weighted mean (circular in heading) of the cluster with the largest total weight,
        clusters being connected groups of occupied KLD bins (:func:`cluster_bins`). The covariance is, as in
        nav2, that of the whole cloud about its own weighted mean (heading residuals wrapped), so a multi-modal
        cloud reports a large covariance.

        Returns:
            ``(mean (3,) map-frame x, y, theta in m and rad, cov (3, 3) in m^2, m rad, rad^2)``.
        """
        self._check_cloud()
        w = self.weights if self.weights.sum() > 0 else np.ones(len(self.weights))
        p = self.params
        keys = kld_bin_keys(self.particles, p.kld_bin_xy, p.kld_bin_theta)
        _, first, inverse = np.unique(_bin_codes(keys, self._n_theta), return_index=True, return_inverse=True)
        labels = cluster_bins(keys[first], self._n_theta)[inverse.ravel()]
        best = int(np.argmax(np.bincount(labels, weights=w)))
        in_best = labels == best
        mean, _ = weighted_pose_stats(self.particles[in_best], w[in_best])
        _, cov = weighted_pose_stats(self.particles, w)
        return mean, cov


def _march_scan(occupancy: OccupancyMap, pose: np.ndarray, angles: np.ndarray, range_max: float) -> np.ndarray:
    """Ranges (m) from ``pose`` along base-frame ``angles`` to the first OCCUPIED cell, ``range_max`` if none.

    Marches in steps of half a cell (benchmark input only; off-map cells are passed through).
    """
    res = float(occupancy.resolution)
    grid = occupancy.grid
    rows, cols = grid.shape
    steps = np.arange(0.5 * res, range_max, 0.5 * res)
    heading = pose[2] + np.asarray(angles, dtype=np.float64)
    c, s = np.cos(heading), np.sin(heading)
    col = np.floor((pose[0] + steps[:, None] * c - occupancy.origin[0]) / res).astype(np.int64)
    row = np.floor((pose[1] + steps[:, None] * s - occupancy.origin[1]) / res).astype(np.int64)
    inside = (col >= 0) & (col < cols) & (row >= 0) & (row < rows)
    hit = np.zeros(col.shape, dtype=bool)
    hit[inside] = grid[row[inside], col[inside]] == OCCUPIED
    first = np.argmax(hit, axis=0)
    return np.where(hit.any(axis=0), steps[first], range_max)


def benchmark_update(num_particles: int, num_beams: int = 60, repeats: int = 50, seed: int = 0) -> float:
    """Mean wall time (ms) of one :meth:`AMCL.sensor_update` (weigh + normalise) + :meth:`AMCL.resample` cycle.

    On the packaged ``paper_lobby`` map with a noisy 1440-beam scan ray-marched from ``(6.0, 5.0, 0.3)`` (the
    localization env's lidar), ``max_beams = num_beams`` and ``min_particles = max_particles = num_particles``
    so the cloud keeps its size (KLD still bins every draw). The cloud starts as a Gaussian of 0.3 m / 0.2 rad
    std around the truth; one warm-up cycle is not timed.

    Args:
        num_particles: particles (>= 1).
        num_beams: nav2 ``max_beams`` (>= 2).
        repeats: timed cycles (>= 1).
        seed: seed of the filter's and the scan noise's generator.

    Returns:
        Milliseconds per cycle.
    """
    from mobimanip.maps.io import load_occupancy_map, packaged_map_dir

    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    occupancy = load_occupancy_map(packaged_map_dir() / "map.yaml")
    params = AMCLParams(min_particles=num_particles, max_particles=num_particles, max_beams=num_beams)
    rng = np.random.default_rng(seed)
    amcl = AMCL(occupancy, params, rng)
    truth = np.array([6.0, 5.0, 0.3])
    angles = -np.pi + np.arange(1440) * (2 * np.pi / 1440)
    ranges = _march_scan(occupancy, truth, angles, amcl.range_max)
    ranges = np.where(ranges < amcl.range_max, ranges + 0.02 * rng.standard_normal(len(ranges)), ranges)
    ranges = ranges.astype(np.float32)
    amcl.initialize(truth, np.diag([0.3**2, 0.3**2, 0.2**2]))
    amcl.sensor_update(ranges, angles)
    amcl.resample()
    start = time.perf_counter()
    for _ in range(repeats):
        amcl.sensor_update(ranges, angles)
        amcl.resample()
    return (time.perf_counter() - start) / repeats * 1e3
