"""Where the maps built by mapping runs live, and what their ``mapping.json`` says.

A built map (``mobimanip map``; :mod:`mobimanip.training.mapping`) is a directory with ``map.yaml`` + ``map.pgm``,
``reflectors.yaml`` and ``mapping.json``, for one scenario file and one mapping seed. The paper lobby's map of seed
0 ships with the package (``mobimanip/maps/paper_lobby/built_seed0``); others are built into the cache,
``$MOBIMANIP_CACHE/maps/<scenario name>-<key>`` (default ``~/.cache/mobimanip``), keyed by the scenario file's bytes,
the seed and :data:`MAPPING_VERSION`. It imports only the standard library and :mod:`mobimanip.maps.io`, so envs
and policies may read it.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

from mobimanip.maps.io import packaged_map_dir

#: Bumped whenever the mapping run's sensors, route or SLAM change (a built map of another version is not reused).
MAPPING_VERSION = 1

#: The files a built map directory holds.
BUILT_FILES = ("map.yaml", "map.pgm", "reflectors.yaml", "mapping.json")


def cache_root() -> Path:
    """The cache directory of built maps (``$MOBIMANIP_CACHE/maps``, default ``~/.cache/mobimanip/maps``)."""
    return Path(os.environ.get("MOBIMANIP_CACHE", Path.home() / ".cache" / "mobimanip")) / "maps"


def map_key(scenario_file: str | Path, seed: int) -> str:
    """The cache key of the map a mapping run of ``seed`` builds in the scenario file."""
    digest = hashlib.sha256(Path(scenario_file).read_bytes())
    digest.update(f"seed={int(seed)};version={MAPPING_VERSION}".encode())
    return digest.hexdigest()[:16]


def built_map_dir(scenario_file: str | Path, scenario_name: str, seed: int, packaged_default: Path | None = None
                  ) -> Path:
    """The directory of the built map of ``scenario_file`` and ``seed``: the packaged one for the default scenario
    (``packaged_default``, its file) at seed 0, else the cache's. It may not exist yet (:func:`require_built_map`)."""
    if packaged_default is not None and Path(scenario_file).resolve() == Path(packaged_default).resolve() \
            and seed == 0:
        return packaged_map_dir(scenario_name) / "built_seed0"
    return cache_root() / f"{scenario_name}-{map_key(scenario_file, seed)}"


@dataclass(frozen=True)
class BuiltMap:
    """A built map's directory and the frames its mapping run measured.

    Attributes:
        directory: holds :data:`BUILT_FILES`.
        world_to_map: ``(x, y, theta)``: world poses carried into the map frame (fitted to the whole run).
        work_area_to_map: the same, fitted to the run's poses around the work area: where a place taught there
            lies on the map.
        record: the whole ``mapping.json``.
    """

    directory: Path
    world_to_map: tuple[float, float, float]
    work_area_to_map: tuple[float, float, float]
    record: dict


def require_built_map(directory: Path, scenario_file: str | Path, seed: int) -> BuiltMap:
    """The built map in ``directory``.

    Raises:
        FileNotFoundError: naming the missing files and the command that builds them.
    """
    missing = [name for name in BUILT_FILES if not (Path(directory) / name).is_file()]
    if missing:
        raise FileNotFoundError(
            f"no built map for {scenario_file} (mapping seed {seed}) in {directory}: {', '.join(missing)} missing; "
            f"build it with: mobimanip map --scenario {scenario_file} --seed {seed}")
    record = json.loads((Path(directory) / "mapping.json").read_text())
    fits = record["world_to_map"]
    return BuiltMap(Path(directory), tuple(fits["global"]), tuple(fits["work_area"]), record)  # type: ignore[arg-type]


__all__ = ["BUILT_FILES", "MAPPING_VERSION", "BuiltMap", "built_map_dir", "cache_root", "map_key",
           "require_built_map"]
