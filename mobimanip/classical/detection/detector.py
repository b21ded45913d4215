"""The learned detector at run time: a trained :class:`~mobimanip.classical.detection.model.SSD` with its
preprocessing, loaded from a weights file, turning an RGB frame into the list of detected objects (Fig. 12).

A weights file (``detector.pt``) is a ``torch.save`` dictionary: ``format`` (:data:`WEIGHTS_FORMAT`), ``spec``
(:meth:`DetectorSpec.to_dict`), ``preprocessing`` (:meth:`Preprocessing.to_dict`), ``state_dict`` (float16 to keep
the shipped file small; inference runs in float32) and ``training`` (how it was made). The package ships one,
:data:`SHIPPED_WEIGHTS`, which :func:`load_detector` loads by default.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch

from mobimanip.classical.detection.model import SSD, DetectorSpec
from mobimanip.classical.detection.output import Detection
from mobimanip.classical.detection.preprocess import Preprocessing

WEIGHTS_FORMAT = "mobimanip-ssd-1"

#: The score threshold and the detections per frame that mAP is measured with (SSD's evaluation: 0.01 and 200;
#: COCO counts at most 100 per image).
EVAL_SCORE_THRESHOLD, EVAL_MAX_DETECTIONS = 0.01, 100

_MODELS = Path(__file__).resolve().parents[2] / "policies" / "models"

#: The weights the package ships, by name (trained on ``mobimanip detector dataset --seed 0``, docs/detector.md):
#: the full network and its NetAdapt-pruned version (45 % of the parameters).
SHIPPED = {"detector-ssd": _MODELS / "detector-ssd" / "detector.pt",
           "detector-ssd-pruned": _MODELS / "detector-ssd-pruned" / "detector.pt"}

#: The weights loaded by default.
SHIPPED_WEIGHTS = SHIPPED["detector-ssd"]


class Detector:
    """A trained SSD with its preprocessing: ``detector(rgb)`` is the list of :class:`Detection`, best first.

    Frames of another size than the network's input are scaled to fit it, keeping their aspect ratio (the rest is
    padded, black, at the right or the bottom: a 128x128 frame becomes 120x120 in a 160x120 input), and the boxes
    are mapped back, so that they are always in the frame's own pixels. Inference runs in float32 on the CPU, in
    the calling thread's torch thread pool (``torch.set_num_threads``).
    """

    def __init__(self, model: SSD, preprocessing: Preprocessing, training: dict[str, Any] | None = None,
                 score_threshold: float | None = None, max_detections: int | None = None) -> None:
        self.model = model.eval()
        self.spec: DetectorSpec = model.spec
        self.preprocessing = preprocessing
        self.training = dict(training or {})
        #: Overrides of the spec's operating point (``None``: the spec's).
        self.score_threshold, self.max_detections = score_threshold, max_detections

    def for_evaluation(self) -> Detector:
        """The same detector reporting every box down to :data:`EVAL_SCORE_THRESHOLD`, up to
        :data:`EVAL_MAX_DETECTIONS` per frame: mAP integrates the whole precision-recall curve, so a detector is
        scored below its operating threshold, as SSD's and COCO's evaluations do."""
        return Detector(self.model, self.preprocessing, self.training, EVAL_SCORE_THRESHOLD, EVAL_MAX_DETECTIONS)

    @property
    def classes(self) -> tuple[str, ...]:
        return self.spec.classes

    def input_scale(self, frame_shape: tuple[int, ...]) -> float:
        """Input pixels per frame pixel for a frame of ``frame_shape`` ``(h, w, ...)`` (see the class docstring)."""
        width, height = self.spec.image_size
        return min(width / frame_shape[1], height / frame_shape[0])

    def prepare(self, rgb: np.ndarray) -> np.ndarray:
        """The network's input frame: preprocessed, scaled and padded to the input size (RGB uint8)."""
        rgb = self.preprocessing(np.ascontiguousarray(rgb[..., :3]))
        width, height = self.spec.image_size
        if rgb.shape[1] == width and rgb.shape[0] == height:
            return rgb
        scale = self.input_scale(rgb.shape)
        size = (min(width, round(rgb.shape[1] * scale)), min(height, round(rgb.shape[0] * scale)))
        interpolation = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
        scaled = cv2.resize(rgb, size, interpolation=interpolation)
        out = np.zeros((height, width, 3), np.uint8)
        out[: size[1], : size[0]] = scaled
        return out

    def __call__(self, rgb: np.ndarray) -> list[Detection]:
        return self.detect_batch([rgb])[0]

    def detect_batch(self, frames: list[np.ndarray]) -> list[list[Detection]]:
        """Detections of several frames in one forward pass."""
        if not frames:
            return []
        for rgb in frames:
            if rgb.ndim != 3 or rgb.shape[2] < 3 or rgb.dtype != np.uint8:
                raise ValueError(f"a frame must be an (h, w, 3) uint8 RGB image, got {rgb.shape} {rgb.dtype}")
        batch = np.stack([self.prepare(rgb) for rgb in frames])
        images = torch.from_numpy(batch).permute(0, 3, 1, 2).float().div_(255.0)
        out = []
        found_all = self.model.detect(images, self.score_threshold, self.max_detections)
        for rgb, found in zip(frames, found_all, strict=True):
            boxes = (found["boxes"] / self.input_scale(rgb.shape)).tolist()
            out.append([Detection(self.classes[int(c)], float(s),
                                  (float(np.clip(b[0], 0, rgb.shape[1])), float(np.clip(b[1], 0, rgb.shape[0])),
                                   float(np.clip(b[2], 0, rgb.shape[1])), float(np.clip(b[3], 0, rgb.shape[0]))))
                        for b, s, c in zip(boxes, found["scores"].tolist(), found["classes"].tolist(), strict=True)])
        return out

    def weights(self, training: dict[str, Any] | None = None) -> dict[str, Any]:
        """The weights-file dictionary (see the module docstring)."""
        return {"format": WEIGHTS_FORMAT, "spec": self.spec.to_dict(), "preprocessing": self.preprocessing.to_dict(),
                "state_dict": {k: v.half() if v.is_floating_point() else v
                               for k, v in self.model.state_dict().items()},
                "training": dict(training if training is not None else self.training)}

    def save(self, path: str | Path, training: dict[str, Any] | None = None) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        torch.save(self.weights(training), tmp)
        tmp.replace(path)  # never a half-written weights file
        return path


def load_detector(path: str | Path | None = None) -> Detector:
    """A :class:`Detector` from a weights file or the name of shipped weights (:data:`SHIPPED`; default:
    :data:`SHIPPED_WEIGHTS`).

    Raises:
        FileNotFoundError: the file does not exist (naming it).
        ValueError: it is no detector weights file or is damaged (naming it and what is wrong).
    """
    path = SHIPPED_WEIGHTS if path is None else SHIPPED.get(str(path), Path(path))
    if not path.is_file():
        raise FileNotFoundError(f"detector weights not found: {path} (train some with `mobimanip detector train`, "
                                f"or leave --weights out for the shipped ones)")
    try:
        doc = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # a truncated or foreign file: torch raises several kinds
        raise ValueError(f"{path} is not a readable detector weights file ({type(error).__name__}: {error})") from error
    if not isinstance(doc, dict) or doc.get("format") != WEIGHTS_FORMAT:
        found = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise ValueError(f"{path} is not a detector weights file: expected format {WEIGHTS_FORMAT!r}, got {found!r}")
    try:
        model = SSD(DetectorSpec.from_dict(doc["spec"]))
        model.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in doc["state_dict"].items()})
        preprocessing = Preprocessing.from_dict(doc["preprocessing"])
    except (KeyError, TypeError, ValueError, RuntimeError) as error:
        raise ValueError(f"{path}: damaged detector weights ({type(error).__name__}: {error})") from error
    return Detector(model, preprocessing, doc.get("training"))
