"""The scenario file, the world built from it, and the map and landmark files exported from it."""

from __future__ import annotations

import contextlib
import copy
import itertools
import math
import signal
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
import yaml

from mobimanip.maps import (
    FREE,
    OCCUPIED,
    UNKNOWN,
    Landmarks,
    OccupancyMap,
    load_landmarks,
    load_occupancy_map,
    packaged_map_dir,
    save_landmarks,
    save_occupancy_map,
)
from mobimanip.sim import SimClient
from mobimanip.sim.scenario import DEFAULT_SCENARIO, ScenarioError, load_scenario, parse_scenario
from mobimanip.sim.world import World, export_map_files, rasterize

LOBBY_DOC = yaml.safe_load(DEFAULT_SCENARIO.read_text())
LOBBY = load_scenario()


def _lobby_doc() -> dict:
    return copy.deepcopy(LOBBY_DOC)


@pytest.fixture(scope="module")
def lobby_world() -> Iterator[World]:
    sim = SimClient()
    yield World(sim, LOBBY)
    sim.close()


@contextlib.contextmanager
def _time_limit(seconds: float) -> Iterator[None]:
    """Raise TimeoutError in the main thread if the block runs longer than ``seconds``."""

    def alarm(signum, frame):
        raise TimeoutError(f"still running after {seconds} s")

    previous = signal.signal(signal.SIGALRM, alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, previous)


def _cell(occupancy: OccupancyMap, x: float, y: float) -> int:
    row, col = occupancy.world_to_cell(np.array([x, y]))
    return int(occupancy.grid[row, col])


# ------------------------------------------------------------------------------------------ map files
def test_packaged_map_files_are_reproducible(tmp_path):
    written = export_map_files(load_scenario(), tmp_path)
    assert written == tmp_path
    packaged = packaged_map_dir("paper_lobby")
    for name in ("map.yaml", "map.pgm", "reflectors.yaml"):
        assert (tmp_path / name).read_bytes() == (packaged / name).read_bytes(), name


def test_packaged_map_contents():
    occupancy = load_occupancy_map(packaged_map_dir() / "map.yaml")
    assert occupancy.resolution == 0.05
    # Walls span x in [-14, 12], y in [0, 10]; 1 m of margin on every side.
    assert occupancy.origin == (-15.0, -1.0, 0.0)
    assert occupancy.shape == (round(12 / 0.05), round(28 / 0.05))
    assert set(np.unique(occupancy.grid)) == {FREE, OCCUPIED, UNKNOWN}
    # Every point of every wall centre line lies in an occupied cell.
    for x0, y0, x1, y1 in LOBBY.wall_segments:
        for s in np.linspace(0.0, 1.0, 101):
            assert _cell(occupancy, x0 + s * (x1 - x0), y0 + s * (y1 - y0)) == OCCUPIED, (x0, y0, x1, y1, s)
    # All obstacles (each taller than the 0.30 m scan plane), the desk and the posts are occupied.
    for box in (*LOBBY.obstacles, LOBBY.desk):
        assert _cell(occupancy, *box.center) == OCCUPIED, box.name
    for x, y in LOBBY.reflector_positions:
        assert _cell(occupancy, x, y) == OCCUPIED
    # The whole work area is free, and so are the lobby and the corridor that the robot could see.
    xs, ys = occupancy.cell_centers()
    low, high = LOBBY.work_area.low, LOBBY.work_area.high
    inside = (xs >= low[0]) & (xs <= high[0]) & (ys >= low[1]) & (ys <= high[1])
    assert inside.sum() == 40 * 60 and np.all(occupancy.grid[inside] == FREE)
    for x, y in ((7.6, 4.0), (3.8, 5.0), (-7.0, 5.0), (-13.5, 5.0), (11.0, 9.5)):
        assert _cell(occupancy, x, y) == FREE, (x, y)
    # Outside the building: unknown.
    for x, y in ((6.0, -0.5), (-7.0, 8.0), (-7.0, 2.0), (12.5, 5.0), (-14.5, 5.0), (5.0, 10.6)):
        assert _cell(occupancy, x, y) == UNKNOWN, (x, y)


def test_map_image_rows_run_north_to_south(tmp_path):
    grid = np.full((4, 6), FREE, np.int8)
    grid[1, 4] = OCCUPIED  # the cell of (x, y) = (1 + 4.5 * 0.5, 2 + 1.5 * 0.5) = (3.25, 2.75)
    grid[0, :2] = UNKNOWN  # the south-west corner
    path = save_occupancy_map(OccupancyMap(grid, 0.5, (1.0, 2.0, 0.0)), tmp_path, name="tiny")
    assert path == tmp_path / "tiny.yaml"
    meta = yaml.safe_load(path.read_text())
    assert meta["image"] == "tiny.pgm" and meta["resolution"] == 0.5 and meta["origin"] == [1.0, 2.0, 0.0]
    assert meta["mode"] == "trinary" and meta["negate"] == 0
    data = (tmp_path / "tiny.pgm").read_bytes()
    header = b"P5\n6 4\n255\n"
    assert data.startswith(header) and len(data) == len(header) + 24
    image = np.frombuffer(data[len(header):], np.uint8).reshape(4, 6)
    expected = np.full((4, 6), 254, np.uint8)
    expected[4 - 1 - 1, 4] = 0  # grid row 1 from the south is image row 2 from the north
    expected[3, :2] = 205  # the south edge is the last image row
    np.testing.assert_array_equal(image, expected)
    loaded = load_occupancy_map(path)
    np.testing.assert_array_equal(loaded.grid, grid)
    assert loaded.resolution == 0.5 and loaded.origin == (1.0, 2.0, 0.0)
    assert tuple(loaded.world_to_cell(np.array([3.25, 2.75]))) == (1, 4)
    assert _cell(loaded, 3.25, 2.75) == OCCUPIED and _cell(loaded, 3.25, 3.25) == FREE


def test_map_yaml_thresholds_and_negate_are_applied(tmp_path):
    values = np.array([[0, 50, 100, 160, 205, 210, 250, 254]], np.uint8)
    (tmp_path / "m.pgm").write_bytes(b"P5\n# a comment\n8 1\n255\n" + values.tobytes())
    (tmp_path / "m.yaml").write_text("image: m.pgm\nresolution: 0.1\norigin: [0.0, 0.0, 0.0]\n"
                                     "occupied_thresh: 0.65\nfree_thresh: 0.196\n")
    # map_server: p = (255 - value) / 255; occupied if p > 0.65, free if p < 0.196.
    p = (255.0 - values[0]) / 255.0
    expected = np.where(p > 0.65, OCCUPIED, np.where(p < 0.196, FREE, UNKNOWN))
    np.testing.assert_array_equal(load_occupancy_map(tmp_path / "m.yaml").grid[0], expected)
    (tmp_path / "m.yaml").write_text("image: m.pgm\nresolution: 0.1\norigin: [0.0, 0.0, 0.0]\nnegate: 1\n")
    p = values[0] / 255.0
    expected = np.where(p > 0.65, OCCUPIED, np.where(p < 0.196, FREE, UNKNOWN))
    np.testing.assert_array_equal(load_occupancy_map(tmp_path / "m.yaml").grid[0], expected)


def test_load_occupancy_map_missing_files_name_the_path(tmp_path):
    missing = tmp_path / "nowhere" / "map.yaml"
    with pytest.raises(FileNotFoundError, match=str(missing)):
        load_occupancy_map(missing)
    (tmp_path / "map.yaml").write_text("image: gone.pgm\nresolution: 0.05\norigin: [0.0, 0.0, 0.0]\n")
    with pytest.raises(FileNotFoundError, match=str(tmp_path / "gone.pgm")):
        load_occupancy_map(tmp_path / "map.yaml")


@pytest.mark.parametrize(
    ("meta", "key"),
    [
        ("resolution: 0.05\norigin: [0, 0, 0]\n", "image"),
        ("image: m.pgm\norigin: [0, 0, 0]\n", "resolution"),
        ("image: m.pgm\nresolution: 0.05\norigin: [0, 0]\n", "origin"),
        ("image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0.5]\n", "yaw"),
        ("image: m.pgm\nresolution: -0.05\norigin: [0, 0, 0]\n", "resolution"),
    ],
)
def test_load_occupancy_map_rejects_bad_metadata(tmp_path, meta, key):
    (tmp_path / "m.pgm").write_bytes(b"P5\n2 2\n255\n" + bytes([254] * 4))
    (tmp_path / "m.yaml").write_text(meta)
    with pytest.raises(ValueError, match=key):
        load_occupancy_map(tmp_path / "m.yaml")


@pytest.mark.parametrize(
    "pgm",
    [
        b"",
        b"P5\n4 4\n",
        b"P5\n4 4\n255\n" + bytes(3),  # complete header, 3 of 16 pixels
        b"P2\n2 2\n255\n254 254 254 254\n",  # ASCII PGM
    ],
    ids=["empty", "no-maxval", "short-data", "ascii"],
)
def test_load_occupancy_map_rejects_a_broken_image(tmp_path, pgm):
    (tmp_path / "m.pgm").write_bytes(pgm)
    (tmp_path / "m.yaml").write_text("image: m.pgm\nresolution: 0.05\norigin: [0.0, 0.0, 0.0]\n")
    with _time_limit(1.0), pytest.raises(ValueError):
        load_occupancy_map(tmp_path / "m.yaml")


# ------------------------------------------------------------------------------------- landmark files
def test_packaged_landmarks_are_the_scenario_reflectors():
    landmarks = load_landmarks(packaged_map_dir("paper_lobby") / "reflectors.yaml")
    np.testing.assert_array_equal(landmarks.ids, np.arange(9))
    np.testing.assert_array_equal(landmarks.positions, np.array(LOBBY.reflector_positions))
    assert landmarks.radius == LOBBY.reflector_radius == 0.04


def test_landmarks_round_trip(tmp_path):
    positions = np.array([[1.25, -2.5], [3.0, 4.123456], [-7.5, 0.0], [0.1, 0.2]])
    path = save_landmarks(Landmarks(np.array([4, 2, 9, 0]), positions, 0.05), tmp_path / "sub" / "r.yaml")
    loaded = load_landmarks(path)
    np.testing.assert_array_equal(loaded.ids, [4, 2, 9, 0])
    np.testing.assert_array_equal(loaded.positions, positions)
    assert loaded.radius == 0.05


def _write_reflectors(path: Path, entries) -> Path:
    path.write_text(yaml.safe_dump({"frame": "map", "radius": 0.04, "reflectors": entries}))
    return path


def _entries(n: int) -> list[dict]:
    return [{"id": k, "x": float(k), "y": 2.0 * k} for k in range(n)]


def test_load_landmarks_needs_three_reflectors(tmp_path):
    path = _write_reflectors(tmp_path / "r.yaml", _entries(2))
    with pytest.raises(ValueError, match="at least 3"):
        load_landmarks(path)
    assert len(load_landmarks(_write_reflectors(path, _entries(3))).ids) == 3


def test_load_landmarks_names_duplicate_ids(tmp_path):
    entries = _entries(6)
    entries[3]["id"] = 1
    entries[5]["id"] = 4
    with pytest.raises(ValueError, match=r"duplicate reflector ids \[1, 4\]"):
        load_landmarks(_write_reflectors(tmp_path / "r.yaml", entries))


@pytest.mark.parametrize(
    "mutate",
    [
        lambda e: e[1].pop("y"),
        lambda e: e[1].pop("id"),
        lambda e: e.__setitem__(1, [1.0, 2.0]),
        lambda e: e[1].__setitem__("x", "east"),
        lambda e: e[1].__setitem__("x", None),
        lambda e: e[1].__setitem__("y", [1.0, 2.0]),
    ],
    ids=["missing-y", "missing-id", "not-a-mapping", "x-not-a-number", "x-null", "y-a-list"],
)
def test_load_landmarks_rejects_malformed_entries(tmp_path, mutate):
    entries = _entries(4)
    mutate(entries)
    with pytest.raises(ValueError):
        load_landmarks(_write_reflectors(tmp_path / "r.yaml", entries))


@pytest.mark.parametrize("text", ["[1, 2, 3]\n", "reflectors: 5\n", "frame: map\n"])
def test_load_landmarks_rejects_a_file_without_a_reflector_list(tmp_path, text):
    (tmp_path / "r.yaml").write_text(text)
    with pytest.raises(ValueError, match="reflectors"):
        load_landmarks(tmp_path / "r.yaml")


def test_load_landmarks_missing_file_names_the_path(tmp_path):
    missing = tmp_path / "none" / "reflectors.yaml"
    with pytest.raises(FileNotFoundError, match=str(missing)):
        load_landmarks(missing)


# ------------------------------------------------------------------------------------------ scenarios
def test_default_scenario():
    assert DEFAULT_SCENARIO.is_file()
    assert LOBBY.name == "paper_lobby" and LOBBY.source == str(DEFAULT_SCENARIO)
    assert len(LOBBY.reflector_positions) == 9 and len(LOBBY.wall_segments) == 8
    assert LOBBY.reflector_radius == 0.04 and LOBBY.reflector_height == 1.2
    assert LOBBY.desk.size == (0.6, 1.2, 0.35) and len(LOBBY.objects) == 7
    # Wall boxes are lengthened by the thickness so that corners close.
    wall = LOBBY.walls[1]  # [12, 0] -> [12, 10]
    assert wall.center == (12.0, 5.0) and wall.size == (10.15, 0.15, 2.5)
    assert wall.yaw == pytest.approx(math.pi / 2, abs=1e-15)


def _set(path: str, value) -> Callable[[dict], None]:
    """A mutation that sets the value at a dotted key path like ``objects[3].color``."""

    def mutate(doc: dict) -> None:
        *parents, last = path.replace("[", ".").replace("]", "").split(".")
        node = doc
        for key in parents:
            node = node[int(key)] if isinstance(node, list) else node[key]
        if isinstance(node, list):
            node[int(last)] = value
        else:
            node[last] = value

    return mutate


def _delete(path: str) -> Callable[[dict], None]:
    def mutate(doc: dict) -> None:
        *parents, last = path.split(".")
        node = doc
        for key in parents:
            node = node[key]
        del node[last]

    return mutate


SCENARIO_ERRORS = [
    ("missing-top", _delete("desk"), r": missing key 'desk'"),
    ("missing-nested", _delete("reflectors.radius"), r"reflectors: missing key 'radius'"),
    ("missing-region", _delete("work_area.size"), r"work_area: missing key 'size'"),
    ("unknown-top", _set("extra", 1), r"extra: unknown key"),
    ("unknown-nested", _set("walls.colour", 1), r"walls\.colour: unknown key"),
    ("unknown-obstacle", _set("obstacles[1].mass", 3.0), r"obstacles\[1\]\.mass: unknown key"),
    ("position-one-number", _set("reflectors.positions[2]", [1.0]), r"reflectors\.positions\[2\]: expected"),
    ("position-not-number", _set("reflectors.positions[4]", [1.0, "x"]), r"reflectors\.positions\[4\]\[1\]"),
    ("thickness-string", _set("walls.thickness", "thick"), r"walls\.thickness: expected a finite number"),
    ("thickness-bool", _set("walls.thickness", True), r"walls\.thickness: expected a finite number"),
    ("height-infinite", _set("walls.height", math.inf), r"walls\.height: expected a finite number"),
    ("segment-three", _set("walls.segments[3]", [0.0, 0.0, 1.0]), r"walls\.segments\[3\]"),
    ("segments-not-list", _set("walls.segments", {"a": 1}), r"walls\.segments: expected a list"),
    ("walls-not-mapping", _set("walls", [1, 2]), r"walls: expected a mapping"),
    ("height-zero", _set("walls.height", 0), r"walls\.height: expected a positive number"),
    ("obstacle-size", _set("obstacles[0].size[2]", -1.0), r"obstacles\[0\]\.size\[2\]: expected a positive"),
    ("desk-size", _set("desk.size[0]", 0.0), r"desk\.size\[0\]: expected a positive"),
    ("post-radius", _set("reflectors.radius", -0.04), r"reflectors\.radius: expected a positive"),
    ("region-size", _set("start_region.size[1]", 0.0), r"start_region\.size\[1\]: expected a positive"),
    ("object-mass", _set("objects[2].mass", 0.0), r"objects\[2\]\.mass: expected a positive"),
    ("desk-colour", _set("desk.color", [1.2, 0.0, 0.0, 1.0]), r"desk\.color: colour components"),
    ("object-colour", _set("objects[3].color", [0.5, 0.5, -0.1, 1.0]), r"objects\[3\]\.color: colour"),
    ("colour-rgb", _set("desk.color", [0.5, 0.5, 0.5]), r"desk\.color: expected a list of 4"),
    ("two-reflectors", _set("reflectors.positions", [[1.0, 1.0], [2.0, 2.0]]),
     r"reflectors\.positions: needs at least 3 reflectors, got 2"),
    ("object-shape", _set("objects[0].shape", "cone"), r"objects\[0\]\.shape: expected cylinder, sphere or box"),
    ("cylinder-radius", lambda doc: doc["objects"][0].pop("radius"), r"objects\[0\]: a cylinder needs key 'radius'"),
    ("object-names", _set("objects[1].name", "yida_bottle"), r"objects: names must be unique"),
    ("empty-mapping", lambda doc: doc.clear(), r"lobby\.yaml: missing key 'desk'"),
]


@pytest.mark.parametrize(("mutate", "message"), [c[1:] for c in SCENARIO_ERRORS],
                         ids=[c[0] for c in SCENARIO_ERRORS])
def test_malformed_scenario_names_the_key_path(mutate, message):
    doc = _lobby_doc()
    mutate(doc)
    with pytest.raises(ScenarioError, match=message) as info:
        parse_scenario(doc, source="lobby.yaml")
    assert str(info.value).startswith("lobby.yaml: ")


def test_scenario_that_is_not_a_mapping():
    with pytest.raises(ScenarioError, match="expected a mapping, got list"):
        parse_scenario([1, 2], source="x.yaml")


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (_set("objects[0].radius", -0.034), r"objects\[0\]\.radius"),
        (_set("objects[2].radius", 0.0), r"objects\[2\]\.radius"),
        (_set("objects[3].size[1]", -0.05), r"objects\[3\]\.size\[1\]"),
        (_set("objects[5].height", 0.0), r"objects\[5\]\.height"),
    ],
    ids=["cylinder-radius", "sphere-radius", "box-size", "cylinder-height"],
)
def test_malformed_object_dimensions_are_rejected(mutate, message):
    doc = _lobby_doc()
    mutate(doc)
    with pytest.raises(ScenarioError, match=message):
        parse_scenario(doc, source="lobby.yaml")


def test_duplicate_obstacle_names_are_a_scenario_error():
    doc = _lobby_doc()
    doc["obstacles"][1]["name"] = "pillar"
    with pytest.raises(ScenarioError, match="obstacles"):
        parse_scenario(doc, source="lobby.yaml")


def test_load_scenario_errors_name_the_file(tmp_path):
    missing = tmp_path / "missing.yaml"
    with pytest.raises(FileNotFoundError, match=str(missing)):
        load_scenario(missing)
    broken = tmp_path / "broken.yaml"
    broken.write_text("name: [unclosed\nwalls: {thickness: 0.1\n")
    with pytest.raises(ScenarioError, match=f"{broken}: not valid YAML"):
        load_scenario(broken)
    doc = _lobby_doc()
    doc["reflectors"]["positions"][2] = [1.0]
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(doc))
    with pytest.raises(ScenarioError, match=rf"{bad}: reflectors\.positions\[2\]: expected"):
        load_scenario(bad)
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    with pytest.raises(ScenarioError, match=f"{empty}: expected a mapping"):
        load_scenario(empty)
    good = tmp_path / "copy.yaml"
    good.write_text(DEFAULT_SCENARIO.read_text())
    assert load_scenario(good).reflector_positions == LOBBY.reflector_positions


# ---------------------------------------------------------------------------------------------- world
@pytest.mark.parametrize(
    ("points", "collides"),
    [
        ([[7.6, 4.0]], False),  # the work area's centre
        ([[3.8, 5.0], [-7.0, 5.0], [11.0, 9.0], [9.6, 3.2]], False),  # lobby, corridor, a corner, by the desk
        ([[6.0, 0.0]], True),  # on the south wall's centre line
        ([[6.0, 0.07]], True),  # inside the south wall, 5 mm from its face
        ([[6.0, 0.10]], False),  # 2.5 cm off the face
        ([[9.6, 4.0]], True),  # the desk
        ([[9.85, 4.55]], True),  # the desk, near its corner
        ([[5.83, 1.89]], True),  # reflector post 0
        ([[2.6, 8.6]], True),  # the pillar
        ([[3.0, 0.45]], True),  # the 0.45 m bench
        ([[6.0, -0.5]], True),  # outside the building, inside the map
        ([[100.0, 100.0]], True),  # outside the map
        ([[-20.0, 5.0]], True),
        ([[7.6, 4.0], [7.7, 4.0], [9.6, 4.0]], True),  # one bad point is enough
    ],
)
def test_footprint_collides(lobby_world, points, collides):
    assert lobby_world.footprint_collides(np.array(points, dtype=float)) is collides


def test_world_bodies_and_reflector_positions(lobby_world):
    sim = lobby_world.sim
    names = set(sim.bodies)
    assert {"floor", "walls", "desk", "desk_rays"} <= names
    assert {f"reflector_{k}" for k in range(9)} <= names
    assert {f"wall_{k}" for k in range(8)} <= names
    assert {o.name for o in LOBBY.obstacles} <= names and set(lobby_world.object_names) <= names
    np.testing.assert_array_equal(lobby_world.reflector_positions, np.array(LOBBY.reflector_positions))
    assert lobby_world.desk_top == 0.35
    # Objects stand on the desk: centre at desk top + half their standing height.
    for obj in LOBBY.objects:
        position, _ = sim.base_pose(obj.name)
        expected = (LOBBY.desk.center[0] + obj.offset[0], LOBBY.desk.center[1] + obj.offset[1],
                    0.35 + obj.standing_height / 2)
        np.testing.assert_allclose(position, expected, atol=1e-9)


def _with_low_obstacle() -> tuple:
    doc = _lobby_doc()
    doc["obstacles"].append({"name": "low_step", "center": [5.0, 5.0], "size": [0.4, 0.4, 0.20]})
    return parse_scenario(doc, source="test")


@pytest.mark.parametrize(
    ("height", "step", "bench", "posts"),
    [
        (0.30, FREE, OCCUPIED, OCCUPIED),  # the 0.20 m step is below the scan plane
        (None, OCCUPIED, OCCUPIED, OCCUPIED),  # every shape
        (0.10, OCCUPIED, OCCUPIED, OCCUPIED),
        (0.20, OCCUPIED, OCCUPIED, OCCUPIED),  # a shape whose top is at the height is seen
        (0.50, FREE, FREE, OCCUPIED),  # above the 0.45 m bench
        (1.50, FREE, FREE, FREE),  # above the 1.2 m posts; walls (2.5 m) still seen
    ],
)
def test_rasterize_keeps_only_shapes_that_reach_the_height(height, step, bench, posts):
    scenario = _with_low_obstacle()
    occupancy = rasterize(scenario, 0.05, height=height)
    assert _cell(occupancy, 5.0, 5.0) == step
    assert _cell(occupancy, 5.15, 4.85) == step  # inside the step, near its corner
    assert _cell(occupancy, 3.0, 0.45) == bench
    assert all(_cell(occupancy, x, y) == posts for x, y in scenario.reflector_positions)
    assert _cell(occupancy, 6.0, 0.0) == OCCUPIED and _cell(occupancy, 7.6, 4.0) == FREE
    assert _cell(occupancy, 5.25, 5.0) == FREE  # beside the step


def test_rasterize_box_footprint_to_the_cell():
    """A cell is occupied exactly when its centre lies inside a box, for a rotated box too."""
    doc = _lobby_doc()
    doc["obstacles"] = [{"name": "slab", "center": [5.0, 5.0], "size": [1.0, 0.4, 1.0], "yaw": 0.5}]
    scenario = parse_scenario(doc, source="test")
    resolution = 0.02
    occupancy = rasterize(scenario, resolution)
    xs, ys = occupancy.cell_centers()
    dx, dy = xs - 5.0, ys - 5.0
    c, s = math.cos(0.5), math.sin(0.5)
    u, v = c * dx + s * dy, -s * dx + c * dy
    region = (np.abs(dx) < 1.0) & (np.abs(dy) < 1.0)
    # Away from the boundary (1e-9 m of rounding) the occupancy is exactly the point-in-box test.
    margin = 1e-9
    inside = (np.abs(u) < 0.5 - margin) & (np.abs(v) < 0.2 - margin)
    outside = (np.abs(u) > 0.5 + margin) | (np.abs(v) > 0.2 + margin)
    assert np.all(occupancy.grid[region & inside] == OCCUPIED)
    assert np.all(occupancy.grid[region & outside] == FREE)
    assert (region & inside).sum() == pytest.approx(1.0 * 0.4 / resolution**2, rel=0.05)


def test_reflector_triangles_are_distinguishable():
    positions = np.array(LOBBY.reflector_positions)
    triangles = np.array([
        sorted(np.linalg.norm(positions[a] - positions[b]) for a, b in ((i, j), (j, k), (i, k)))
        for i, j, k in itertools.combinations(range(len(positions)), 3)
    ])
    assert len(triangles) == 84
    # Largest side-length difference between every pair of triangles: the closest pair must still differ.
    diff = np.abs(triangles[:, None, :] - triangles[None, :, :]).max(axis=-1)
    closest = diff[np.triu_indices(len(triangles), k=1)].min()
    assert closest > 0.3
    assert closest == pytest.approx(0.33, abs=0.005)  # the figure the scenario file quotes
