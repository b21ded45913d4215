"""SSD's multibox loss: smooth-L1 on the matched boxes' offsets plus cross-entropy with hard-negative mining."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch.nn import functional as F  # noqa: N812 (PyTorch's own convention)

from mobimanip.classical.detection.boxes import match


def match_batch(truth: Sequence[tuple[torch.Tensor, torch.Tensor]], defaults: torch.Tensor,
                iou_threshold: float = 0.5) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`~mobimanip.classical.detection.boxes.match` per image: labels ``(b, n)`` and offsets ``(b, n, 4)``."""
    labels, offsets = zip(*(match(boxes, classes, defaults, iou_threshold) for boxes, classes in truth), strict=True)
    return torch.stack(labels), torch.stack(offsets)


def multibox_loss(locs: torch.Tensor, confs: torch.Tensor, labels: torch.Tensor, offsets: torch.Tensor,
                  negatives_per_positive: float = 3.0) -> tuple[torch.Tensor, dict[str, float]]:
    """SSD's objective (Liu et al. 2016, Eq. 1), averaged over the positives of the batch.

    Args:
        locs: predicted offsets ``(b, n, 4)``.
        confs: class logits ``(b, n, c + 1)``.
        labels: matched labels ``(b, n)``, 0 for background.
        offsets: matched ground-truth offsets ``(b, n, 4)``.
        negatives_per_positive: background boxes kept per positive, the hardest (highest loss) first.

    Returns:
        The loss and its parts (``box``, ``class``) as floats.
    """
    positive = labels > 0
    n_positive = positive.sum(dim=1, keepdim=True)
    box_loss = F.smooth_l1_loss(locs[positive], offsets[positive], reduction="sum")
    class_loss_all = F.cross_entropy(confs.reshape(-1, confs.shape[-1]), labels.reshape(-1),
                                     reduction="none").reshape(labels.shape)
    # hard-negative mining: per image, the background boxes that the network gets most wrong
    negative_loss = class_loss_all.detach().clone()
    negative_loss[positive] = 0.0
    rank = negative_loss.argsort(dim=1, descending=True).argsort(dim=1)
    n_negative = (negatives_per_positive * n_positive).clamp(min=1, max=labels.shape[1] - 1)
    negative = rank < n_negative
    class_loss = class_loss_all[positive | negative].sum()
    total_positive = n_positive.sum().clamp(min=1).float()
    loss = (box_loss + class_loss) / total_positive
    parts = {"box": float(box_loss.detach() / total_positive), "class": float(class_loss.detach() / total_positive)}
    return loss, parts
