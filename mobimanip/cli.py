"""The ``mobimanip`` command: ``demo``, ``eval``, ``train``, ``record``, ``bc``, ``leaderboard``, ``bench``,
``sweep``, ``policies``, ``reproduce``, ``export-map``, ``map``, ``detector`` (``dataset``, ``train``, ``eval``,
``prune``).

A user error (a bad flag value, a missing or malformed file, an unknown env kwarg, a policy that does not
fit the env) ends in one line, ``mobimanip COMMAND: error: ...``, and exit status 2; Ctrl-C keeps what the
command had finished, says so in one line and exits 130. ``--debug`` shows the traceback instead.
"""

from __future__ import annotations

import argparse
import sys
import textwrap
from collections.abc import Callable, Sequence
from typing import Any

import mobimanip
from mobimanip.protocol import TEST_SEEDS

DESCRIPTION = """Gymnasium environments and reference policies for reflector-enhanced mobile manipulation.

A user error ends in one line and exit status 2; Ctrl-C keeps what a command had finished and exits 130;
--debug shows tracebacks."""

#: Exit status of a user error (as argparse's) and of Ctrl-C (128 + SIGINT).
EXIT_USAGE, EXIT_INTERRUPTED = 2, 130


def _torch_one_thread() -> None:
    """On small machines one torch thread per process is faster for SB3 (and evaluation)."""
    import torch

    torch.set_num_threads(1)


def _env_kwargs(args: argparse.Namespace) -> tuple[dict[str, Any], dict[str, str]]:
    """The env kwargs of ``--env-kwargs FILE`` and ``--env-kwarg KEY=VALUE`` (the flags win), with their sources."""
    from mobimanip.training.evaluate import gather_env_kwargs

    return gather_env_kwargs(args.env_kwargs, args.env_kwarg)


def _cmd_demo(args: argparse.Namespace) -> int:
    from mobimanip.training.demo import run_demo

    env_kwargs, origins = _env_kwargs(args)
    files = run_demo(args.env, args.policy, args.seed, args.out, env_kwargs, origins, log=print, video=args.video,
                     target_object=args.target)
    print("demo written:")
    for name, path in files.items():
        print(f"  {name:9s} {path.resolve()}")
    return 0


def _cmd_eval(args: argparse.Namespace) -> int:
    from mobimanip.training.evaluate import evaluate, format_summary, load_policy_kwargs

    _torch_one_thread()
    env_kwargs, origins = _env_kwargs(args)
    doc = evaluate(args.env, args.policy, args.episodes, args.seed, env_kwargs,
                   load_policy_kwargs(args.policy_kwargs, args.env), out=args.out, progress=not args.quiet,
                   resume=args.resume, env_kwargs_origins=origins, log=print)
    print(format_summary(doc))
    if args.out:
        print(f"wrote {args.out}")
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    from mobimanip.training.evaluate import load_policy_kwargs, parse_env_kwarg
    from mobimanip.training.run_robot import format_runs, run_policy

    _torch_one_thread()
    env_kwargs, _ = _env_kwargs(args)
    options = dict(parse_env_kwarg(text) for text in args.reset_option or ())
    records = run_policy(args.env, args.policy, args.backend, args.episodes, args.seed, env_kwargs,
                         load_policy_kwargs(args.policy_kwargs, args.env), max_steps=args.max_steps,
                         profile=args.profile, reset_options=options, bag=args.bag, progress=not args.quiet,
                         log=print)
    print(format_runs(records))
    return 0


def _cmd_train(args: argparse.Namespace) -> int:
    from mobimanip.training.train import resume_training, train

    if args.resume:
        if args.env or args.out:
            raise ValueError("--resume DIR continues the run in DIR with its own env and config; drop --env/--out")
        record = resume_training(args.resume, args.timesteps, args.max_minutes, progress=not args.quiet, log=print)
        out = args.resume
    else:
        if not args.env or not args.out:
            raise ValueError("train needs --env ID and --out DIR (or --resume DIR to continue a run)")
        record = train(args.algo, args.env, args.config, args.out, args.variant, args.seed, args.timesteps,
                       args.max_minutes, progress=not args.quiet, her=args.her, n_envs=args.n_envs,
                       eval_freq=args.eval_freq, eval_episodes=args.eval_episodes, init_from=args.init_from,
                       demos=args.demos, log=print)
        out = args.out
    print(f"trained {record['algo']} on {record['env_id']} ({record['variant'] or 'default'}): "
          f"{record['timesteps']} steps in {record['wall_seconds']:.0f} s ({record['steps_per_s']:.1f} steps/s); "
          f"model {out}/model.zip")
    return 0


def _cmd_record(args: argparse.Namespace) -> int:
    from mobimanip.training.evaluate import load_policy_kwargs
    from mobimanip.training.record import record

    _torch_one_thread()
    env_kwargs, _ = _env_kwargs(args)
    if args.format in ("ros1", "ros2"):
        from mobimanip.robot_io.rosbag import bag_path
        from mobimanip.training.progress import progress_bar
        from mobimanip.training.record_bag import record_bag

        for seed in progress_bar(range(args.seed, args.seed + args.episodes), desc="recording bags", unit="ep",
                                 disable=args.quiet):
            doc = record_bag(args.env, args.policy, seed, args.out, args.format, env_kwargs,
                             load_policy_kwargs(args.policy_kwargs, args.env))
            print(f"{bag_path(args.out, args.env, args.policy, seed, args.format)}: {doc['steps']} steps, "
                  f"success {doc['is_success']}")
        return 0
    path = record(args.env, args.policy, args.episodes, args.seed, args.out, env_kwargs, args.dataset_id,
                  progress=not args.quiet, overwrite=args.overwrite,
                  policy_kwargs=load_policy_kwargs(args.policy_kwargs, args.env))
    print(f"dataset written: {path}\nload it with MINARI_DATASETS_PATH={args.out} and minari.load_dataset(...)")
    return 0


def _cmd_bc(args: argparse.Namespace) -> int:
    from mobimanip.training.imitation import behaviour_clone
    from mobimanip.training.record import load_demonstrations, recorded_metadata
    from mobimanip.training.train import algorithm_kwargs, load_train_config

    _torch_one_thread()
    hyper = None
    if args.config is not None or args.variant is not None:
        env_id = recorded_metadata(load_demonstrations(args.dataset))["env_id"]
        entry = load_train_config(args.config, env_id, args.variant, args.algo)
        hyper = algorithm_kwargs(entry)
    path = behaviour_clone(args.dataset, args.algo, args.out, args.epochs, args.batch_size, args.seed,
                           learning_rate=args.lr, hyperparameters=hyper, overwrite=args.overwrite,
                           progress=not args.quiet)
    print(f"cloned policy written: {path}")
    return 0


def _cmd_dagger(args: argparse.Namespace) -> int:
    from mobimanip.training.dagger import DaggerConfig, dagger, resume_dagger
    from mobimanip.training.evaluate import load_policy_kwargs
    from mobimanip.training.train import load_train_config

    _torch_one_thread()
    if args.resume is not None:
        path = resume_dagger(args.resume, args.iterations, args.max_minutes, progress=not args.quiet)
    else:
        if args.env is None or args.expert is None or args.out is None:
            raise ValueError("mobimanip dagger needs --env, --expert and --out (or --resume DIR)")
        entry = load_train_config(args.config, args.env, args.variant, args.algo)
        defaults = DaggerConfig()
        config = DaggerConfig(iterations=args.iterations or defaults.iterations, episodes=args.episodes,
                              beta_decay=args.beta_decay, epochs=args.epochs, batch_size=args.batch_size,
                              learning_rate=args.lr, dev_episodes=args.dev_episodes,
                              max_minutes=args.max_minutes or defaults.max_minutes)
        path = dagger(args.env, args.expert, args.out, entry, config, args.seed, algo=args.algo,
                      overwrite=args.overwrite, progress=not args.quiet,
                      expert_kwargs=load_policy_kwargs(args.expert_kwargs, args.env))
    print(f"learned policy written: {path}")
    return 0


def _cmd_leaderboard(args: argparse.Namespace) -> int:
    from mobimanip.training.leaderboard import EPISODES, QUICK_EPISODES, add_results, build_leaderboard

    _torch_one_thread()
    episodes = args.episodes or (QUICK_EPISODES if args.quick else EPISODES)
    results = args.results or ("leaderboard_results/quick" if args.quick else "leaderboard_results")
    out = args.out or ("leaderboard_quick" if args.quick else ".")
    for file in args.add or []:
        print(f"added {add_results(file, results, episodes)}")
    learned: dict[str, list[str]] = {}
    for item in args.learned or []:
        name, sep, dirs = item.partition("=")
        if not sep or not name or not dirs:
            raise ValueError(f"--learned expects NAME=RUN_DIR[,RUN_DIR...] (one run per training seed), got {item!r}")
        learned[name] = dirs.split(",")
    text = build_leaderboard(out, results, episodes, args.env, learned, run=not args.no_run,
                             progress=not args.quiet, log=print)
    print(text)
    print(f"wrote {out}/LEADERBOARD.md")
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    from mobimanip.training.sweep import run_sweep

    _torch_one_thread()
    rows = run_sweep(args.config, args.ray, progress=not args.quiet, log=print)
    for r in rows:
        print(f"{r['row']:24s} seed {r['seed']}: success {r['success_rate']:.2f} after {r['timesteps']} steps "
              f"({r['results_file']})")
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    _torch_one_thread()  # as training runs it (the learned detector's inference is in the step)
    if args.peers:
        import json
        from pathlib import Path

        from mobimanip.training.bench_peers import bench_peers, format_peers

        report = bench_peers(seconds=max(args.seconds, 1.0))
        print(format_peers(report))
        if args.out:
            Path(args.out).write_text(json.dumps({"peers": report}, indent=2) + "\n")
            print(f"wrote {args.out}")
        return 0
    if args.watchdog:
        import json
        from pathlib import Path

        from mobimanip.training.bench_watchdog import bench_watchdog, format_watchdog

        report = bench_watchdog(progress=not args.quiet)
        print(format_watchdog(report))
        if args.out:
            Path(args.out).write_text(json.dumps({"watchdog": report}, indent=2) + "\n")
            print(f"wrote {args.out}")
        return 0
    if args.training:
        import json
        from pathlib import Path

        from mobimanip.training.bench_training import bench_training, format_training

        report = bench_training(args.env[0] if args.env else "mobimanip/TrackGrasp-v0",
                                None if args.env else {"obs_mode": "state"})
        print(format_training(report))
        if args.out:
            Path(args.out).write_text(json.dumps({"training": report}, indent=2) + "\n")
            print(f"wrote {args.out}")
        return 0
    from mobimanip.training.bench import run_bench

    run_bench(args.env, args.seconds, args.out, progress=not args.quiet)
    return 0


def _cmd_policies(args: argparse.Namespace) -> int:
    from mobimanip.policies import list_policies

    specs = list_policies()
    width = max(len("policy"), *(len(spec.name) for spec in specs))
    print(f"{'policy':{width}s} {'env ids':28s} {'needs env kwargs':22s} description")
    for spec in specs:
        needs = ", ".join(f"{k}={v}" for k, v in spec.env_kwargs.items()) or "-"
        print(f"{spec.name:{width}s} {', '.join(spec.env_ids):28s} {needs:22s} {spec.description}")
    print("or the path of an SB3 model .zip from `mobimanip train` (it brings the env kwargs of its train.json)")
    return 0


def _cmd_reproduce(args: argparse.Namespace) -> int:
    _torch_one_thread()
    seed = args.seed if args.seed is not None else (TEST_SEEDS[0] if args.what == "approach" else 0)
    if args.what == "localization":
        from mobimanip.training.reproduce_localization import reproduce_localization

        env_id = args.env or "mobimanip/Localization-v0"
        if env_id not in ("mobimanip/Localization-v0", "mobimanip/Localization-v1"):
            raise ValueError(f"--env must be mobimanip/Localization-v0 or -v1 for localization, got {env_id!r}")
        default_out = "reproduce/localization" + ("" if env_id.endswith("-v0") else "-v1")
        reproduce_localization(args.runs, seed, args.out or default_out, env_id=env_id)
    elif args.what == "tracking":
        from mobimanip.training.reproduce_tracking import reproduce_tracking

        env_id = args.env or "mobimanip/TrackGrasp-v0"
        if env_id not in ("mobimanip/TrackGrasp-v0", "mobimanip/TrackGrasp-v1"):
            raise ValueError(f"--env must be mobimanip/TrackGrasp-v0 or -v1 for tracking, got {env_id!r}")
        default_out = "reproduce/tracking" + ("" if env_id.endswith("-v0") else "-v1")
        if args.detector is not None:
            default_out += f"-{args.detector}"
        reproduce_tracking(args.trials, seed, args.out or default_out, tuple(args.part or ("sweep", "table3")),
                           env_id=env_id, detector=args.detector)
    elif args.what == "approach":
        from mobimanip.training.reproduce_approach import reproduce_approach

        if args.episodes < 1:
            raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
        print(reproduce_approach(args.episodes, seed, args.out or "reproduce/approach"))
    elif args.what == "pick":
        from mobimanip.training.reproduce_pick import reproduce_pick

        env_id = args.env or "mobimanip/MobilePick-v0"
        if env_id not in ("mobimanip/MobilePick-v0", "mobimanip/MobilePick-v1"):
            raise ValueError(f"--env must be mobimanip/MobilePick-v0 or -v1 for pick, got {env_id!r}")
        pick_seed = args.seed if args.seed is not None else TEST_SEEDS[0]
        default_out = "reproduce/pick" + ("" if env_id.endswith("-v0") else "-v1")
        print(reproduce_pick(args.runs, pick_seed, args.out or default_out, env_id=env_id))
    return 0


def _cmd_detector(args: argparse.Namespace) -> int:
    _torch_one_thread()
    from mobimanip.training import detector_cli

    return detector_cli.run(args)


def _cmd_export_map(args: argparse.Namespace) -> int:
    from mobimanip.sim.scenario import load_scenario
    from mobimanip.sim.world import export_map_files

    directory = export_map_files(load_scenario(args.scenario), args.out, args.resolution)
    print(f"wrote {directory / 'map.yaml'}, {directory / 'map.pgm'}, {directory / 'reflectors.yaml'}")
    return 0


def _cmd_map(args: argparse.Namespace) -> int:
    from mobimanip.training.mapping import MappingSettings, build_map
    from mobimanip.training.progress import progress_bar

    settings = MappingSettings()
    bar = progress_bar(desc="mapping run", unit="scan", disable=args.quiet)  # the tour decides its length
    done = [0]

    def advance(step: int, _: int) -> None:
        bar.update(step - done[0])
        done[0] = step

    try:
        directory, record = build_map(args.scenario, args.seed, args.out, settings, advance)
    finally:
        bar.close()
    aligned = record["survey_error_aligned_m"]
    print(f"wrote {directory}: {record['scans']} scans; SLAM pose error {record['pose_error_m']['mean'] * 100:.1f} cm "
          f"mean ({record['pose_error_m']['max'] * 100:.1f} max); survey error {aligned['mean'] * 100:.2f} cm mean "
          f"({aligned['max'] * 100:.2f} max) once the map's rigid offset from the world "
          f"({record['survey_error_m']['mean'] * 100:.1f} cm raw) is taken out")
    return 0


def _epilog() -> str:
    """The registered env ids and policies (imported only when help is shown)."""
    from mobimanip.policies import list_policies

    names = ", ".join(spec.name for spec in list_policies())
    lines = [f"env ids: {', '.join(mobimanip.ENV_IDS)}", f"policies: {names} (details: mobimanip policies)"]
    return "\n".join(textwrap.fill(line, 100, subsequent_indent="  ", break_on_hyphens=False) for line in lines)


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Shows each option's default (except None and False, which say nothing) and keeps the epilog's lines."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        if action.default is None or action.default is False:
            return action.help
        return super()._get_help_string(action)


class _Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose epilog may be computed when help is shown (``epilog_factory``)."""

    def __init__(self, *args: Any, epilog_factory: Callable[[], str] | None = None, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", _HelpFormatter)
        super().__init__(*args, **kwargs)
        self.epilog_factory = epilog_factory

    def format_help(self) -> str:
        if self.epilog_factory is not None:
            self.epilog = self.epilog_factory()
        return super().format_help()


def _add_env_kwargs_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--env-kwargs", default=None, metavar="FILE",
                        help="YAML file of env kwargs, or the name of a packaged example (mobimanip/configs/"
                             "env_kwargs/, e.g. TrackGrasp-v0_fast_target)")
    parser.add_argument("--env-kwarg", action="append", default=None, metavar="KEY=VALUE",
                        help="one env kwarg, the value read as YAML (repeatable; wins over --env-kwargs), "
                             "e.g. --env-kwarg object_speed=0.1 --env-kwarg camera_size=[64,64]")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="mobimanip", description=DESCRIPTION, epilog_factory=_epilog)
    parser.add_argument("--version", action="version", version=f"mobimanip {mobimanip.__version__}")
    parser.add_argument("--debug", action="store_true", help="show the traceback of an error")
    # Also after the command (`mobimanip eval ... --debug`); SUPPRESS keeps the top-level flag's value.
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                        help="show the traceback of an error")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    def command(name: str, help_text: str, **kwargs: Any) -> argparse.ArgumentParser:
        return sub.add_parser(name, help=help_text, description=help_text, parents=[common], **kwargs)

    demo = command("demo", "one episode of the default scene; pictures and results into --out",
                   epilog_factory=_epilog)
    demo.add_argument("--env", default="mobimanip/MobilePick-v0", help="registered env id (default: the whole task)")
    demo.add_argument("--policy", default=None, help="registered policy name (default: the env's reference)")
    demo.add_argument("--seed", type=int, default=0, help="the episode's reset seed")
    demo.add_argument("--out", default="mobimanip_demo", help="output directory")
    demo.add_argument("--video", nargs="?", const="episode.mp4", default=None, metavar="FILE",
                      help="MobilePick: also write a video of the episode (.mp4 or .gif; default episode.mp4 in --out)")
    demo.add_argument("--target", default=None, metavar="OBJECT",
                      help="MobilePick: the object the operator names (default: one drawn from the seed)")
    _add_env_kwargs_options(demo)
    demo.set_defaults(func=_cmd_demo)

    ev = command("eval", "evaluate a policy for N seeded episodes; write the results JSON (after every episode)",
                 epilog_factory=_epilog)
    ev.add_argument("--env", required=True, help="registered env id")
    ev.add_argument("--policy", required=True, help="registered policy name or path to an SB3 .zip")
    ev.add_argument("--episodes", type=int, default=10, help="episodes, seeded --seed, --seed + 1, ...")
    ev.add_argument("--seed", type=int, default=0, help="seed of the first episode")
    ev.add_argument("--out", default=None, help="results JSON path")
    ev.add_argument("--resume", action="store_true",
                    help="continue the interrupted run in --out (same arguments): run only its missing seeds")
    _add_env_kwargs_options(ev)
    ev.add_argument("--policy-kwargs", default=None,
                    help="YAML keyed by env id: a path, or a packaged config by name (e.g. amcl)")
    ev.add_argument("--quiet", action="store_true", help="no progress bar")
    ev.set_defaults(func=_cmd_eval)

    run = command("run", "drive a stage with a policy through a backend (the simulator; the same policy object a "
                         "robot backend would drive)")
    run.add_argument("--env", required=True, help="registered env id (the stage whose observations and actions)")
    run.add_argument("--policy", required=True, help="registered policy name or path to an SB3 .zip")
    run.add_argument("--backend", default="sim",
                     help="sim (default), ros (a robot behind rosbridge: --profile), loopback (the simulator behind "
                          "a rosbridge server on 127.0.0.1, over the ros backend's link), or rosbag (replay --bag)")
    run.add_argument("--profile", default=None, help="robot profile YAML for --backend ros (or 'example')")
    run.add_argument("--bag", default=None, help="the bag for --backend rosbag (from mobimanip record --format ros1)")
    run.add_argument("--reset-option", action="append", default=None, metavar="KEY=VALUE",
                     help="the operator's task input on a robot, read as YAML, e.g. --reset-option "
                          "target=[7.5,3.0,1.57] (repeatable)")
    run.add_argument("--episodes", type=int, default=1, help="episodes, seeded --seed, --seed + 1, ...")
    run.add_argument("--seed", type=int, default=0, help="seed of the first episode")
    run.add_argument("--max-steps", type=int, default=None, help="end an episode after this many commands")
    _add_env_kwargs_options(run)
    run.add_argument("--policy-kwargs", default=None, help="YAML keyed by env id: a path, or a packaged config")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.set_defaults(func=_cmd_run)

    tr = command("train", "train an SB3 agent from a packaged or given config; model, log and curve into --out; "
                          "--resume DIR continues a stopped run")
    tr.add_argument("--algo", default="sac", help="ppo, sac, td3 or tqc (sb3-contrib)")
    tr.add_argument("--env", default=None, help="registered env id")
    tr.add_argument("--config", default=None,
                    help="YAML keyed by env id: a path, or a packaged config by name (default: packaged <algo>.yml)")
    tr.add_argument("--variant", default=None, help="entry under the env id, e.g. state or detection")
    tr.add_argument("--out", default=None, help="run directory")
    tr.add_argument("--resume", default=None, metavar="DIR",
                    help="continue the run in DIR from its last checkpoint (model, replay buffer, step count)")
    tr.add_argument("--her", action="store_true",
                    help="train on the env's goal-conditioned variant with HER (sac, td3, tqc)")
    tr.add_argument("--n-envs", type=int, default=None, help="envs stepped in subprocesses (config: n_envs)")
    tr.add_argument("--eval-freq", type=int, default=None,
                    help="steps between evaluations on development seeds, 0 for none (default 10000)")
    tr.add_argument("--eval-episodes", type=int, default=None, help="development seeds per evaluation (default 10)")
    tr.add_argument("--init-from", default=None, metavar="MODEL",
                    help="start from this cloned policy (a model zip or run directory from mobimanip bc)")
    tr.add_argument("--demos", default=None, metavar="DATASET",
                    help="put this dataset (from mobimanip record) into the replay buffer first")
    tr.add_argument("--seed", type=int, default=0, help="seed of the agent and the env")
    tr.add_argument("--timesteps", type=int, default=None, help="override the config's n_timesteps")
    tr.add_argument("--max-minutes", type=float, default=None, help="override the config's wall-clock budget")
    tr.add_argument("--quiet", action="store_true", help="no progress bar")
    tr.set_defaults(func=_cmd_train)

    rec = command("record", "write a reference policy's episodes as a Minari dataset (demonstrations)")
    rec.add_argument("--env", required=True, help="registered env id")
    rec.add_argument("--policy", required=True, help="registered policy name")
    rec.add_argument("--episodes", type=int, default=100, help="episodes, seeded --seed, --seed + 1, ...")
    rec.add_argument("--seed", type=int, default=0, help="seed of the first episode (development seeds: 0-99)")
    rec.add_argument("--out", required=True,
                     help="datasets folder (Minari's MINARI_DATASETS_PATH), or the bags' folder")
    rec.add_argument("--format", default="minari", choices=["minari", "ros1", "ros2"],
                     help="a Minari dataset (default), or one bag per episode (ROS 1 .bag, ROS 2 folder; the base "
                          "stages, and MobilePick made as for a robot: --env-kwargs MobilePick-v0_robot)")
    rec.add_argument("--dataset-id", default=None, help="Minari dataset id (default from env, obs mode and policy)")
    rec.add_argument("--overwrite", action="store_true", help="replace an existing dataset of that id")
    _add_env_kwargs_options(rec)
    rec.add_argument("--policy-kwargs", default=None, help="YAML keyed by env id: a path, or a packaged config")
    rec.add_argument("--quiet", action="store_true", help="no progress bar")
    rec.set_defaults(func=_cmd_record)

    bc = command("bc", "behaviour cloning: fit a SAC/TQC actor to a recorded dataset; model zip into --out")
    bc.add_argument("--dataset", required=True, help="dataset folder or Minari id from mobimanip record")
    bc.add_argument("--algo", default="sac", help="sac or tqc")
    bc.add_argument("--out", required=True, help="run directory")
    bc.add_argument("--epochs", type=int, default=100, help="passes over the transitions")
    bc.add_argument("--batch-size", type=int, default=256, help="minibatch size")
    bc.add_argument("--lr", type=float, default=1e-3, help="Adam learning rate")
    bc.add_argument("--seed", type=int, default=0, help="seed of the network and the minibatch order")
    bc.add_argument("--config", default=None,
                    help="training config whose network to build (so that train --init-from can reuse it)")
    bc.add_argument("--variant", default=None, help="entry under the env id of --config")
    bc.add_argument("--overwrite", action="store_true", help="replace a model already in --out")
    bc.add_argument("--quiet", action="store_true", help="no progress bar")
    bc.set_defaults(func=_cmd_bc)

    dg = command("dagger", "DAgger: a reference policy labels the states a SAC/TQC actor visits (iteration 0 clones "
                           "the expert's episodes); model zip into --out; --resume DIR continues a stopped run")
    dg.add_argument("--env", default=None, help="registered env id")
    dg.add_argument("--expert", default=None, help="registered reference policy that labels the states")
    dg.add_argument("--expert-kwargs", default=None,
                    help="the expert's kwargs: YAML keyed by env id, a path or a packaged config (teacher/docking)")
    dg.add_argument("--out", default=None, help="run directory")
    dg.add_argument("--resume", default=None, metavar="DIR", help="continue the run in DIR")
    dg.add_argument("--algo", default="sac", help="sac or tqc: the model whose actor learns")
    dg.add_argument("--config", default=None,
                    help="training config of the student (env kwargs, env_wrapper, network; default <algo>.yml)")
    dg.add_argument("--variant", default=None, help="entry under the env id of --config, e.g. state")
    dg.add_argument("--iterations", type=int, default=None,
                    help="rounds of collection and fitting (default 5; with --resume: the new total)")
    dg.add_argument("--episodes", type=int, default=40, help="episodes per iteration")
    dg.add_argument("--beta-decay", type=float, default=0.5, help="expert's share of actions: decay**iteration")
    dg.add_argument("--epochs", type=int, default=20, help="passes over all data after each iteration")
    dg.add_argument("--batch-size", type=int, default=256, help="minibatch size")
    dg.add_argument("--lr", type=float, default=1e-3, help="Adam learning rate")
    dg.add_argument("--dev-episodes", type=int, default=20, help="development seeds evaluated after each iteration")
    dg.add_argument("--max-minutes", type=float, default=None,
                    help="wall-clock budget of the run (default 60; with --resume: the new total)")
    dg.add_argument("--seed", type=int, default=0, help="training seed")
    dg.add_argument("--overwrite", action="store_true", help="start afresh in a folder that holds a run")
    dg.add_argument("--quiet", action="store_true", help="no progress bars")
    dg.set_defaults(func=_cmd_dagger)

    lb = command("leaderboard", "every policy on every stage env on the test seeds: LEADERBOARD.md and a PNG per stage")
    lb.add_argument("--quick", action="store_true", help="5 episodes per policy, into leaderboard_quick/ (minutes)")
    lb.add_argument("--episodes", type=int, default=None, help="test seeds per policy (default 100; --quick 5)")
    lb.add_argument("--env", action="append", default=None, help="stage env id (repeatable; default: every stage)")
    lb.add_argument("--out", default=None, help="where LEADERBOARD.md goes (default: . ; --quick: leaderboard_quick)")
    lb.add_argument("--results", default=None,
                    help="results files folder, reused when valid (default leaderboard_results[/quick])")
    lb.add_argument("--learned", action="append", default=None, metavar="NAME=DIR,DIR,...",
                    help="a learned row: its training runs, one per training seed (repeatable)")
    lb.add_argument("--add", action="append", default=None, metavar="FILE.json",
                    help="an outside results file to check and add as a row (repeatable)")
    lb.add_argument("--no-run", action="store_true", help="build from the results files only; evaluate nothing")
    lb.add_argument("--quiet", action="store_true", help="no progress bars")
    lb.set_defaults(func=_cmd_leaderboard)

    sw = command("sweep", "an env x algorithm x seed grid of training runs and their test-seed evaluations, "
                          "here in order or as Ray Tune trials")
    sw.add_argument("--config", required=True, help="sweep YAML (see mobimanip/configs/sweeps/)")
    sw.add_argument("--ray", default=None, metavar="ADDRESS",
                    help="run the trials on Ray Tune: a cluster address, or 'local' (needs the distributed extra)")
    sw.add_argument("--quiet", action="store_true", help="no progress bars")
    sw.set_defaults(func=_cmd_sweep)

    bench = command("bench", "env steps/s beside the simulator's raw limits")
    bench.add_argument("--out", default=None, help="JSON path")
    bench.add_argument("--env", action="append", default=None, help="env id (repeatable; default: all)")
    bench.add_argument("--seconds", type=float, default=3.0, help="measuring time per item")
    bench.add_argument("--training", action="store_true",
                       help="training throughput instead: PPO with 2 subprocess envs against their raw step rate, "
                            "SAC/TQC steps/s and their share of time in gradient steps")
    bench.add_argument("--peers", action="store_true",
                       help="TrackGrasp-v0 and -v1 beside panda-gym's PandaPickAndPlace-v3 in simulated seconds per "
                            "second "
                            "(needs panda-gym: pip install \"mobimanip[peers]\")")
    bench.add_argument("--watchdog", action="store_true",
                       help="how soon the watchdog's stop reaches the wire when the robot stalls (loopback link)")
    bench.add_argument("--quiet", action="store_true", help="no progress bar")
    bench.set_defaults(func=_cmd_bench)

    pol = command("policies", "list the registered policies: their env ids and the env kwargs they need")
    pol.set_defaults(func=_cmd_policies)

    rep = command("reproduce", "regenerate the paper's results in simulation")
    rep.add_argument("what", choices=["localization", "tracking", "approach", "pick"], help="which results")
    rep.add_argument("--runs", type=int, default=20,
                     help="localization: runs per method for the table; pick: runs per object (Table 4: 20)")
    rep.add_argument("--trials", type=int, default=10, help="tracking: episodes per table cell / sweep point")
    rep.add_argument("--part", action="append", choices=["sweep", "table3"], default=None,
                     help="tracking: which part (repeatable; default both)")
    rep.add_argument("--episodes", type=int, default=100, help="approach: episodes per policy")
    rep.add_argument("--seed", type=int, default=None,
                     help="seed of the first run / trial (default 0; approach and pick: 100, the first test seed)")
    rep.add_argument("--env", default=None,
                     help="localization: mobimanip/Localization-v0 (default) or -v1 (the paper's world); "
                          "tracking: mobimanip/TrackGrasp-v0 (default) or -v1; pick: mobimanip/MobilePick-v0 "
                          "(default) or -v1")
    rep.add_argument("--detector", default=None, choices=["mask", "color", "learned"],
                     help="tracking: the detector of every trial (default: the env's; v0 mask, v1 learned)")
    rep.add_argument("--out", default=None, help="output directory (default: reproduce/<what>)")
    rep.set_defaults(func=_cmd_reproduce)

    exp = command("export-map", "write map.yaml/map.pgm/reflectors.yaml for a scenario YAML")
    exp.add_argument("--scenario", default=None, help="scenario YAML (default: the paper's lobby)")
    exp.add_argument("--out", required=True, help="output directory")
    exp.add_argument("--resolution", type=float, default=0.05, help="metres per cell")
    exp.set_defaults(func=_cmd_export_map)

    mp = command("map", "build a scenario's map and reflector landmarks by a mapping run (SLAM with the v1 sensors), "
                 "where the v1 envs look for them")
    mp.add_argument("--scenario", default=None, help="scenario YAML (default: the paper's lobby)")
    mp.add_argument("--seed", type=int, default=0, help="the mapping run's seed")
    mp.add_argument("--out", default=None, help="output directory (default: the v1 envs' map cache)")
    mp.add_argument("--quiet", action="store_true", help="no progress bar")
    mp.set_defaults(func=_cmd_map)

    from mobimanip.training.detector_cli import add_arguments

    det = command("detector", "the learned object detector: make its data, train, evaluate and prune it")
    add_arguments(det, parents=[common])
    det.set_defaults(func=_cmd_detector)
    return parser


def _one_line(err: BaseException) -> str:
    """The error's message on one line (a KeyError's own text, not its repr)."""
    text = err.args[0] if isinstance(err, KeyError) and err.args and isinstance(err.args[0], str) else str(err)
    return " ".join(text.split()) or type(err).__name__


def _is_user_error(err: BaseException) -> bool:
    """ValueError, OSError (a missing file) and a KeyError that is a sentence are what bad input raises here;
    a bare ``KeyError('detection')`` is a lookup gone wrong inside, not a message."""
    if isinstance(err, KeyError):
        return bool(err.args) and isinstance(err.args[0], str) and " " in err.args[0]
    return isinstance(err, ValueError | OSError)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line ``argv`` (default: ``sys.argv[1:]``); returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    debug = bool(getattr(args, "debug", False))
    prefix = f"mobimanip {args.command}"
    try:
        return args.func(args)
    except KeyboardInterrupt as stop:
        from mobimanip.training.results import Interrupted

        detail = f": {stop}" if isinstance(stop, Interrupted) else " (nothing kept)"
        print(f"{prefix}: interrupted{detail}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as err:
        if debug:
            raise
        if _is_user_error(err):
            print(f"{prefix}: error: {_one_line(err)}", file=sys.stderr)
            return EXIT_USAGE
        print(f"{prefix}: error: {type(err).__name__}: {_one_line(err)} (rerun with --debug for the traceback)",
              file=sys.stderr)
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
