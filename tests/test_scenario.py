"""The scenario loader checks what a scene means: a mutated scenario is a clear error naming the key, or a scene
that builds and stands inside its building.

The mutations are those of the review that found the loader too lenient (issue 9, item 16): a key or list
item deleted, or a value replaced by null, a string, -1, 0, 1, 1e9, NaN, a list or a dict.
"""

from __future__ import annotations

import copy
import functools
import math
import re
from collections.abc import Iterator

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mobimanip.sim import SimClient
from mobimanip.sim.scenario import (
    DEFAULT_SCENARIO,
    MAX_BUILDING_SPAN,
    MAX_DESK_HEIGHT,
    MAX_GRIP_WIDTH,
    MAX_OBJECT_HEIGHT,
    MAX_OBJECT_MASS,
    Scenario,
    ScenarioError,
    parse_scenario,
)
from mobimanip.sim.world import World

LOBBY_DOC = yaml.safe_load(DEFAULT_SCENARIO.read_text())
DELETE = object()  # the mutation that deletes the key or list item
BAD_VALUES = {"null": None, "string": "x", "-1": -1, "0": 0, "1": 1, "1e9": 1e9, "nan": math.nan,
              "list": [1, 2], "dict": {"a": 1}}
#: The key path in a message: ``lobby.yaml: objects[2].size[1]: expected ...`` (none for the top level).
KEY_PATH = re.compile(r"([A-Za-z_]\w*(?:\[\d+\]|\.\w+)*): ")


def _paths(node, prefix: tuple = ()) -> Iterator[tuple]:
    """Every key path of a YAML document: mapping keys and list indices, at every depth."""
    items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
    for key, value in items:
        yield (*prefix, key)
        yield from _paths(value, (*prefix, key))


PATHS = list(_paths(LOBBY_DOC))
#: The lobby with the optional ``people_regions`` (the packaged lobby leaves it out: people walk anywhere), so
#: that its keys are mutated too: one region in the lobby, one in the corridor.
PEOPLE_DOC = {**LOBBY_DOC, "people_regions": [{"center": [6.0, 5.0], "size": [10.0, 8.0]},
                                               {"center": [-7.0, 5.0], "size": [12.0, 1.4]}]}
PEOPLE_PATHS = [p for p in _paths(PEOPLE_DOC) if p[0] == "people_regions"]


def _dotted(path: tuple) -> str:
    """``("objects", 2, "size", 1)`` as ``objects[2].size[1]``, the loader's spelling."""
    return "".join(f"[{k}]" if isinstance(k, int) else (f".{k}" if i else k) for i, k in enumerate(path))


def _mutated(path: tuple, value, base: dict = LOBBY_DOC) -> dict:
    """``base`` with one mutation; containers along ``path`` are copied, the rest is shared (never written)."""
    doc = copy.copy(base)
    node = doc
    for key in path[:-1]:
        node[key] = copy.copy(node[key])
        node = node[key]
    if value is DELETE:
        del node[path[-1]]
    else:
        node[path[-1]] = copy.deepcopy(value)
    return doc


def _names_the_key(message: str, path: tuple) -> bool:
    """Whether a loader message points at the mutated key.

    It does when the key path it names is the mutated key, one inside it (a replaced list or mapping), or one
    that holds it (``desk: missing key 'center'``); or when its text names the mutated key or one of its
    parents below the top level (a bound set by another key: ``expected at most 2.5 m (walls.height)``).
    """
    text = message.removeprefix("lobby.yaml: ")
    match = KEY_PATH.match(text)
    where = match.group(1) if match else ""
    chain = [_dotted(path[:n]) for n in range(1, len(path) + 1)]
    mutated = chain[-1]
    if where and (where in chain or where.startswith((mutated + ".", mutated + "["))):
        return True
    if not where and f"'{path[0]}'" in text:
        return True
    return any(key in text for key in chain[1:])


def _check_meaning(doc: dict, scenario: Scenario) -> None:
    """What an accepted scenario must mean, restated independently of the loader's code."""
    names = [doc["name"], *(o["name"] for o in doc.get("obstacles", [])), *(o["name"] for o in doc.get("objects", []))]
    assert all(isinstance(n, str) and n for n in names), names
    (x_lo, y_lo), (x_hi, y_hi) = scenario.wall_bounds
    assert 0 < x_hi - x_lo <= MAX_BUILDING_SPAN and 0 < y_hi - y_lo <= MAX_BUILDING_SPAN

    def inside(x: float, y: float, margin: float = 0.0) -> bool:
        return x_lo <= x - margin and x + margin <= x_hi and y_lo <= y - margin and y + margin <= y_hi

    for box in (*scenario.obstacles, scenario.desk):
        hx, hy = box.size[0] / 2, box.size[1] / 2
        c, s = math.cos(box.yaw), math.sin(box.yaw)
        corners = [(box.center[0] + c * u - s * v, box.center[1] + s * u + c * v) for u in (-hx, hx) for v in (-hy, hy)]
        assert all(inside(x, y) for x, y in corners), box
        assert box.size[2] <= scenario.wall_height
    assert scenario.desk.size[2] <= MAX_DESK_HEIGHT
    assert all(inside(x, y, scenario.reflector_radius) for x, y in scenario.reflector_positions)
    assert scenario.reflector_height <= scenario.wall_height
    for region in (scenario.start_region, scenario.work_area, scenario.approach_start_region,
                   *scenario.people_regions):
        assert inside(*region.low) and inside(*region.high), region
        assert region.size[0] > 0 and region.size[1] > 0, region
    if "approach_start_region" not in doc:
        assert scenario.approach_start_region == scenario.start_region
    assert len(scenario.people_regions) == len(doc.get("people_regions", []))
    for face in scenario.glossy:
        x0, y0, x1, y1 = face.segment
        assert inside(x0, y0) and inside(x1, y1) and (x0, y0) != (x1, y1) and face.lobe_width > 0, face
    for obj in scenario.objects:
        assert obj.grip_width <= MAX_GRIP_WIDTH and obj.standing_height <= MAX_OBJECT_HEIGHT
        assert 0 < obj.mass <= MAX_OBJECT_MASS


def _assert_named_or_meaningful(path: tuple, value, base: dict = LOBBY_DOC) -> Scenario | None:
    doc = _mutated(path, value, base)
    try:
        scenario = parse_scenario(doc, source="lobby.yaml")
    except ScenarioError as err:
        assert str(err).startswith("lobby.yaml: ")
        assert _names_the_key(str(err), path), f"{_dotted(path)} <- {value!r}: {err}"
        return None
    _check_meaning(doc, scenario)
    return scenario


@functools.cache
def _single_mutations() -> dict[tuple, Scenario | None]:
    """Every mutation of the review's kinds at every key path, and the scenario it loads to (None: an error)."""
    return {(path, kind): _assert_named_or_meaningful(path, value)
            for path in PATHS for kind, value in (("delete", DELETE), *BAD_VALUES.items())}


def test_every_single_mutation_is_an_error_naming_the_key_or_a_meaningful_scene() -> None:
    results = _single_mutations()
    accepted = sum(scenario is not None for scenario in results.values())
    # Most of the 2690 mutations break the scene; harmless ones load (a wall end moved to x = 0, a colour
    # component of 1, a list item deleted, a pillar moved to [1, 2], approach_start_region deleted, a glossy
    # face's end moved inside the walls, ...).
    assert len(results) == 2690 and 250 < accepted < 410


def test_every_single_mutation_of_people_regions_is_an_error_naming_the_key_or_a_meaningful_scene() -> None:
    results = {(path, kind): _assert_named_or_meaningful(path, value, PEOPLE_DOC)
               for path in PEOPLE_PATHS for kind, value in (("delete", DELETE), *BAD_VALUES.items())}
    accepted = sum(scenario is not None for scenario in results.values())
    # 15 paths x 10 mutations. Loads: the list or a region deleted, an empty list (the whole key deleted),
    # a centre or size moved to 0 or 1 where the region stays inside the walls.
    assert len(results) == 150 and 10 < accepted < 40, accepted


VALUES = st.one_of(
    st.sampled_from([DELETE, *BAD_VALUES.values()]),
    st.none(), st.booleans(), st.integers(-(10**30), 10**30),
    st.floats(allow_nan=True, allow_infinity=True), st.floats(-20.0, 20.0),
    st.text(max_size=6),
    st.lists(st.one_of(st.floats(-20.0, 20.0), st.integers(-3, 3), st.text(max_size=2)), max_size=5),
    st.dictionaries(st.one_of(st.text(max_size=4), st.integers()), st.integers(), max_size=3),
)


@settings(max_examples=150, deadline=None, database=None, derandomize=True)
@given(path=st.sampled_from(PATHS), value=VALUES)
def test_random_mutations_are_errors_naming_the_key_or_meaningful_scenes(path: tuple, value) -> None:
    _assert_named_or_meaningful(path, value)


@settings(max_examples=60, deadline=None, database=None, derandomize=True)
@given(path=st.sampled_from(PEOPLE_PATHS), value=VALUES)
def test_random_mutations_of_people_regions_are_errors_naming_the_key_or_meaningful_scenes(path: tuple,
                                                                                            value) -> None:
    _assert_named_or_meaningful(path, value, PEOPLE_DOC)


@settings(max_examples=12, deadline=None, database=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_accepted_mutations_build_a_world_inside_its_walls_with_the_objects_at_rest(data) -> None:
    accepted = sorted((key for key, scenario in _single_mutations().items() if scenario is not None), key=repr)
    scenario = _single_mutations()[data.draw(st.sampled_from(accepted), label="mutation")]
    sim = SimClient()
    try:
        world = World(sim, scenario)
        (x_lo, y_lo), (x_hi, y_hi) = scenario.wall_bounds
        t = scenario.wall_thickness  # a wall box reaches at most t (a diagonal's corner) beyond its centre line
        building = np.array([[x_lo - t, y_lo - t, -0.002], [x_hi + t, y_hi + t, scenario.wall_height + 0.002]])
        # The ray mesh holds every wall, obstacle and post; the desk and objects are bodies of their own.
        for name in ("walls", "desk", *world.object_names):
            low, high = np.array(sim.pb.getAABB(sim.bodies[name]))
            assert (low >= building[0]).all() and (high <= building[1]).all(), (name, low, high)
        start = {n: sim.base_pose(n)[0] for n in world.object_names}
        sim.step(120)  # 0.5 s: an object off the desk falls, overlapping ones push each other away
        for obj in scenario.objects:
            position = sim.base_pose(obj.name)[0]
            assert np.hypot(*(position[:2] - start[obj.name][:2])) < 5e-3, obj.name
            assert abs(position[2] - (world.desk_top + obj.standing_height / 2)) < 3e-3, obj.name
    finally:
        sim.close()


# ---------------------------------------------------------------------------------------- the review's finds
def _set(path: str, value):
    def mutate(doc: dict) -> None:
        *parents, last = path.replace("[", ".").replace("]", "").split(".")
        node = doc
        for key in parents:
            node = node[int(key)] if isinstance(node, list) else node[key]
        node[int(last) if isinstance(node, list) else last] = value

    return mutate


def _set_all(*changes: tuple[str, object]):
    def mutate(doc: dict) -> None:
        for path, value in changes:
            _set(path, value)(doc)

    return mutate


MEANING_ERRORS = [
    ("name-list", _set("name", ["a"]),
     r"name: expected a name \(a string of letters, digits, '_' and '-'\), got \['a'\]"),
    ("name-number", _set("name", 3), r"name: expected a name .*got 3"),
    ("name-empty", _set("name", ""), r"name: expected a name .*got ''"),
    ("obstacle-name-dict", _set("obstacles[1].name", {"a": 1}), r"obstacles\[1\]\.name: expected a name"),
    ("object-name-number", _set("objects[0].name", 1e9), r"objects\[0\]\.name: expected a name .*got 1000000000\.0"),
    ("shape-list", _set("objects[2].shape", ["sphere"]),
     r"objects\[2\]\.shape: expected cylinder, sphere or box, got \['sphere'\]"),
    ("shape-dict", _set("objects[0].shape", {"a": 1}), r"objects\[0\]\.shape: expected cylinder, sphere or box"),
    ("reflector-far", _set("reflectors.positions[3][0]", 1e9),
     r"reflectors\.positions\[3\]\[0\]: expected a map coordinate in \[-100, 100\] m .*got 1000000000\.0"),
    ("reflector-outside", _set("reflectors.positions[3]", [20.0, 4.94]),
     r"reflectors\.positions\[3\]: expected a post \(radius 0\.04 m\) inside the bounding box of walls\.segments "
     r"\(x in \[-14, 12\] m, y in \[0, 10\] m\), got \[20, 4\.94\]"),
    ("reflector-on-the-edge", _set("reflectors.positions[2]", [11.97, 1.41]),
     r"reflectors\.positions\[2\]: expected a post"),
    ("reflectors-overlap", _set("reflectors.positions[5]", [5.85, 1.9]),
     r"reflectors\.positions\[5\]: expected a post apart from reflectors\.positions\[0\] \[5\.83, 1\.89\]"),
    ("desk-far", _set("desk.center[0]", 1e9), r"desk\.center\[0\]: expected a map coordinate"),
    ("desk-outside", _set("desk.center", [11.9, 4.0]),
     r"desk: expected its footprint \(center \[11\.9, 4\], size \[0\.6, 1\.2\], yaw 0\) inside the bounding box of "
     r"walls\.segments .*; it spans x in \[11\.6, 12\.2\]"),
    ("desk-yawed-outside", _set_all(("desk.center", [11.6, 4.0]), ("desk.yaw", 0.3)),  # fits unrotated, not so
     r"desk: expected its footprint \(center \[11\.6, 4\], size \[0\.6, 1\.2\], yaw 0\.3\) "
     r".*it spans x in \[11\.136\d*, 12\.063\d*\]"),
    ("desk-too-high", _set("desk.size[2]", 1.0),
     r"desk\.size\[2\]: expected at most 0\.9 m \(a desk the arm works on\)"),
    ("start-far", _set("start_region.center[1]", 1e9), r"start_region\.center\[1\]: expected a map coordinate"),
    ("start-outside", _set("start_region.size", [4.0, 11.0]),
     r"start_region: expected the region \(center \[3\.8, 5\], size \[4, 11\]\) inside the bounding box of "
     r"walls\.segments .*; it spans x in \[1\.8, 5\.8\], y in \[-0\.5, 10\.5\]"),
    ("work-area-outside", _set("work_area.center", [11.5, 4.0]), r"work_area: expected the region"),
    ("approach-start-outside", _set("approach_start_region.center", [-14.0, 5.0]),
     r"approach_start_region: expected the region \(center \[-14, 5\], size \[12, 1\.4\]\) inside the bounding "
     r"box of walls\.segments .*; it spans x in \[-20, -8\]"),
    ("approach-start-flat", _set("approach_start_region.size[1]", 0.0),
     r"approach_start_region\.size\[1\]: expected a positive number, got 0"),
    ("people-regions-dict", lambda doc: doc.update(people_regions={"center": [1.0, 1.0], "size": [1.0, 1.0]}),
     r"people_regions: expected a list, got dict"),
    ("people-region-outside", lambda doc: doc.update(people_regions=[{"center": [6.0, 5.0], "size": [1.0, 1.0]},
                                                                     {"center": [6.0, 9.8], "size": [1.0, 1.0]}]),
     r"people_regions\[1\]: expected the region \(center \[6, 9\.8\], size \[1, 1\]\) inside"),
    ("people-region-extra-key", lambda doc: doc.update(people_regions=[{"center": [6.0, 5.0], "size": [1.0, 1.0],
                                                                        "weight": 2}]),
     r"people_regions\[0\]\.weight: unknown key"),
    ("obstacle-outside", _set("obstacles[2].size[0]", 30.0), r"obstacles\[2\]: expected its footprint"),
    ("obstacle-above-walls", _set("obstacles[0].size[2]", 3.0),
     r"obstacles\[0\]\.size\[2\]: expected at most 2\.5 m \(walls\.height\)"),
    ("object-1e9-tall", _set("objects[0].height", 1e9),
     r"objects\[0\]\.height: expected at most 0\.5 m \(a hand-sized object grasped from above\), got 1000000000\.0"),
    ("box-1e9-tall", _set("objects[3].size[2]", 1e9), r"objects\[3\]\.size\[2\]: expected at most 0\.5 m"),
    ("cylinder-too-wide", _set("objects[4].radius", 0.05),
     r"objects\[4\]\.radius: expected at most 0\.0425 m \(half the 2F-85's 85 mm stroke\), got 0\.05"),
    ("box-too-wide", _set("objects[3].size", [0.09, 0.1, 0.05]),
     r"objects\[3\]\.size: expected a narrower horizontal side of at most 0\.085 m"),
    ("object-too-heavy", _set("objects[4].mass", 5.0), r"objects\[4\]\.mass: expected at most 4 kg"),
    ("object-off-the-desk", _set("objects[1].offset", [-0.15, 0.59]),
     r"objects\[1\]: expected its footprint \(offset \[-0\.15, 0\.59\] from the desk centre, radius 0\.013 m\) on the "
     r"desk top \(desk\.size \[0\.6, 1\.2\]\)"),
    ("desk-shrunk", _set("desk.size[1]", 0.8), r"objects\[0\]: expected its footprint .*\(desk\.size \[0\.6, 0\.8\]\)"),
    ("objects-overlap", _set("objects[2].offset", [-0.15, 0.1]),
     r"objects\[3\]: expected its footprint \(offset \[-0\.15, 0\.15\], radius 0\.0353553 m\) apart from that of "
     r"objects\[2\] \(offset \[-0\.15, 0\.1\], radius 0\.0335 m\)"),
    ("sphere-height", _set("objects[2].height", 1e9),
     r"objects\[2\]\.height: a sphere has no height \(its dimensions: \['radius'\]\)"),
    ("walls-below-the-scan", _set("walls.height", 0.2),
     r"walls\.height: expected at least 0\.3 m \(the lidar's scan plane"),
    ("walls-1e9-high", _set("walls.height", 1e9), r"walls\.height: expected at most 10 m \(a storey\)"),
    ("walls-lower-than-posts", _set("walls.height", 1.0),
     r"reflectors\.height: expected at most 1 m \(walls\.height\), got 1\.2"),
    ("walls-1e9-thick", _set("walls.thickness", 1e9), r"walls\.thickness: expected at most 1 m"),
    ("wall-far", _set("walls.segments[1][2]", 1e9), r"walls\.segments\[1\]\[2\]: expected a map coordinate"),
    ("building-too-big", _set("walls.segments[1]", [12.0, 0.0, 99.0, 10.0]),
     r"walls\.segments: expected a floor at most 100 m x 100 m that encloses an area, "
     r"got a bounding box of 113 m x 10 m"),
    ("walls-two", _set("walls.segments", [[0.0, 0.0, 12.0, 0.0], [12.0, 0.0, 12.0, 10.0]]),
     r"walls\.segments: expected at least 3 segments to enclose a floor, got 2"),
    ("walls-a-line", _set("walls.segments", [[0.0, 0.0, 1.0, 0.0], [1.0, 0.0, 2.0, 0.0], [2.0, 0.0, 0.0, 0.0]]),
     r"walls\.segments: expected a floor .* got a bounding box of 2 m x 0 m"),
    ("post-radius-pillar", _set("reflectors.radius", 1.0), r"reflectors\.radius: expected at most 0\.25 m"),
    ("post-below-the-scan", _set("reflectors.height", 0.25), r"reflectors\.height: expected at least 0\.3 m"),
    ("yaw-1e9", _set("obstacles[1].yaw", 1e9), r"obstacles\[1\]\.yaw: expected an angle in \[-2 pi, 2 pi\] rad"),
    ("huge-int", _set("walls.thickness", 10**400), r"walls\.thickness: expected a finite number"),
    ("int-key", lambda doc: doc["walls"].update({7: 1, "extra": 2}), r"walls\.7: unknown key"),  # sorts by text
]


@pytest.mark.parametrize(("mutate", "message"), [c[1:] for c in MEANING_ERRORS], ids=[c[0] for c in MEANING_ERRORS])
def test_meaningless_values_are_errors_naming_key_value_and_expectation(mutate, message) -> None:
    doc = copy.deepcopy(LOBBY_DOC)
    mutate(doc)
    with pytest.raises(ScenarioError, match=message):
        parse_scenario(doc, source="lobby.yaml")


def test_the_desk_and_object_bounds_stay_within_the_arms_top_down_reach() -> None:
    """MAX_DESK_HEIGHT + MAX_OBJECT_HEIGHT: the TCP reaches that high pointing straight down."""
    from mobimanip.classical.kinematics import ArmKinematics

    tcp = ArmKinematics().forward([0.0, -math.pi / 2, 0.0, -math.pi, math.pi / 2, 0.0])  # upper arm and forearm up
    assert tcp[2, 2] == pytest.approx(-1.0, abs=1e-9)  # tool axis straight down
    assert tcp[2, 3] >= MAX_DESK_HEIGHT + MAX_OBJECT_HEIGHT
    assert pytest.approx(0.085) == MAX_GRIP_WIDTH  # the 2F-85's stroke
