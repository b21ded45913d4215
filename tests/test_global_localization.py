"""Global localization from a box prior: the corridor start of Approach-v0, where nav2's sum of cubes fails."""

from __future__ import annotations

import numpy as np
import pytest

from mobimanip.classical.global_localization import GlobalSearchParams, free_cells_in_box, localize_in_box
from mobimanip.classical.likelihood_field import LikelihoodField
from mobimanip.geometry import wrap_angle
from mobimanip.maps import FREE, OCCUPIED, OccupancyMap

RES = 0.05


def _corridor() -> OccupancyMap:
    """A 12 x 2 m corridor, closed at x = 0, open into a 6 x 6 m room at x = 12, with a planter at x = 5."""
    grid = np.full((160, 400), OCCUPIED, np.int8)  # 8 m x 20 m, origin (-1, -3)
    def free(x0: float, x1: float, y0: float, y1: float) -> None:
        grid[round((y0 + 3) / RES):round((y1 + 3) / RES), round((x0 + 1) / RES):round((x1 + 1) / RES)] = FREE
    free(0.0, 12.0, 0.0, 2.0)
    free(12.0, 18.0, -2.0, 4.0)
    grid[round((1.6 + 3) / RES):round((2.0 + 3) / RES), round((5 + 1) / RES):round((5.6 + 1) / RES)] = OCCUPIED
    return OccupancyMap(grid, RES, (-1.0, -3.0, 0.0))


def _scan(occupancy: OccupancyMap, pose: np.ndarray, angles: np.ndarray, range_max: float) -> np.ndarray:
    """Ray-march the map from ``pose`` (exact ranges; ``range_max`` when nothing is hit)."""
    steps = np.arange(0.0, range_max, RES / 4)
    out = np.full(len(angles), range_max)
    for k, a in enumerate(angles):
        xy = pose[:2] + steps[:, None] * np.array([np.cos(pose[2] + a), np.sin(pose[2] + a)])
        cells = occupancy.world_to_cell(xy)
        inside = (cells[:, 0] >= 0) & (cells[:, 0] < occupancy.shape[0]) & (cells[:, 1] >= 0) & (
            cells[:, 1] < occupancy.shape[1])
        hit = np.flatnonzero(~inside | (occupancy.grid[np.clip(cells[:, 0], 0, occupancy.shape[0] - 1),
                                                       np.clip(cells[:, 1], 0, occupancy.shape[1] - 1)] != FREE))
        if len(hit):
            out[k] = steps[hit[0]]
    return out


@pytest.mark.parametrize("seed", [100, 101, 102, 103])
def test_the_search_places_a_corridor_start_within_a_few_centimetres(seed: int) -> None:
    occupancy = _corridor()
    rng = np.random.default_rng(seed)
    truth = np.array([rng.uniform(1.0, 11.0), rng.uniform(0.6, 1.4), rng.uniform(-np.pi, np.pi)])
    angles = -np.pi + 2 * np.pi / 180 * np.arange(180)
    ranges = _scan(occupancy, truth, angles, 30.0) + rng.normal(0.0, 0.02, 180)
    field = LikelihoodField(occupancy, 0.2, 0.5, 0.5, 2.0, 30.0)
    cells = free_cells_in_box(occupancy, (0.0, 0.0), (12.0, 2.0))
    fix = localize_in_box(field, cells, RES, ranges, angles, 30.0, (0.0, 0.0, 0.0), rng,
                          GlobalSearchParams(particles=10_000))
    assert np.hypot(*(fix.pose[:2] - truth[:2])) < 0.10
    assert abs(wrap_angle(fix.pose[2] - truth[2])) < 0.05
    assert fix.beams >= 3 and np.all(np.linalg.eigvalsh(fix.cov) >= -1e-12)


def test_bad_priors_and_scans_are_refused() -> None:
    occupancy = _corridor()
    with pytest.raises(ValueError, match="holds no free cell"):
        free_cells_in_box(occupancy, (-0.9, -2.9), (-0.5, -2.5))
    with pytest.raises(ValueError, match="low < high"):
        free_cells_in_box(occupancy, (2.0, 0.0), (1.0, 2.0))
    field = LikelihoodField(occupancy, 0.2, 0.5, 0.5, 2.0, 30.0)
    cells = free_cells_in_box(occupancy, (0.0, 0.0), (12.0, 2.0))
    with pytest.raises(ValueError, match="at least 3 returns"):
        localize_in_box(field, cells, RES, np.full(10, 30.0), np.linspace(-3, 3, 10), 30.0, (0, 0, 0),
                        np.random.default_rng(0))
    with pytest.raises(ValueError, match="particles"):
        GlobalSearchParams(particles=5)
