"""Global localization from a coarse prior: where in a box (any heading) does one scan fit the map best?

The robot of Approach-v0 starts somewhere in a corridor that has no reflectors, knowing only a box around its
start. AMCL spread over that box with nav2's likelihood (``1 + sum pz^3``) does not settle: in a corridor most
beams hit the side walls, which fit equally well all along it, and nav2's sum of cubed beam likelihoods lets
the few beams that see the corridor's ends count for little (measured on the paper's corridor, 10 dev-seed
starts, one scan of 60 beams, 8 updates at rest: 0/10 within 0.3 m with 5000 particles, 2/10 with 20000).

So the search here weighs particles with the PRODUCT of the beam likelihoods (Probabilistic Robotics Table
6.3, :meth:`~mobimanip.classical.likelihood_field.LikelihoodField.scan_log_likelihood`), in which one beam that
misses by a metre rules a pose out, and refines them as the cross-entropy method does (Rubinstein & Kroese,
*The Cross-Entropy Method*, Springer 2004): draw particles uniformly over the FREE cells of the box with
uniform heading; each round keep the best ``elite_fraction``, redraw the cloud from them with Gaussian jitter
that halves from round to round. The best pose and the spread of the final elite seed the tracking filter.

Pure numpy; the map's likelihood field comes from :mod:`mobimanip.classical.likelihood_field`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mobimanip.classical.amcl import weighted_pose_stats
from mobimanip.classical.likelihood_field import LikelihoodField
from mobimanip.geometry import wrap_angle
from mobimanip.maps.io import FREE, OccupancyMap


@dataclass(frozen=True)
class GlobalSearchParams:
    """Settings of :func:`localize_in_box`.

    Attributes:
        particles: poses drawn per round. The box of Approach-v0's paper corridor is 12 x 1.4 m, so 20 000 poses
            put one within about 0.13 m and 0.3 rad of any pose, close enough for the refinement rounds to
            find the product likelihood's peak. Measured on Approach-v0's first scans (dev seeds 0-19, people in
            view), fixes within 10 cm and 3 degrees: 1000 poses 10/20, 2000 18/20, 5000 20/20, 20 000 20/20;
            the default keeps a factor of four above the smallest count that placed them all (0.26 s, once).
        rounds: refinement rounds after the uniform draw.
        elite_fraction: share of the best-scoring poses kept each round.
        jitter: ``(m, m, rad)`` standard deviation of the first round's redraw around the elite; halves each round.
        max_beams: beams of the scan used (evenly spread over the valid ones).
    """

    particles: int = 20_000
    rounds: int = 6
    elite_fraction: float = 0.02
    jitter: tuple[float, float, float] = (0.15, 0.15, 0.10)
    max_beams: int = 120

    def __post_init__(self) -> None:
        if not (isinstance(self.particles, int) and self.particles >= 10):
            raise ValueError(f"particles must be an integer >= 10, got {self.particles!r}")
        if not (isinstance(self.rounds, int) and self.rounds >= 0):
            raise ValueError(f"rounds must be an integer >= 0, got {self.rounds!r}")
        if not 0.0 < self.elite_fraction < 1.0:
            raise ValueError(f"elite_fraction must be in (0, 1), got {self.elite_fraction!r}")
        if len(self.jitter) != 3 or not all(math.isfinite(j) and j >= 0 for j in self.jitter):
            raise ValueError(f"jitter must be three non-negative numbers (m, m, rad), got {self.jitter!r}")
        if not (isinstance(self.max_beams, int) and self.max_beams >= 3):
            raise ValueError(f"max_beams must be an integer >= 3, got {self.max_beams!r}")


@dataclass(frozen=True)
class GlobalFix:
    """The result of a global search.

    Attributes:
        pose: ``(x, y, theta)`` map frame (m, rad): the best-scoring pose.
        cov: ``(3, 3)`` covariance of the final elite about its mean (m^2, m rad, rad^2).
        log_likelihood: the best pose's ``sum log pz`` over the used beams.
        beams: how many beams were used.
    """

    pose: np.ndarray
    cov: np.ndarray
    log_likelihood: float
    beams: int


def free_cells_in_box(occupancy: OccupancyMap, low: Sequence[float], high: Sequence[float]) -> np.ndarray:
    """``(F, 2)`` map-frame centres of the FREE cells inside the box ``low = (x_min, y_min)``, ``high`` (m).

    Raises:
        ValueError: for an empty or non-finite box, or one without a FREE cell.
    """
    lo, hi = np.asarray(low, float), np.asarray(high, float)
    finite = np.isfinite(lo).all() and np.isfinite(hi).all()
    if lo.shape != (2,) or hi.shape != (2,) or not (finite and (lo < hi).all()):
        raise ValueError(f"the prior box needs finite low < high (x, y), got low={low!r}, high={high!r}")
    xs, ys = occupancy.cell_centers()
    inside = (occupancy.grid == FREE) & (xs >= lo[0]) & (xs <= hi[0]) & (ys >= lo[1]) & (ys <= hi[1])
    if not inside.any():
        raise ValueError(f"the prior box low={tuple(lo)}, high={tuple(hi)} holds no free cell of the map")
    return np.stack([xs[inside], ys[inside]], axis=1)


def localize_in_box(field: LikelihoodField, cells: np.ndarray, resolution: float, ranges: np.ndarray,
                    angles: np.ndarray, range_max: float, laser_pose: Sequence[float], rng: np.random.Generator,
                    params: GlobalSearchParams | None = None) -> GlobalFix:
    """The pose in the prior that best explains one scan (see the module notes).

    Args:
        field: the map's likelihood field.
        cells: ``(F, 2)`` FREE cell centres of the prior box (:func:`free_cells_in_box`), m.
        resolution: their cell size, m (poses are drawn uniformly inside the cells).
        ranges: ``(n,)`` the scan's ranges, m; ``>= range_max`` or non-finite = no return.
        angles: ``(n,)`` their bearings in the base frame, rad.
        range_max: the scanner's maximum range, m.
        laser_pose: ``(x, y, yaw)`` of the scanner in the base frame (m, rad).
        rng: random generator.
        params: search settings.

    Raises:
        ValueError: when the scan has fewer than 3 returns.
    """
    p = params or GlobalSearchParams()
    ranges, angles = np.asarray(ranges, float), np.asarray(angles, float)
    with np.errstate(invalid="ignore"):
        valid = np.flatnonzero(np.isfinite(ranges) & np.isfinite(angles) & (ranges < range_max) & (ranges > 0))
    if len(valid) < 3:
        raise ValueError(f"global localization needs at least 3 returns in the scan, got {len(valid)}")
    used = valid[np.linspace(0, len(valid) - 1, min(p.max_beams, len(valid))).round().astype(int)]
    r, a = ranges[used], angles[used]
    poses = np.empty((p.particles, 3))
    picks = rng.integers(0, len(cells), size=p.particles)
    poses[:, :2] = cells[picks] + rng.uniform(-0.5, 0.5, size=(p.particles, 2)) * resolution
    poses[:, 2] = rng.uniform(-np.pi, np.pi, size=p.particles)
    n_elite = max(2, round(p.elite_fraction * p.particles))
    jitter = np.asarray(p.jitter, float)
    for k in range(p.rounds + 1):
        score = field.scan_log_likelihood(poses, r, a, laser_pose)
        elite = np.argpartition(-score, n_elite - 1)[:n_elite]
        if k == p.rounds:
            break
        parents = poses[elite[rng.integers(0, n_elite, size=p.particles - n_elite)]]
        children = parents + rng.standard_normal(parents.shape) * (jitter / 2.0**k)
        children[:, 2] = wrap_angle(children[:, 2])
        poses = np.concatenate([poses[elite], children])
    best = elite[int(np.argmax(score[elite]))]
    _, cov = weighted_pose_stats(poses[elite], np.ones(n_elite))
    return GlobalFix(poses[best].copy(), cov, float(score[best]), len(used))


__all__ = ["GlobalFix", "GlobalSearchParams", "free_cells_in_box", "localize_in_box"]
