"""Map files in the ROS ``map_server`` format and reflector landmark files.

The directory ``mobimanip/maps/<scenario>/`` holds what a real robot would load: ``map.yaml`` +
``map.pgm`` (occupancy grid) and ``reflectors.yaml`` (laser-reflector landmarks). The simulator writes
them (:mod:`mobimanip.sim.world`); policies read them (:func:`load_occupancy_map`, :func:`load_landmarks`).
This module is pure numpy + PyYAML so both sides can use it.
"""

from mobimanip.maps.io import (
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

__all__ = [
    "FREE",
    "OCCUPIED",
    "UNKNOWN",
    "Landmarks",
    "OccupancyMap",
    "load_landmarks",
    "load_occupancy_map",
    "packaged_map_dir",
    "save_landmarks",
    "save_occupancy_map",
]
