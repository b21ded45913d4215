"""NetAdapt's layer-wise latency look-up table for the detector network (Yang et al., ECCV 2018, Sec. 3.2).

NetAdapt does not time every candidate network: it times each layer once per shape it is asked about and
estimates a network's latency as the sum of its layers' entries, which is fast and, on a CPU running one layer at
a time, close to the measured total. Here a layer is a backbone block (3x3 convolution, batch norm, ReLU) or the
pair of detection heads on a tapped feature map; an entry is the CPU time of that layer alone at one thread, in
milliseconds, on an input of the size the layer sees: the fastest of ``repeats`` runs, which a second job on the
machine disturbs least (entries are measured at different times, and a median taken under changing load once
made a 30-channel layer look 0.3 ms slower than its 27-channel cut). The decoding and non-maximum suppression after
the network do not depend on the widths and are not in the table.
"""

from __future__ import annotations

import time
from collections.abc import Iterator

import torch
from torch import nn

from mobimanip.classical.detection.model import ConvBlock, DetectorSpec


def layer_shapes(spec: DetectorSpec) -> Iterator[tuple[tuple, int, int]]:
    """Each layer of ``spec``'s network as ``(table key, input height px, input width px)``: the blocks
    ``("block", in_channels, out_channels, stride)``, then the heads ``("heads", channels, loc_out, conf_out)``."""
    width, height = spec.image_size
    channels = [3, *spec.widths]
    feature_sizes = []
    for i, stride in enumerate(spec.strides):
        yield ("block", channels[i], channels[i + 1], stride), height, width
        height, width = -(-height // stride), -(-width // stride)  # 3x3, padding 1: the ceiling
        feature_sizes.append((height, width))
    n_classes = len(spec.classes) + 1
    for tap, boxes in zip(spec.taps, spec.boxes, strict=True):
        rows, cols = feature_sizes[tap]
        yield ("heads", spec.widths[tap], boxes.boxes_per_cell * 4, boxes.boxes_per_cell * n_classes), rows, cols


class _Heads(nn.Module):
    def __init__(self, channels: int, loc_out: int, conf_out: int) -> None:
        super().__init__()
        self.loc = nn.Conv2d(channels, loc_out, 3, padding=1)
        self.conf = nn.Conv2d(channels, conf_out, 3, padding=1)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.loc(x), self.conf(x)


class LatencyTable:
    """Per-layer CPU latency (ms, one thread), measured on first use and kept.

    Args:
        repeats: timed runs per entry (the fastest is kept), after ``warmup`` untimed ones.
        warmup: untimed runs per entry.
    """

    def __init__(self, repeats: int = 30, warmup: int = 5) -> None:
        if repeats < 1 or warmup < 0:
            raise ValueError(f"LatencyTable needs repeats >= 1 and warmup >= 0, got {repeats}, {warmup}")
        self.repeats, self.warmup = repeats, warmup
        self.entries: dict[tuple, float] = {}

    def layer_ms(self, key: tuple, height: int, width: int) -> float:
        """The entry of one layer (:func:`layer_shapes`' key) on a ``height x width`` input."""
        full_key = (*key, height, width)
        if full_key not in self.entries:
            self.entries[full_key] = self._measure(key, height, width)
        return self.entries[full_key]

    def estimate_ms(self, spec: DetectorSpec) -> float:
        """The network's latency estimate: the sum of its layers' entries, ms."""
        return sum(self.layer_ms(key, h, w) for key, h, w in layer_shapes(spec))

    def _measure(self, key: tuple, height: int, width: int) -> float:
        kind, channels, a, b = key
        module: nn.Module = ConvBlock(channels, a, b) if kind == "block" else _Heads(channels, a, b)
        module.eval()
        x = torch.rand(1, channels, height, width, generator=torch.Generator().manual_seed(0))
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        times = []
        try:
            with torch.no_grad():
                for k in range(self.warmup + self.repeats):
                    started = time.perf_counter()
                    module(x)
                    if k >= self.warmup:
                        times.append(1000.0 * (time.perf_counter() - started))
        finally:
            torch.set_num_threads(threads)
        return min(times)


__all__ = ["LatencyTable", "layer_shapes"]
