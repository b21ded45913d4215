"""The realism presets: what ``realism="paper"`` (the ``-v1`` worlds) switches on, per env family.

Each entry is an env keyword of the family's table; ``docs/realism.md`` gives every value's source. ``"ideal"`` (the
``-v0`` worlds) is the configs' defaults: nothing switched on.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

#: The NAV350-based base's sensors and drive in the paper's world (Localization, Approach, the mapping run).
PAPER_BASE_SENSING: dict[str, Any] = {
    "reflector_model": "beams",
    "reflector_spurious": True,
    "lidar_motion_distortion": True,
    "lidar_latency": 0.125,
    "odometry_rate": 50.0,
    "base_model": "wheels",
}

#: The wrist camera, its detector and its calibration in the paper's world (TrackGrasp).
PAPER_ARM_PERCEPTION: dict[str, Any] = {
    "detection_latency": 0.055,
    "calibration_focal_std": 0.005,
    "calibration_principal_point_std": 2.0,
    "calibration_hand_eye_position_std": 0.002,
    "calibration_hand_eye_rotation_std": 0.005,
}

#: What a mapping run drives with: the paper's base sensing in an empty building (no passers-by), scans handed over
#: at once (a mapping run is processed offline, from a recording, as Gmapping and Hector maps often are).
MAPPING_SENSING: dict[str, Any] = {**PAPER_BASE_SENSING, "lidar_latency": 0.0}

#: Each env family's presets by realism: ``"ideal"`` (v0) switches nothing on.
LOCALIZATION_REALISM: dict[str, dict[str, Any]] = {
    "ideal": {}, "paper": {**PAPER_BASE_SENSING, "map_source": "built", "num_people": 3}}
APPROACH_REALISM: dict[str, dict[str, Any]] = {"ideal": {}, "paper": {**PAPER_BASE_SENSING, "map_source": "built"}}
TRACK_GRASP_REALISM: dict[str, dict[str, Any]] = {"ideal": {}, "paper": dict(PAPER_ARM_PERCEPTION)}


def with_realism(presets: Mapping[str, Mapping[str, Any]], realism: str, kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """``kwargs`` over the preset of ``realism`` (what the caller names wins).

    Raises:
        ValueError: for a realism the family has no preset of.
    """
    if realism not in presets:
        raise ValueError(f"realism must be one of {list(presets)}, got {realism!r}")
    return {**presets[realism], **kwargs}


__all__ = ["APPROACH_REALISM", "LOCALIZATION_REALISM", "MAPPING_SENSING", "PAPER_ARM_PERCEPTION",
           "PAPER_BASE_SENSING", "TRACK_GRASP_REALISM", "with_realism"]
