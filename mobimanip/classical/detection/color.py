"""The classical baseline to beat: a colour and contour detector that knows each object's colour.

Each pixel's chromaticity ``(r, g, b) / (r + g + b)`` (independent of the light's intensity, to first order) is
compared with each object's colour from the scenario; the pixels within ``threshold`` of a colour, opened by a
3x3 kernel, make that object's mask, and each outer contour of at least ``min_pixels`` px is one detection, its
box the contour's bounding rectangle and its score how close the pixels' colour is (1 at the colour itself).
Very dark pixels (grey level under ``min_brightness``) carry no colour and are left out. It cannot tell two
objects of one chromaticity apart (the white cup and the pale blue bottle, nearly) and takes a desk of the
object's colour for the object: the gap a learned detector closes.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import cv2
import numpy as np

from mobimanip.classical.detection.output import Detection


def chromaticity(rgb: np.ndarray) -> np.ndarray:
    """``(..., 3)`` RGB to chromaticity (sums to 1; black gives a third each)."""
    rgb = np.asarray(rgb, np.float32)
    total = rgb.sum(-1, keepdims=True)
    return np.where(total > 0, rgb / np.maximum(total, 1e-6), 1.0 / 3.0)


class ColorContourDetector:
    """``detector(rgb)``: the list of :class:`Detection` (best first) by colour thresholds and contours.

    Args:
        colors: object name to its RGB colour in [0, 1] (the scenario's ``color``).
        threshold: largest chromaticity distance (Euclidean) of a pixel of the object.
        min_pixels: smallest contour area, px.
        min_brightness: darkest grey level (0-255) whose colour is trusted.
    """

    def __init__(self, colors: Mapping[str, Sequence[float]], threshold: float = 0.045, min_pixels: int = 12,
                 min_brightness: float = 20.0) -> None:
        if not colors:
            raise ValueError("ColorContourDetector needs at least one object colour")
        self.classes = tuple(colors)
        self.targets = chromaticity(np.array([list(c)[:3] for c in colors.values()], np.float32))
        self.threshold, self.min_pixels, self.min_brightness = float(threshold), int(min_pixels), float(min_brightness)

    @classmethod
    def for_scenario(cls, scenario: object, **kwargs: float) -> ColorContourDetector:
        return cls({o.name: o.color for o in scenario.objects}, **kwargs)

    def __call__(self, rgb: np.ndarray) -> list[Detection]:
        rgb = np.ascontiguousarray(rgb[..., :3])
        chroma = chromaticity(rgb)
        bright = rgb.astype(np.float32).mean(-1) >= self.min_brightness
        distances = np.linalg.norm(chroma[:, :, None, :] - self.targets[None, None], axis=-1)  # (h, w, classes)
        nearest = distances.argmin(-1)
        kernel = np.ones((3, 3), np.uint8)
        out = []
        for k, name in enumerate(self.classes):
            mask = ((nearest == k) & (distances[..., k] < self.threshold) & bright).astype(np.uint8)
            mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, kernel)
            contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
            for contour in contours:
                if cv2.contourArea(contour) < self.min_pixels:
                    continue
                x, y, w, h = cv2.boundingRect(contour)
                inside = mask[y:y + h, x:x + w].astype(bool)
                score = 1.0 - float(distances[y:y + h, x:x + w, k][inside].mean()) / self.threshold
                out.append(Detection(name, float(np.clip(score, 0.0, 1.0)), (float(x), float(y), float(x + w),
                                                                             float(y + h))))
        return sorted(out, key=lambda d: -d.score)
