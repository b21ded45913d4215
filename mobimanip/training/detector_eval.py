"""``mobimanip detector eval``: mAP@0.5 and mAP@[.5:.95] per object and light preset on held-out renders
(pycocotools), and CPU latency per frame at one thread.

Every detector sees the raw frames and runs its own preprocessing, as it would in the env. mAP is scored on every
box down to a score of 0.01 (``Detector.for_evaluation``: mAP integrates the precision-recall curve, as SSD's and
COCO's evaluations do); the latency is
that of the whole call (preprocessing, resizing, the network and non-maximum suppression), timed frame by frame
on ``latency_frames`` frames after a warm-up, with ``torch.set_num_threads(1)``; several detectors take turns
frame by frame, so that a change in the machine's load hits them alike and their ratios are measured in one run
(timed one after the other on this shared machine, a pruned network once read slower than the full one). Results
go to ``<out>/<name>.json`` and a Markdown table ``<out>/detector_eval.md``.
"""

from __future__ import annotations

import json
import math
import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mobimanip.classical.detection.preprocess import PRESETS, RAW
from mobimanip.training.detector_data import light_split
from mobimanip.training.detector_train import FrameSet, coco_map
from mobimanip.training.progress import progress_bar

#: Frames timed for the latency.
LATENCY_FRAMES = 200


def load_named_detector(weights: str | None, preprocess: str | None = None) -> tuple[str, Any]:
    """``(name, detector)`` for a ``--weights`` value: a weights path, ``None`` or ``"shipped"`` (the shipped
    weights) or ``"color"`` (the colour and contour baseline). ``preprocess`` overrides a learned detector's
    preprocessing."""
    from mobimanip.classical.detection.detector import SHIPPED, SHIPPED_WEIGHTS, load_detector

    if weights == "color":
        from mobimanip.classical.detection.color import ColorContourDetector
        from mobimanip.sim.scenario import load_scenario

        return "color-contour", ColorContourDetector.for_scenario(load_scenario(None))
    if weights == "shipped":
        weights = None
    detector = load_detector(weights)
    if weights in SHIPPED:
        name = f"shipped:{weights}"
    else:
        name = Path(weights).parent.name if weights else f"shipped:{SHIPPED_WEIGHTS.parent.name}"
    if preprocess is not None:
        if preprocess not in PRESETS:
            raise ValueError(f"--preprocess must be one of {sorted(PRESETS)}, got {preprocess!r}")
        detector = replace_preprocessing(detector, PRESETS[preprocess])
        name += f"+{preprocess}"
    return name, detector


def replace_preprocessing(detector: Any, preprocessing: Any) -> Any:
    from mobimanip.classical.detection.detector import Detector

    return Detector(detector.model, preprocessing, detector.training, detector.score_threshold,
                    detector.max_detections)


def evaluate_detector(detector: Any, frames: FrameSet, progress: bool = True,
                      latency_frames: int = LATENCY_FRAMES) -> dict[str, Any]:
    """mAP overall, per light and per object x light, plus latency (unless ``latency_frames`` is 0), of one
    detector on raw ``frames``."""
    results = []
    classes = frames.classes
    scoring = detector.for_evaluation() if hasattr(detector, "for_evaluation") else detector
    for k in progress_bar(range(len(frames)), desc="detecting", unit="frame", disable=not progress):
        found = scoring(frames.frames[k])
        for d in found:
            x0, y0, x1, y1 = d.box
            results.append({"image_id": frames.ids[k], "category_id": classes.index(d.name) + 1,
                            "bbox": [x0, y0, x1 - x0, y1 - y0], "score": d.score})
    by_light = light_split(frames.coco)
    doc: dict[str, Any] = {"frames": len(frames), "objects": len(frames.coco["annotations"]), "per_light": {},
                           "per_object": {}}
    doc["map50"], doc["map"] = coco_map(frames.coco, results)
    for light, ids in by_light.items():
        map50, map_all = coco_map(frames.coco, results, image_ids=ids)
        doc["per_light"][light] = {"map50": map50, "map": map_all, "frames": len(ids)}
    for c, name in enumerate(classes, start=1):
        doc["per_object"][name] = {}
        for light, ids in by_light.items():
            map50, map_all = coco_map(frames.coco, results, image_ids=ids, category_ids=[c])
            doc["per_object"][name][light] = {"map50": map50, "map": map_all}
    if latency_frames:
        doc.update(latency_summary(interleaved_latency_ms([detector], frames, latency_frames)[0]))
    return doc


def interleaved_latency_ms(detectors: list[Any], frames: FrameSet, latency_frames: int = LATENCY_FRAMES
                           ) -> list[list[float]]:
    """Per detector, the latency of each of ``latency_frames`` frames (ms, one thread), after 10 warm-up frames;
    the detectors take turns frame by frame (which goes first rotates), so that load hits all alike."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    latencies: list[list[float]] = [[] for _ in detectors]
    try:
        for k in range(min(latency_frames, len(frames)) + 10):
            frame = frames.frames[k % len(frames)]
            for j in range(len(detectors)):
                i = (j + k) % len(detectors)
                started = time.perf_counter()
                detectors[i](frame)
                if k >= 10:  # warm-up
                    latencies[i].append(1000.0 * (time.perf_counter() - started))
    finally:
        torch.set_num_threads(threads)
    return latencies


def latency_summary(ms: list[float]) -> dict[str, Any]:
    """The results document's ``latency_ms`` (median, 95th percentile, frames, threads) and ``fps``."""
    median = statistics.median(ms)
    return {"latency_ms": {"median": median, "p95": float(np.percentile(ms, 95)), "frames": len(ms), "threads": 1},
            "fps": 1000.0 / median}


def _cell(value: float) -> str:
    return "-" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.3f}"


def markdown_table(docs: dict[str, dict[str, Any]]) -> str:
    """The evaluation as Markdown: one summary row per detector, then mAP@0.5 per object and light."""
    lights = ("normal", "high", "dark")
    lines = ["| detector | parameters | mAP@0.5 | mAP@[.5:.95] | normal | high | dark | latency (ms, 1 thread) | fps |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for name, doc in docs.items():
        per = doc["per_light"]
        lines.append(f"| {name} | {doc.get('parameters', '-')} | {_cell(doc['map50'])} | {_cell(doc['map'])} | "
                     + " | ".join(_cell(per.get(light, {}).get("map50", math.nan)) for light in lights)
                     + f" | {doc['latency_ms']['median']:.1f} | {doc['fps']:.0f} |")
    for name, doc in docs.items():
        lines += ["", f"mAP@0.5 per object, {name}:", "",
                  "| object | normal | high | dark |", "| --- | ---: | ---: | ---: |"]
        for obj, per in doc["per_object"].items():
            lines.append(f"| {obj} | " + " | ".join(_cell(per.get(light, {}).get("map50", math.nan))
                                                   for light in lights) + " |")
    return "\n".join(lines)


def detection_figure(detector: Any, frames: FrameSet, path: Path, per_light: int = 4) -> Path:
    """A grid of held-out frames, ``per_light`` per light preset (rows: normal, high, dark), with the detector's
    boxes, classes, scores and grasp edges drawn in (the paper's Fig. 12)."""
    import cv2

    from mobimanip.classical.detection.output import draw_detections

    rows = []
    for light in ("normal", "high", "dark"):
        picks = [k for k, frame_light in enumerate(frames.lights) if frame_light == light][:per_light]
        if picks:
            rows.append(np.hstack([draw_detections(frames.frames[k], detector(frames.frames[k])) for k in picks]))
    width = max(r.shape[1] for r in rows)
    grid = np.vstack([np.pad(r, ((0, 0), (0, width - r.shape[1]), (0, 0))) for r in rows])
    cv2.imwrite(str(path), cv2.cvtColor(grid, cv2.COLOR_RGB2BGR))
    return path


def evaluate_detectors(data: str | Path, weights: list[str | None], out: str | Path, preprocess: str | None = None,
                       progress: bool = True) -> str:
    """Evaluate each of ``weights`` (see :func:`load_named_detector`) on the dataset ``data``; writes the results
    into ``out`` and returns the Markdown table."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    frames = FrameSet(data, RAW, progress=progress)
    docs, detectors = {}, {}
    for w in weights:
        name, detector = load_named_detector(w, preprocess)
        detectors[name] = detector
        doc = evaluate_detector(detector, frames, progress=progress, latency_frames=0)
        doc.update({"detector": name, "weights": w, "data": str(data)})
        if hasattr(detector, "model"):
            doc["parameters"] = sum(p.numel() for p in detector.model.parameters())
            doc["preprocessing"] = detector.preprocessing.to_dict()
            doc["training"] = {k: v for k, v in detector.training.items() if k != "history"}
        dataset = Path(data) / "dataset.json"
        doc["dataset"] = json.loads(dataset.read_text()) if dataset.is_file() else {}
        docs[name] = doc
    for name, ms in zip(docs, interleaved_latency_ms(list(detectors.values()), frames), strict=True):
        docs[name].update(latency_summary(ms))
        docs[name]["latency_measured_with"] = list(docs)
        stem = name.replace(":", "_").replace("+", "_")
        (out / f"{stem}.json").write_text(json.dumps(docs[name], indent=2))
        detection_figure(detectors[name], frames, out / f"{stem}_detections.png")
    table = markdown_table(docs)
    (out / "detector_eval.md").write_text(table + "\n")
    return table
