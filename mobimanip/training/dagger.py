"""DAgger: a reference policy teaches a learned one on the states the learner itself visits.

Behaviour cloning (:mod:`mobimanip.training.imitation`) fits the actor to the expert's own episodes; once the
clone drifts off them it meets states no demonstration covers, and its errors compound (Ross, Gordon and Bagnell,
*A Reduction of Imitation Learning and Structured Prediction to No-Regret Online Learning*, AISTATS 2011). DAgger
closes that gap: iteration ``i`` runs the mixture that takes the expert's action with probability ``beta_i`` and
the current learner's otherwise (``beta_0 = 1``: iteration 0 is plain behaviour cloning; then
``beta_i = beta_decay ** i``), labels every visited state with the expert's action, adds the labelled states to
the data set, and fits the learner again on all of it.

**Teacher and student may observe differently.** The expert acts on the observation of the env it needs (its
registered env kwargs: ``ibvs`` needs ``obs_mode="detection"``, ``state-servo`` ``"state"``); the learner sees the
training config's observation: the same env with the config's ``env_wrapper`` (``LocalizerObservation``) on top.
Where the two modes of TrackGrasp-v0 differ, the env runs in the other one and the state is derived from it
(:class:`StateView`, the simulator's ground truth): for a state-mode student of ``ibvs``, or for a detection-mode
student of ``state-servo`` (a privileged teacher, as in Chen et al., *Learning by Cheating*, CoRL 2019). The
learned model is saved with the student's env kwargs and wrappers, so that it is evaluated in the student's own
env by the same code as every other policy.

The learner is the actor of an SB3 ``SAC`` / sb3-contrib ``TQC`` model, fitted by the likelihood of the expert's
actions (:func:`~mobimanip.training.imitation.fit_actor`, as behaviour cloning fits it), so that it loads and runs
like any trained model and can be fine-tuned with ``mobimanip train --init-from``.

A run folder holds ``dagger.json`` (the settings and one entry per finished iteration), ``data_NN.npz`` (each
iteration's labelled states, scaled as the learner sees them), ``model.zip`` and ``train.json`` (DAgger's output:
of the learners after each iteration, the one with the best success on the development seeds, the earlier one on
a tie, as Ross et al. return the best policy on validation; the last one without development seeds),
``last_model.zip`` (the learner after the last finished iteration, which a resumed run continues from) and
``learning_curve.png`` (success per iteration). Everything is written when
an iteration ends, atomically; ``resume`` redoes an interrupted iteration from the last finished one, on the same
rollout seeds, and gives the run an uninterrupted one would have given.
"""

from __future__ import annotations

import contextlib
import copy
import json
import os
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from mobimanip import policies
from mobimanip.envs.wrappers import ScaledObservation
from mobimanip.policies.registry import check_fits, required_env_kwargs
from mobimanip.policies.sb3 import observation_mode
from mobimanip.protocol import DEV_SEEDS, TEST_SEEDS
from mobimanip.training.evaluate import make_env
from mobimanip.training.imitation import (
    MIN_LOG_STD,
    bc_algorithm_class,
    clip_for_likelihood,
    cloned_model_record,
    fit_actor,
    save_model_atomic,
)
from mobimanip.training.progress import progress_bar
from mobimanip.training.results import Interrupted, git_commit, jsonable, write_json_atomic

#: What ``train.json`` says about a model's start (``"init"``).
INIT = "DAgger"

#: Rollout seeds: iteration ``i`` of training seed ``s`` runs episodes on seeds
#: ``ROLLOUT_SEEDS_START + s * SEEDS_PER_RUN + i * SEEDS_PER_ITERATION + j``: never a development or test seed.
ROLLOUT_SEEDS_START, SEEDS_PER_RUN, SEEDS_PER_ITERATION = 10_000, 10_000, 1_000

STATE_FILE = "dagger.json"

#: The learner after the last finished iteration (what a resumed run continues from); ``model.zip`` is the
#: run's output, the iterate with the best success on the development seeds.
LAST_MODEL = "last_model.zip"


@dataclass(frozen=True)
class DaggerConfig:
    """The settings of a DAgger run.

    Attributes:
        iterations: rounds of collection and fitting (iteration 0 is behaviour cloning on the expert's episodes).
        episodes: episodes collected per iteration (< ``SEEDS_PER_ITERATION``).
        beta_decay: the expert's share of the actions in iteration ``i`` is ``beta_decay ** i``.
        epochs: passes over all the data collected so far after each iteration.
        batch_size: transitions per gradient step.
        learning_rate: Adam's step size (a fresh optimizer each iteration; the actor carries over).
        min_log_std: the floor of the fitted log standard deviation (before the tanh).
        dev_episodes: development seeds (0, 1, ...) the learner is evaluated on after each iteration; 0: none.
        max_minutes: wall-clock budget of the whole run (resumed parts added up); at its end no new episode starts,
            the iteration's data collected so far is fitted and the run stops.
    """

    iterations: int = 5
    episodes: int = 40
    beta_decay: float = 0.5
    epochs: int = 20
    batch_size: int = 256
    learning_rate: float = 1e-3
    min_log_std: float = MIN_LOG_STD
    dev_episodes: int = 20
    max_minutes: float = 60.0

    def __post_init__(self) -> None:
        for name in ("iterations", "epochs", "batch_size"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
                raise ValueError(f"DaggerConfig.{name} must be an integer >= 1, got {value!r}")
        if isinstance(self.episodes, bool) or not isinstance(self.episodes, int | np.integer) \
                or not 1 <= self.episodes < SEEDS_PER_ITERATION:
            raise ValueError(f"DaggerConfig.episodes must be an integer in [1, {SEEDS_PER_ITERATION - 1}], "
                             f"got {self.episodes!r}")
        if isinstance(self.dev_episodes, bool) or not isinstance(self.dev_episodes, int | np.integer) \
                or not 0 <= self.dev_episodes <= len(DEV_SEEDS):
            raise ValueError(f"DaggerConfig.dev_episodes must be an integer in [0, {len(DEV_SEEDS)}], "
                             f"got {self.dev_episodes!r}")
        if not 0.0 <= self.beta_decay <= 1.0:
            raise ValueError(f"DaggerConfig.beta_decay must lie in [0, 1], got {self.beta_decay!r}")
        for name in ("learning_rate", "max_minutes"):
            if not getattr(self, name) > 0:
                raise ValueError(f"DaggerConfig.{name} must be > 0, got {getattr(self, name)!r}")

    def beta(self, iteration: int) -> float:
        """The expert's share of the actions in ``iteration``."""
        return 1.0 if iteration == 0 else float(self.beta_decay ** iteration)


def rollout_seed(seed: int, iteration: int, episode: int) -> int:
    """The env seed of ``episode`` of ``iteration`` in the run of training seed ``seed``."""
    value = ROLLOUT_SEEDS_START + seed * SEEDS_PER_RUN + iteration * SEEDS_PER_ITERATION + episode
    if value in DEV_SEEDS or value in TEST_SEEDS:
        raise ValueError(f"rollout seed {value} is a development or test seed")
    return value


class ObservationTap(gym.Wrapper):
    """Passes everything through and keeps the last observation (``observation``): the expert's view, below the
    student's wrappers."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.observation: Any = None

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        self.observation, info = self.env.reset(**kwargs)
        return self.observation, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        self.observation, reward, terminated, truncated, info = self.env.step(action)
        return self.observation, reward, terminated, truncated, info


class StateView(gym.ObservationWrapper):
    """A TrackGrasp env of another observation mode seen as ``obs_mode="state"``: its joint and gripper readings plus
    the target's true position in the camera frame (``TrackGraspEnv.state_observation``), for a student that will
    be evaluated in ``obs_mode="state"`` and a teacher that needs the detection."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        if not hasattr(env.unwrapped, "state_observation"):
            raise ValueError(f"{env.unwrapped.__class__.__name__} has no state observation to present "
                             f"(only TrackGrasp envs do)")
        self.observation_space = env.unwrapped.state_observation_space()

    def observation(self, observation: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return self.env.unwrapped.state_observation(observation)


@dataclass
class Envs:
    """The teacher-student env chain: ``student`` (what the learner sees, scaled) over ``tap`` (the env's own
    observation), ``expert_env`` (the env as the expert is built on: its spaces and files) and ``expert_view``
    (the expert's observation from the tapped one; None: the tapped one itself)."""

    tap: ObservationTap
    student: gym.Env
    student_mode: str | None
    expert_env: gym.Env
    expert_view: StateView | None = None

    def expert_observation(self) -> Any:
        """What the expert sees of the last step."""
        observation = self.tap.observation
        return observation if self.expert_view is None else self.expert_view.observation(observation)

    def close(self) -> None:
        self.student.close()


def teacher_env_kwargs(expert: str, student_kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """The student's env kwargs with the expert's required ones on top (``ibvs``: ``obs_mode="detection"``)."""
    return {**dict(student_kwargs), **required_env_kwargs(expert)}


def build_envs(env_id: str, expert: str, entry: Mapping[str, Any]) -> Envs:
    """The env both observe, tapped; the student's view of it (the config's wrappers and ``ScaledObservation``,
    as ``mobimanip train`` wraps its envs) and the expert's.

    Where the two need different observation modes, the env runs in the one that is not ``"state"`` and the
    state is derived from it (:class:`StateView`, the simulator's ground truth): a state-mode student of a
    detection-mode expert (``ibvs``), or a detection-mode student of a state-mode expert (``state-servo``, a
    privileged teacher).

    Raises:
        ValueError: for two modes neither of which is ``"state"``.
    """
    from mobimanip.policies.sb3 import wrapper_specs

    student_kwargs = dict(entry.get("env_kwargs") or {})
    teacher_kwargs = teacher_env_kwargs(expert, student_kwargs)
    teacher_mode = teacher_kwargs.get("obs_mode")
    student_mode = student_kwargs.get("obs_mode", teacher_mode)  # unnamed: the mode the expert needs
    if student_mode != teacher_mode and "state" not in (student_mode, teacher_mode):
        raise ValueError(f"the expert {expert!r} needs obs_mode={teacher_mode!r}; a student in "
                         f"obs_mode={student_mode!r} cannot be shown it (only 'state' can be derived)")
    teacher_sees_state = teacher_mode == "state" and student_mode != teacher_mode
    base_kwargs = {**teacher_kwargs, "obs_mode": student_mode} if teacher_sees_state else teacher_kwargs
    tap = ObservationTap(make_env(env_id, base_kwargs))
    try:
        env: gym.Env = StateView(tap) if student_mode == "state" and student_mode != teacher_mode else tap
        for cls, kwargs in wrapper_specs(entry.get("env_wrapper"), env_id):
            env = cls(env, **kwargs)
        expert_view = StateView(tap) if teacher_sees_state else None
        return Envs(tap, ScaledObservation(env), observation_mode(tap.env) if student_mode is None else student_mode,
                    expert_view if expert_view is not None else tap.env, expert_view)
    except BaseException:
        tap.close()
        raise


def _stack(observations: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    return {key: np.stack([o[key] for o in observations]) for key in observations[0]}


def collect(envs: Envs, expert: Any, model: Any, beta: float, seeds: list[int], rng: np.random.Generator,
            deadline: float | None = None, progress: bool = True, desc: str = "DAgger") -> dict[str, Any]:
    """Run one episode per seed with the ``beta`` mixture of expert and learner; label each state with the expert.

    Args:
        envs: from :func:`build_envs`.
        expert: the reference policy, built on the tapped env (``policies.make``).
        model: the learner (an SB3 model on ``envs.student``); unused when ``beta`` is 1.
        beta: the probability that a step executes the expert's action.
        seeds: the episodes' env seeds.
        rng: draws the per-step choice between expert and learner.
        deadline: a ``time.perf_counter()`` value after which no new episode starts.
        progress: show a progress bar over the episodes.

    Returns:
        ``observations`` (the student's scaled observations, a Dict of arrays), ``actions`` (the expert's, in the
        action box's units), ``seeds`` and ``successes`` of the episodes run, and ``expert_share`` (the fraction of
        executed actions that were the expert's).
    """
    observations: list[dict[str, np.ndarray]] = []
    actions: list[np.ndarray] = []
    successes: list[bool] = []
    executed_expert = 0
    bar = progress_bar(total=len(seeds), desc=desc, unit="ep", disable=not progress, mininterval=1.0)
    try:
        for seed in seeds:
            if deadline is not None and time.perf_counter() > deadline and successes:
                break
            obs, _ = envs.student.reset(seed=int(seed))
            expert.reset()
            start, done, info = True, False, {}
            while not done:
                label, _ = expert.predict(envs.expert_observation(), episode_start=np.array([start]))
                start = False
                label = np.asarray(label, np.float32).reshape(envs.student.action_space.shape)
                observations.append(obs)
                actions.append(label)
                if beta >= 1.0 or rng.random() < beta:
                    action = label
                    executed_expert += 1
                else:
                    action, _ = model.predict(obs, deterministic=True)
                obs, _, terminated, truncated, info = envs.student.step(action)
                done = terminated or truncated
            successes.append(bool(info.get("is_success", False)))
            bar.update(1)
            bar.set_postfix(success=f"{np.mean(successes):.2f}", beta=f"{beta:.2f}", refresh=False)
    finally:
        bar.close()
    return {"observations": _stack(observations), "actions": np.stack(actions),
            "seeds": [int(s) for s in seeds[:len(successes)]], "successes": successes,
            "expert_share": executed_expert / max(len(actions), 1)}


def _save_data(path: Path, data: Mapping[str, Any]) -> None:
    staged = path.with_name(f".{path.stem}.tmp.npz")
    arrays = {f"obs/{k}": v for k, v in data["observations"].items()}
    np.savez_compressed(staged, actions=data["actions"], **arrays)
    os.replace(staged, path)


def _load_data(path: Path) -> dict[str, Any]:
    with np.load(path) as npz:
        return {"observations": {k[4:]: npz[k] for k in npz.files if k.startswith("obs/")},
                "actions": npz["actions"]}


def _aggregate(parts: list[dict[str, Any]]) -> tuple[dict[str, np.ndarray], np.ndarray]:
    keys = parts[0]["observations"]
    return ({k: np.concatenate([p["observations"][k] for p in parts]) for k in keys},
            np.concatenate([p["actions"] for p in parts]))


def _dev_success(model: Any, env_id: str, entry: Mapping[str, Any], count: int) -> float | None:
    """The learner's success rate on the first ``count`` development seeds, in the student's own env."""
    if count == 0:
        return None
    from mobimanip.training.train import evaluate_on_dev_seeds, make_training_env

    venv = make_training_env(env_id, dict(entry), 1, None)
    try:
        return evaluate_on_dev_seeds(model, venv, list(DEV_SEEDS[:count]))["success_rate"]
    finally:
        venv.close()


def dagger(env_id: str, expert: str, out_dir: str | Path, entry: Mapping[str, Any], config: DaggerConfig,
           seed: int, algo: str = "sac", overwrite: bool = False, resume: bool = False, progress: bool = True,
           log: Callable[[str], None] | None = print, more: Mapping[str, Any] | None = None,
           expert_kwargs: Mapping[str, Any] | None = None) -> Path:
    """Train a learner by DAgger from the reference policy ``expert`` on ``env_id``; returns ``model.zip`` (the
    iterate with the best development-seed success).

    Args:
        env_id: the env (a registered id the expert fits).
        expert: the registered reference policy that labels the states.
        expert_kwargs: keyword arguments of the expert's factory (``policies.make(expert, env, **expert_kwargs)``),
            e.g. ``{"controller": {"memoryless": True}}`` for a docking navigator whose labels are a function of
            the state (see :class:`~mobimanip.classical.navigation.GoToPoseController`).
        out_dir: the run folder.
        entry: the training config entry of the student (``mobimanip train``'s YAML entry: ``policy``,
            ``env_kwargs``, ``env_wrapper`` and the algorithm's hyperparameters, e.g. ``policy_kwargs``).
        config: the DAgger settings.
        seed: the training seed: the model's initialisation, the minibatch order, the expert/learner draws and
            the rollout seeds (:func:`rollout_seed`).
        algo: ``"sac"`` or ``"tqc"``: the model whose actor is the learner.
        overwrite: start afresh in a folder that already holds a run.
        resume: continue the run in ``out_dir`` from its last finished iteration (its settings are kept, but
            for those in ``more``).
        more: with ``resume``: settings to change for the rest of the run, ``iterations`` (more rounds) and
            ``max_minutes`` (a larger budget).
        progress: show progress bars.
        log: where one line per iteration goes (None: nowhere).

    Returns:
        the path of ``model.zip``.

    Raises:
        ValueError: a bad algo, an expert that does not fit the env, a folder that holds a run (without
            ``overwrite`` or ``resume``), nothing to resume, or a resume with other settings.
        KeyboardInterrupt: on Ctrl-C or SIGTERM, after the last finished iteration is on disk.
    """
    import torch

    from mobimanip.training.train import algorithm_kwargs, terminate_as_interrupt

    say = log or (lambda _line: None)
    out = Path(out_dir)
    state_path = out / STATE_FILE
    entry = copy.deepcopy(dict(entry))
    settings = {"env_id": env_id, "expert": expert, "expert_kwargs": jsonable(dict(expert_kwargs or {})),
                "algo": algo, "seed": int(seed), "entry": jsonable(entry), "config": asdict(config)}
    if resume:
        if not state_path.is_file():
            raise ValueError(f"{out} holds no DAgger run to resume ({STATE_FILE} is missing)")
        state = json.loads(state_path.read_text())
        settings = state["settings"]
        env_id, expert, algo, seed = settings["env_id"], settings["expert"], settings["algo"], settings["seed"]
        unknown = sorted(set(more or {}) - {"iterations", "max_minutes"})
        if unknown:
            raise ValueError(f"a resumed DAgger run may change iterations and max_minutes only, got {unknown}")
        settings["config"].update({k: v for k, v in (more or {}).items() if v is not None})
        commits = state.setdefault("commits", [state.get("commit", "unknown")])
        if git_commit() != commits[-1]:
            commits.append(git_commit())  # the code of each part of the run, in order
        entry, config = dict(settings["entry"]), DaggerConfig(**settings["config"])
    else:
        if state_path.is_file() and not overwrite:
            raise ValueError(f"{out} already holds a DAgger run; continue it with resume, or overwrite")
        state = {"settings": settings, "iterations": [], "wall_seconds": 0.0, "commit": git_commit()}
    cls = bc_algorithm_class(algo)
    check_fits(expert, env_id)
    hyper = algorithm_kwargs(entry)
    policy_alias = str(entry.get("policy", "MultiInputPolicy"))

    torch.set_num_threads(1)
    started = time.perf_counter()
    spent = float(state["wall_seconds"])
    deadline = started + config.max_minutes * 60 - spent
    envs = build_envs(env_id, expert, entry)
    try:
        expert_policy = policies.make(expert, envs.expert_env, **settings.get("expert_kwargs", {}))
        done_iterations = len(state["iterations"])
        if done_iterations:
            model = cls.load(str(out / LAST_MODEL), env=envs.student, device="cpu")
        else:
            model = cls(policy_alias, envs.student, seed=int(seed), verbose=0, device="cpu", **copy.deepcopy(hyper))
        parts = [_load_data(out / f"data_{i:02d}.npz") for i in range(done_iterations)]
        selected = state.get("selected_iteration")
        best = -1.0 if selected is None else state["iterations"][selected]["dev_success"]
        best = -1.0 if best is None else best
        out.mkdir(parents=True, exist_ok=True)
        with terminate_as_interrupt(), _keep_on_interrupt(out, state):
            for iteration in range(done_iterations, config.iterations):
                if time.perf_counter() > deadline:
                    say(f"DAgger: the {config.max_minutes:g}-minute budget is spent after {iteration} iterations")
                    break
                beta = config.beta(iteration)
                seeds = [rollout_seed(int(seed), iteration, j) for j in range(config.episodes)]
                rng = np.random.default_rng([int(seed), iteration])
                data = collect(envs, expert_policy, model, beta, seeds, rng, deadline, progress,
                               desc=f"DAgger {iteration + 1}/{config.iterations}")
                parts.append(data)
                observations, actions = _aggregate(parts)
                obs_tensor, _ = model.policy.obs_to_tensor(observations)
                scaled = torch.as_tensor(model.policy.scale_action(actions), device=model.device)
                optimizer = torch.optim.Adam(model.actor.parameters(), lr=config.learning_rate)
                generator = torch.Generator().manual_seed(int(seed) * 1000 + iteration)
                losses = fit_actor(model, obs_tensor, clip_for_likelihood(scaled), config.epochs, config.batch_size,
                                   optimizer, generator, config.min_log_std,
                                   f"fitting on {len(actions)} transitions", progress)
                dev = _dev_success(model, env_id, entry, config.dev_episodes)
                wall = spent + time.perf_counter() - started
                summary = {"iteration": iteration, "beta": beta, "episodes": len(data["successes"]),
                           "seeds": [data["seeds"][0], data["seeds"][-1]], "transitions": len(data["actions"]),
                           "total_transitions": len(actions), "collection_success": float(np.mean(data["successes"])),
                           "expert_share": data["expert_share"], "nll": losses[-1], "dev_success": dev,
                           "wall_seconds": round(wall, 1)}
                chosen = dev is None or dev > best  # the best on the development seeds, the earlier one on a tie
                best = dev if chosen and dev is not None else best
                with _deferred_interrupts():  # an iteration's files and its entry in the state go together
                    _save_data(out / f"data_{iteration:02d}.npz", data)
                    save_model_atomic(model, out / LAST_MODEL)
                    if chosen:
                        save_model_atomic(model, out / "model.zip")
                        state["selected_iteration"] = iteration
                    state["iterations"].append(summary)
                    state["wall_seconds"] = wall
                    state["student_obs_mode"] = envs.student_mode
                    write_json_atomic(jsonable(training_record(state)), out / "train.json")
                    write_json_atomic(jsonable(state), state_path)
                plot_dagger_curve(state, out / "learning_curve.png")
                say(f"DAgger iteration {iteration}: beta {beta:.2f}, {summary['episodes']} episodes "
                    f"(success {summary['collection_success']:.2f}), {len(actions)} transitions, nll {losses[-1]:.3f}"
                    + ("" if dev is None else f", dev success {dev:.2f}") + f", {wall / 60:.1f} min")
    finally:
        envs.close()
    if not state["iterations"]:
        raise ValueError(f"DAgger finished no iteration in {out} (budget {config.max_minutes} min)")
    return out / "model.zip"


def plot_dagger_curve(state: Mapping[str, Any], out: Path) -> Path:
    """Success per iteration: the learner's on the development seeds and the executed mixture's while collecting,
    with the expert's share of the actions (``beta``) for scale; written to ``out`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    iterations = state["iterations"]
    x = [it["iteration"] for it in iterations]
    fig, ax = plt.subplots(figsize=(6, 3.6))
    dev = [(i, it["dev_success"]) for i, it in zip(x, iterations, strict=True) if it["dev_success"] is not None]
    if dev:
        ax.plot(*zip(*dev, strict=True), "-o", color="tab:green", label="learner, development seeds")
    ax.plot(x, [it["collection_success"] for it in iterations], "-s", ms=4, color="tab:blue",
            label="mixture while collecting")
    ax.plot(x, [it["beta"] for it in iterations], "--", color="tab:gray", label="expert's share (beta)")
    settings = state["settings"]
    ax.set(xlabel="DAgger iteration", ylabel="success", ylim=(-0.05, 1.05),
           title=f"DAgger from {settings['expert']} on {settings['env_id']} (seed {settings['seed']})")
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def training_record(state: Mapping[str, Any]) -> dict[str, Any]:
    """``train.json`` of a DAgger run, from its ``dagger.json`` state: the keys ``mobimanip train`` writes (with
    the student's env kwargs, wrappers and observation mode, which evaluation rebuilds) plus ``init``
    (``"DAgger"``), ``dataset_policy`` (the expert) and ``dataset_policy_kwargs`` (its factory's keyword arguments),
    ``dagger_iterations`` (run), ``selected_iteration`` (the one
    ``model.zip`` holds) with its ``selected_dev_success`` and ``dataset_transitions`` (those it was fitted on),
    ``epochs`` and ``dagger`` (the settings and each iteration's summary)."""
    from mobimanip.training.train import algorithm_kwargs

    settings, iterations = state["settings"], state["iterations"]
    entry = dict(settings["entry"])
    hyper = algorithm_kwargs(entry)
    record = cloned_model_record(settings["algo"], settings["env_id"], state.get("student_obs_mode"),
                                 entry.get("env_kwargs") or {}, hyper, str(entry.get("policy", "MultiInputPolicy")),
                                 int(settings["seed"]), float(state["wall_seconds"]),
                                 env_wrapper=entry.get("env_wrapper"), commit=state.get("commit"))
    selected = state.get("selected_iteration", len(iterations) - 1)
    record.update({"init": INIT, "dataset_policy": settings["expert"],
                   "dataset_policy_kwargs": settings.get("expert_kwargs", {}),
                   "commits": state.get("commits", [record["commit"]]),
                   "dataset_transitions": iterations[selected]["total_transitions"] if iterations else 0,
                   "dagger_iterations": len(iterations), "selected_iteration": selected,
                   "selected_dev_success": iterations[selected]["dev_success"] if iterations else None,
                   "epochs": settings["config"]["epochs"],
                   "dagger": {**settings["config"], "iterations_done": list(iterations)}})
    return record


def resume_dagger(run_dir: str | Path, iterations: int | None = None, max_minutes: float | None = None,
                  progress: bool = True, log: Callable[[str], None] | None = print) -> Path:
    """Continue the DAgger run in ``run_dir`` from its last finished iteration, with its own settings; ``iterations``
    and ``max_minutes``, when given, are the run's new totals. Returns ``model.zip`` (see :func:`dagger`)."""
    return dagger("", "", run_dir, {}, DaggerConfig(), 0, resume=True, progress=progress, log=log,
                  more={"iterations": iterations, "max_minutes": max_minutes})


@contextlib.contextmanager
def _deferred_interrupts() -> Iterator[None]:
    """Hold Ctrl-C and SIGTERM until the block has run, then raise KeyboardInterrupt (main thread only)."""
    from mobimanip.training.train import stop_signals_handled_by

    caught: list[int] = []
    with stop_signals_handled_by(lambda signum, _frame: caught.append(signum)):
        yield
    if caught:
        raise KeyboardInterrupt(f"signal {caught[0]}")


@contextlib.contextmanager
def _keep_on_interrupt(out: Path, state: Mapping[str, Any]) -> Iterator[None]:
    """Turn Ctrl-C / SIGTERM into :class:`~mobimanip.training.results.Interrupted` saying what is kept."""
    try:
        yield
    except KeyboardInterrupt as stop:
        if isinstance(stop, Interrupted):
            raise
        done = len(state["iterations"])
        raise Interrupted(f"{done} DAgger iteration(s) finished and kept in {out}; "
                          f"continue with mobimanip dagger --resume {out}") from stop


__all__ = ["INIT", "DaggerConfig", "Envs", "ObservationTap", "StateView", "build_envs", "collect", "dagger",
           "resume_dagger", "rollout_seed", "teacher_env_kwargs"]
