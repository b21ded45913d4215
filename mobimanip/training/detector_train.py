"""``mobimanip detector train``: the single-shot detector trained on a ``mobimanip detector dataset``, on the CPU,
within a time budget, resumable.

A run folder holds ``checkpoint.pt`` (model, optimiser, step, elapsed time and random state, written every
``checkpoint_every`` steps, on Ctrl-C and at the end), ``detector.pt`` (the weights at the best validation
mAP@0.5, the file :func:`~mobimanip.classical.detection.detector.load_detector` reads), ``last.pt`` (the last
weights), ``train.json`` (configuration, progress and the validation history) and ``tb/`` (tensorboard: loss,
its parts, learning rate, validation mAP). ``--resume DIR`` continues a stopped run where its checkpoint left it.

The frames are preprocessed once when loaded (:class:`~mobimanip.classical.detection.preprocess.Preprocessing`
touches dark frames only), then augmented per batch: SSD's "zoom in" (Liu et al., ECCV 2016, Sec. 3: a random
patch, here of 60-100 % of each side, scaled back to the input; a box is kept, clipped, when its centre lies in
the patch), which makes larger objects cut by the border as the grasp's last views have them, a horizontal flip,
and a brightness and contrast change within +-15 % (the camera's exposure is not exact). The learning rate follows
a cosine from ``learning_rate`` to zero over the budget (steps or minutes, whichever ends first). A validation
split of the training set (``val_images``, the last ids) scores mAP@0.5 with pycocotools every ``eval_every``
steps.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch

import mobimanip
from mobimanip.classical.detection.detector import EVAL_MAX_DETECTIONS, EVAL_SCORE_THRESHOLD, Detector, load_detector
from mobimanip.classical.detection.loss import match_batch, multibox_loss
from mobimanip.classical.detection.model import SSD, DetectorSpec, parameter_count
from mobimanip.classical.detection.preprocess import PRESETS, Preprocessing
from mobimanip.training.detector_data import boxes_per_image, load_coco
from mobimanip.training.progress import progress_bar
from mobimanip.training.results import git_commit, uncommitted_changes


@dataclass(frozen=True)
class DetectorTrainConfig:
    """How a detector is trained.

    Attributes:
        preprocess: a :data:`~mobimanip.classical.detection.preprocess.PRESETS` name.
        lights: train (and validate) on the frames of these light presets only (``None``: all); the ablation of
            a detector that never saw the dark.
        batch_size: frames per gradient step.
        learning_rate: Adam's initial learning rate (cosine to zero over the budget).
        weight_decay: AdamW's decoupled weight decay.
        max_steps: gradient steps in all (across resumes).
        max_minutes: training wall-clock minutes in all (across resumes); ``None``: no limit.
        val_images: frames at the end of the data set kept out of training for validation.
        eval_every: steps between validations.
        checkpoint_every: steps between checkpoints.
        augment: crop, flip and brightness/contrast augmentation.
        crop_prob: share of the frames of a batch that are cropped (SSD's "zoom in"; 0 switches it off).
        seed: seed of the initialisation, the batches and the augmentation.
    """

    preprocess: str = "paper"
    lights: tuple[str, ...] | None = None
    batch_size: int = 32
    learning_rate: float = 3e-3
    weight_decay: float = 1e-4
    max_steps: int = 20_000
    max_minutes: float | None = 45.0
    val_images: int = 300
    eval_every: int = 1000
    checkpoint_every: int = 250
    augment: bool = True
    crop_prob: float = 0.5
    seed: int = 0

    def __post_init__(self) -> None:
        if self.preprocess not in PRESETS:
            raise ValueError(f"preprocess must be one of {sorted(PRESETS)}, got {self.preprocess!r}")
        for name in ("batch_size", "max_steps", "eval_every", "checkpoint_every"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be at least 1, got {getattr(self, name)!r}")
        if self.val_images < 0:
            raise ValueError(f"val_images must be >= 0, got {self.val_images!r}")
        if not 0.0 <= self.crop_prob <= 1.0:
            raise ValueError(f"crop_prob must be within [0, 1], got {self.crop_prob!r}")
        if not self.learning_rate > 0:
            raise ValueError(f"learning_rate must be positive, got {self.learning_rate!r}")
        if self.max_minutes is not None and not self.max_minutes > 0:
            raise ValueError(f"max_minutes must be positive, got {self.max_minutes!r}")


class FrameSet:
    """A dataset folder in memory: frames ``(n, h, w, 3)`` uint8 (preprocessed), their boxes and labels."""

    def __init__(self, folder: str | Path, preprocessing: Preprocessing, size: tuple[int, int] | None = None,
                 progress: bool = True) -> None:
        self.folder = Path(folder)
        self.coco = load_coco(self.folder)
        self.classes = tuple(c["name"] for c in sorted(self.coco["categories"], key=lambda c: c["id"]))
        truth = boxes_per_image(self.coco)
        self.ids = [im["id"] for im in self.coco["images"]]
        self.lights = [im.get("light", "normal") for im in self.coco["images"]]
        frames = []
        for im in progress_bar(self.coco["images"], desc="loading frames", unit="frame", disable=not progress):
            path = self.folder / im["file_name"]
            bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
            if bgr is None:
                raise FileNotFoundError(f"frame {path} named in {self.folder / 'annotations.json'} cannot be read")
            rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
            scale = (1.0, 1.0)
            if size is not None and (rgb.shape[1], rgb.shape[0]) != tuple(size):
                scale = (size[0] / rgb.shape[1], size[1] / rgb.shape[0])
                rgb = cv2.resize(rgb, tuple(size), interpolation=cv2.INTER_AREA)
            frames.append(preprocessing(rgb))
            im["_scale"] = scale
        self.frames = np.stack(frames)
        self.boxes, self.labels = [], []
        for im in self.coco["images"]:
            sx, sy = im.pop("_scale")
            items = truth[im["id"]]
            self.boxes.append(torch.tensor([[b[0] * sx, b[1] * sy, b[2] * sx, b[3] * sy] for b, _ in items],
                                           dtype=torch.float32).reshape(-1, 4))
            self.labels.append(torch.tensor([c for _, c in items], dtype=torch.long))

    def __len__(self) -> int:
        return len(self.ids)

    def batch(self, indices: np.ndarray, rng: np.random.Generator | None = None, crop_prob: float = 0.0
              ) -> tuple[torch.Tensor, list[tuple[torch.Tensor, torch.Tensor]]]:
        """Images ``(b, 3, h, w)`` in [0, 1] and their ``(boxes, labels)``, augmented when ``rng`` is given (a
        ``crop_prob`` share of them cropped first; see the module docstring)."""
        images = torch.from_numpy(self.frames[indices]).permute(0, 3, 1, 2).float().div_(255.0)
        truth = [(self.boxes[i].clone(), self.labels[i]) for i in indices]
        if rng is not None:
            width = images.shape[-1]
            crop = rng.random(len(indices)) < crop_prob
            for k in np.nonzero(crop)[0]:
                images[k], truth[k] = zoom_in(images[k], *truth[k], rng)
            flip = rng.random(len(indices)) < 0.5
            for k in np.nonzero(flip)[0]:
                images[k] = images[k].flip(-1)
                boxes = truth[k][0]
                boxes[:, [0, 2]] = width - boxes[:, [2, 0]]
            gain = torch.from_numpy(rng.uniform(0.85, 1.15, (len(indices), 1, 1, 1))).float()
            contrast = torch.from_numpy(rng.uniform(0.85, 1.15, (len(indices), 1, 1, 1))).float()
            mean = images.mean(dim=(1, 2, 3), keepdim=True)
            images = ((images - mean) * contrast + mean * gain).clamp_(0.0, 1.0)
        return images, truth


#: The smallest side of a "zoom in" patch, as a share of the frame's.
CROP_MIN_SCALE = 0.6


def zoom_in(image: torch.Tensor, boxes: torch.Tensor, labels: torch.Tensor, rng: np.random.Generator
            ) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
    """SSD's "zoom in": a random patch of ``image`` ``(3, h, w)`` (each side ``CROP_MIN_SCALE``-1 of the frame's,
    the frame's aspect) scaled back to ``(h, w)``; the corner ``boxes`` (px) whose centre lies in the patch, clipped
    to it and scaled with it, and their labels."""
    height, width = image.shape[-2:]
    scale = rng.uniform(CROP_MIN_SCALE, 1.0)
    cw, ch = max(1, round(width * scale)), max(1, round(height * scale))
    x, y = int(rng.integers(0, width - cw + 1)), int(rng.integers(0, height - ch + 1))
    patch = torch.nn.functional.interpolate(image[None, :, y:y + ch, x:x + cw], size=(height, width),
                                            mode="bilinear", align_corners=False)[0]
    centre_x, centre_y = (boxes[:, 0] + boxes[:, 2]) / 2, (boxes[:, 1] + boxes[:, 3]) / 2
    keep = (centre_x > x) & (centre_x < x + cw) & (centre_y > y) & (centre_y < y + ch)
    kept = boxes[keep].clone()
    kept[:, [0, 2]] = (kept[:, [0, 2]] - x).clamp(0, cw) * (width / cw)
    kept[:, [1, 3]] = (kept[:, [1, 3]] - y).clamp(0, ch) * (height / ch)
    return patch, (kept, labels[keep])


def coco_detections(detector: Detector, frames: FrameSet, indices: list[int] | np.ndarray,
                    batch_size: int = 64, preprocessed: bool = True) -> list[dict[str, Any]]:
    """The detector's boxes on ``frames[indices]`` as COCO result records (``image_id``, ``category_id``,
    ``bbox`` ``[x, y, w, h]``, ``score``). ``preprocessed``: the frames were preprocessed when loaded, so the
    detector's own preprocessing is skipped."""
    model = detector.model.eval()
    out = []
    indices = list(indices)
    for start in range(0, len(indices), batch_size):
        chunk = indices[start:start + batch_size]
        if preprocessed:
            images = torch.from_numpy(frames.frames[chunk]).permute(0, 3, 1, 2).float().div_(255.0)
            found = model.detect(images, EVAL_SCORE_THRESHOLD, EVAL_MAX_DETECTIONS)
        else:
            found = [None] * len(chunk)
        for i, result in zip(chunk, found, strict=True):
            if result is None:
                dets = detector.for_evaluation()(frames.frames[i])
                boxes = [d.box for d in dets]
                scores = [d.score for d in dets]
                classes = [detector.classes.index(d.name) for d in dets]
            else:
                boxes, scores, classes = result["boxes"].tolist(), result["scores"].tolist(), result["classes"].tolist()
            for b, s, c in zip(boxes, scores, classes, strict=True):
                out.append({"image_id": frames.ids[i], "category_id": int(c) + 1,
                            "bbox": [b[0], b[1], b[2] - b[0], b[3] - b[1]], "score": float(s)})
    return out


def coco_map(coco: dict[str, Any], results: list[dict[str, Any]], image_ids: list[int] | None = None,
             category_ids: list[int] | None = None) -> tuple[float, float]:
    """``(mAP@0.5, mAP@[.5:.95])`` by pycocotools over ``image_ids`` and ``category_ids`` (default: all).

    Categories without any ground truth in the selection are left out of the mean (pycocotools' -1), and an
    empty selection gives NaN.
    """
    import contextlib
    import io

    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    with contextlib.redirect_stdout(io.StringIO()):
        truth = COCO()
        truth.dataset = {k: coco[k] for k in ("images", "annotations", "categories")}
        truth.createIndex()
        if not results:
            return 0.0, 0.0
        found = truth.loadRes(results)
        evaluation = COCOeval(truth, found, "bbox")
        if image_ids is not None:
            evaluation.params.imgIds = list(image_ids)
        if category_ids is not None:
            evaluation.params.catIds = list(category_ids)
        evaluation.params.maxDets = [1, 10, 100]
        evaluation.evaluate()
        evaluation.accumulate()
        evaluation.summarize()
    map_all, map_50 = float(evaluation.stats[0]), float(evaluation.stats[1])
    return (map_50 if map_50 >= 0 else math.nan), (map_all if map_all >= 0 else math.nan)


def gradient_step(model: SSD, optimiser: torch.optim.Optimizer, frames: FrameSet, train_idx: np.ndarray,
                  batch_size: int, rng: np.random.Generator, augment: bool = True, crop_prob: float = 0.0
                  ) -> tuple[float, dict[str, float]]:
    """One step of the multibox loss on a random batch of ``frames[train_idx]`` (augmented, ``crop_prob`` of it
    cropped, when ``augment``); returns the loss and its parts (a non-finite loss is returned before the step,
    which is then not taken)."""
    batch_idx = rng.choice(train_idx, size=min(batch_size, len(train_idx)), replace=False)
    images, truth = frames.batch(batch_idx, rng if augment else None, crop_prob)
    labels, offsets = match_batch(truth, model.defaults)
    locs, confs = model(images)
    loss, parts = multibox_loss(locs, confs, labels, offsets)
    if not torch.isfinite(loss):
        return float(loss), parts
    optimiser.zero_grad(set_to_none=True)
    loss.backward()
    optimiser.step()
    return float(loss.detach()), parts


def f1_optimal_threshold(detector: Detector, frames: FrameSet, indices: np.ndarray,
                         thresholds: np.ndarray | None = None, iou: float = 0.5) -> tuple[float, float]:
    """The operating score threshold: the one of ``thresholds`` (default 0.05-0.6 in steps of 0.05) at which the
    detections on ``frames[indices]`` have the best F1 (a detection is right when it overlaps an unclaimed
    ground-truth box of its class by ``iou``, best scores claiming first). Returns ``(threshold, f1)``."""
    from mobimanip.classical.detection.boxes import box_iou

    thresholds = np.arange(0.05, 0.61, 0.05) if thresholds is None else thresholds
    found = coco_detections(detector, frames, indices)
    by_image: dict[int, list[dict[str, Any]]] = {}
    for r in found:
        by_image.setdefault(r["image_id"], []).append(r)
    best = (float(thresholds[0]), -1.0)
    for t in thresholds:
        hits = false = missed = 0
        for i in indices:
            truth_boxes, truth_labels = frames.boxes[i], frames.labels[i]
            claimed = torch.zeros(len(truth_boxes), dtype=torch.bool)
            for r in sorted((r for r in by_image.get(frames.ids[i], []) if r["score"] >= t), key=lambda r: -r["score"]):
                x, y, w, h = r["bbox"]
                overlaps = box_iou(torch.tensor([[x, y, x + w, y + h]]), truth_boxes)[0] if len(truth_boxes) else None
                if overlaps is not None:
                    overlaps[(truth_labels != r["category_id"]) | claimed] = 0.0
                if overlaps is not None and float(overlaps.max()) >= iou:
                    claimed[int(overlaps.argmax())] = True
                    hits += 1
                else:
                    false += 1
            missed += int((~claimed).sum())
        f1 = 2 * hits / max(1, 2 * hits + false + missed)
        if f1 > best[1]:
            best = (float(round(t, 2)), f1)
    return best


def _lr(config: DetectorTrainConfig, step: int, elapsed_s: float) -> float:
    fraction = step / config.max_steps
    if config.max_minutes is not None:
        fraction = max(fraction, elapsed_s / (60.0 * config.max_minutes))
    return config.learning_rate * 0.5 * (1.0 + math.cos(math.pi * min(fraction, 1.0)))


def train_detector(data: str | Path, out: str | Path, config: DetectorTrainConfig | None = None,
                   spec: DetectorSpec | None = None, resume: bool = False, progress: bool = True,
                   init: Detector | None = None, budget: dict[str, Any] | None = None) -> Path:
    """Train (or, with ``resume``, continue training) a detector into the run folder ``out``; returns the path of
    its best weights.

    Args:
        data: a ``mobimanip detector dataset`` folder.
        out: the run folder (see the module docstring). Without ``resume`` an existing run there is refused.
        config: how to train (ignored on resume: the run's own is used).
        spec: the architecture (default: :class:`DetectorSpec` with the dataset's classes).
        resume: continue the run in ``out`` from its checkpoint.
        init: start from this detector's weights (fine-tuning, as pruning does) instead of at random.
        budget: on resume, a new ``max_steps`` and/or ``max_minutes`` (totals across the parts of the run).
    """
    from torch.utils.tensorboard import SummaryWriter

    out = Path(out)
    checkpoint_path = out / "checkpoint.pt"
    if resume:
        if not checkpoint_path.is_file():
            raise FileNotFoundError(f"nothing to resume: no {checkpoint_path}")
        checkpoint = torch.load(checkpoint_path, map_location="cpu", weights_only=False)
        saved = dict(checkpoint["config"])
        if saved.get("lights") is not None:
            saved["lights"] = tuple(saved["lights"])
        config = config_with(DetectorTrainConfig(**saved), **(budget or {}))
        spec = DetectorSpec.from_dict(checkpoint["spec"])
        data = checkpoint["data"]
    else:
        if checkpoint_path.exists() or (out / "detector.pt").exists():
            raise FileExistsError(f"{out} holds a detector run: --resume it or choose another --out")
        config = config or DetectorTrainConfig()
        checkpoint = None
    preprocessing = PRESETS[config.preprocess]
    torch.manual_seed(config.seed)
    frames = FrameSet(data, preprocessing, size=spec.image_size if spec else None, progress=progress)
    if spec is None:
        spec = init.spec if init is not None else DetectorSpec(classes=frames.classes,
                                                                 image_size=frames.frames.shape[2:0:-1])
    if tuple(spec.classes) != frames.classes:
        raise ValueError(f"the dataset's classes {frames.classes} differ from the detector's {spec.classes}")
    n_val = min(config.val_images, len(frames) // 5)
    train_idx, val_idx = np.arange(len(frames) - n_val), np.arange(len(frames) - n_val, len(frames))
    if config.lights is not None:
        unknown = sorted(set(config.lights) - set(frames.lights))
        if unknown:
            raise ValueError(f"lights {unknown} have no frames in {data} (it has {sorted(set(frames.lights))})")
        chosen = np.array([light in config.lights for light in frames.lights])
        train_idx, val_idx = train_idx[chosen[train_idx]], val_idx[chosen[val_idx]]
        n_val = len(val_idx)
    model = SSD(spec)
    if init is not None:
        model.load_state_dict(init.model.state_dict())
    optimiser = torch.optim.AdamW(model.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay)
    rng = np.random.default_rng(config.seed)
    state: dict[str, Any] = {"step": 0, "elapsed_s": 0.0, "history": [], "best_map50": -1.0}
    if init is not None:  # what the fine-tuned weights were trained on before (kept in the checkpoint's state)
        state["init"] = {k: v for k, v in init.training.items() if k != "history"}
    if checkpoint is not None:
        model.load_state_dict(checkpoint["model"])
        optimiser.load_state_dict(checkpoint["optimiser"])
        rng.bit_generator.state = checkpoint["rng"]
        torch.set_rng_state(checkpoint["torch_rng"])
        state = checkpoint["state"]
    out.mkdir(parents=True, exist_ok=True)
    detector = Detector(model, preprocessing)
    training_doc = {"data": str(data), "config": asdict(config), "parameters": parameter_count(model),
                    "version": mobimanip.__version__, "commit": git_commit(),
                    "uncommitted_changes": uncommitted_changes(),
                    "dataset": json.loads((Path(data) / "dataset.json").read_text())
                    if (Path(data) / "dataset.json").is_file() else {}}

    def save_checkpoint() -> None:
        tmp = checkpoint_path.with_name("checkpoint.pt.tmp")
        torch.save({"model": model.state_dict(), "optimiser": optimiser.state_dict(), "rng": rng.bit_generator.state,
                    "torch_rng": torch.get_rng_state(), "state": state, "config": asdict(config),
                    "spec": spec.to_dict(), "data": str(data)}, tmp)
        tmp.replace(checkpoint_path)
        detector.save(out / "last.pt", {**training_doc, **_progress(state)})
        (out / "train.json").write_text(json.dumps({**training_doc, **_progress(state)}, indent=2))

    def validate() -> None:
        if not n_val:
            return
        model.eval()
        map50, map_all = coco_map(frames.coco, coco_detections(detector, frames, val_idx),
                                  image_ids=[frames.ids[i] for i in val_idx])
        model.train()
        state["history"].append({"step": state["step"], "map50": map50, "map": map_all,
                                 "elapsed_s": round(state["elapsed_s"], 1)})
        writer.add_scalar("val/map50", map50, state["step"])
        writer.add_scalar("val/map", map_all, state["step"])
        if map50 > state["best_map50"]:
            state["best_map50"] = map50
            detector.save(out / "detector.pt", {**training_doc, **_progress(state)})

    torch.set_num_threads(1)  # two trainings share this 2-core machine; one thread each is the faster split
    writer = SummaryWriter(str(out / "tb"))
    budget_s = None if config.max_minutes is None else 60.0 * config.max_minutes
    bar = progress_bar(total=config.max_steps, initial=state["step"], desc="training detector", unit="step",
                       disable=not progress)
    model.train()
    started = time.perf_counter() - state["elapsed_s"]
    try:
        while state["step"] < config.max_steps and (budget_s is None or state["elapsed_s"] < budget_s):
            for group in optimiser.param_groups:
                group["lr"] = _lr(config, state["step"], state["elapsed_s"])
            loss, parts = gradient_step(model, optimiser, frames, train_idx, config.batch_size, rng, config.augment,
                                        config.crop_prob)
            if not math.isfinite(loss):
                raise FloatingPointError(f"the detector's loss became {loss} at step {state['step']}; "
                                         f"the last checkpoint in {out} is intact: resume with a lower learning rate")
            state["step"] += 1
            state["elapsed_s"] = time.perf_counter() - started
            bar.update(1)
            if state["step"] % 20 == 0:
                writer.add_scalar("train/loss", loss, state["step"])
                writer.add_scalar("train/box_loss", parts["box"], state["step"])
                writer.add_scalar("train/class_loss", parts["class"], state["step"])
                writer.add_scalar("train/learning_rate", optimiser.param_groups[0]["lr"], state["step"])
                bar.set_postfix(loss=f"{loss:.2f}", best_map50=f"{state['best_map50']:.3f}", refresh=False)
                if budget_s is not None:  # the bar's ETA from the time budget, not only the step budget
                    bar.set_description(f"training detector ({max(0.0, budget_s - state['elapsed_s']) / 60:.0f} "
                                        f"min left)", refresh=False)
            if state["step"] % config.eval_every == 0:
                validate()
            if state["step"] % config.checkpoint_every == 0:
                save_checkpoint()
        if not state["history"] or state["history"][-1]["step"] != state["step"]:
            validate()
        if not n_val or not (out / "detector.pt").exists():
            detector.save(out / "detector.pt", {**training_doc, **_progress(state)})
        if n_val:  # the score threshold the validation split would choose for the best weights, for the record
            best = load_detector(out / "detector.pt")
            threshold, f1 = f1_optimal_threshold(best, frames, val_idx)
            state["val_f1_threshold"] = {"threshold": threshold, "f1": round(f1, 4),
                                         "operating": best.spec.score_threshold}
    finally:  # Ctrl-C or an error: the progress so far is kept for --resume
        save_checkpoint()
        bar.close()
        writer.close()
    return out / "detector.pt"


def _progress(state: dict[str, Any]) -> dict[str, Any]:
    return {"steps": state["step"], "minutes": round(state["elapsed_s"] / 60.0, 2),
            "best_val_map50": state["best_map50"], "history": state["history"],
            **{key: state[key] for key in ("init", "val_f1_threshold") if key in state}}


def config_with(config: DetectorTrainConfig, **overrides: Any) -> DetectorTrainConfig:
    """``config`` with the overrides that are not ``None``."""
    return replace(config, **{k: v for k, v in overrides.items() if v is not None})


__all__ = ["DetectorTrainConfig", "FrameSet", "coco_detections", "coco_map", "config_with", "f1_optimal_threshold",
           "gradient_step", "train_detector"]
