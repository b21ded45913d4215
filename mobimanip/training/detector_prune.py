"""``mobimanip detector prune``: channel pruning in NetAdapt's spirit (Yang et al. 2018; the paper, Sec. 4.3.2).

NetAdapt shrinks a trained network step by step under a resource budget: in each iteration it makes one
proposal per layer (that layer alone loses as many channels as it takes to free the iteration's share of the
resource, choosing the channels of smallest magnitude), fine-tunes each proposal briefly, keeps the one whose
accuracy on held-out data is highest, and stops when the budget is met; a longer fine-tuning ends it.

Here there are two resources, each with its budget as a share of the original network's: the CPU latency of
the network's layers at one thread, estimated from NetAdapt's layer-wise look-up table
(:class:`~mobimanip.training.detector_latency.LatencyTable`), and the parameter count (memory, which the paper
prunes for). Each iteration frees the step share of the resource that is furthest above its budget (relative to
the budget). Each backbone block is a layer, a channel's magnitude is the L1 norm of its filter times its
batch-norm scale, the short fine-tuning is ``short_steps`` Adam steps, and the accuracy is mAP@0.5
(pycocotools) on the training set's validation split. The whole detector's measured CPU latency (with decoding
and non-maximum suppression) is logged beside the table's estimate. The run folder gets ``detector.pt`` (the
pruned, fine-tuned weights), ``prune.json`` (every iteration's proposals and choice, and the look-up table),
``iterations/iteration<k>.pt`` (the network each iteration kept, before the final fine-tuning: NetAdapt's family
of networks at decreasing budgets) and ``finetune/`` (the final fine-tuning run).
"""

from __future__ import annotations

import json
import statistics
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mobimanip.classical.detection.detector import Detector, load_detector
from mobimanip.classical.detection.model import SSD, DetectorSpec, parameter_count
from mobimanip.training.detector_latency import LatencyTable
from mobimanip.training.detector_train import (
    DetectorTrainConfig,
    FrameSet,
    coco_detections,
    coco_map,
    gradient_step,
    train_detector,
)
from mobimanip.training.progress import progress_bar


@dataclass(frozen=True)
class PruneConfig:
    """How far and how to prune.

    Attributes:
        target_parameters: the parameter budget, a share of the original's (None: no budget).
        target_latency: the latency budget, a share of the original network's layers' latency as the look-up
            table estimates it (None: no budget).
        step_share: share of the original parameters an iteration on the parameters removes.
        latency_step_share: share of the original latency an iteration on the latency removes.
        short_steps: fine-tuning steps of each proposal.
        learning_rate: Adam's learning rate of the short fine-tuning.
        final_minutes: minutes of the final fine-tuning (cosine from ``learning_rate``).
        min_channels: fewest channels a block keeps.
        seed: seed of the fine-tuning batches.
    """

    target_parameters: float | None = 0.45
    target_latency: float | None = 0.75
    step_share: float = 0.2
    latency_step_share: float = 0.1
    short_steps: int = 150
    learning_rate: float = 1e-3
    final_minutes: float = 12.0
    min_channels: int = 8
    seed: int = 0

    def __post_init__(self) -> None:
        if self.target_parameters is None and self.target_latency is None:
            raise ValueError("PruneConfig needs a budget: target_parameters, target_latency or both")
        for name in ("target_parameters", "target_latency", "step_share", "latency_step_share"):
            value = getattr(self, name)
            if value is not None and not 0.0 < value < 1.0:
                raise ValueError(f"{name} must be in (0, 1), got {value!r}")
        if self.short_steps < 1 or self.min_channels < 1:
            raise ValueError(f"short_steps and min_channels must be >= 1, got {self.short_steps}, "
                             f"{self.min_channels}")
        if not self.final_minutes > 0:
            raise ValueError(f"final_minutes must be positive, got {self.final_minutes!r}")


def channel_importance(model: SSD, block: int) -> torch.Tensor:
    """Per output channel of ``block``: the L1 norm of its filter times its batch-norm scale's magnitude."""
    conv, norm = model.blocks[block][0], model.blocks[block][1]
    return conv.weight.detach().abs().sum(dim=(1, 2, 3)) * norm.weight.detach().abs()


def prune_block(model: SSD, block: int, keep: torch.Tensor) -> SSD:
    """A new network without the output channels of ``block`` that ``keep`` (indices) leaves out: that block's
    filters and batch-norm entries, the next block's and the detection heads' input weights of those channels."""
    keep = keep.sort().values
    widths = list(model.spec.widths)
    widths[block] = len(keep)
    pruned = SSD(model.spec.with_widths(tuple(widths)))
    heads = [j for j, t in enumerate(model.spec.taps) if t == block]
    state = {}
    for name, value in model.state_dict().items():
        parts = name.split(".")
        if parts[0] == "blocks" and int(parts[1]) == block and value.dim() >= 1:
            value = value[keep]  # the conv's output channels, the batch norm's entries
        elif parts[0] == "blocks" and int(parts[1]) == block + 1 and parts[2] == "0":
            value = value[:, keep]  # the next conv's input channels
        elif parts[0] in ("loc_heads", "conf_heads") and int(parts[1]) in heads and parts[2] == "weight":
            value = value[:, keep]
        state[name] = value.clone()
    pruned.load_state_dict(state)
    return pruned


def spec_parameters(spec: DetectorSpec) -> float:
    """The parameter count of ``spec``'s network."""
    return float(parameter_count(SSD(spec)))


def width_for_reduction(spec: DetectorSpec, block: int, amount: float, resource: Callable[[DetectorSpec], float],
                        min_channels: int) -> int | None:
    """The largest width of ``block`` whose network uses at least ``amount`` less of ``resource`` (a function
    of the architecture: :func:`spec_parameters`, :meth:`LatencyTable.estimate_ms`) than ``spec``'s, or None."""
    total = resource(spec)
    for width in range(spec.widths[block] - 1, min_channels - 1, -1):
        widths = list(spec.widths)
        widths[block] = width
        if total - resource(spec.with_widths(tuple(widths))) >= amount:
            return width
    return None


def cpu_latency_ms(model: SSD, frames: int = 50) -> float:
    """Median forward-plus-NMS time (ms) of one frame at one thread."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    width, height = model.spec.image_size
    image = torch.rand(1, 3, height, width, generator=torch.Generator().manual_seed(0))
    model.eval()
    times = []
    try:
        for k in range(frames + 5):
            started = time.perf_counter()
            model.detect(image)
            if k >= 5:
                times.append(1000.0 * (time.perf_counter() - started))
    finally:
        torch.set_num_threads(threads)
    return statistics.median(times)


def _val_map50(model: SSD, frames: FrameSet, val_idx: np.ndarray, preprocessing: Any) -> float:
    model.eval()
    results = coco_detections(Detector(model, preprocessing), frames, val_idx)
    return coco_map(frames.coco, results, image_ids=[frames.ids[i] for i in val_idx])[0]


def _resources(model: SSD, resources: dict[str, Callable[[DetectorSpec], float]]) -> dict[str, float]:
    return {name: resource(model.spec) for name, resource in resources.items()}


def _table_rows(table: LatencyTable) -> list[dict[str, Any]]:
    """The look-up table as JSON rows: the layer's key fields, its input size and its milliseconds."""
    return [{"layer": list(key[:-2]), "input": list(key[-2:]), "ms": round(ms, 4)} for key, ms in table.entries.items()]


def prune_detector(weights: str | Path | None, data: str | Path, out: str | Path, config: PruneConfig | None = None,
                   progress: bool = True) -> str:
    """Prune ``weights`` (default: the shipped ones) with fine-tuning on the dataset ``data`` into ``out``;
    returns a summary table (before and after: parameters, latency, validation mAP@0.5)."""
    config = config or PruneConfig()
    out = Path(out)
    if any((out / name).exists() for name in ("detector.pt", "prune.json", "finetune", "iterations")):
        raise FileExistsError(f"{out} holds a pruning run: choose another --out")  # before, not after, the work
    out.mkdir(parents=True, exist_ok=True)
    original = load_detector(weights)
    train_config = DetectorTrainConfig(**{k: v for k, v in original.training.get("config", {}).items()
                                          if k in DetectorTrainConfig.__dataclass_fields__})
    preprocessing = original.preprocessing
    frames = FrameSet(data, preprocessing, size=original.spec.image_size, progress=progress)
    n_val = min(train_config.val_images, len(frames) // 5)
    train_idx, val_idx = np.arange(len(frames) - n_val), np.arange(len(frames) - n_val, len(frames))
    rng = np.random.default_rng(config.seed)
    torch.manual_seed(config.seed)
    torch.set_num_threads(1)  # as the training does: the proposals' fine-tuning shares the machine
    model = original.model
    table = LatencyTable()
    resources: dict[str, Callable[[DetectorSpec], float]] = {"parameters": spec_parameters,
                                                             "latency_ms": table.estimate_ms}
    budgets = {name: share for name, share in (("parameters", config.target_parameters),
                                               ("latency_ms", config.target_latency)) if share is not None}
    steps = {"parameters": config.step_share, "latency_ms": config.latency_step_share}
    start = {**_resources(model, resources), "measured_latency_ms": cpu_latency_ms(model),
             "val_map50": _val_map50(model, frames, val_idx, preprocessing), "widths": list(model.spec.widths)}
    log: dict[str, Any] = {"config": asdict(config), "weights": str(weights), "data": str(data), "start": start,
                           "iterations": []}
    iteration = 0
    while True:
        used = _resources(model, resources)
        excess = {name: used[name] / (share * start[name]) for name, share in budgets.items()}
        resource = max(excess, key=excess.__getitem__)
        if excess[resource] <= 1.0:
            log["stopped"] = "every budget met"
            break
        iteration += 1
        amount = min(steps[resource] * start[resource], used[resource] - budgets[resource] * start[resource])
        proposals = []
        blocks = range(len(model.spec.widths))
        for block in progress_bar(blocks, desc=f"pruning iteration {iteration} ({resource})", unit="proposal",
                                  disable=not progress):
            width = width_for_reduction(model.spec, block, amount, resources[resource], config.min_channels)
            if width is None:
                continue
            keep = channel_importance(model, block).argsort(descending=True)[:width]
            candidate = prune_block(model, block, keep)
            candidate.train()
            optimiser = torch.optim.Adam(candidate.parameters(), lr=config.learning_rate)
            for _ in range(config.short_steps):
                gradient_step(candidate, optimiser, frames, train_idx, train_config.batch_size, rng,
                              train_config.augment, train_config.crop_prob)
            proposals.append({"block": block, "width": width, **_resources(candidate, resources),
                              "val_map50": _val_map50(candidate, frames, val_idx, preprocessing),
                              "model": candidate})
        if not proposals:
            log["stopped"] = f"no block can free {amount:.4g} of {resource} above {config.min_channels} channels"
            break
        best = max(proposals, key=lambda p: p["val_map50"])
        model = best["model"]
        log["iterations"].append({
            "iteration": iteration, "resource": resource, "amount": amount, "chosen_block": best["block"],
            "widths": list(model.spec.widths), **_resources(model, resources),
            "measured_latency_ms": cpu_latency_ms(model), "val_map50": best["val_map50"],
            "proposals": [{k: v for k, v in p.items() if k != "model"} for p in proposals]})
        log["latency_table_ms"] = _table_rows(table)
        Detector(model, preprocessing).save(out / "iterations" / f"iteration{iteration}.pt",
                                            {**original.training, "pruning_iteration": iteration})
        (out / "prune.json").write_text(json.dumps(log, indent=2))
    final_config = DetectorTrainConfig(preprocess=train_config.preprocess, batch_size=train_config.batch_size,
                                       learning_rate=config.learning_rate, max_minutes=config.final_minutes,
                                       val_images=train_config.val_images, eval_every=500, seed=config.seed,
                                       crop_prob=train_config.crop_prob)
    tuned = load_detector(train_detector(data, out / "finetune", final_config, spec=model.spec, progress=progress,
                                         init=Detector(model, preprocessing)))
    end = {**_resources(tuned.model, resources), "measured_latency_ms": cpu_latency_ms(tuned.model),
           "val_map50": _val_map50(tuned.model, frames, val_idx, preprocessing), "widths": list(tuned.spec.widths)}
    log["end"] = end
    log["latency_table_ms"] = _table_rows(table)
    training = {**tuned.training, "pruned_from": original.training, "pruning": {k: v for k, v in log.items()
                                                                               if k != "iterations"}}
    tuned.save(out / "detector.pt", training)
    (out / "prune.json").write_text(json.dumps(log, indent=2))
    rows = [("parameters", int(start["parameters"]), int(end["parameters"])),
            ("network layers' latency, ms (1 thread, look-up table)", f"{start['latency_ms']:.2f}",
             f"{end['latency_ms']:.2f}"),
            ("detector latency, ms (1 thread, measured, with decoding and NMS)",
             f"{start['measured_latency_ms']:.2f}", f"{end['measured_latency_ms']:.2f}"),
            ("validation mAP@0.5", f"{start['val_map50']:.3f}", f"{end['val_map50']:.3f}"),
            ("widths", start["widths"], end["widths"])]
    return "\n".join(["| | before | after |", "| --- | ---: | ---: |"]
                     + [f"| {name} | {a} | {b} |" for name, a, b in rows]
                     + [f"wrote {out / 'detector.pt'} and {out / 'prune.json'}"])
