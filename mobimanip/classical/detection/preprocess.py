"""Dark-light preprocessing before detection (the paper, Sec. 4.3.2): histogram equalisation, edge enhancement and
mean filtering, each switchable.

The paper equalises dark frames' histograms to raise their contrast, enhances edges so that the object outlines
survive, and mean-filters the noise that equalisation amplifies. Here each step is one field of
:class:`Preprocessing`; frames are RGB ``uint8`` arrays ``(h, w, 3)``. The steps run only on frames whose mean
grey level is below ``dark_below`` (the paper preprocesses dark frames only; a well-lit frame equalised looks
unlike the frames a detector is trained on), so one detector serves every light.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import cv2
import numpy as np

EQUALISATIONS = ("none", "hist", "clahe")


@dataclass(frozen=True)
class Preprocessing:
    """Which dark-light steps run, in the paper's order: equalise, enhance edges, mean-filter.

    Attributes:
        equalise: ``"none"``, ``"hist"`` (global histogram equalisation of the luma) or ``"clahe"``
            (contrast-limited adaptive equalisation, 4x4 tiles, clip limit ``clahe_clip``).
        clahe_clip: CLAHE's clip limit (OpenCV's unit: multiples of the mean histogram bin).
        edge_gain: weight of the Laplacian edge image subtracted from the luma (0: no edge enhancement).
        mean_kernel: side (px) of the box (mean) filter; 1 or 0: none.
        dark_below: mean grey level (0-255) under which a frame counts as dark and is preprocessed;
            256 preprocesses every frame.
    """

    equalise: str = "clahe"
    clahe_clip: float = 2.0
    edge_gain: float = 0.3
    mean_kernel: int = 3
    dark_below: float = 60.0

    def __post_init__(self) -> None:
        if self.equalise not in EQUALISATIONS:
            raise ValueError(f"Preprocessing.equalise must be one of {EQUALISATIONS}, got {self.equalise!r}")
        if not self.clahe_clip > 0:
            raise ValueError(f"Preprocessing.clahe_clip must be positive, got {self.clahe_clip!r}")
        if not self.edge_gain >= 0:
            raise ValueError(f"Preprocessing.edge_gain must be >= 0, got {self.edge_gain!r}")
        if self.mean_kernel < 0:
            raise ValueError(f"Preprocessing.mean_kernel must be >= 0 px, got {self.mean_kernel!r}")

    @property
    def active(self) -> bool:
        """Whether any step runs at all."""
        return self.equalise != "none" or self.edge_gain > 0 or self.mean_kernel > 1

    def is_dark(self, rgb: np.ndarray) -> bool:
        return float(rgb.mean()) < self.dark_below

    def __call__(self, rgb: np.ndarray) -> np.ndarray:
        """The preprocessed frame (a new array), or ``rgb`` itself when it is not dark or no step is on."""
        if not self.active or not self.is_dark(rgb):
            return rgb
        ycrcb = cv2.cvtColor(rgb, cv2.COLOR_RGB2YCrCb)
        luma = ycrcb[..., 0]
        if self.equalise == "hist":
            luma = cv2.equalizeHist(luma)
        elif self.equalise == "clahe":
            luma = cv2.createCLAHE(clipLimit=self.clahe_clip, tileGridSize=(4, 4)).apply(luma)
        if self.edge_gain > 0:
            edges = cv2.Laplacian(luma, cv2.CV_32F, ksize=3)
            luma = np.clip(luma.astype(np.float32) - self.edge_gain * edges, 0, 255).astype(np.uint8)
        ycrcb[..., 0] = luma
        out = cv2.cvtColor(ycrcb, cv2.COLOR_YCrCb2RGB)
        if self.mean_kernel > 1:
            out = cv2.blur(out, (self.mean_kernel, self.mean_kernel))
        return out

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, doc: dict[str, Any]) -> Preprocessing:
        return cls(**doc)


#: No preprocessing at all (the ablation).
RAW = Preprocessing(equalise="none", edge_gain=0.0, mean_kernel=0)

#: The named presets ``--preprocess`` takes.
PRESETS = {"paper": Preprocessing(), "raw": RAW,
           "equalise-only": Preprocessing(edge_gain=0.0, mean_kernel=0)}
