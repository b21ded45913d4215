"""The scene as data: a scenario YAML (walls, furniture, desk, reflectors, regions, objects), validated.

A malformed file raises :class:`ScenarioError` naming the file and the key path, e.g.
``paper_lobby.yaml: reflectors.positions[2]: expected a list of 2 numbers, got [1.0]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

DEFAULT_SCENARIO = Path(__file__).resolve().parent.parent / "scenarios" / "paper_lobby.yaml"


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
        unknown = sorted(value.keys() - required - optional)
        if unknown:
            raise self.fail(f"{where}.{unknown[0]}" if where else unknown[0],
                            f"unknown key (expected one of {sorted(required | optional)})")
        return value

    def number(self, value: Any, where: str, positive: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise self.fail(where, f"expected a finite number, got {value!r}")
        if positive and value <= 0:
            raise self.fail(where, f"expected a positive number, got {value!r}")
        return float(value)

    def vector(self, value: Any, where: str, n: int, positive: bool = False) -> tuple[float, ...]:
        if not isinstance(value, list | tuple) or len(value) != n:
            raise self.fail(where, f"expected a list of {n} numbers, got {value!r}")
        return tuple(self.number(v, f"{where}[{i}]", positive) for i, v in enumerate(value))

    def items(self, value: Any, where: str) -> list:
        if not isinstance(value, list):
            raise self.fail(where, f"expected a list, got {type(value).__name__}")
        return value

    def color(self, value: Any, where: str) -> tuple[float, float, float, float]:
        rgba = self.vector(value, where, 4)
        if not all(0.0 <= c <= 1.0 for c in rgba):
            raise self.fail(where, f"colour components must lie in [0, 1], got {value!r}")
        return rgba  # type: ignore[return-value]

    def box(self, value: Any, where: str, name: str | None = None) -> Box:
        keys = {"center", "size"}
        d = self.mapping(value, where, keys if name else keys | {"name"}, {"yaw", "color"})
        kwargs = {"color": self.color(d["color"], f"{where}.color")} if "color" in d else {}
        return Box(name or str(d["name"]), self.vector(d["center"], f"{where}.center", 2),  # type: ignore[arg-type]
                   self.vector(d["size"], f"{where}.size", 3, positive=True),  # type: ignore[arg-type]
                   self.number(d.get("yaw", 0.0), f"{where}.yaw"), **kwargs)

    def region(self, value: Any, where: str) -> Region:
        d = self.mapping(value, where, {"center", "size"})
        return Region(self.vector(d["center"], f"{where}.center", 2),  # type: ignore[arg-type]
                      self.vector(d["size"], f"{where}.size", 2, positive=True))  # type: ignore[arg-type]

    def object(self, value: Any, where: str) -> ObjectSpec:
        d = self.mapping(value, where, {"name", "shape", "mass", "color", "offset"}, {"radius", "height", "size"})
        shape = d["shape"]
        need = {"cylinder": {"radius", "height"}, "sphere": {"radius"}, "box": {"size"}}
        if shape not in need:
            raise self.fail(f"{where}.shape", f"expected cylinder, sphere or box, got {shape!r}")
        for key in sorted(need[shape] - d.keys()):
            raise self.fail(where, f"a {shape} needs key {key!r}")
        dims: dict[str, Any] = {}
        for key in sorted(need[shape]):  # the dimensions the shape uses must be positive
            dims[key] = (self.vector(d[key], f"{where}.{key}", 3, positive=True) if key == "size"
                         else self.number(d[key], f"{where}.{key}", positive=True))
        return ObjectSpec(
            name=str(d["name"]), shape=shape, mass=self.number(d["mass"], f"{where}.mass", positive=True),
            color=self.color(d["color"], f"{where}.color"),
            offset=self.vector(d["offset"], f"{where}.offset", 2),  # type: ignore[arg-type]
            **dims,
        )


def parse_scenario(doc: Any, source: str = "<memory>") -> Scenario:
    """Validate a scenario mapping (as loaded from YAML) into a :class:`Scenario`."""
    r = _Reader(source)
    top = r.mapping(doc, "", {"name", "walls", "desk", "reflectors", "start_region", "work_area"},
                    {"obstacles", "objects"})
    walls = r.mapping(top["walls"], "walls", {"thickness", "height", "segments"})
    refl = r.mapping(top["reflectors"], "reflectors", {"radius", "height", "positions"})
    positions = tuple(r.vector(p, f"reflectors.positions[{i}]", 2)
                      for i, p in enumerate(r.items(refl["positions"], "reflectors.positions")))
    if len(positions) < 3:
        raise r.fail("reflectors.positions", f"needs at least 3 reflectors, got {len(positions)}")
    objects = tuple(r.object(o, f"objects[{i}]") for i, o in enumerate(r.items(top.get("objects", []), "objects")))
    obstacles = tuple(r.box(o, f"obstacles[{i}]") for i, o in enumerate(r.items(top.get("obstacles", []),
                                                                                "obstacles")))
    # Every body in the world is named; these names are taken by the world's own bodies.
    reserved = {"floor", "walls", "desk", "desk_rays", "robot"}
    reserved |= {f"wall_{k}" for k in range(len(r.items(walls["segments"], "walls.segments")))}
    reserved |= {f"reflector_{k}" for k in range(len(positions))}
    for section, names in (("obstacles", [o.name for o in obstacles]), ("objects", [o.name for o in objects])):
        if len(set(names)) != len(names):
            raise r.fail(section, f"names must be unique, got {names}")
        clash = sorted(set(names) & reserved)
        if clash:
            raise r.fail(section, f"name {clash[0]!r} is taken by the world's own bodies")
        reserved |= set(names)
    return Scenario(
        name=str(top["name"]),
        wall_thickness=r.number(walls["thickness"], "walls.thickness", positive=True),
        wall_height=r.number(walls["height"], "walls.height", positive=True),
        wall_segments=tuple(r.vector(s, f"walls.segments[{i}]", 4)  # type: ignore[misc]
                            for i, s in enumerate(r.items(walls["segments"], "walls.segments"))),
        obstacles=obstacles,
        desk=r.box(top["desk"], "desk", name="desk"),
        reflector_radius=r.number(refl["radius"], "reflectors.radius", positive=True),
        reflector_height=r.number(refl["height"], "reflectors.height", positive=True),
        reflector_positions=positions,  # type: ignore[arg-type]
        start_region=r.region(top["start_region"], "start_region"),
        work_area=r.region(top["work_area"], "work_area"),
        objects=objects,
        source=source,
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
        doc = yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        raise ScenarioError(f"{path}: not valid YAML: {err}") from err
    return parse_scenario(doc, source=str(path))
