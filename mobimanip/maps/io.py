"""Readers and writers for occupancy maps (ROS ``map_server`` YAML + PGM) and landmark files."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from mobimanip.yaml_files import read_yaml_mapping

#: Cell values of :attr:`OccupancyMap.grid` (ROS ``nav_msgs/OccupancyGrid`` convention).
FREE, OCCUPIED, UNKNOWN = 0, 100, -1

_PGM_FREE, _PGM_OCCUPIED, _PGM_UNKNOWN = 254, 0, 205


@dataclass(frozen=True)
class OccupancyMap:
    """A 2-D occupancy grid in the map frame.

    Attributes:
        grid: ``(rows, cols)`` int8 array; row 0 is the SOUTH edge (``y = origin[1]``), values
            :data:`FREE`, :data:`OCCUPIED` or :data:`UNKNOWN`.
        resolution: cell size in metres.
        origin: ``(x, y, yaw)`` of the lower-left corner of cell ``(0, 0)`` in the map frame
            (metres, radians); yaw must be 0.
    """

    grid: np.ndarray
    resolution: float
    origin: tuple[float, float, float]

    @property
    def shape(self) -> tuple[int, int]:
        return self.grid.shape  # type: ignore[return-value]

    def world_to_cell(self, xy: np.ndarray) -> np.ndarray:
        """Map-frame points ``(..., 2)`` in metres to integer ``(..., 2)`` cells ``(row, col)``."""
        xy = np.asarray(xy, dtype=float)
        col = np.floor((xy[..., 0] - self.origin[0]) / self.resolution).astype(int)
        row = np.floor((xy[..., 1] - self.origin[1]) / self.resolution).astype(int)
        return np.stack([row, col], axis=-1)

    def cell_centers(self) -> tuple[np.ndarray, np.ndarray]:
        """``(x, y)`` arrays of shape ``grid.shape``: the map-frame centre of every cell (metres)."""
        rows, cols = self.grid.shape
        xs = self.origin[0] + (np.arange(cols) + 0.5) * self.resolution
        ys = self.origin[1] + (np.arange(rows) + 0.5) * self.resolution
        return np.meshgrid(xs, ys)


@dataclass(frozen=True)
class Landmarks:
    """Laser-reflector landmarks: ``ids`` (n,) int and ``positions`` (n, 2) in the map frame, metres."""

    ids: np.ndarray
    positions: np.ndarray
    radius: float


def packaged_map_dir(scenario_name: str = "paper_lobby") -> Path:
    """Directory of the map files shipped with the package for a built-in scenario."""
    return Path(__file__).resolve().parent / scenario_name


def save_occupancy_map(occupancy: OccupancyMap, directory: str | Path, name: str = "map") -> Path:
    """Write ``<name>.yaml`` and ``<name>.pgm`` (binary P5, map_server's trinary mode) into ``directory``.

    Returns:
        The path of the YAML file.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    pixels = np.full(occupancy.grid.shape, _PGM_UNKNOWN, dtype=np.uint8)
    pixels[occupancy.grid == FREE] = _PGM_FREE
    pixels[occupancy.grid == OCCUPIED] = _PGM_OCCUPIED
    rows, cols = pixels.shape
    pgm = directory / f"{name}.pgm"
    # Image row 0 is the NORTH edge, so flip the south-first grid.
    pgm.write_bytes(f"P5\n{cols} {rows}\n255\n".encode() + np.flipud(pixels).tobytes())
    meta = {
        "image": pgm.name,
        "mode": "trinary",
        "resolution": float(occupancy.resolution),
        "origin": [float(v) for v in occupancy.origin],
        "negate": 0,
        "occupied_thresh": 0.65,
        "free_thresh": 0.196,
    }
    path = directory / f"{name}.yaml"
    path.write_text(yaml.safe_dump(meta, sort_keys=False))
    return path


def _read_pgm(path: Path) -> np.ndarray:
    data = path.read_bytes()
    tokens: list[bytes] = []
    pos = 0
    while len(tokens) < 4:  # magic, width, height, maxval; '#' comments allowed between them
        while pos < len(data) and data[pos : pos + 1].isspace():
            pos += 1
        if pos >= len(data):
            raise ValueError(f"{path}: truncated PGM header (expected magic, width, height, maxval)")
        if data[pos : pos + 1] == b"#":
            newline = data.find(b"\n", pos)
            pos = len(data) if newline < 0 else newline + 1
            continue
        end = pos
        while end < len(data) and not data[end : end + 1].isspace():
            end += 1
        tokens.append(data[pos:end])
        pos = end
    pos += 1  # the single whitespace byte after maxval
    if tokens[0] != b"P5" or tokens[3] != b"255":
        raise ValueError(f"{path}: expected a binary 8-bit PGM (P5, maxval 255), got {tokens[0]!r}/{tokens[3]!r}")
    try:
        cols, rows = int(tokens[1]), int(tokens[2])
    except ValueError as err:
        raise ValueError(f"{path}: PGM width/height are not integers: {tokens[1]!r} {tokens[2]!r}") from err
    if len(data) - pos < rows * cols:
        raise ValueError(f"{path}: PGM holds {len(data) - pos} bytes of pixels, expected {rows * cols}")
    pixels = np.frombuffer(data, dtype=np.uint8, count=rows * cols, offset=pos)
    return pixels.reshape(rows, cols)


def load_occupancy_map(yaml_path: str | Path) -> OccupancyMap:
    """Read a map_server ``map.yaml`` and its image (thresholds and ``negate`` as map_server applies them).

    Raises:
        FileNotFoundError: naming the missing YAML or image path.
        ValueError: naming the key that is missing or malformed.
    """
    yaml_path = Path(yaml_path)
    meta = read_yaml_mapping(yaml_path, "map", expected="a mapping with image, resolution, origin")
    for key in ("image", "resolution", "origin"):
        if key not in meta:
            raise ValueError(f"{yaml_path}: missing key {key!r}")
    image = yaml_path.parent / meta["image"]
    if not image.is_file():
        raise FileNotFoundError(f"map image not found: {image} (named by {yaml_path})")
    origin = meta["origin"]
    if not (isinstance(origin, list) and len(origin) == 3):
        raise ValueError(f"{yaml_path}: origin must be [x, y, yaw], got {origin!r}")
    if float(origin[2]) != 0.0:
        raise ValueError(f"{yaml_path}: only origin yaw 0 is supported, got {origin[2]!r}")
    resolution = float(meta["resolution"])
    if not resolution > 0:
        raise ValueError(f"{yaml_path}: resolution must be > 0, got {resolution!r}")
    pixels = np.flipud(_read_pgm(image)).astype(float)
    occ = pixels / 255.0 if meta.get("negate", 0) else (255.0 - pixels) / 255.0
    grid = np.full(pixels.shape, UNKNOWN, dtype=np.int8)
    grid[occ > float(meta.get("occupied_thresh", 0.65))] = OCCUPIED
    grid[occ < float(meta.get("free_thresh", 0.196))] = FREE
    return OccupancyMap(grid=grid, resolution=resolution, origin=(float(origin[0]), float(origin[1]), 0.0))


def save_landmarks(landmarks: Landmarks, path: str | Path) -> Path:
    """Write reflector landmarks as YAML: ``{frame: map, radius: r, reflectors: [{id, x, y}, ...]}``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    doc = {
        "frame": "map",
        "radius": float(landmarks.radius),
        "reflectors": [
            {"id": int(i), "x": round(float(p[0]), 6), "y": round(float(p[1]), 6)}
            for i, p in zip(landmarks.ids, landmarks.positions, strict=True)
        ],
    }
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def load_landmarks(path: str | Path) -> Landmarks:
    """Read a reflector landmark file written by :func:`save_landmarks`.

    Raises:
        FileNotFoundError: naming the path.
        ValueError: on a malformed entry, a duplicate id or fewer than three reflectors (trilateration
            and triangle matching need at least three).
    """
    path = Path(path)
    doc = read_yaml_mapping(path, "landmark", expected="a mapping with a 'reflectors' list")
    if not isinstance(doc.get("reflectors"), list):
        raise ValueError(f"{path}: expected a mapping with a 'reflectors' list")
    ids, positions = [], []
    for k, entry in enumerate(doc["reflectors"]):
        if not (isinstance(entry, dict) and {"id", "x", "y"} <= entry.keys()):
            raise ValueError(f"{path}: reflectors[{k}] must have keys id, x, y; got {entry!r}")
        try:
            ids.append(int(entry["id"]))
            positions.append((float(entry["x"]), float(entry["y"])))
        except (TypeError, ValueError) as err:
            raise ValueError(f"{path}: reflectors[{k}] needs an integer id and numeric x, y; got {entry!r}") from err
        if not all(np.isfinite(positions[-1])):
            raise ValueError(f"{path}: reflectors[{k}] position is not finite: {entry!r}")
    if len(set(ids)) != len(ids):
        dup = sorted({i for i in ids if ids.count(i) > 1})
        raise ValueError(f"{path}: duplicate reflector ids {dup}")
    if len(ids) < 3:
        raise ValueError(f"{path}: needs at least 3 reflectors, found {len(ids)}")
    return Landmarks(
        ids=np.asarray(ids, dtype=int),
        positions=np.asarray(positions, dtype=float),
        radius=float(doc.get("radius", 0.0)),
    )
