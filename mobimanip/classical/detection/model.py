"""A small single-shot multibox detector (SSD, Liu et al. 2016; the paper's detector, Sec. 3.2.1) in plain PyTorch.

The backbone is a chain of 3x3 convolution + batch-norm + ReLU blocks, each halving the resolution or not; the
outputs of the blocks named in ``taps`` are the feature maps, each with a 3x3 convolutional head that predicts,
per default box, the encoded box offsets and the class scores (background first). Every width is in
:class:`DetectorSpec`, so that a pruned network is the same class with fewer channels
(:mod:`mobimanip.classical.detection.pruning`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import torch
from torch import nn

from mobimanip.classical.detection.boxes import FeatureMapBoxes, batched_nms, decode, default_boxes


@dataclass(frozen=True)
class DetectorSpec:
    """The architecture and the output of a detector.

    Attributes:
        classes: object names; class ``i + 1`` of the network is ``classes[i]`` (0 is the background).
        image_size: ``(width, height)`` of the input, px (frames of another size are resized to it).
        widths: output channels of each backbone block.
        strides: stride (1 or 2) of each backbone block.
        taps: indices of the blocks whose outputs carry a detection head.
        boxes: the default boxes of each tapped feature map.
        score_threshold: lowest class score reported.
        nms_iou: overlap above which a lower-scoring box of the same class is suppressed.
        max_detections: most boxes reported per image.
    """

    classes: tuple[str, ...]
    image_size: tuple[int, int] = (160, 120)
    widths: tuple[int, ...] = (16, 32, 32, 64, 64, 96, 128)
    strides: tuple[int, ...] = (2, 2, 1, 2, 1, 2, 2)
    taps: tuple[int, ...] = (4, 5, 6)
    boxes: tuple[FeatureMapBoxes, ...] = field(default_factory=lambda: (
        FeatureMapBoxes(8, (12.0, 20.0), (1.0, 2.0, 0.5, 4.0, 0.25)),
        FeatureMapBoxes(16, (32.0, 48.0), (1.0, 2.0, 0.5, 4.0, 0.25)),
        FeatureMapBoxes(32, (72.0, 110.0), (1.0, 2.0, 0.5, 4.0, 0.25)),
    ))
    score_threshold: float = 0.3
    nms_iou: float = 0.45
    max_detections: int = 20

    def __post_init__(self) -> None:
        if not self.classes or len(set(self.classes)) != len(self.classes):
            raise ValueError(f"DetectorSpec.classes must be distinct names, got {self.classes!r}")
        if len(self.widths) != len(self.strides) or any(s not in (1, 2) for s in self.strides):
            raise ValueError(f"DetectorSpec: one stride of 1 or 2 per block, got widths={self.widths}, "
                             f"strides={self.strides}")
        if any(w < 1 for w in self.widths):
            raise ValueError(f"DetectorSpec.widths must be positive, got {self.widths}")
        if len(self.taps) != len(self.boxes) or not all(0 <= t < len(self.widths) for t in self.taps):
            raise ValueError(f"DetectorSpec: one default-box set per tapped block, got taps={self.taps} for "
                             f"{len(self.widths)} blocks and {len(self.boxes)} box sets")
        for t, spec in zip(self.taps, self.boxes, strict=True):
            stride = math.prod(self.strides[: t + 1])
            if spec.stride != stride:
                raise ValueError(f"DetectorSpec: block {t} has stride {stride}, but its boxes say {spec.stride}")

    def grid_sizes(self) -> list[tuple[int, int]]:
        """``(rows, cols)`` of each tapped feature map (a 3x3 convolution of stride 2 and padding 1 gives ceil)."""
        width, height = self.image_size
        sizes, out = [], []
        for stride in self.strides:
            height, width = -(-height // stride), -(-width // stride)
            sizes.append((height, width))
        for t in self.taps:
            out.append(sizes[t])
        return out

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, doc: dict[str, Any]) -> DetectorSpec:
        doc = dict(doc)
        doc["boxes"] = tuple(FeatureMapBoxes(b["stride"], tuple(b["sizes"]), tuple(b["aspect_ratios"]))
                             for b in doc["boxes"])
        for key in ("classes", "image_size", "widths", "strides", "taps"):
            doc[key] = tuple(doc[key])
        return cls(**doc)

    def with_widths(self, widths: tuple[int, ...]) -> DetectorSpec:
        return replace(self, widths=tuple(int(w) for w in widths))


class ConvBlock(nn.Sequential):
    """3x3 convolution (no bias), batch norm, ReLU."""

    def __init__(self, in_channels: int, out_channels: int, stride: int) -> None:
        super().__init__(nn.Conv2d(in_channels, out_channels, 3, stride, 1, bias=False),
                         nn.BatchNorm2d(out_channels), nn.ReLU(inplace=True))


class SSD(nn.Module):
    """The detector network: input ``(b, 3, h, w)`` float in [0, 1], RGB; output per default box the encoded
    offsets ``(b, n, 4)`` and the class logits ``(b, n, classes + 1)``."""

    def __init__(self, spec: DetectorSpec) -> None:
        super().__init__()
        self.spec = spec
        channels = [3, *spec.widths]
        self.blocks = nn.ModuleList(ConvBlock(channels[i], channels[i + 1], s) for i, s in enumerate(spec.strides))
        n_classes = len(spec.classes) + 1
        self.loc_heads = nn.ModuleList(nn.Conv2d(spec.widths[t], b.boxes_per_cell * 4, 3, padding=1)
                                       for t, b in zip(spec.taps, spec.boxes, strict=True))
        self.conf_heads = nn.ModuleList(nn.Conv2d(spec.widths[t], b.boxes_per_cell * n_classes, 3, padding=1)
                                        for t, b in zip(spec.taps, spec.boxes, strict=True))
        self.register_buffer("defaults", default_boxes(spec.image_size, spec.boxes, spec.grid_sizes()),
                             persistent=False)

    def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        features, x = [], images
        taps = set(self.spec.taps)
        for i, block in enumerate(self.blocks):
            x = block(x)
            if i in taps:
                features.append(x)
        n_classes = len(self.spec.classes) + 1
        locs, confs = [], []
        for feature, loc_head, conf_head in zip(features, self.loc_heads, self.conf_heads, strict=True):
            b = feature.shape[0]
            locs.append(loc_head(feature).permute(0, 2, 3, 1).reshape(b, -1, 4))
            confs.append(conf_head(feature).permute(0, 2, 3, 1).reshape(b, -1, n_classes))
        return torch.cat(locs, 1), torch.cat(confs, 1)

    @torch.no_grad()
    def detect(self, images: torch.Tensor, score_threshold: float | None = None,
               max_detections: int | None = None) -> list[dict[str, torch.Tensor]]:
        """Boxes (corners, input px), scores and class indices (0-based into ``spec.classes``) per image,
        after per-class non-maximum suppression, best first. ``score_threshold`` and ``max_detections``
        override the spec's (mAP is measured with a low threshold, see ``mobimanip.training.detector_eval``)."""
        threshold = self.spec.score_threshold if score_threshold is None else score_threshold
        limit = self.spec.max_detections if max_detections is None else max_detections
        locs, confs = self(images)
        probabilities = confs.softmax(-1)[..., 1:]
        boxes = decode(locs, self.defaults)
        out = []
        for image_boxes, image_probs in zip(boxes, probabilities, strict=True):
            scores, classes = image_probs.max(-1)
            keep = scores >= threshold
            image_boxes, scores, classes = image_boxes[keep], scores[keep], classes[keep]
            kept = batched_nms(image_boxes, scores, classes, self.spec.nms_iou)[:limit]
            out.append({"boxes": image_boxes[kept], "scores": scores[kept], "classes": classes[kept]})
        return out


def parameter_count(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
