"""Unmapped obstacles for Approach-v0: chairs and carts dropped at random in the free space, absent from the map.

pybullet cannot resize a collision shape, so each of the ``count`` slots holds one body per catalogue entry
(``clutter_<slot>_<entry>``), created once; :meth:`Clutter.reset` draws an entry per slot, places that body and
parks the others below the floor, out of every ray's reach. The bodies are box meshes in ``RAY_GROUP`` (mesh rays
are ~3x cheaper than box rays): the lidar sees them, they occlude reflector posts, and nothing physical touches them
(the env checks the robot's footprint against :func:`~mobimanip.sim.world.with_boxes` of the collision grid).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from mobimanip.maps import FREE, OccupancyMap
from mobimanip.sim.client import RAY_GROUP, SimClient
from mobimanip.sim.scenario import Box
from mobimanip.sim.world import _box_mesh, mark_box

#: What may stand in a lobby without being on the map: ``(name, (sx, sy, sz) m)``. Assumed sizes (typical
#: catalogue dimensions, not measured): a stacking chair about 0.45 m x 0.45 m with its back 0.9 m high; a
#: service / luggage cart about 0.9 m x 0.5 m, 1.0 m high to its handle. Both reach the lidar's 0.30 m plane.
CATALOGUE: tuple[tuple[str, tuple[float, float, float]], ...] = (
    ("chair", (0.45, 0.45, 0.9)),
    ("cart", (0.9, 0.5, 1.0)),
)
#: Random poses tried per slot before :meth:`Clutter.reset` gives up.
TRIES = 500
_COLORS = {"chair": (0.45, 0.30, 0.20, 1.0), "cart": (0.55, 0.58, 0.62, 1.0)}
_PARK_Z = -100.0  # below the floor, out of every ray's reach
_IDENTITY = (0.0, 0.0, 0.0, 1.0)


class Clutter:
    """``count`` boxes dropped at random in the free space each episode.

    Args:
        sim: the simulator client.
        free_space: the ground-truth occupancy grid (e.g. ``World.collision_grid``); a box's footprint must cover
            only FREE cells.
        count: number of boxes (0 allowed).
        catalogue: ``(name, (sx, sy, sz))`` entries to draw from, metres (:data:`CATALOGUE`).
        prefix: body names are ``<prefix>_<slot>_<entry>``, box names ``<prefix>_<slot>``.

    Raises:
        ValueError: on a negative count or an empty catalogue.
    """

    def __init__(self, sim: SimClient, free_space: OccupancyMap, count: int = 2,
                 catalogue: Sequence[tuple[str, tuple[float, float, float]]] = CATALOGUE,
                 prefix: str = "clutter") -> None:
        if isinstance(count, bool) or not isinstance(count, int | np.integer) or count < 0:
            raise ValueError(f"count: expected a number of boxes >= 0, got {count!r}")
        if not catalogue:
            raise ValueError("catalogue: expected at least one (name, size) entry, got none")
        self.sim = sim
        self.free_space = free_space
        self.count = int(count)
        self.prefix = prefix
        self.catalogue = tuple((str(name), tuple(float(v) for v in size)) for name, size in catalogue)
        self.boxes: list[Box] = []
        """The boxes placed by the last :meth:`reset`, map frame (name ``clutter_<slot>``)."""
        with sim.no_rendering():
            for slot in range(self.count):
                for name, size in self.catalogue:
                    verts, tris = _box_mesh(Box("", (0.0, 0.0), size))  # type: ignore[arg-type]
                    body = f"{prefix}_{slot}_{name}"
                    sim.add_mesh(body, verts, tris, (0.0, 0.0, _PARK_Z), color=_COLORS.get(name, (0.6, 0.6, 0.6, 1)))
                    sim.set_collision_group(body, RAY_GROUP, RAY_GROUP)
        xs, ys = free_space.cell_centers()
        free = free_space.grid == FREE
        self._free_points = np.stack([xs[free], ys[free]], -1)

    def _fits(self, box: Box, occupied: np.ndarray) -> bool:
        """Whether the box's footprint covers only FREE cells not taken by the boxes placed before it."""
        mask = np.zeros(self.free_space.shape, bool)
        mark_box(mask, self.free_space, box)
        if not mask.any():
            return False
        return bool((self.free_space.grid[mask] == FREE).all() and not occupied[mask].any())

    def reset(self, rng: np.random.Generator, candidate_ok: Callable[[Box], bool] = lambda box: True) -> list[Box]:
        """Drop every box at a random pose (uniform free point, uniform yaw) that fits and that ``candidate_ok``
        accepts (e.g. clear of the robot's start, its goal and a passage between them); returns :attr:`boxes`.

        Raises:
            RuntimeError: if a box finds no pose in :data:`TRIES` draws.
        """
        self.boxes = []
        occupied = np.zeros(self.free_space.shape, bool)
        for slot in range(self.count):
            entry = int(rng.integers(len(self.catalogue)))
            name, size = self.catalogue[entry]
            for _ in range(TRIES):
                x, y = self._free_points[int(rng.integers(len(self._free_points)))]
                box = Box(f"{self.prefix}_{slot}", (float(x), float(y)), size, float(rng.uniform(-math.pi, math.pi)),
                          _COLORS.get(name, (0.6, 0.6, 0.6, 1.0)))  # type: ignore[arg-type]
                if self._fits(box, occupied) and candidate_ok(box):
                    break
            else:
                raise RuntimeError(f"{self.prefix}_{slot} ({name}, size {size}) found no free pose accepted by "
                                   f"candidate_ok in {TRIES} draws")
            mark_box(occupied, self.free_space, box)
            self.boxes.append(box)
            for other, _ in self.catalogue:
                body = f"{self.prefix}_{slot}_{other}"
                if other == name:
                    quat = (0.0, 0.0, math.sin(box.yaw / 2), math.cos(box.yaw / 2))
                    self.sim.set_base_pose(body, (box.center[0], box.center[1], 0.0), quat)
                else:
                    self.sim.set_base_pose(body, (0.0, 0.0, _PARK_Z), _IDENTITY)
        return list(self.boxes)

    def body_name(self, box: Box) -> str:
        """The simulator body that stands for a placed box."""
        slot = int(box.name.removeprefix(f"{self.prefix}_"))
        entry = next(name for name, size in self.catalogue if size == box.size)
        return f"{self.prefix}_{slot}_{entry}"


__all__ = ["CATALOGUE", "Clutter"]
