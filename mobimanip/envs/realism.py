"""The realism presets: what ``realism="paper"`` (the ``-v1`` worlds) switches on, per env family.

Each entry is an env keyword of the family's table; ``docs/realism.md`` gives every value's source. ``"ideal"`` (the
``-v0`` worlds) is the configs' defaults: nothing switched on.
"""

from __future__ import annotations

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


__all__ = ["MAPPING_SENSING", "PAPER_ARM_PERCEPTION", "PAPER_BASE_SENSING"]
