"""What a detector reports (the paper, Sec. 3.2.1 and Fig. 12), in plain numpy: the list of detected objects with
class, score and box, the grasp edge of each box, and TrackGrasp's ``detection`` observation made from them with
the depth image. No torch here: the envs import it whatever their detector.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Detection:
    """One detected object.

    Attributes:
        name: object class.
        score: class probability, in [0, 1].
        box: ``(x0, y0, x1, y1)`` px of the frame it was detected in (x right, y down).
    """

    name: str
    score: float
    box: tuple[float, float, float, float]

    @property
    def centre(self) -> tuple[float, float]:
        """The box centre, px: the paper's object centre (Sec. 3.2.1)."""
        x0, y0, x1, y1 = self.box
        return (x0 + x1) / 2, (y0 + y1) / 2

    def grasp_edge(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """The graspable edge, the box's longest side (Sec. 3.2.1): its two end points, px.

        For a box wider than tall it is the bottom side, else the left side (the two long sides are parallel;
        the gripper closes across them, so either names the same grasp direction).
        """
        x0, y0, x1, y1 = self.box
        if x1 - x0 >= y1 - y0:
            return (x0, y1), (x1, y1)
        return (x0, y0), (x0, y1)

    def grasp_angle(self) -> float:
        """Angle of the graspable edge in the image, rad from the image's x axis (0 or pi / 2)."""
        (u0, v0), (u1, v1) = self.grasp_edge()
        return math.atan2(v1 - v0, u1 - u0)


def depth_at_box(depth: np.ndarray, box: tuple[float, float, float, float], quantile: float = 0.2) -> float:
    """Distance (m) to the object in ``box``, from the depth image alone (no mask).

    The depth values of the central third of the box are taken and their ``quantile`` returned: the object
    stands out of the desk towards the camera, so its pixels are the nearer ones, and a low quantile stays on
    the object when the box also holds desk around a thin or diagonal object. NaN when the box is empty.
    """
    x0, y0, x1, y1 = box
    u, v, w, h = (x0 + x1) / 2, (y0 + y1) / 2, x1 - x0, y1 - y0
    rows = slice(max(0, int(v - h / 6)), max(0, math.ceil(v + h / 6)))
    cols = slice(max(0, int(u - w / 6)), max(0, math.ceil(u + w / 6)))
    patch = depth[rows, cols]
    patch = patch[np.isfinite(patch) & (patch > 0)]
    return float(np.quantile(patch, quantile)) if patch.size else float("nan")


def detection_vector(detections: list[Detection], target: str, depth: np.ndarray) -> np.ndarray:
    """TrackGrasp's ``detection`` observation ``[u, v, w, h, depth, valid]`` for ``target``: its best-scoring
    detection's box centre and size (px), the depth at the box (:func:`depth_at_box`, m) and 1; zeros when the
    target was not detected."""
    out = np.zeros(6)
    for d in detections:  # best first
        if d.name == target:
            distance = depth_at_box(depth, d.box)
            if math.isfinite(distance):
                x0, y0, x1, y1 = d.box
                out[:] = ((x0 + x1) / 2, (y0 + y1) / 2, x1 - x0, y1 - y0, distance, 1.0)
            break
    return out


def draw_detections(rgb: np.ndarray, detections: list[Detection], scale: int = 3) -> np.ndarray:
    """The frame enlarged ``scale`` times with each detection's box, class and score and its grasp edge (thick)
    drawn in, as in the paper's Fig. 12 (RGB uint8)."""
    import cv2

    image = cv2.resize(np.ascontiguousarray(rgb[..., :3]), None, fx=scale, fy=scale,
                       interpolation=cv2.INTER_NEAREST)
    for d in detections:
        x0, y0, x1, y1 = (round(v * scale) for v in d.box)
        cv2.rectangle(image, (x0, y0), (x1, y1), (0, 255, 0), 1)
        (u0, v0), (u1, v1) = d.grasp_edge()
        cv2.line(image, (int(u0 * scale), int(v0 * scale)), (int(u1 * scale), int(v1 * scale)), (255, 64, 0), 2)
        cv2.putText(image, f"{d.name} {d.score:.2f}", (x0, max(10, y0 - 3)), cv2.FONT_HERSHEY_SIMPLEX, 0.35,
                    (255, 255, 0), 1, cv2.LINE_AA)
    return image
