"""``mobimanip detector ship``: copy trained detector weights into the package with a model card written from
their held-out evaluation, so that every number on the card is one that ``mobimanip detector eval`` measured.

A shipped detector is a folder ``mobimanip/policies/models/<name>/`` holding ``detector.pt``, ``eval.json`` (the
evaluation's results document, on the held-out renders), ``MODEL_CARD.md`` and, for pruned weights, the pruning
log ``prune.json``.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

from mobimanip.envs.detection_scenes import LIGHT_PRESETS as LIGHTS
from mobimanip.policies.shipped import MAX_MODEL_BYTES, MODELS_DIR


def _f(value: Any) -> str:
    return "-" if value is None else f"{value:.3f}"


def _init_row(init: dict[str, Any]) -> str:
    """The card's row for weights fine-tuned from others: what those were trained on."""
    dataset = init.get("dataset", {})
    config = init.get("config", {})
    return (f"| fine-tuned from | weights best on validation at step {init.get('steps')} "
            f"({init.get('minutes', 0):.0f} min; learning rate {config.get('learning_rate')}) on "
            f"{dataset.get('images')} renders of seed {dataset.get('seed')} made by commit "
            f"`{str(dataset.get('commit'))[:7]}`, validation mAP@0.5 {_f(init.get('best_val_map50'))}, commit "
            f"`{str(init.get('commit'))[:7]}` |")


def detector_card(name: str, evaluation: dict[str, Any], machine: str, notes: str = "",
                  prune: dict[str, Any] | None = None) -> str:
    """The model card's Markdown: what the weights were trained on and how, and their held-out evaluation."""
    training = evaluation.get("training", {})
    config = training.get("config", {})
    dataset = training.get("dataset", {})
    held_out = evaluation.get("dataset", {})
    per_light = evaluation["per_light"]
    lines = [f"# {name}", "", "| | |", "| --- | --- |",
             f"| model | single-shot multibox detector, {evaluation.get('parameters')} parameters, input "
             f"{'x'.join(str(v) for v in dataset.get('size', []))} px |",
             f"| preprocessing | `{evaluation.get('preprocessing')}` |",
             f"| training data | {dataset.get('images')} renders of seed {dataset.get('seed')} "
             f"(lights {config.get('lights') or dataset.get('lights')}, {dataset.get('arm_poses')} arm poses), "
             f"commit `{str(dataset.get('commit'))[:7]}` |",
             f"| training | budget {config.get('max_minutes')} min or {config.get('max_steps')} steps, batch "
             f"{config.get('batch_size')}, learning rate {config.get('learning_rate')}, seed {config.get('seed')}; "
             f"these weights are the best on validation (mAP@0.5 {_f(training.get('best_val_map50'))}), at step "
             f"{training.get('steps')} ({training.get('minutes', 0):.0f} min); commit "
             f"`{str(training.get('commit'))[:7]}` |",
             *([_init_row(training["init"])] if training.get("init") else []),
             f"| machine | {machine} |",
             f"| evaluation | {evaluation['frames']} held-out renders of seed {held_out.get('seed')} "
             f"({evaluation['objects']} objects), pycocotools: mAP@0.5 {_f(evaluation['map50'])}, mAP@[.5:.95] "
             f"{_f(evaluation['map'])}; per light " + ", ".join(
                 f"{light} {_f(per_light.get(light, {}).get('map50'))}" for light in LIGHTS) + " |",
             f"| latency | {evaluation['latency_ms']['median']:.1f} ms median per frame at one CPU thread "
             f"({evaluation['fps']:.0f} frames/s; p95 {evaluation['latency_ms']['p95']:.1f} ms) |"]
    if prune is not None:
        before, after = prune.get("start", {}), prune.get("end", {})
        config = prune.get("config", {})
        latency = ""
        if "latency_ms" in before and "latency_ms" in after:
            latency = (f", the network layers' CPU latency {before['latency_ms']:.2f} -> {after['latency_ms']:.2f} ms "
                       f"(NetAdapt's look-up table)")
        budgets = ", ".join(f"{what} at most {config[key]:g} of the original" for key, what in
                            (("target_latency", "latency"), ("target_parameters", "parameters"))
                            if config.get(key) is not None)
        lines.append(f"| pruning | {int(before.get('parameters', 0))} -> {int(after.get('parameters', 0))} parameters "
                     f"(widths {before.get('widths')} -> {after.get('widths')}){latency}, validation mAP@0.5 "
                     f"{_f(before.get('val_map50'))} -> {_f(after.get('val_map50'))}, "
                     f"{len(prune.get('iterations', []))} iterations (`prune.json`)"
                     + (f"; budgets: {budgets}" if budgets else "") + " |")
    lines += ["", f'Load it with `TrackGrasp(detector="learned", detector_weights="{name}")`, '
              f'`mobimanip.classical.detection.detector.load_detector("{name}")` or '
              f"`mobimanip detector eval --weights {name}`.", "",
              "## mAP@0.5 per object", "", "| object | " + " | ".join(LIGHTS) + " |",
              "| --- | " + " | ".join("---:" for _ in LIGHTS) + " |"]
    for obj, per in evaluation["per_object"].items():
        lines.append(f"| {obj} | " + " | ".join(_f(per.get(light, {}).get("map50")) for light in LIGHTS) + " |")
    if notes:
        lines += ["", notes]
    return "\n".join(lines) + "\n"


def ship_detector(weights: str | Path, evaluation: str | Path, name: str, machine: str, notes: str = "",
                  target: Path = MODELS_DIR) -> Path:
    """Copy ``weights`` into ``target/name`` with ``eval.json``, ``MODEL_CARD.md`` and, when it lies beside the
    weights, ``prune.json``; returns the folder.

    Raises:
        FileNotFoundError: a missing weights or evaluation file (naming it).
        ValueError: weights over :data:`MAX_MODEL_BYTES`, or an evaluation of other weights.
    """
    weights, evaluation = Path(weights), Path(evaluation)
    for path in (weights, evaluation):
        if not path.is_file():
            raise FileNotFoundError(f"{path} does not exist")
    if weights.stat().st_size > MAX_MODEL_BYTES:
        raise ValueError(f"{weights} is {weights.stat().st_size / 2**20:.1f} MB; shipped weights are at most "
                         f"{MAX_MODEL_BYTES / 2**20:.0f} MB")
    doc = json.loads(evaluation.read_text())
    if Path(str(doc.get("weights"))).resolve() != weights.resolve():  # a file of the same name is not enough
        raise ValueError(f"{evaluation} evaluates {doc.get('weights')!r}, not {weights}: evaluate these weights "
                         f"with `mobimanip detector eval --weights {weights}`")
    folder = target / name
    folder.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(weights, folder / "detector.pt")
    (folder / "eval.json").write_text(json.dumps(doc, indent=1) + "\n")
    prune_log = weights.with_name("prune.json")
    prune = json.loads(prune_log.read_text()) if prune_log.is_file() else None
    if prune is not None:
        shutil.copyfile(prune_log, folder / "prune.json")
    (folder / "MODEL_CARD.md").write_text(detector_card(name, doc, machine, notes, prune))
    return folder


__all__ = ["detector_card", "ship_detector"]
