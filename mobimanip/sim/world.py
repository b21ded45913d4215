"""The world: floor, walls, furniture, the desk, reflector posts and the objects of Fig. 11.

Built from a :class:`~mobimanip.sim.scenario.Scenario`. It also rasterises the scene into the occupancy
map a robot would have built with Gmapping (Sec. 3.1.1) and exports it, with the reflector landmarks, in
the files that policies load.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from mobimanip.maps import FREE, OCCUPIED, UNKNOWN, Landmarks, OccupancyMap, save_landmarks, save_occupancy_map
from mobimanip.maps.clearance import ClearanceMap
from mobimanip.sim.client import ALL_GROUPS, OBJECT_GROUP, RAY_GROUP, STATIC_GROUP, SimClient
from mobimanip.sim.scenario import Box, Scenario

#: Sides of the polygonal prisms that approximate reflector posts in the ray-cast mesh.
POST_SIDES = 24

_BOX_TRIANGLES = np.array([(0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1),
                           (2, 3, 7), (2, 7, 6), (0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3)])


def _box_mesh(box: Box) -> tuple[np.ndarray, np.ndarray]:
    hx, hy, hz = box.size[0] / 2, box.size[1] / 2, box.size[2] / 2
    corners = np.array([[sx * hx, sy * hy, sz * hz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    c, s = math.cos(box.yaw), math.sin(box.yaw)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return corners @ rot.T + np.array([box.center[0], box.center[1], hz]), _BOX_TRIANGLES


def _prism_mesh(center: tuple[float, float], radius: float, height: float,
                sides: int = POST_SIDES) -> tuple[np.ndarray, np.ndarray]:
    """A vertical prism on the floor (``z`` in ``[0, height]``) around a circle: ``(vertices (m, 3), triangles)``.

    Circumscribed polygon of ``sides`` sides: its faces touch the true circle, so range errors stay below
    ``r (1/cos(pi/n) - 1)`` and the prism holds the whole disc.
    """
    ang = 2 * np.pi * np.arange(sides) / sides
    r = radius / math.cos(math.pi / sides)
    ring = np.stack([center[0] + r * np.cos(ang), center[1] + r * np.sin(ang)], axis=1)
    verts = np.concatenate([np.c_[ring, np.zeros(sides)], np.c_[ring, np.full(sides, height)],
                            [[center[0], center[1], 0.0], [center[0], center[1], height]]])
    tris = []
    for i in range(sides):
        j = (i + 1) % sides
        tris += [(i, j, sides + j), (i, sides + j, sides + i),
                 (2 * sides, j, i), (2 * sides + 1, sides + i, sides + j)]
    return verts, np.array(tris)


def mark_box(occupied: np.ndarray, occupancy: OccupancyMap, box: Box) -> None:
    """Set, in place, the cells of ``occupied`` (``occupancy.shape`` bool) whose centre lies in ``box``'s footprint.

    The one home of footprint rasterisation (:func:`rasterize`, :func:`with_boxes`). A cell is in the footprint
    when its centre lies in the yawed rectangle, edges included. Only the cells under the box's axis-aligned
    extent are evaluated; they get the same centre coordinates as :meth:`OccupancyMap.cell_centers`.
    """
    rows, cols = occupancy.shape
    res, (ox, oy) = occupancy.resolution, occupancy.origin[:2]
    ex, ey = box.extent
    c0 = max(math.floor((box.center[0] - ex - ox) / res) - 1, 0)
    c1 = min(math.ceil((box.center[0] + ex - ox) / res) + 1, cols)
    r0 = max(math.floor((box.center[1] - ey - oy) / res) - 1, 0)
    r1 = min(math.ceil((box.center[1] + ey - oy) / res) + 1, rows)
    if c0 >= c1 or r0 >= r1:
        return
    xs = ox + (np.arange(c0, c1) + 0.5) * res
    ys = oy + (np.arange(r0, r1) + 0.5) * res
    dx, dy = xs[None, :] - box.center[0], ys[:, None] - box.center[1]
    c, s = math.cos(box.yaw), math.sin(box.yaw)
    occupied[r0:r1, c0:c1] |= ((np.abs(c * dx + s * dy) <= box.size[0] / 2)
                               & (np.abs(-s * dx + c * dy) <= box.size[1] / 2))


def with_boxes(grid: OccupancyMap, boxes: Sequence[Box]) -> OccupancyMap:
    """A copy of ``grid`` with the footprints of ``boxes`` (e.g. unmapped clutter) marked :data:`OCCUPIED`.

    Args:
        grid: the occupancy map (e.g. :attr:`World.collision_grid`); not modified.
        boxes: boxes standing on the floor, map frame (their heights are ignored).

    Returns:
        The new map, same resolution and origin.
    """
    occupied = np.zeros(grid.shape, bool)
    for box in boxes:
        mark_box(occupied, grid, box)
    cells = grid.grid.copy()
    cells[occupied] = OCCUPIED
    return OccupancyMap(cells, grid.resolution, grid.origin)


@functools.lru_cache(maxsize=32)
def rasterize(scenario: Scenario, resolution: float, height: float | None = None,
              margin: float = 1.0) -> OccupancyMap:
    """Occupancy grid of the scene's footprints.

    Args:
        scenario: the scene.
        resolution: cell size, metres.
        height: only shapes whose vertical extent contains this height (metres above the floor) are
            marked, as a planar lidar at that height would see them; None marks every shape.
        margin: free border around the walls' bounding box, metres.

    Returns:
        The map: occupied cells, free space reachable from the work area, unknown elsewhere. It is cached per
        scenario and arguments (a scenario is an immutable value) and its grid is read-only.
    """
    seg = np.array(scenario.wall_segments)
    lo = np.minimum(seg[:, :2].min(0), seg[:, 2:].min(0)) - margin
    hi = np.maximum(seg[:, :2].max(0), seg[:, 2:].max(0)) + margin
    cols, rows = np.ceil((hi - lo) / resolution).astype(int)
    occupancy = OccupancyMap(np.zeros((rows, cols), np.int8), resolution,
                             (round(float(lo[0]), 6), round(float(lo[1]), 6), 0.0))
    xs, ys = occupancy.cell_centers()
    occupied = np.zeros((rows, cols), bool)
    for box in (*scenario.walls, *scenario.obstacles, scenario.desk):
        if height is None or height <= box.size[2]:
            mark_box(occupied, occupancy, box)
    if height is None or height <= scenario.reflector_height:
        for px, py in scenario.reflector_positions:
            occupied |= (xs - px) ** 2 + (ys - py) ** 2 <= scenario.reflector_radius**2
    # Free space is what a robot could have seen: flood-fill from the work area's centre.
    seed = occupancy.world_to_cell(np.array(scenario.work_area.center))
    fill = np.where(occupied, 1, 0).astype(np.uint8)
    mask = np.zeros((rows + 2, cols + 2), np.uint8)
    cv2.floodFill(fill, mask, (int(seed[1]), int(seed[0])), 2)
    grid = np.full((rows, cols), UNKNOWN, np.int8)
    grid[fill == 2] = FREE
    grid[occupied] = OCCUPIED
    grid.flags.writeable = False  # cached and shared by every env of the scenario: copy to change it
    return OccupancyMap(grid, resolution, occupancy.origin)


def points_in_obstacle(grid: OccupancyMap, points_xy: np.ndarray) -> bool:
    """Whether any of the map-frame points ``(n, 2)`` lies in a cell of ``grid`` that is not free, or outside it
    (e.g. a chassis outline against the collision grid, with or without an episode's unmapped boxes)."""
    rows, cols = grid.shape
    cells = (points_xy - grid.origin[:2]) / grid.resolution  # (n, 2): column, row coordinates
    # Outside the grid (astype truncates towards zero, so -0.5 would map to 0: test the coordinates themselves).
    if cells.min() < 0.0 or cells[:, 0].max() >= cols or cells[:, 1].max() >= rows:
        return True
    index = cells.astype(np.intp)
    return bool(grid.grid[index[:, 1], index[:, 0]].any())  # FREE is 0; occupied and unknown are not


@functools.lru_cache(maxsize=8)
def collision_clearance(scenario: Scenario, resolution: float) -> ClearanceMap:
    """The clearance of the ground-truth collision grid (:func:`rasterize` at ``resolution``), cached per scenario
    like the grid itself: every env of a scenario asks the same question of the same walls."""
    return ClearanceMap(rasterize(scenario, resolution))


class World:
    """The static scene and the objects, inside a :class:`SimClient`.

    Bodies are named ``floor``, ``walls`` (one invisible triangle-mesh collider for walls, furniture and
    reflector posts), ``desk_rays`` (the desk's twin for rays), ``wall_k`` / obstacle names (visuals),
    ``reflector_k``, ``desk`` and each object's name.

    Args:
        sim: the simulator client.
        scenario: the scene description.
        collision_resolution: cell size of the ground-truth footprint grid used for base collisions, metres.
    """

    def __init__(self, sim: SimClient, scenario: Scenario, collision_resolution: float = 0.02) -> None:
        self.sim = sim
        self.scenario = scenario
        self.object_names = tuple(o.name for o in scenario.objects)
        with sim.no_rendering():
            self._build()
        self.collision_grid = rasterize(scenario, collision_resolution)
        self.collision_resolution = collision_resolution

    def _build(self) -> None:
        sc, sim = self.scenario, self.sim
        verts, tris = [], []
        for box in (*sc.walls, *sc.obstacles):
            v, t = _box_mesh(box)
            tris.append(t + sum(len(x) for x in verts))
            verts.append(v)
            hz = box.size[2] / 2
            sim.add_box(box.name, [box.size[0] / 2, box.size[1] / 2, hz], [*box.center, hz], box.yaw,
                        color=box.color, collide=False)
        for k, (x, y) in enumerate(sc.reflector_positions):
            v, t = _prism_mesh((x, y), sc.reflector_radius, sc.reflector_height)
            tris.append(t + sum(len(x) for x in verts))
            verts.append(v)
            sim.add_cylinder(f"reflector_{k}", sc.reflector_radius, sc.reflector_height,
                             [x, y, sc.reflector_height / 2], color=(0.95, 0.95, 0.95, 1.0), collide=False)
        sim.add_static_mesh("walls", np.concatenate(verts), np.concatenate(tris))
        sim.set_collision_group("walls", RAY_GROUP | STATIC_GROUP, ALL_GROUPS)
        desk = sc.desk
        sim.add_box("desk", [desk.size[0] / 2, desk.size[1] / 2, desk.size[2] / 2],
                    [*desk.center, desk.size[2] / 2], desk.yaw, color=desk.color)
        # The desk box carries the objects (physics, not hit by rays); a mesh twin that collides with
        # nothing answers the lidar's rays (mesh rays are ~3x cheaper than box rays).
        sim.set_collision_group("desk", STATIC_GROUP, ALL_GROUPS)
        sim.add_static_mesh("desk_rays", *_box_mesh(desk))
        sim.set_collision_group("desk_rays", RAY_GROUP, RAY_GROUP)
        self.desk_top = desk.size[2]
        c, s = math.cos(desk.yaw), math.sin(desk.yaw)
        for obj in sc.objects:
            x = desk.center[0] + c * obj.offset[0] - s * obj.offset[1]
            y = desk.center[1] + s * obj.offset[0] + c * obj.offset[1]
            z = self.desk_top + obj.standing_height / 2
            if obj.shape == "cylinder":
                sim.add_cylinder(obj.name, obj.radius, obj.height, [x, y, z], obj.mass, obj.color)
            elif obj.shape == "sphere":
                sim.add_sphere(obj.name, obj.radius, [x, y, z], obj.mass, obj.color)
            else:
                sim.add_box(obj.name, [v / 2 for v in obj.size], [x, y, z], 0.0, obj.mass, obj.color)
            sim.set_collision_group(obj.name, OBJECT_GROUP, ALL_GROUPS)
            # Felt, cardboard and plastic do not roll or spin freely on a desk (pybullet's defaults are 0).
            sim.set_friction(obj.name, -1, lateral=0.8, rolling=0.001, spinning=0.002)
        # The floor goes last: TinyRenderer draws bodies in creation order and skips the shading of pixels
        # that are already nearer, so drawing the floor after the desk and objects halves a frame's cost.
        seg = np.array(sc.wall_segments)
        extent = float(np.abs(np.r_[seg[:, :2], seg[:, 2:]]).max()) * 2 + 10.0
        sim.add_plane("floor", size=extent)
        sim.set_collision_group("floor", STATIC_GROUP, ALL_GROUPS)

    @functools.cached_property
    def collision_clearance(self) -> ClearanceMap:
        """Clearance on :attr:`collision_grid` (the grid that decides collisions), shared by the scenario's envs
        (and kept here: the shared cache's key, the whole scenario, costs more to hash than a step's lookup)."""
        return collision_clearance(self.scenario, self.collision_resolution)

    @property
    def reflector_positions(self) -> np.ndarray:
        """``(n, 2)`` true reflector centres in the map frame, metres (ground truth; policies use the file)."""
        return np.asarray(self.scenario.reflector_positions, dtype=float)

    def footprint_collides(self, points_xy: np.ndarray) -> bool:
        """Whether any of the map-frame points ``(n, 2)`` lies in an occupied or outside cell of the collision grid."""
        return points_in_obstacle(self.collision_grid, points_xy)

    def export_map_files(self, directory: str | Path, resolution: float = 0.05, lidar_height: float = 0.30) -> Path:
        """Write ``map.yaml``, ``map.pgm`` and ``reflectors.yaml`` into ``directory``; returns it."""
        export_map_files(self.scenario, directory, resolution, lidar_height)
        return Path(directory)


def export_map_files(scenario: Scenario, directory: str | Path, resolution: float = 0.05,
                     lidar_height: float = 0.30) -> Path:
    """Write the map and landmark files for ``scenario`` (no simulator needed); returns ``directory``."""
    directory = Path(directory)
    save_occupancy_map(rasterize(scenario, resolution, lidar_height), directory)
    positions = np.asarray(scenario.reflector_positions, dtype=float)
    save_landmarks(Landmarks(np.arange(len(positions)), positions, scenario.reflector_radius),
                   directory / "reflectors.yaml")
    return directory
