"""The scene as data: a scenario YAML (walls, furniture, desk, reflectors, regions, objects), validated.

A malformed file raises :class:`ScenarioError` naming the file, the key path, the value and what was
expected, e.g. ``paper_lobby.yaml: reflectors.positions[2]: expected a list of 2 numbers, got [1.0]``.

Beyond types and shapes the loader checks what the values mean (the bounds below, each with its physical
assumption): names are strings; everything that stands in the building (the regions, desk, reflector posts and
obstacles) lies inside the bounding box of the wall centre lines; furniture and posts stand below the walls'
height; the desk objects are graspable by the 2F-85 from above, lie on the desk top and do not overlap.
"""

from __future__ import annotations

import itertools
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from mobimanip import robot_model
from mobimanip.yaml_files import safe_load

DEFAULT_SCENARIO = Path(__file__).resolve().parent.parent / "scenarios" / "paper_lobby.yaml"

#: One floor of a building: the walls' bounding box is at most this long on each side and every wall
#: coordinate lies within this distance of the map origin (a mapping run puts the origin at its start
#: pose, inside the building) [m]. The paper's corridor and lobby span 26 m; the 0.02 m collision grid of a
#: 100 m x 100 m floor already has 25 million cells.
MAX_BUILDING_SPAN = 100.0
#: Walls are at most 1 m thick (masonry load-bearing walls are 0.2-0.5 m) [m].
MAX_WALL_THICKNESS = 1.0
#: Walls are at most 10 m high: a storey, up to a double-height hall [m].
MAX_WALL_HEIGHT = 10.0
#: Height of the lidar's scan plane above the floor [m]: walls and reflector posts must reach it, or the lidar
#: never sees them (and the exported map, cut at this height, has no walls).
SCAN_HEIGHT = robot_model.LIDAR_XYZ[2]
#: A reflector is a post (the paper's are 80 mm in diameter), not a pillar: radius at most 0.25 m [m].
MAX_REFLECTOR_RADIUS = 0.25
#: The desk's top is at most 0.9 m above the floor (desks are 0.35-0.75 m, counters 0.9 m): with an object of
#: :data:`MAX_OBJECT_HEIGHT` on it the object's top stays within 1.40 m, the highest the chassis-mounted
#: UR5e's TCP reaches pointing down [m].
MAX_DESK_HEIGHT = 0.9
#: The widest object the 2F-85 closes around: its 85 mm stroke (cylinder and sphere diameter, a box's
#: narrower horizontal side) [m].
MAX_GRIP_WIDTH = 2 * robot_model.FINGER_STROKE
#: The 2F-85 grasps a desk object from above by its top: hand-sized objects at most 0.5 m tall (Fig. 11's
#: tallest, the water bottle, is 0.21 m), whose top stays within the arm's top-down reach on any desk [m].
MAX_OBJECT_HEIGHT = 0.5
#: The UR5e's 5 kg payload less the gripper and camera it carries (1.0 kg in the URDF) [kg].
MAX_OBJECT_MASS = 4.0
#: Object shapes and the dimension keys each one uses.
SHAPE_KEYS = {"box": ("size",), "cylinder": ("height", "radius"), "sphere": ("radius",)}

_NAME = re.compile(r"[A-Za-z0-9_-]+")


class ScenarioError(ValueError):
    """A scenario file that does not describe a valid scene."""


@dataclass(frozen=True)
class Box:
    """An axis-aligned-in-its-own-frame box standing on the floor: centre ``(x, y)``, size ``(sx, sy, sz)``."""

    name: str
    center: tuple[float, float]
    size: tuple[float, float, float]
    yaw: float = 0.0
    color: tuple[float, float, float, float] = (0.75, 0.75, 0.72, 1.0)

    @property
    def extent(self) -> tuple[float, float]:
        """Half sizes ``(ex, ey)`` of the map-frame axis-aligned rectangle around the yawed footprint, metres."""
        c, s = abs(math.cos(self.yaw)), abs(math.sin(self.yaw))
        hx, hy = self.size[0] / 2, self.size[1] / 2
        return (c * hx + s * hy, s * hx + c * hy)


#: The glossy materials a scenario may name, and the width (standard deviation, rad) of their specular lobe: the
#: spread of the surface's local normals, which decides how far off normal incidence a beam still comes straight back
#: (:func:`mobimanip.sim.reflector_beams.glossy_returns`). Stated assumptions, not data-sheet values: float glass is
#: flat to a fraction of a degree; brushed or painted steel panels are wavier.
GLOSSY_MATERIALS: dict[str, float] = {"glass": math.radians(0.5), "steel": math.radians(2.0)}


@dataclass(frozen=True)
class GlossySurface:
    """A glossy face (a glass door, a steel cabinet's side) where the scanner may see a spurious reflector.

    Attributes:
        name: for messages.
        segment: ``(x0, y0, x1, y1)`` the face's trace in the map frame, m (on a wall's or a box's face).
        material: a key of :data:`GLOSSY_MATERIALS`.
    """

    name: str
    segment: tuple[float, float, float, float]
    material: str

    @property
    def lobe_width(self) -> float:
        """The material's specular lobe width, rad."""
        return GLOSSY_MATERIALS[self.material]


@dataclass(frozen=True)
class Region:
    """An axis-aligned rectangle in the map frame."""

    center: tuple[float, float]
    size: tuple[float, float]

    @property
    def low(self) -> tuple[float, float]:
        return (self.center[0] - self.size[0] / 2, self.center[1] - self.size[1] / 2)

    @property
    def high(self) -> tuple[float, float]:
        return (self.center[0] + self.size[0] / 2, self.center[1] + self.size[1] / 2)


@dataclass(frozen=True)
class ObjectSpec:
    """A graspable object on the desk (Fig. 11); ``offset`` is ``(x, y)`` from the desk centre in metres."""

    name: str
    shape: str
    mass: float
    color: tuple[float, float, float, float]
    offset: tuple[float, float]
    radius: float = 0.0
    height: float = 0.0
    size: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def standing_height(self) -> float:
        """Height of the object's top above its support, metres."""
        return {"cylinder": self.height, "sphere": 2 * self.radius, "box": self.size[2]}[self.shape]

    @property
    def grip_width(self) -> float:
        """Width the gripper closes across in a top-down grasp (a box's narrower horizontal side), metres."""
        return 2 * self.radius if self.shape != "box" else min(self.size[0], self.size[1])

    @property
    def footprint_radius(self) -> float:
        """Radius of the circle about ``offset`` that holds the object's footprint, metres."""
        return self.radius if self.shape != "box" else math.hypot(self.size[0], self.size[1]) / 2


@dataclass(frozen=True)
class Scenario:
    """A validated scene description; see ``mobimanip/scenarios/paper_lobby.yaml`` for the format."""

    name: str
    wall_thickness: float
    wall_height: float
    wall_segments: tuple[tuple[float, float, float, float], ...]
    obstacles: tuple[Box, ...]
    desk: Box
    reflector_radius: float
    reflector_height: float
    reflector_positions: tuple[tuple[float, float], ...]
    start_region: Region
    work_area: Region
    objects: tuple[ObjectSpec, ...] = field(default=())
    source: str = "<memory>"
    approach_start_region: Region | None = None
    """Where Approach-v0's robot starts (map frame); None (the key absent) means :attr:`start_region`."""
    people_regions: tuple[Region, ...] = ()
    """Where passers-by pick their goals (map frame); empty means anywhere in the free space."""
    glossy: tuple[GlossySurface, ...] = ()
    """Faces that may give spurious reflector returns (the v1 worlds' ``reflectors.spurious``)."""

    def __post_init__(self) -> None:
        if self.approach_start_region is None:
            object.__setattr__(self, "approach_start_region", self.start_region)

    @property
    def wall_bounds(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """``((x_min, y_min), (x_max, y_max))`` of the wall centre lines, map frame, metres."""
        return _segment_bounds(self.wall_segments)

    @property
    def walls(self) -> tuple[Box, ...]:
        """Each wall segment as a box (lengthened by the thickness so that corners close)."""
        boxes = []
        for k, (x0, y0, x1, y1) in enumerate(self.wall_segments):
            length = math.hypot(x1 - x0, y1 - y0) + self.wall_thickness
            boxes.append(Box(f"wall_{k}", ((x0 + x1) / 2, (y0 + y1) / 2),
                             (length, self.wall_thickness, self.wall_height), math.atan2(y1 - y0, x1 - x0),
                             (0.92, 0.91, 0.88, 1.0)))
        return tuple(boxes)


def _segment_bounds(segments: Any) -> tuple[tuple[float, float], tuple[float, float]]:
    """Bounding box ``((x_min, y_min), (x_max, y_max))`` of wall segments ``[x0, y0, x1, y1]``."""
    xs = [v for seg in segments for v in (seg[0], seg[2])]
    ys = [v for seg in segments for v in (seg[1], seg[3])]
    return (min(xs), min(ys)), (max(xs), max(ys))


def _finite(value: float) -> bool:
    try:
        return math.isfinite(value)
    except OverflowError:  # an int beyond the float range (a long digit string in YAML)
        return False


def _fmt(values: Any) -> str:
    """``[1, 2.5]`` for a sequence of numbers (``%g``), for messages."""
    return "[" + ", ".join(f"{v:g}" for v in values) + "]"


@dataclass(frozen=True)
class _Bounds:
    """The bounding box of the wall centre lines, for the "stands inside the building" checks."""

    low: tuple[float, float]
    high: tuple[float, float]

    def holds(self, center: tuple[float, ...], half: tuple[float, float]) -> bool:
        """Whether the rectangle ``center +- half`` (map frame) lies inside, edges included."""
        return all(self.low[i] <= center[i] - half[i] and center[i] + half[i] <= self.high[i] for i in (0, 1))

    def __str__(self) -> str:
        return (f"the bounding box of walls.segments (x in [{self.low[0]:g}, {self.high[0]:g}] m, "
                f"y in [{self.low[1]:g}, {self.high[1]:g}] m)")


def _span(center: tuple[float, ...], half: tuple[float, float]) -> str:
    return (f"x in [{center[0] - half[0]:g}, {center[0] + half[0]:g}], "
            f"y in [{center[1] - half[1]:g}, {center[1] + half[1]:g}]")


class _Reader:
    """Typed access to a YAML mapping that names the key path in every error."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, where: str, message: str) -> ScenarioError:
        return ScenarioError(f"{self.source}: {where}: {message}" if where else f"{self.source}: {message}")

    def mapping(self, value: Any, where: str, required: set[str], optional: set[str] = frozenset()) -> dict:
        if not isinstance(value, dict):
            raise self.fail(where, f"expected a mapping, got {type(value).__name__}")
        missing = sorted(required - value.keys())
        if missing:
            raise self.fail(where, f"missing key {missing[0]!r}")
        unknown = sorted(value.keys() - required - optional, key=str)
        if unknown:
            raise self.fail(f"{where}.{unknown[0]}" if where else str(unknown[0]),
                            f"unknown key (expected one of {sorted(required | optional)})")
        return value

    def number(self, value: Any, where: str, positive: bool = False,
               at_most: tuple[float, str] | None = None, at_least: tuple[float, str] | None = None) -> float:
        """A finite number; ``at_most`` / ``at_least`` are ``(bound, "unit (why)")`` pairs."""
        if isinstance(value, bool) or not isinstance(value, int | float) or not _finite(value):
            raise self.fail(where, f"expected a finite number, got {value!r}")
        if positive and value <= 0:
            raise self.fail(where, f"expected a positive number, got {value!r}")
        if at_least is not None and value < at_least[0]:
            raise self.fail(where, f"expected at least {at_least[0]:g} {at_least[1]}, got {value!r}")
        if at_most is not None and value > at_most[0]:
            raise self.fail(where, f"expected at most {at_most[0]:g} {at_most[1]}, got {value!r}")
        return float(value)

    def vector(self, value: Any, where: str, n: int, positive: bool = False) -> tuple[float, ...]:
        if not isinstance(value, list | tuple) or len(value) != n:
            raise self.fail(where, f"expected a list of {n} numbers, got {value!r}")
        return tuple(self.number(v, f"{where}[{i}]", positive) for i, v in enumerate(value))

    def coordinates(self, value: Any, where: str, n: int) -> tuple[float, ...]:
        """``n`` map-frame coordinates, each within :data:`MAX_BUILDING_SPAN` of the origin."""
        v = self.vector(value, where, n)
        for i, c in enumerate(v):
            if abs(c) > MAX_BUILDING_SPAN:
                raise self.fail(f"{where}[{i}]", f"expected a map coordinate in [{-MAX_BUILDING_SPAN:g}, "
                                f"{MAX_BUILDING_SPAN:g}] m (one floor of a building about the map origin), "
                                f"got {value[i]!r}")
        return v

    def items(self, value: Any, where: str) -> list:
        if not isinstance(value, list):
            raise self.fail(where, f"expected a list, got {type(value).__name__}")
        return value

    def name(self, value: Any, where: str) -> str:
        if not isinstance(value, str) or not _NAME.fullmatch(value):
            raise self.fail(where, f"expected a name (a string of letters, digits, '_' and '-'), got {value!r}")
        return value

    def angle(self, value: Any, where: str) -> float:
        yaw = self.number(value, where)
        if abs(yaw) > 2 * math.pi:
            raise self.fail(where, f"expected an angle in [-2 pi, 2 pi] rad, got {value!r}")
        return yaw

    def color(self, value: Any, where: str) -> tuple[float, float, float, float]:
        rgba = self.vector(value, where, 4)
        if not all(0.0 <= c <= 1.0 for c in rgba):
            raise self.fail(where, f"colour components must lie in [0, 1], got {value!r}")
        return rgba  # type: ignore[return-value]

    def box(self, value: Any, where: str, bounds: _Bounds, height: tuple[float, str],
            name: str | None = None) -> Box:
        """A box that stands inside ``bounds`` and is at most ``height = (bound, why)`` tall."""
        keys = {"center", "size"}
        d = self.mapping(value, where, keys if name else keys | {"name"}, {"yaw", "color"})
        kwargs = {"color": self.color(d["color"], f"{where}.color")} if "color" in d else {}
        name = name or self.name(d["name"], f"{where}.name")
        center = self.coordinates(d["center"], f"{where}.center", 2)
        size = self.vector(d["size"], f"{where}.size", 3, positive=True)
        self.number(size[2], f"{where}.size[2]", at_most=height)
        box = Box(name, center, size, self.angle(d.get("yaw", 0.0), f"{where}.yaw"), **kwargs)  # type: ignore[arg-type]
        if not bounds.holds(center, box.extent):
            raise self.fail(where, f"expected its footprint (center {_fmt(center)}, size {_fmt(size[:2])}, yaw "
                            f"{box.yaw:g}) inside {bounds}; it spans {_span(center, box.extent)}")
        return box

    def region(self, value: Any, where: str, bounds: _Bounds) -> Region:
        d = self.mapping(value, where, {"center", "size"})
        region = Region(self.coordinates(d["center"], f"{where}.center", 2),  # type: ignore[arg-type]
                        self.vector(d["size"], f"{where}.size", 2, positive=True))  # type: ignore[arg-type]
        half = (region.size[0] / 2, region.size[1] / 2)
        if not bounds.holds(region.center, half):
            raise self.fail(where, f"expected the region (center {_fmt(region.center)}, size {_fmt(region.size)}) "
                            f"inside {bounds}; it spans {_span(region.center, half)}")
        return region

    def glossy(self, value: Any, where: str, bounds: _Bounds) -> GlossySurface:
        d = self.mapping(value, where, {"name", "segment", "material"})
        segment = self.coordinates(d["segment"], f"{where}.segment", 4)
        for end in (segment[:2], segment[2:]):
            if not bounds.holds(end, (0.0, 0.0)):
                raise self.fail(f"{where}.segment", f"expected both ends inside {bounds}, got {_fmt(segment)}")
        if math.hypot(segment[2] - segment[0], segment[3] - segment[1]) <= 0:
            raise self.fail(f"{where}.segment", f"expected two distinct ends, got {_fmt(segment)}")
        material = d["material"]
        if not isinstance(material, str) or material not in GLOSSY_MATERIALS:
            raise self.fail(f"{where}.material", f"expected one of {sorted(GLOSSY_MATERIALS)}, got {material!r}")
        return GlossySurface(self.name(d["name"], f"{where}.name"), segment, material)  # type: ignore[arg-type]

    def object(self, value: Any, where: str) -> ObjectSpec:
        """A desk object graspable by the 2F-85 (its offset on the desk is checked by the caller)."""
        d = self.mapping(value, where, {"name", "shape", "mass", "color", "offset"}, {"radius", "height", "size"})
        shape = d["shape"]
        if not isinstance(shape, str) or shape not in SHAPE_KEYS:
            raise self.fail(f"{where}.shape", f"expected cylinder, sphere or box, got {shape!r}")
        missing = sorted(set(SHAPE_KEYS[shape]) - d.keys())
        if missing:
            raise self.fail(where, f"a {shape} needs key {missing[0]!r}")
        unused = sorted(({"radius", "height", "size"} - set(SHAPE_KEYS[shape])) & d.keys())
        if unused:
            raise self.fail(f"{where}.{unused[0]}", f"a {shape} has no {unused[0]} (its dimensions: "
                            f"{list(SHAPE_KEYS[shape])})")
        grip = (MAX_GRIP_WIDTH / 2, f"m (half the 2F-85's {MAX_GRIP_WIDTH * 1e3:g} mm stroke)")
        tall = (MAX_OBJECT_HEIGHT, "m (a hand-sized object grasped from above)")
        dims: dict[str, Any] = {}
        if shape == "box":
            dims["size"] = self.vector(d["size"], f"{where}.size", 3, positive=True)
            self.number(dims["size"][2], f"{where}.size[2]", at_most=tall)
            if min(dims["size"][:2]) > MAX_GRIP_WIDTH:
                raise self.fail(f"{where}.size", f"expected a narrower horizontal side of at most "
                                f"{MAX_GRIP_WIDTH:g} m (the 2F-85's stroke), got {d['size']!r}")
        else:
            dims["radius"] = self.number(d["radius"], f"{where}.radius", positive=True, at_most=grip)
            if shape == "cylinder":
                dims["height"] = self.number(d["height"], f"{where}.height", positive=True, at_most=tall)
        return ObjectSpec(
            name=self.name(d["name"], f"{where}.name"), shape=shape,
            mass=self.number(d["mass"], f"{where}.mass", positive=True,
                             at_most=(MAX_OBJECT_MASS, "kg (the UR5e's payload less its gripper and camera)")),
            color=self.color(d["color"], f"{where}.color"),
            offset=self.vector(d["offset"], f"{where}.offset", 2),  # type: ignore[arg-type]
            **dims,
        )


def _walls(r: _Reader, doc: Any) -> tuple[float, float, tuple[tuple[float, float, float, float], ...], _Bounds]:
    """``(thickness, height, segments, bounds)`` of the ``walls`` section."""
    walls = r.mapping(doc, "walls", {"thickness", "height", "segments"})
    thickness = r.number(walls["thickness"], "walls.thickness", positive=True,
                         at_most=(MAX_WALL_THICKNESS, "m (a building's walls)"))
    height = r.number(walls["height"], "walls.height", positive=True,
                      at_least=(SCAN_HEIGHT, "m (the lidar's scan plane, or no wall is seen)"),
                      at_most=(MAX_WALL_HEIGHT, "m (a storey)"))
    items = r.items(walls["segments"], "walls.segments")
    if len(items) < 3:
        raise r.fail("walls.segments", f"expected at least 3 segments to enclose a floor, got {len(items)}")
    segments = tuple(r.coordinates(seg, f"walls.segments[{i}]", 4) for i, seg in enumerate(items))
    low, high = _segment_bounds(segments)
    width, depth = high[0] - low[0], high[1] - low[1]
    if not (0 < width <= MAX_BUILDING_SPAN and 0 < depth <= MAX_BUILDING_SPAN):
        raise r.fail("walls.segments", f"expected a floor at most {MAX_BUILDING_SPAN:g} m x {MAX_BUILDING_SPAN:g} m "
                     f"that encloses an area, got a bounding box of {width:g} m x {depth:g} m")
    return thickness, height, segments, _Bounds(low, high)  # type: ignore[return-value]


def _reflectors(r: _Reader, doc: Any, bounds: _Bounds, wall_height: float
                ) -> tuple[float, float, tuple[tuple[float, float], ...]]:
    """``(radius, height, positions)`` of the ``reflectors`` section: posts inside the building, apart."""
    refl = r.mapping(doc, "reflectors", {"radius", "height", "positions"})
    radius = r.number(refl["radius"], "reflectors.radius", positive=True,
                      at_most=(MAX_REFLECTOR_RADIUS, "m (a post rather than a pillar)"))
    height = r.number(refl["height"], "reflectors.height", positive=True,
                      at_least=(SCAN_HEIGHT, "m (the lidar's scan plane, or the post is never seen)"),
                      at_most=(wall_height, "m (walls.height)"))
    items = r.items(refl["positions"], "reflectors.positions")
    positions = tuple(r.coordinates(p, f"reflectors.positions[{i}]", 2) for i, p in enumerate(items))
    if len(positions) < 3:
        raise r.fail("reflectors.positions", f"needs at least 3 reflectors, got {len(positions)}")
    for i, p in enumerate(positions):
        if not bounds.holds(p, (radius, radius)):
            raise r.fail(f"reflectors.positions[{i}]", f"expected a post (radius {radius:g} m) inside {bounds}, "
                         f"got {_fmt(p)}")
    for i, j in itertools.combinations(range(len(positions)), 2):
        if math.dist(positions[i], positions[j]) < 2 * radius:
            raise r.fail(f"reflectors.positions[{j}]", f"expected a post apart from reflectors.positions[{i}] "
                         f"{_fmt(positions[i])} (centres at least 2 x reflectors.radius = {2 * radius:g} m apart), "
                         f"got {_fmt(positions[j])}")
    return radius, height, positions  # type: ignore[return-value]


def _objects(r: _Reader, doc: Any, desk: Box) -> tuple[ObjectSpec, ...]:
    """The desk objects: graspable, their footprint circles on the desk top and apart."""
    objects = tuple(r.object(o, f"objects[{i}]") for i, o in enumerate(r.items(doc, "objects")))
    top = (desk.size[0] / 2, desk.size[1] / 2)
    for i, obj in enumerate(objects):
        rad = obj.footprint_radius
        if not all(abs(obj.offset[k]) + rad <= top[k] for k in (0, 1)):
            raise r.fail(f"objects[{i}]", f"expected its footprint (offset {_fmt(obj.offset)} from the desk centre, "
                         f"radius {rad:g} m) on the desk top (desk.size {_fmt(desk.size[:2])})")
    for i, j in itertools.combinations(range(len(objects)), 2):
        a, b = objects[i], objects[j]
        if math.dist(a.offset, b.offset) < a.footprint_radius + b.footprint_radius:
            raise r.fail(f"objects[{j}]", f"expected its footprint (offset {_fmt(b.offset)}, radius "
                         f"{b.footprint_radius:g} m) apart from that of objects[{i}] (offset {_fmt(a.offset)}, "
                         f"radius {a.footprint_radius:g} m)")
    return objects


def parse_scenario(doc: Any, source: str = "<memory>") -> Scenario:
    """Validate a scenario mapping (as loaded from YAML) into a :class:`Scenario`.

    Raises:
        ScenarioError: naming ``source``, the key path, the value and what was expected.
    """
    r = _Reader(source)
    top = r.mapping(doc, "", {"name", "walls", "desk", "reflectors", "start_region", "work_area"},
                    {"obstacles", "objects", "approach_start_region", "people_regions", "glossy"})
    name = r.name(top["name"], "name")
    thickness, wall_height, segments, bounds = _walls(r, top["walls"])
    ceiling = (wall_height, "m (walls.height)")
    radius, post_height, positions = _reflectors(r, top["reflectors"], bounds, wall_height)
    desk_height = ((MAX_DESK_HEIGHT, "m (a desk the arm works on)") if wall_height >= MAX_DESK_HEIGHT
                   else (wall_height, "m (walls.height)"))
    desk = r.box(top["desk"], "desk", bounds, desk_height, name="desk")
    objects = _objects(r, top.get("objects", []), desk)
    obstacles = tuple(r.box(o, f"obstacles[{i}]", bounds, ceiling)
                      for i, o in enumerate(r.items(top.get("obstacles", []), "obstacles")))
    # Every body in the world is named; these names are taken by the world's own bodies.
    reserved = {"floor", "walls", "desk", "desk_rays", "robot"}
    reserved |= {f"wall_{k}" for k in range(len(segments))}
    reserved |= {f"reflector_{k}" for k in range(len(positions))}
    for section, names in (("obstacles", [o.name for o in obstacles]), ("objects", [o.name for o in objects])):
        if len(set(names)) != len(names):
            raise r.fail(section, f"names must be unique, got {names}")
        clash = sorted(set(names) & reserved)
        if clash:
            raise r.fail(section, f"name {clash[0]!r} is taken by the world's own bodies")
        reserved |= set(names)
    return Scenario(
        name=name,
        wall_thickness=thickness,
        wall_height=wall_height,
        wall_segments=segments,
        obstacles=obstacles,
        desk=desk,
        reflector_radius=radius,
        reflector_height=post_height,
        reflector_positions=positions,
        start_region=r.region(top["start_region"], "start_region", bounds),
        work_area=r.region(top["work_area"], "work_area", bounds),
        objects=objects,
        source=source,
        approach_start_region=(r.region(top["approach_start_region"], "approach_start_region", bounds)
                               if "approach_start_region" in top else None),
        people_regions=tuple(r.region(g, f"people_regions[{i}]", bounds)
                             for i, g in enumerate(r.items(top.get("people_regions", []), "people_regions"))),
        glossy=tuple(r.glossy(g, f"glossy[{i}]", bounds)
                     for i, g in enumerate(r.items(top.get("glossy", []), "glossy"))),
    )


def load_scenario(path: str | Path | None = None) -> Scenario:
    """Load and validate a scenario YAML (the paper's lobby when ``path`` is None).

    Raises:
        FileNotFoundError: naming the path.
        ScenarioError: naming the file and the offending key.
    """
    path = DEFAULT_SCENARIO if path is None else Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"scenario file not found: {path}")
    try:
        doc = safe_load(path.read_text())
    except yaml.YAMLError as err:
        raise ScenarioError(f"{path}: not valid YAML: {err}") from err
    return parse_scenario(doc, source=str(path))
