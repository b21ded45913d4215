"""Run a policy on an env for N seeded episodes and write the results file (one episode at a time).

Also the env kwargs plumbing that every command shares: reading them (YAML files, packaged examples,
``--env-kwarg KEY=VALUE``), applying what a policy declares it needs, and building the env with errors that
name the file or flag a bad kwarg came from.
"""

from __future__ import annotations

import difflib
import importlib.resources
import inspect
import json
import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import yaml

import mobimanip
from mobimanip import policies
from mobimanip.configs import resolve_config
from mobimanip.policies.registry import is_model_path
from mobimanip.training.progress import progress_bar
from mobimanip.training.results import Interrupted, file_sha256, jsonable, results_document, write_results
from mobimanip.yaml_files import read_yaml_mapping

#: ``info`` keys copied into each episode's record when present (the stage's ground-truth metrics).
METRIC_KEYS = ("position_error", "heading_error", "collision", "reflectors_visible", "time",
               "tracking_error_px", "target_visible", "tracking_error_m", "manipulability", "grasped",
               "path_length", "shortest_path_length", "spl", "time_to_goal", "min_person_distance",
               # MobilePick-v0: each stage's outcome and time, the docking error, the named object
               "target", "navigation", "localization", "detection", "grasp", "navigation_time", "localization_time",
               "detection_time", "grasp_time", "docking_position_error", "docking_heading_error", "park_attempts")

#: How the printed summary shows a metric: ``(unit, factor from the SI value)``, in the units of the stage's
#: success criterion (Localization: cm and degrees; TrackGrasp: px, cm, s). The results file stays SI.
DISPLAY_UNITS: dict[str, tuple[str, float]] = {
    "position_error": ("cm", 100.0), "heading_error": ("deg", 180.0 / math.pi), "time": ("s", 1.0),
    "tracking_error_px": ("px", 1.0), "tracking_error_m": ("cm", 100.0), "length": ("steps", 1.0),
    "path_length": ("m", 1.0), "shortest_path_length": ("m", 1.0), "spl": ("", 1.0), "time_to_goal": ("s", 1.0),
    "min_person_distance": ("m", 1.0), "navigation_time": ("s", 1.0), "localization_time": ("s", 1.0),
    "detection_time": ("s", 1.0), "grasp_time": ("s", 1.0), "docking_position_error": ("cm", 100.0),
    "docking_heading_error": ("deg", 180.0 / math.pi),
}

#: Where the example env-kwargs files ship, inside the package (``<EnvName>-v<N>_<what>.yml``).
PACKAGED_ENV_KWARGS = ("configs", "env_kwargs")

#: Keyword arguments of ``gym.make`` itself that may stand among env kwargs.
_MAKE_KWARGS = ("max_episode_steps",)


# -- reading env kwargs ------------------------------------------------------------------------------
def packaged_env_kwargs() -> dict[str, Any]:
    """The shipped example env-kwargs files by name (file name without ``.yml``), as importlib resources."""
    folder = importlib.resources.files("mobimanip").joinpath(*PACKAGED_ENV_KWARGS)
    if not folder.is_dir():
        return {}
    return {entry.name[: -len(".yml")]: entry for entry in sorted(folder.iterdir(), key=lambda e: e.name)
            if entry.name.endswith(".yml")}


def _load_mapping(path: Path, what: str) -> dict[str, Any]:
    """A YAML file that holds one mapping; errors name the file and what it was meant to hold."""
    return read_yaml_mapping(path, what, empty_ok=True)


def load_env_kwargs(path: str | Path | None) -> dict[str, Any]:
    """Read env kwargs from a YAML mapping file, or a packaged example by name (None -> ``{}``).

    Raises:
        FileNotFoundError: naming the path, the closest packaged name and all of them.
        ValueError: malformed YAML (file and line) or not a mapping.
    """
    if path is None:
        return {}
    path = Path(path)
    if path.is_file():
        return _load_mapping(path, "env kwargs")
    shipped = packaged_env_kwargs()
    name = path.name[: -len(".yml")] if path.name.endswith(".yml") else path.name
    if name in shipped and path.parent == Path("."):
        with importlib.resources.as_file(shipped[name]) as file:
            return _load_mapping(file, "env kwargs")
    close = difflib.get_close_matches(name, list(shipped), n=1)
    hint = f"; did you mean the packaged {close[0]!r}?" if close else ""
    raise FileNotFoundError(f"env kwargs file not found: {path}{hint} (packaged examples: "
                            f"{', '.join(shipped) or 'none'})")


def parse_env_kwarg(text: str) -> tuple[str, Any]:
    """``"KEY=VALUE"`` -> ``(KEY, value)``, the value read as YAML (``0.1``, ``true``, ``[64, 64]``, ``dark``).

    Raises:
        ValueError: naming the flag's text and the form expected.
    """
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key.isidentifier():
        raise ValueError(f"--env-kwarg {text!r}: expected KEY=VALUE with KEY an env kwarg name "
                         "(e.g. --env-kwarg object_speed=0.1)")
    try:
        return key, yaml.safe_load(raw)
    except yaml.YAMLError as err:
        raise ValueError(f"--env-kwarg {text!r}: the value is not valid YAML "
                         f"({' '.join(str(getattr(err, 'problem', err)).split())})") from err


def gather_env_kwargs(path: str | Path | None, pairs: Sequence[str] | None = None
                      ) -> tuple[dict[str, Any], dict[str, str]]:
    """Env kwargs from a file and ``--env-kwarg`` flags (the flags win); and where each came from.

    Returns:
        ``(kwargs, origins)``, ``origins[key]`` naming the file or ``"--env-kwarg"``.
    """
    kwargs = load_env_kwargs(path)
    origins = dict.fromkeys(kwargs, str(path))
    for text in pairs or ():
        key, value = parse_env_kwarg(text)
        kwargs[key] = value
        origins[key] = "--env-kwarg"
    return kwargs, origins


# -- building the env --------------------------------------------------------------------------------
def check_env_id(env_id: str) -> None:
    """Raise a ValueError naming ``env_id``, the closest registered id and all of them, unless registered."""
    if env_id not in gym.registry:
        close = difflib.get_close_matches(env_id, list(mobimanip.ENV_IDS), n=1)
        hint = f"did you mean {close[0]!r}? " if close else ""
        raise ValueError(f"unknown env id {env_id!r}; {hint}registered: {', '.join(mobimanip.ENV_IDS)}")


def accepted_env_kwargs(env_id: str) -> tuple[str, ...] | None:
    """The keyword arguments the env takes: its constructor's named ones plus, for an env built on config
    dataclasses, every name of its ``kwargs_table``; None when it takes ``**kwargs`` and has no table."""
    entry_point = gym.spec(env_id).entry_point
    creator = gym.envs.registration.load_env_creator(entry_point) if isinstance(entry_point, str) else entry_point
    parameters = inspect.signature(creator).parameters.values()
    names = [p.name for p in parameters if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)]
    table = getattr(creator, "kwargs_table", None)
    if table is not None:
        names += [name for name in (*table.names(), *getattr(creator, "extra_kwargs", ())) if name not in names]
    elif any(p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters):
        return None
    return (*names, *_MAKE_KWARGS)


def _check_kwarg_names(env_id: str, env_kwargs: Mapping[str, Any], origins: Mapping[str, str]) -> None:
    """Name an unknown env kwarg with its source, the closest valid name and all of them."""
    accepted = accepted_env_kwargs(env_id)
    if accepted is None:
        return
    for key in env_kwargs:
        if key not in accepted:
            close = difflib.get_close_matches(key, accepted, n=1)
            hint = f"did you mean {close[0]!r}? " if close else ""
            raise ValueError(f"{origins.get(key, 'env kwargs')}: unknown env kwarg {key!r} for {env_id}; {hint}"
                             f"valid: {', '.join(accepted)}")


def make_env(env_id: str, env_kwargs: Mapping[str, Any] | None = None, origins: Mapping[str, str] | None = None,
             **make_kwargs: Any) -> gym.Env:
    """``gym.make(env_id, **make_kwargs, **env_kwargs)`` with user errors that name where a kwarg came from.

    Args:
        env_id: a registered env id.
        env_kwargs: the env's keyword arguments.
        origins: per kwarg, the file or flag it came from (for the errors).
        make_kwargs: further arguments that are not the user's (``render_mode``).

    Raises:
        ValueError: an unknown env id or kwarg (with the closest valid one), or a value the env rejects
            (the env's own message, after the sources of the kwargs).
    """
    check_env_id(env_id)
    env_kwargs, origins = dict(env_kwargs or {}), dict(origins or {})
    _check_kwarg_names(env_id, env_kwargs, origins)
    try:
        return gym.make(env_id, **make_kwargs, **env_kwargs)
    except (TypeError, ValueError) as err:
        if not env_kwargs:
            raise
        shown = {k: v for k, v in env_kwargs.items() if k in origins} or env_kwargs  # the user's, where known
        given = "; ".join(f"{k}={v!r} ({origins.get(k, 'env kwargs')})" for k, v in shown.items())
        message = " ".join(str(err).split(" was raised from the environment creator")[0].split())
        raise ValueError(f"{env_id} rejected its env kwargs ({given}): {message}") from err


def _format_kwargs(kwargs: Mapping[str, Any]) -> str:
    return ", ".join(f"{k}={v!r}" for k, v in kwargs.items())


def resolve_env_kwargs(env_id: str, policy_name: str, env_kwargs: Mapping[str, Any] | None = None,
                       origins: Mapping[str, str] | None = None) -> tuple[dict[str, Any], str | None]:
    """The env kwargs to run ``policy_name`` with: the user's plus what the policy needs; and a note on it.

    A registered policy's declared env kwargs (``ibvs``: ``obs_mode="detection"``) are added; a user value
    that differs is an error. A model zip from ``mobimanip train`` brings the env kwargs of its
    ``train.json`` (when trained on ``env_id``); the user's own override them.

    Returns:
        ``(env_kwargs, note)``: ``note`` is one line saying what was applied, or None when nothing was.

    Raises:
        KeyError: an unknown policy name.
        ValueError: the policy is for another env, or a user kwarg conflicts with what it needs.
    """
    user, origins = dict(env_kwargs or {}), dict(origins or {})
    if policies.registry.is_model_path(policy_name):
        return _model_env_kwargs(env_id, policy_name, user)
    policies.registry.check_fits(policy_name, env_id)
    needs = policies.required_env_kwargs(policy_name)
    for key, value in needs.items():
        if key in user and jsonable(user[key]) != jsonable(value):
            others = [s.name for s in policies.list_policies() if env_id in s.env_ids
                      and jsonable(s.env_kwargs.get(key, user[key])) == jsonable(user[key])]
            raise ValueError(f"policy {policy_name!r} needs the env kwarg {key}={value!r}, but "
                             f"{origins.get(key, 'the env kwargs')} sets {key}={user[key]!r}; drop it, or pick a "
                             f"policy for {env_id} that runs with it: {', '.join(others) or 'none'}")
    added = {k: v for k, v in needs.items() if k not in user}
    note = f"policy {policy_name} needs env kwargs {_format_kwargs(added)}: applied" if added else None
    return {**user, **needs}, note


def _model_env_kwargs(env_id: str, path: str, user: dict[str, Any]) -> tuple[dict[str, Any], str | None]:
    """A model zip's training env kwargs under the user's (see :func:`resolve_env_kwargs`)."""
    from mobimanip.policies.sb3 import read_training_record

    record = read_training_record(Path(path)) if Path(path).is_file() else {}
    if record.get("env_id", env_id) != env_id:
        return user, None  # trained on another env: the model itself refuses it
    trained = dict(record.get("env_kwargs") or {})
    added = {k: v for k, v in trained.items() if k not in user}
    if not added:
        return user, None
    overridden = {k: user[k] for k in trained if k in user}
    tail = f" (yours kept: {_format_kwargs(overridden)})" if overridden else ""
    return {**trained, **user}, f"{path} was trained with env kwargs {_format_kwargs(added)}: applied{tail}"


def load_policy_kwargs(path: str | Path | None, env_id: str) -> dict[str, Any]:
    """Policy kwargs for ``env_id`` from a YAML keyed by env id: a path or a shipped name (``"amcl"``)."""
    if path is None:
        return {}
    path = resolve_config(path)  # a file, or the name of a shipped config such as "amcl"
    doc = _load_mapping(path, "policy kwargs")
    entry = doc.get(env_id)
    if env_id not in doc or not isinstance(entry or {}, dict):
        raise ValueError(f"{path}: expected a mapping keyed by env id with a mapping for {env_id!r}")
    return entry or {}


# -- running -----------------------------------------------------------------------------------------
def run_episode(env: gym.Env, policy: Any, seed: int,
                on_step: Callable[[dict[str, Any], dict[str, Any]], None] | None = None,
                options: dict[str, Any] | None = None) -> dict[str, Any]:
    """One episode from ``reset(seed=seed, options=options)``; returns its metric record (``is_success``, return,
    length, ...).

    ``on_step(observation, info)`` is called after the reset and after every step (for the demo's paths).
    """
    obs, info = env.reset(seed=seed, options=options)
    if on_step:
        on_step(obs, info)
    episode_start = np.array([True])
    total, length = 0.0, 0
    while True:
        action, _ = policy.predict(obs, episode_start=episode_start, deterministic=True)
        episode_start = np.array([False])
        obs, reward, terminated, truncated, info = env.step(action)
        total += float(reward)
        length += 1
        if on_step:
            on_step(obs, info)
        if terminated or truncated:
            break
    record = {"seed": seed, "is_success": bool(info.get("is_success", False)), "return": total, "length": length,
              "truncated": bool(truncated and not terminated)}
    record.update({k: info[k] for k in METRIC_KEYS if k in info})
    if "true_pose" in info:
        record["final_true_pose"] = list(info["true_pose"])
    return record


def model_digest(policy_name: str) -> str | None:
    """The SHA-256 of a saved model's file (what its results files name as ``model_sha256``); None for a
    registered policy or a path with no file."""
    return file_sha256(policy_name) if is_model_path(policy_name) and Path(policy_name).is_file() else None


def resumable_episodes(path: str | Path, expected: Mapping[str, Any]) -> dict[int, dict[str, Any]]:
    """The finished episodes of the results file ``path`` by seed, after checking it is the same run.

    Args:
        path: the results file of the interrupted run.
        expected: this run's ``env_id``, ``env_kwargs``, ``policy``, ``policy_kwargs`` and ``seeds``, and for
            a saved model ``model_sha256`` (a file retrained since is another run).

    Raises:
        FileNotFoundError: no such file.
        ValueError: not a results file, or one of a different run (naming the field, its value and ours).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"nothing to resume: results file not found: {path}")
    try:
        doc = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ValueError(f"cannot resume {path}: not valid JSON ({err})") from err
    if not isinstance(doc, dict) or not isinstance(doc.get("episodes"), list):
        raise ValueError(f"cannot resume {path}: not a results file (no 'episodes' list)")
    keys = ("env_id", "env_kwargs", "policy", "policy_kwargs", "seeds", "version")
    for key in (*keys, "model_sha256") if expected.get("model_sha256") else keys:
        ours = jsonable(expected[key]) if key != "version" else mobimanip.__version__
        if doc.get(key) != ours:
            raise ValueError(f"cannot resume {path}: its {key} is {doc.get(key)!r}, this run's is {ours!r} "
                             "(resume with the same arguments as the interrupted run)")
    return {int(e["seed"]): e for e in doc["episodes"] if e.get("seed") in doc["seeds"]}


def evaluate(env_id: str, policy_name: str, episodes: int = 10, seed: int = 0,
             env_kwargs: dict[str, Any] | None = None, policy_kwargs: dict[str, Any] | None = None,
             out: str | Path | None = None, progress: bool = True, resume: bool = False,
             env_kwargs_origins: Mapping[str, str] | None = None,
             log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Evaluate ``policy_name`` (registered name or SB3 ``.zip``) on ``episodes`` episodes seeded
    ``seed, seed + 1, ...``; returns the results document.

    The env kwargs are ``env_kwargs`` plus what the policy needs (:func:`resolve_env_kwargs`). With ``out``
    the results file is rewritten (atomically) after every episode, ``"complete": false`` until the last.
    Ctrl-C keeps the finished episodes there and raises :class:`~mobimanip.training.results.Interrupted`;
    ``resume=True`` reads them back from ``out`` and runs only the missing seeds.

    Args:
        env_kwargs_origins: per env kwarg, the file or flag it came from (for the errors).
        log: called with one line when the policy's env kwargs are applied, or a resumed run's count.
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if resume and out is None:
        raise ValueError("resume needs the results file of the interrupted run (--out FILE)")
    check_env_id(env_id)
    env_kwargs, note = resolve_env_kwargs(env_id, policy_name, env_kwargs, env_kwargs_origins)
    policy_kwargs = dict(policy_kwargs or {})
    seeds = [seed + i for i in range(episodes)]
    digest = model_digest(policy_name)
    records: dict[int, dict[str, Any]] = {}
    if resume:
        records = resumable_episodes(out, {"env_id": env_id, "env_kwargs": env_kwargs, "policy": policy_name,
                                           "policy_kwargs": policy_kwargs, "seeds": seeds,
                                           "model_sha256": digest})
    if log is not None:
        if note:
            log(note)
        if resume:
            log(f"resuming {out}: {len(records)} of {len(seeds)} episodes done, running the other "
                f"{len(seeds) - len(records)}")

    def document() -> dict[str, Any]:
        return results_document(env_id, env_kwargs, policy_name, policy_kwargs, seeds,
                                [records[s] for s in seeds if s in records], model_sha256=digest)

    env = make_env(env_id, env_kwargs, env_kwargs_origins)
    bar = progress_bar(total=len(seeds), initial=len(records), desc=f"eval {policy_name} on {env_id}", unit="ep",
                       disable=not progress, mininterval=0.5)
    ran = False
    try:
        policy = policies.make(policy_name, env, **policy_kwargs)
        for s in seeds:
            if s in records:
                continue
            records[s] = run_episode(env, policy, s)
            ran = True
            if out is not None:
                write_results(document(), out)
            bar.update(1)
            bar.set_postfix(success=f"{np.mean([r['is_success'] for r in records.values()]):.2f}", refresh=False)
    except KeyboardInterrupt:
        partial = document()
        where = "none kept (no --out)"
        if out is not None:
            write_results(partial, out)
            where = f"written to {out} with \"complete\": false; continue with --resume"
        raise Interrupted(f"{len(records)} of {len(seeds)} episodes done, {where}", partial) from None
    finally:
        bar.close()
        env.close()
    final = document()
    if out is not None and not ran:
        write_results(final, out)  # a resumed run that had nothing left to run
    return final


# -- the printed summary -----------------------------------------------------------------------------
def seed_ranges(seeds: Sequence[int]) -> str:
    """``[0, 1, 2, 5]`` -> ``"0-2, 5"``."""
    parts: list[str] = []
    ordered = sorted(seeds)
    start = prev = None
    for s in [*ordered, None]:
        if start is not None and (s is None or s != prev + 1):
            parts.append(str(start) if start == prev else f"{start}-{prev}")
            start = None
        if s is not None and start is None:
            start = s
        prev = s
    return ", ".join(parts)


def _shown(value: float | None, factor: float) -> str:
    return "n/a" if value is None else f"{factor * value:.4g}"


def format_summary(document: Mapping[str, Any]) -> str:
    """The summary for people: the seed range, success with its 95 % Wilson interval, and each metric's mean
    with its 95 % bootstrap interval and std, in the units of the stage's success criterion."""
    summary, seeds = document["summary"], document["seeds"]
    n = len(document["episodes"])
    low, high = summary["success_ci"] or (float("nan"), float("nan"))
    lines = [f"{document['policy']} on {document['env_id']}, seed{'s' if len(seeds) > 1 else ''} "
             f"{seed_ranges(seeds)} ({n} episode{'s' if n != 1 else ''}):",
             f"  {'success rate':20s} {summary['success_rate']:.2f}  95 % CI [{low:.2f}, {high:.2f}] (Wilson)",
             f"  {'metric':20s} {'mean':>9s}  {'95 % CI of the mean (bootstrap)':>31s} {'std':>9s}  unit"]
    for key, stats in summary.items():
        if not isinstance(stats, dict):
            continue
        unit, factor = DISPLAY_UNITS.get(key, ("", 1.0))
        ci = stats["ci"]
        interval = f"[{_shown(ci[0], factor)}, {_shown(ci[1], factor)}]" if ci else "n/a"
        lines.append(f"  {key:20s} {_shown(stats['mean'], factor):>9s}  {interval:>31s} "
                     f"{_shown(stats['std'], factor):>9s}  {unit}")
    return "\n".join(lines)
