"""``mobimanip detector dataset|train|eval|prune``: the arguments and what each runs."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

#: The held-out evaluation renders' default seed (the training data's is 0; docs/protocol.md).
EVAL_DATA_SEED = 1000


def add_arguments(parser: argparse.ArgumentParser, parents: list[argparse.ArgumentParser]) -> None:
    sub = parser.add_subparsers(dest="detector_command", required=True, parser_class=type(parser))

    def command(name: str, help_text: str) -> argparse.ArgumentParser:
        return sub.add_parser(name, help=help_text, description=help_text, parents=parents)

    ds = command("dataset", "render labelled wrist-camera frames of the desk scene (COCO JSON + PNGs)")
    ds.add_argument("--out", required=True, help="dataset folder (must not hold one)")
    ds.add_argument("--images", type=int, default=8000, help="frames to render")
    ds.add_argument("--seed", type=int, default=0, help="seed of everything drawn (training data: 0; held-out: "
                    f"{EVAL_DATA_SEED})")
    ds.add_argument("--size", type=int, nargs=2, default=(160, 120), metavar=("W", "H"), help="frame size, px")
    ds.add_argument("--quiet", action="store_true", help="no progress bar")

    tr = command("train", "train the single-shot detector on a dataset, within a time budget (resumable)")
    tr.add_argument("--data", default=None, help="dataset folder (from `mobimanip detector dataset`)")
    tr.add_argument("--out", default=None, help="run folder (must not hold a run unless --resume)")
    tr.add_argument("--resume", default=None, metavar="DIR", help="continue the run in DIR from its checkpoint")
    tr.add_argument("--preprocess", default=None, help="dark-light preprocessing preset: paper (default), raw, "
                    "equalise-only")
    tr.add_argument("--max-minutes", type=float, default=None,
                    help="wall-clock budget, minutes, in all (default 45; with --resume: a new total)")
    tr.add_argument("--max-steps", type=int, default=None,
                    help="gradient steps in all (default 20000; with --resume: a new total)")
    tr.add_argument("--batch-size", type=int, default=None, help="frames per step (default 32)")
    tr.add_argument("--learning-rate", type=float, default=None, help="initial learning rate (default 3e-3)")
    tr.add_argument("--seed", type=int, default=None, help="seed of initialisation and batches (default 0)")
    tr.add_argument("--lights", nargs="+", default=None, choices=["normal", "high", "dark"],
                    help="train on the frames of these light presets only (default all; the dark ablation)")
    tr.add_argument("--init", default=None, metavar="WEIGHTS",
                    help="fine-tune: start from these weights (a file or shipped name) instead of at random")
    tr.add_argument("--quiet", action="store_true", help="no progress bar")

    ev = command("eval", "mAP per object and light preset (pycocotools) on held-out renders, and CPU latency")
    ev.add_argument("--data", default=None, help="held-out dataset folder (default: render --images frames of "
                    "--seed into --out/data)")
    ev.add_argument("--seed", type=int, default=EVAL_DATA_SEED, help="seed of the held-out renders")
    ev.add_argument("--images", type=int, default=1200, help="frames to render when --data is not given")
    ev.add_argument("--weights", action="append", default=None,
                    help="detector weights (repeatable; default the shipped ones, also named 'shipped'); 'color' "
                         "is the colour and contour baseline")
    ev.add_argument("--preprocess", default=None, help="override the weights' preprocessing preset (the ablation)")
    ev.add_argument("--out", default="detector_eval", help="output folder: results JSON and a table")
    ev.add_argument("--quiet", action="store_true", help="no progress bar")

    pr = command("prune", "NetAdapt-style channel pruning of trained weights, with short fine-tuning")
    pr.add_argument("--weights", default=None, help="weights to prune (default the shipped ones)")
    pr.add_argument("--data", required=True, help="training dataset folder (fine-tuning and the choice of channels)")
    pr.add_argument("--out", required=True, help="run folder for the pruned weights and the pruning log")
    pr.add_argument("--target-parameters", type=_share_or_none, default=0.45,
                    help="parameter budget, a share of the original's, or 'none' (default 0.45)")
    pr.add_argument("--target-latency", type=_share_or_none, default=0.75,
                    help="budget of the network layers' CPU latency (NetAdapt's look-up table), a share of the "
                         "original's, or 'none' (default 0.75)")
    pr.add_argument("--step-share", type=float, default=0.2,
                    help="share of the parameters an iteration on the parameters removes (default 0.2)")
    pr.add_argument("--latency-step-share", type=float, default=0.1,
                    help="share of the latency an iteration on the latency removes (default 0.1)")
    pr.add_argument("--short-steps", type=int, default=150, help="fine-tuning steps per proposal (default 150)")
    pr.add_argument("--final-minutes", type=float, default=12.0, help="fine-tuning of the result, minutes (default 12)")
    pr.add_argument("--seed", type=int, default=0, help="seed of the fine-tuning batches")
    pr.add_argument("--quiet", action="store_true", help="no progress bar")


    sh = command("ship", "copy evaluated weights into the package with a model card written from their evaluation")
    sh.add_argument("--weights", required=True, help="the weights file (a prune.json beside it ships too)")
    sh.add_argument("--eval", required=True, dest="evaluation",
                    help="their results file from `mobimanip detector eval` (<out>/<name>.json)")
    sh.add_argument("--name", required=True, help="the name they will load by (e.g. detector-ssd)")
    sh.add_argument("--machine", default=None, help="what they were trained on (default: this machine)")
    sh.add_argument("--notes", default="", help="a paragraph for the card: what they are good and bad at")


def run(args: argparse.Namespace) -> int:
    return {"dataset": _dataset, "train": _train, "eval": _eval, "prune": _prune,
            "ship": _ship}[args.detector_command](args)


def _dataset(args: argparse.Namespace) -> int:
    from mobimanip.training.detector_data import write_dataset

    path = write_dataset(args.out, args.images, args.seed, size=tuple(args.size), progress=not args.quiet,
                         log=None if args.quiet else print)
    print(f"wrote {args.images} frames and {path}")
    return 0


def _train(args: argparse.Namespace) -> int:
    from mobimanip.training.detector_train import DetectorTrainConfig, config_with, train_detector

    if args.resume:
        path = train_detector(None, args.resume, resume=True, progress=not args.quiet,
                              budget={"max_steps": args.max_steps, "max_minutes": args.max_minutes})
    else:
        if not args.data or not args.out:
            raise ValueError("detector train needs --data and --out (or --resume DIR)")
        config = config_with(DetectorTrainConfig(), preprocess=args.preprocess, max_minutes=args.max_minutes,
                             max_steps=args.max_steps, batch_size=args.batch_size, learning_rate=args.learning_rate,
                             seed=args.seed, lights=tuple(args.lights) if args.lights else None)
        init = None
        if args.init:
            from mobimanip.classical.detection.detector import load_detector

            init = load_detector(args.init)
        path = train_detector(args.data, args.out, config, progress=not args.quiet, init=init)
    doc: dict[str, Any] = json.loads((path.parent / "train.json").read_text())
    print(f"wrote {path}: {doc['steps']} steps in {doc['minutes']:.1f} min, best validation mAP@0.5 "
          f"{doc['best_val_map50']:.3f}")
    return 0


def _eval(args: argparse.Namespace) -> int:
    from mobimanip.training.detector_eval import evaluate_detectors

    data = args.data
    if data is None:
        from mobimanip.training.detector_data import write_dataset

        data = Path(args.out) / "data"
        if not (data / "annotations.json").is_file():
            write_dataset(data, args.images, args.seed, progress=not args.quiet)
    print(evaluate_detectors(data, args.weights or [None], args.out, preprocess=args.preprocess,
                             progress=not args.quiet))
    return 0


def _share_or_none(text: str) -> float | None:
    """A budget argument: a share in (0, 1) (checked by PruneConfig) or ``none``."""
    if text.strip().lower() == "none":
        return None
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a share in (0, 1) or 'none', got {text!r}") from None


def _prune(args: argparse.Namespace) -> int:
    from mobimanip.training.detector_prune import PruneConfig, prune_detector

    config = PruneConfig(target_parameters=args.target_parameters, target_latency=args.target_latency,
                         step_share=args.step_share, latency_step_share=args.latency_step_share,
                         short_steps=args.short_steps, final_minutes=args.final_minutes, seed=args.seed)
    print(prune_detector(args.weights, args.data, args.out, config, progress=not args.quiet))
    return 0


def _ship(args: argparse.Namespace) -> int:
    from mobimanip.training.detector_ship import ship_detector
    from mobimanip.training.leaderboard import machine

    folder = ship_detector(args.weights, args.evaluation, args.name, args.machine or machine(), args.notes)
    print(f"shipped {args.weights} as {args.name} in {folder} (MODEL_CARD.md, eval.json)")
    return 0
