"""Default boxes, box encoding and matching, and non-maximum suppression of the single-shot multibox detector.

Boxes are in pixels of the detector's input image, ``(x0, y0, x1, y1)`` corners (x right, y down) unless a name
says ``cxcywh`` (centre and size). The encoding is SSD's (Liu et al. 2016, Sec. 2.2): a ground-truth box ``g``
against its default box ``d`` becomes ``((g_cx - d_cx) / d_w / v0, (g_cy - d_cy) / d_h / v0, log(g_w / d_w) / v1,
log(g_h / d_h) / v1)`` with the variances ``(v0, v1) = (0.1, 0.2)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch

#: SSD's encoding variances (centre, size).
VARIANCES = (0.1, 0.2)


@dataclass(frozen=True)
class FeatureMapBoxes:
    """The default boxes of one feature map.

    Attributes:
        stride: input pixels per feature-map cell.
        sizes: box sizes (px; the square root of the box area), one set of ``aspect_ratios`` per size.
        aspect_ratios: width over height of each box.
    """

    stride: int
    sizes: tuple[float, ...]
    aspect_ratios: tuple[float, ...] = (1.0, 2.0, 0.5)

    @property
    def boxes_per_cell(self) -> int:
        return len(self.sizes) * len(self.aspect_ratios)


def default_boxes(image_size: tuple[int, int], feature_maps: Sequence[FeatureMapBoxes],
                  grid_sizes: Sequence[tuple[int, int]]) -> torch.Tensor:
    """All default boxes ``(n, 4)`` (cxcywh, px), feature map by feature map, row-major over the cells.

    Args:
        image_size: ``(width, height)`` of the input, px.
        feature_maps: the boxes of each feature map.
        grid_sizes: ``(rows, cols)`` of each feature map (the network's own output sizes).
    """
    if len(feature_maps) != len(grid_sizes):
        raise ValueError(f"{len(feature_maps)} feature maps but {len(grid_sizes)} grid sizes")
    width, height = image_size
    out = []
    for spec, (rows, cols) in zip(feature_maps, grid_sizes, strict=True):
        # cell centres spread over the whole image (a grid of ceil(size / stride) cells covers it)
        cy = (torch.arange(rows, dtype=torch.float32) + 0.5) * (height / rows)
        cx = (torch.arange(cols, dtype=torch.float32) + 0.5) * (width / cols)
        shapes = torch.tensor([(s * r ** 0.5, s / r ** 0.5) for s in spec.sizes for r in spec.aspect_ratios],
                              dtype=torch.float32)
        grid_y, grid_x = torch.meshgrid(cy, cx, indexing="ij")
        centres = torch.stack([grid_x, grid_y], dim=-1).reshape(-1, 1, 2).expand(-1, len(shapes), 2)
        sizes = shapes.reshape(1, -1, 2).expand(rows * cols, -1, 2)
        out.append(torch.cat([centres, sizes], dim=-1).reshape(-1, 4))
    return torch.cat(out)


def cxcywh_to_corners(boxes: torch.Tensor) -> torch.Tensor:
    """``(..., 4)`` centre-size boxes to corners."""
    centre, half = boxes[..., :2], boxes[..., 2:] / 2
    return torch.cat([centre - half, centre + half], dim=-1)


def corners_to_cxcywh(boxes: torch.Tensor) -> torch.Tensor:
    """``(..., 4)`` corner boxes to centre-size."""
    return torch.cat([(boxes[..., :2] + boxes[..., 2:]) / 2, boxes[..., 2:] - boxes[..., :2]], dim=-1)


def box_iou(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Intersection over union ``(n, m)`` of corner boxes ``a`` ``(n, 4)`` and ``b`` ``(m, 4)``."""
    top_left = torch.maximum(a[:, None, :2], b[None, :, :2])
    bottom_right = torch.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = (bottom_right - top_left).clamp(min=0).prod(-1)
    area_a = (a[:, 2:] - a[:, :2]).clamp(min=0).prod(-1)
    area_b = (b[:, 2:] - b[:, :2]).clamp(min=0).prod(-1)
    return inter / (area_a[:, None] + area_b[None, :] - inter).clamp(min=1e-9)


def encode(boxes: torch.Tensor, defaults: torch.Tensor, variances: tuple[float, float] = VARIANCES) -> torch.Tensor:
    """Corner boxes ``(n, 4)`` as offsets from their default boxes ``(n, 4)`` (cxcywh), SSD's encoding."""
    g = corners_to_cxcywh(boxes)
    centre = (g[:, :2] - defaults[:, :2]) / defaults[:, 2:] / variances[0]
    size = torch.log(g[:, 2:].clamp(min=1e-6) / defaults[:, 2:]) / variances[1]
    return torch.cat([centre, size], dim=1)


def decode(offsets: torch.Tensor, defaults: torch.Tensor, variances: tuple[float, float] = VARIANCES) -> torch.Tensor:
    """The inverse of :func:`encode`: offsets ``(..., n, 4)`` to corner boxes."""
    centre = defaults[:, :2] + offsets[..., :2] * variances[0] * defaults[:, 2:]
    size = defaults[:, 2:] * torch.exp((offsets[..., 2:] * variances[1]).clamp(max=10.0))
    return cxcywh_to_corners(torch.cat([centre, size], dim=-1))


def match(truth_boxes: torch.Tensor, truth_labels: torch.Tensor, defaults: torch.Tensor,
          iou_threshold: float = 0.5) -> tuple[torch.Tensor, torch.Tensor]:
    """Assign ground truth to default boxes (SSD's matching strategy).

    Every ground-truth box takes the default box it overlaps most (so that none is left without one), and
    every default box whose best overlap with a ground-truth box reaches ``iou_threshold`` takes that box.

    Args:
        truth_boxes: ``(k, 4)`` corner boxes, px.
        truth_labels: ``(k,)`` class indices, 1-based (0 is the background).
        defaults: ``(n, 4)`` default boxes, cxcywh.
        iou_threshold: the overlap that makes a default box a positive.

    Returns:
        ``labels`` ``(n,)`` (0 for background) and the encoded ``offsets`` ``(n, 4)`` of each default box's box.
    """
    n = len(defaults)
    if len(truth_boxes) == 0:
        return torch.zeros(n, dtype=torch.long), torch.zeros(n, 4)
    overlaps = box_iou(truth_boxes, cxcywh_to_corners(defaults))  # (k, n)
    best_truth_iou, best_truth = overlaps.max(dim=0)  # per default box
    best_default = overlaps.argmax(dim=1)  # per ground-truth box
    # each ground-truth box keeps its best default box, whatever the overlap
    best_truth_iou[best_default] = 2.0
    best_truth[best_default] = torch.arange(len(truth_boxes))
    labels = truth_labels[best_truth].clone()
    labels[best_truth_iou < iou_threshold] = 0
    return labels, encode(truth_boxes[best_truth], defaults)


def nms(boxes: torch.Tensor, scores: torch.Tensor, iou_threshold: float) -> torch.Tensor:
    """Greedy non-maximum suppression: indices of the kept boxes, highest score first.

    A box is dropped when it overlaps a higher-scoring kept box by more than ``iou_threshold``.
    """
    order = scores.argsort(descending=True)
    boxes = boxes[order]
    if len(boxes) == 0:
        return order
    overlaps = box_iou(boxes, boxes)
    keep = torch.ones(len(boxes), dtype=torch.bool)
    for i in range(len(boxes)):
        if keep[i]:
            suppressed = overlaps[i] > iou_threshold
            suppressed[: i + 1] = False
            keep &= ~suppressed
    return order[keep]


def batched_nms(boxes: torch.Tensor, scores: torch.Tensor, classes: torch.Tensor,
                iou_threshold: float) -> torch.Tensor:
    """:func:`nms` within each class: boxes of different classes never suppress each other."""
    if len(boxes) == 0:
        return torch.zeros(0, dtype=torch.long)
    shift = classes.to(boxes.dtype)[:, None] * (boxes.max() + 1.0)  # classes far apart: no overlaps across
    return nms(boxes + shift, scores, iou_threshold)
