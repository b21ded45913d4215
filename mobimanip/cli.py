"""The ``mobimanip`` command: ``demo``, ``eval``, ``train``, ``bench``, ``policies``, ``reproduce``, ``export-map``."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence


def _torch_one_thread() -> None:
    """On small machines one torch thread per process is faster for SB3 (and evaluation)."""
    import torch

    torch.set_num_threads(1)


def _cmd_demo(args: argparse.Namespace) -> int:
    from mobimanip.training.demo import run_demo
    from mobimanip.training.evaluate import load_env_kwargs

    files = run_demo(args.env, args.policy, args.seed, args.out, load_env_kwargs(args.env_kwargs))
    print("demo written:")
    for name, path in files.items():
        print(f"  {name:9s} {path.resolve()}")
    return 0


def _cmd_eval(args: argparse.Namespace) -> int:
    from mobimanip.training.evaluate import evaluate, load_env_kwargs, load_policy_kwargs

    _torch_one_thread()
    doc = evaluate(args.env, args.policy, args.episodes, args.seed, load_env_kwargs(args.env_kwargs),
                   load_policy_kwargs(args.policy_kwargs, args.env), out=args.out, progress=not args.quiet)
    summary = doc["summary"]
    print(f"{args.policy} on {args.env}: success rate {summary['success_rate']:.2f} over {args.episodes} episodes")
    for key, stats in summary.items():
        if isinstance(stats, dict):
            mean, std = (f"{v:.6g}" if isinstance(v, int | float) else "n/a" for v in (stats["mean"], stats["std"]))
            print(f"  {key:20s} mean {mean}  std {std}")  # n/a: undefined in some episode (e.g. out of view)
    if args.out:
        print(f"wrote {args.out}")
    return 0


def _cmd_train(args: argparse.Namespace) -> int:
    from mobimanip.training.train import train

    record = train(args.algo, args.env, args.config, args.out, args.variant, args.seed, args.timesteps,
                   args.max_minutes, progress=not args.quiet)
    print(f"trained {record['algo']} on {record['env_id']} ({record['variant'] or 'default'}): "
          f"{record['timesteps']} steps in {record['wall_seconds']:.0f} s ({record['steps_per_s']:.1f} steps/s); "
          f"model {args.out}/model.zip")
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from mobimanip.training.bench import run_bench

    run_bench(args.env, args.seconds, args.out, progress=not args.quiet)
    return 0


def _cmd_policies(args: argparse.Namespace) -> int:
    from mobimanip.policies import list_policies

    for spec in list_policies():
        print(f"{spec.name:16s} {', '.join(spec.env_ids):32s} {spec.description}")
    return 0


def _cmd_reproduce(args: argparse.Namespace) -> int:
    _torch_one_thread()
    if args.what == "localization":
        from mobimanip.training.reproduce_localization import reproduce_localization

        reproduce_localization(args.runs, args.seed, args.out or "reproduce/localization")
    elif args.what == "tracking":
        from mobimanip.training.reproduce_tracking import reproduce_tracking

        reproduce_tracking(args.trials, args.seed, args.out or "reproduce/tracking",
                           tuple(args.part or ("sweep", "table3")))
    return 0


def _cmd_export_map(args: argparse.Namespace) -> int:
    from mobimanip.sim.scenario import load_scenario
    from mobimanip.sim.world import export_map_files

    directory = export_map_files(load_scenario(args.scenario), args.out, args.resolution)
    print(f"wrote {directory / 'map.yaml'}, {directory / 'map.pgm'}, {directory / 'reflectors.yaml'}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mobimanip", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    demo = sub.add_parser("demo", help="one episode of the default scene; pictures and results into --out")
    demo.add_argument("--env", default="mobimanip/Localization-v0")
    demo.add_argument("--policy", default=None, help="registered policy name (default: the env's reference)")
    demo.add_argument("--seed", type=int, default=0)
    demo.add_argument("--out", default="mobimanip_demo")
    demo.add_argument("--env-kwargs", default=None, help="YAML file of env kwargs")
    demo.set_defaults(func=_cmd_demo)

    ev = sub.add_parser("eval", help="evaluate a policy for N seeded episodes; write the results JSON")
    ev.add_argument("--env", required=True)
    ev.add_argument("--policy", required=True, help="registered policy name or path to an SB3 .zip")
    ev.add_argument("--episodes", type=int, default=10)
    ev.add_argument("--seed", type=int, default=0)
    ev.add_argument("--out", default=None, help="results JSON path")
    ev.add_argument("--env-kwargs", default=None, help="YAML file of env kwargs")
    ev.add_argument("--policy-kwargs", default=None, help="configs/ YAML keyed by env id (e.g. configs/amcl.yml)")
    ev.add_argument("--quiet", action="store_true", help="no progress bar")
    ev.set_defaults(func=_cmd_eval)

    tr = sub.add_parser("train", help="train an SB3 agent from a configs/ YAML; model, log and curve into --out")
    tr.add_argument("--algo", default="sac", help="sac, td3 or ppo")
    tr.add_argument("--env", required=True)
    tr.add_argument("--config", default=None, help="YAML keyed by env id (default: configs/<algo>.yml)")
    tr.add_argument("--variant", default=None, help="entry under the env id, e.g. state or detection")
    tr.add_argument("--out", required=True, help="run directory")
    tr.add_argument("--seed", type=int, default=0)
    tr.add_argument("--timesteps", type=int, default=None, help="override the config's n_timesteps")
    tr.add_argument("--max-minutes", type=float, default=None, help="override the config's wall-clock budget")
    tr.add_argument("--quiet", action="store_true")
    tr.set_defaults(func=_cmd_train)

    bench = sub.add_parser("bench", help="env steps/s beside the simulator's raw limits")
    bench.add_argument("--out", default=None, help="JSON path")
    bench.add_argument("--env", action="append", default=None, help="env id (repeatable; default: all)")
    bench.add_argument("--seconds", type=float, default=3.0, help="measuring time per item")
    bench.add_argument("--quiet", action="store_true")
    bench.set_defaults(func=_cmd_bench)

    pol = sub.add_parser("policies", help="list registered policy names")
    pol.set_defaults(func=_cmd_policies)

    rep = sub.add_parser("reproduce", help="regenerate the paper's results in simulation")
    rep.add_argument("what", choices=["localization", "tracking"], help="which results")
    rep.add_argument("--runs", type=int, default=20, help="localization: runs per method for the table")
    rep.add_argument("--trials", type=int, default=10, help="tracking: episodes per table cell / sweep point")
    rep.add_argument("--part", action="append", choices=["sweep", "table3"], default=None,
                     help="tracking: which part (repeatable; default both)")
    rep.add_argument("--seed", type=int, default=0)
    rep.add_argument("--out", default=None, help="output directory (default: reproduce/<what>)")
    rep.set_defaults(func=_cmd_reproduce)

    exp = sub.add_parser("export-map", help="write map.yaml/map.pgm/reflectors.yaml for a scenario YAML")
    exp.add_argument("--scenario", default=None, help="scenario YAML (default: the paper's lobby)")
    exp.add_argument("--out", required=True)
    exp.add_argument("--resolution", type=float, default=0.05, help="metres per cell")
    exp.set_defaults(func=_cmd_export_map)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, KeyError, FileNotFoundError) as err:
        message = err.args[0] if isinstance(err, KeyError) and err.args else err
        print(f"mobimanip {args.command}: error: {message}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
