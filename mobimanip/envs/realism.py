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

#: The RealSense D435i's colour frame period at 30 frames per second (data sheet): a frame is exposed and read out
#: within one period before it is sent, s.
CAMERA_FRAME_S = 0.033

#: The shipped detector's inference per 160x120 frame (preprocessing, network, non-maximum suppression): the median
#: of `mobimanip detector eval` at one CPU thread on the development machine (docs/detector.md), s.
DETECTOR_INFERENCE_S = 0.0056

#: The wrist camera, its detector and its calibration in the paper's world (TrackGrasp): the learned detector on
#: the D435i's 4:3 colour stream (640x480 at a quarter of each side, the detector's input), its detections as late
#: as a frame period plus the detector's measured inference.
PAPER_ARM_PERCEPTION: dict[str, Any] = {
    "detector": "learned",
    "camera_size": (160, 120),
    "detection_latency": CAMERA_FRAME_S + DETECTOR_INFERENCE_S,
    "calibration_focal_std": 0.005,
    "calibration_principal_point_std": 2.0,
    "calibration_hand_eye_position_std": 0.002,
    "calibration_hand_eye_rotation_std": 0.005,
}

#: Not an imperfection: the desk's solver shortcuts (TrackGrasp's ``DeskPhysicsConfig``). They save more than half of
#: the physics of a step and change the seeded dynamics slightly, which is why v0 keeps them off (docs/realism.md).
V1_DESK_PHYSICS: dict[str, Any] = {"sleep_idle_objects": True, "parked_wheel_contacts": False,
                                   "rigid_parked_base": True}

#: What a mapping run drives with: the paper's base sensing in an empty building (no passers-by), scans handed over
#: at once (a mapping run is processed offline, from a recording, as Gmapping and Hector maps often are).
MAPPING_SENSING: dict[str, Any] = {**PAPER_BASE_SENSING, "lidar_latency": 0.0}

#: Each env family's presets by realism: ``"ideal"`` (v0) switches nothing on.
LOCALIZATION_REALISM: dict[str, dict[str, Any]] = {
    "ideal": {}, "paper": {**PAPER_BASE_SENSING, "map_source": "built", "num_people": 3}}
APPROACH_REALISM: dict[str, dict[str, Any]] = {"ideal": {}, "paper": {**PAPER_BASE_SENSING, "map_source": "built"}}
TRACK_GRASP_REALISM: dict[str, dict[str, Any]] = {"ideal": {}, "paper": {**PAPER_ARM_PERCEPTION, **V1_DESK_PHYSICS}}


def with_realism(presets: Mapping[str, Mapping[str, Any]], realism: str, kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """``kwargs`` over the preset of ``realism`` (what the caller names wins).

    Raises:
        ValueError: for a realism the family has no preset of.
    """
    if realism not in presets:
        raise ValueError(f"realism must be one of {list(presets)}, got {realism!r}")
    return {**presets[realism], **kwargs}


__all__ = ["APPROACH_REALISM", "CAMERA_FRAME_S", "DETECTOR_INFERENCE_S", "LOCALIZATION_REALISM", "MAPPING_SENSING",
           "PAPER_ARM_PERCEPTION",
           "PAPER_BASE_SENSING", "TRACK_GRASP_REALISM", "V1_DESK_PHYSICS", "with_realism"]
