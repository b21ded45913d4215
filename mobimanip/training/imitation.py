"""Imitation for the learned baselines: behaviour cloning from recorded demonstrations, and demos in a replay buffer.

:func:`behaviour_clone` fits the actor of a Stable-Baselines3 ``SAC`` or sb3-contrib ``TQC`` model to a dataset
that :func:`mobimanip.training.record.record` wrote, on the dataset's env wrapped as ``mobimanip train``
wraps it (``ScaledObservation(gym.make(env_id, **env_kwargs))``), and saves ``model.zip`` and ``train.json``
so that ``mobimanip.policies.make(path, env)`` and ``mobimanip eval --policy path`` run it like a trained model.
:func:`demonstrations_to_buffer` puts the same transitions into an SB3 ``DictReplayBuffer``, for RL fine-tuning
that starts from the cloned policy with the demonstrations in the buffer.

The units are SB3's: observations scaled to ``[-1, 1]`` by the env's own bounds
(:func:`~mobimanip.envs.wrappers.scale_observation`), actions rescaled to ``[-1, 1]`` from the action box
(:func:`scale_action`, SB3's ``BasePolicy.scale_action``), which is what the squashed actor outputs and what
SB3's off-policy algorithms store in their buffers.
"""

from __future__ import annotations

import copy
import json
import os
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import mobimanip
from mobimanip.envs.wrappers import ScaledObservation, scale_observation, scaled_observation_space
from mobimanip.policies.sb3 import observation_mode
from mobimanip.training.evaluate import make_env
from mobimanip.training.progress import progress_bar
from mobimanip.training.record import load_demonstrations, recorded_metadata
from mobimanip.training.results import git_commit, jsonable, write_json_atomic

#: The algorithms :func:`behaviour_clone` builds: SB3's SAC and sb3-contrib's TQC (squashed-Gaussian actors).
BC_ALGORITHMS = ("sac", "tqc")

#: Scaled demo actions are clipped to ``[-(1 - m), 1 - m]`` for the likelihood: a saturated command (the
#: gripper's open/close, a twist at its bound) would otherwise need ``atanh(±1) = ±inf`` before the tanh. The
#: clipped command differs from the demo's by at most ``m / 2`` of the action range.
ACTION_MARGIN = 1e-3

#: The lowest log standard deviation (of the Gaussian before the tanh) that the likelihood may fit, by default.
MIN_LOG_STD = -3.0

#: What ``train.json`` says about a model's start (``"init"``).
INIT = "behaviour cloning"


def scale_action(action: np.ndarray, space: gym.spaces.Box) -> np.ndarray:
    """Map an action from the box ``[low, high]`` onto ``[-1, 1]``, as SB3's ``BasePolicy.scale_action`` does.

    Works on single and batched (leading axis) actions; not clipped (a recorded action lies in the box).
    """
    low, high = space.low, space.high
    return (2.0 * ((np.asarray(action, space.dtype) - low) / (high - low)) - 1.0).astype(np.float32)


def dataset_transitions(dataset: Any) -> dict[str, Any]:
    """Every transition of a recorded dataset, episodes in order, as arrays with a leading transition axis.

    Returns:
        ``observations`` and ``next_observations`` (Dicts of raw observations, the env's units), ``actions``
        (raw, the action box's units), ``rewards``, ``terminations`` and ``truncations``; an episode of ``T``
        steps gives ``T`` transitions, its last ``next_observation`` the final observation.
    """
    episodes = list(dataset.iterate_episodes())
    if not episodes:
        raise ValueError(f"dataset {dataset.spec.dataset_id!r} holds no episode")

    def cat(parts: list[Any]) -> Any:
        if isinstance(parts[0], Mapping):
            return {key: cat([p[key] for p in parts]) for key in parts[0]}
        return np.concatenate(parts)

    def head(obs: Any) -> Any:
        return {k: head(v) for k, v in obs.items()} if isinstance(obs, Mapping) else obs[:-1]

    def tail(obs: Any) -> Any:
        return {k: tail(v) for k, v in obs.items()} if isinstance(obs, Mapping) else obs[1:]

    return {"observations": cat([head(e.observations) for e in episodes]),
            "next_observations": cat([tail(e.observations) for e in episodes]),
            "actions": cat([np.asarray(e.actions) for e in episodes]),
            "rewards": cat([np.asarray(e.rewards, np.float64) for e in episodes]),
            "terminations": cat([np.asarray(e.terminations, bool) for e in episodes]),
            "truncations": cat([np.asarray(e.truncations, bool) for e in episodes])}


def _as_dataset(dataset: Any) -> Any:
    """A ``MinariDataset`` as it is, or one loaded by path or id (:func:`~.record.load_demonstrations`)."""
    return dataset if hasattr(dataset, "iterate_episodes") else load_demonstrations(dataset)


def _env_spec_id(env: Any) -> str | None:
    """The env id of a gymnasium env or of the first env of an SB3 VecEnv (None when unknown)."""
    spec = env.get_attr("spec", [0])[0] if hasattr(env, "get_attr") else getattr(env, "spec", None)
    return spec.id if spec is not None else None


def _check_training_env(dataset: Any, meta: Mapping[str, Any], env: Any) -> None:
    """The env must be the dataset's env id, scaled as ``mobimanip train`` scales it, with the same action box."""
    env_id = _env_spec_id(env)
    if env_id is not None and env_id != meta["env_id"]:
        raise ValueError(f"dataset {dataset.spec.dataset_id!r} was recorded on {meta['env_id']}, the env is {env_id}")
    scaled = scaled_observation_space(dataset.observation_space)
    if env.observation_space != scaled:
        raise ValueError(f"the env's observation space {env.observation_space} is not the dataset's scaled to [-1, 1] "
                         f"({scaled}); wrap the env as mobimanip train does: ScaledObservation(gym.make(env_id, "
                         f"**env_kwargs)) with the dataset's env kwargs {meta['env_kwargs']}")
    if env.action_space != dataset.action_space:
        raise ValueError(f"the env's action space {env.action_space} is not the dataset's {dataset.action_space}")


def _buffer_observation(observation: dict[str, np.ndarray], space: gym.spaces.Dict) -> dict[str, np.ndarray]:
    """One scaled observation with a leading env axis, images channel-first where the buffer keeps them so."""
    from stable_baselines3.common.preprocessing import maybe_transpose

    return {key: maybe_transpose(value[None], space[key]) for key, value in observation.items()}


def demonstrations_to_buffer(dataset: Any, replay_buffer: Any, env: Any) -> int:
    """Add a recorded dataset's transitions to an SB3 ``DictReplayBuffer`` as SB3's off-policy algorithms store theirs.

    Each transition goes in through ``replay_buffer.add``: the observation and next observation scaled to
    ``[-1, 1]`` (as ``ScaledObservation`` gives them), the action rescaled to ``[-1, 1]`` (:func:`scale_action`,
    what SB3 stores), the env's reward, ``done = terminated or truncated`` and ``infos[0]["TimeLimit.truncated"]
    = truncated and not terminated``, so that a buffer with ``handle_timeout_termination=True`` (SB3's default)
    bootstraps through time-limit ends and not through terminations; at an episode's end the next observation
    is the final one, as SB3 stores ``terminal_observation``.

    Args:
        dataset: a ``minari.MinariDataset`` recorded by :func:`~mobimanip.training.record.record`, or its path or id.
        replay_buffer: a ``stable_baselines3.common.buffers.DictReplayBuffer`` for one env (``model.replay_buffer``
            of a model built on ``env``), not a ``HerReplayBuffer``.
        env: the training env (a gymnasium env or SB3 VecEnv): the dataset's env id wrapped in ``ScaledObservation``.

    Returns:
        the number of transitions added.

    Raises:
        TypeError: a buffer that is no ``DictReplayBuffer``, or a ``HerReplayBuffer``.
        ValueError: a buffer for several envs or too small for the dataset (its transitions would overwrite
            each other), an env of another id or spaces, or a dataset not recorded by mobimanip.
    """
    from stable_baselines3 import HerReplayBuffer
    from stable_baselines3.common.buffers import DictReplayBuffer

    if not isinstance(replay_buffer, DictReplayBuffer) or isinstance(replay_buffer, HerReplayBuffer):
        raise TypeError(f"expected an SB3 DictReplayBuffer (not HerReplayBuffer), got {type(replay_buffer).__name__}")
    if replay_buffer.n_envs != 1:
        raise ValueError(f"the replay buffer is for {replay_buffer.n_envs} envs; demonstrations go into one for 1 env")
    dataset = _as_dataset(dataset)
    meta = recorded_metadata(dataset)
    _check_training_env(dataset, meta, env)
    data = dataset_transitions(dataset)
    count = len(data["rewards"])
    if count > replay_buffer.buffer_size:
        raise ValueError(f"dataset {dataset.spec.dataset_id!r} has {count} transitions, more than the replay buffer "
                         f"holds ({replay_buffer.buffer_size}): they would overwrite each other")
    space = replay_buffer.observation_space
    observations = scale_observation(data["observations"], dataset.observation_space)
    next_observations = scale_observation(data["next_observations"], dataset.observation_space)
    actions = scale_action(data["actions"], dataset.action_space)
    for t in range(count):
        terminated, truncated = bool(data["terminations"][t]), bool(data["truncations"][t])
        replay_buffer.add(_buffer_observation({k: v[t] for k, v in observations.items()}, space),
                          _buffer_observation({k: v[t] for k, v in next_observations.items()}, space),
                          actions[t][None], np.array([data["rewards"][t]], np.float32),
                          np.array([terminated or truncated]),
                          [{"TimeLimit.truncated": truncated and not terminated}])
    return count


def bc_algorithm_class(algo: str) -> type:
    """The class of a behaviour-cloning algorithm: ``"sac"`` (stable-baselines3) or ``"tqc"`` (sb3-contrib), as
    ``mobimanip train`` builds it (:func:`~mobimanip.training.train.algorithm_class`).

    Raises:
        ValueError: for another name.
    """
    from mobimanip.training.train import algorithm_class

    if algo not in BC_ALGORITHMS:
        raise ValueError(f"behaviour cloning builds one of {BC_ALGORITHMS}, got {algo!r}")
    return algorithm_class(algo)


def bc_negative_log_likelihood(actor: Any, observations: Any, actions: Any, min_log_std: float = MIN_LOG_STD) -> Any:
    """Mean negative log-likelihood (nats per transition) of scaled actions under an SB3 squashed-Gaussian actor.

    The likelihood is SB3's own (``actor.action_dist.log_prob``: the Gaussian of the pre-tanh action and the
    tanh's Jacobian), with the actor's log standard deviation floored at ``min_log_std`` (state-dependent
    exploration keeps its own).

    Args:
        actor: the ``actor`` of an SB3 ``SAC`` or sb3-contrib ``TQC`` model.
        observations: a batch of observations as tensors (``policy.obs_to_tensor``).
        actions: a ``(batch, action_dim)`` tensor of actions in ``(-1, 1)``.
        min_log_std: the floor of the log standard deviation.
    """
    mean, log_std, extra = actor.get_action_dist_params(observations)
    if not extra:
        log_std = log_std.clamp(min=min_log_std)
    distribution = actor.action_dist.proba_distribution(mean, log_std, **extra)
    return -distribution.log_prob(actions).mean()


def _index(observations: Any, rows: Any) -> Any:
    return {k: v[rows] for k, v in observations.items()} if isinstance(observations, dict) else observations[rows]


def _evaluate(actor: Any, observations: Any, targets: Any, scaled: Any, min_log_std: float,
              batch_size: int) -> tuple[float, float]:
    """``(negative log-likelihood, MSE of the deterministic action)`` over the whole dataset, in batches."""
    import torch

    nll, squared, n = 0.0, 0.0, len(targets)
    with torch.no_grad():
        for rows in torch.arange(n, device=targets.device).split(max(batch_size, 1024)):
            batch = _index(observations, rows)
            nll += float(bc_negative_log_likelihood(actor, batch, targets[rows], min_log_std)) * len(rows)
            squared += float(((actor(batch, deterministic=True) - scaled[rows]) ** 2).mean(dim=1).sum())
    return nll / n, squared / n


def cloned_model_record(algo: str, env_id: str, obs_mode: str | None, env_kwargs: Mapping[str, Any],
                        hyperparameters: Mapping[str, Any], policy: str, seed: int, wall_seconds: float,
                        env_wrapper: Any = None, commit: str | None = None) -> dict[str, Any]:
    """The keys of ``train.json`` that ``mobimanip train`` writes, for a model fitted by imitation (no RL steps):
    what the SB3 adapter needs to rebuild its env (env kwargs, ``env_wrapper``, ``ScaledObservation``) and what
    the leaderboard reports; ``commit``: the code's (default: this checkout's). The caller adds its own keys
    (``init`` and how the actor was fitted)."""
    described = json.loads(json.dumps(jsonable(dict(hyperparameters)), default=repr))  # classes by name
    env_kwargs = dict(env_kwargs)
    entry = {"policy": policy, "env_kwargs": env_kwargs, **described}
    if env_wrapper is not None:
        entry["env_wrapper"] = env_wrapper
    return {"algo": algo, "env_id": env_id, "obs_mode": obs_mode, "variant": None,
            "env_kwargs": env_kwargs, "config": None, "observation_wrapper": "ScaledObservation",
            "env_wrapper": env_wrapper, "normalize": False, "frame_stack": 1, "n_envs": 1, "her": False,
            "hyperparameters": described, "policy": policy, "seed": int(seed), "requested_timesteps": 0,
            "entry": entry, "version": mobimanip.__version__, "commit": commit or git_commit(), "timesteps": 0,
            "wall_seconds": round(wall_seconds, 1), "steps_per_s": 0.0}


def save_model_atomic(model: Any, path: Path) -> Path:
    """``model.save`` to ``path`` through a staged file in the same folder and ``os.replace``: a reader (or a
    Ctrl-C in the middle) sees the old model or the new one, never half of one."""
    staged = path.with_name(f".{path.stem}.tmp.zip")
    model.save(str(staged))
    os.replace(staged, path)
    return path


def clip_for_likelihood(scaled_actions: Any) -> Any:
    """Scaled actions pulled :data:`ACTION_MARGIN` inside ``(-1, 1)``, the targets of the likelihood (a tensor)."""
    return scaled_actions.clamp(-1.0 + ACTION_MARGIN, 1.0 - ACTION_MARGIN)


def fit_actor(model: Any, observations: Any, targets: Any, epochs: int, batch_size: int, optimizer: Any,
              generator: Any, min_log_std: float = MIN_LOG_STD, desc: str = "behaviour cloning",
              progress: bool = True) -> list[float]:
    """Maximise the likelihood of ``targets`` under ``model``'s actor: ``epochs`` shuffled passes in minibatches.

    Args:
        model: an SB3 ``SAC`` / sb3-contrib ``TQC`` model.
        observations: scaled observations as tensors (``policy.obs_to_tensor``), a leading transition axis.
        targets: ``(n, action_dim)`` scaled actions inside ``(-1, 1)`` (:func:`clip_for_likelihood`).
        epochs: passes over the transitions.
        batch_size: transitions per gradient step.
        optimizer: a torch optimizer over the actor's parameters.
        generator: the ``torch.Generator`` of the minibatch order.
        min_log_std: the floor of the fitted log standard deviation.
        desc: the progress bar's label.
        progress: show a progress bar over the epochs.

    Returns:
        the mean negative log-likelihood of each epoch (nats per transition). The model is left in eval mode.
    """
    import torch

    actor, n = model.actor, len(targets)
    losses: list[float] = []
    bar = progress_bar(total=int(epochs), desc=desc, unit="epoch", disable=not progress, mininterval=0.5)
    try:
        for _ in range(int(epochs)):
            model.policy.set_training_mode(True)
            total = 0.0
            for rows in torch.randperm(n, generator=generator).to(model.device).split(int(batch_size)):
                loss = bc_negative_log_likelihood(actor, _index(observations, rows), targets[rows], min_log_std)
                optimizer.zero_grad()
                loss.backward()
                optimizer.step()
                total += loss.item() * len(rows)
            losses.append(total / n)
            bar.update(1)
            bar.set_postfix(nll=f"{losses[-1]:.3f}", refresh=False)
    finally:
        bar.close()
        model.policy.set_training_mode(False)
    return losses


def behaviour_clone(dataset_path_or_id: str | Path | Any, algo: str, out_dir: str | Path, epochs: int,
                    batch_size: int, seed: int, learning_rate: float = 1e-3,
                    hyperparameters: Mapping[str, Any] | None = None, policy: str = "MultiInputPolicy",
                    min_log_std: float = MIN_LOG_STD, device: str = "auto", overwrite: bool = False,
                    progress: bool = True) -> Path:
    """Clone a recorded policy into the actor of an SB3 ``SAC`` / sb3-contrib ``TQC`` model; returns ``model.zip``.

    The model is built on the dataset's env (its env id and env kwargs from the recording) wrapped as
    ``mobimanip train`` wraps it, ``ScaledObservation(gym.make(env_id, **env_kwargs))``, seeded with ``seed``;
    its actor is trained for ``epochs`` passes over the dataset's transitions (shuffled with ``seed``, minibatches
    of ``batch_size``, Adam at ``learning_rate``) to maximise the log-likelihood of the demo actions, rescaled
    to ``[-1, 1]`` as SB3 rescales actions, given the scaled observations. The critics are left as built
    (fine-tuning should fit them to the demonstrations before the actor follows them). Nothing is written
    until cloning ends, so Ctrl-C leaves ``out_dir`` as it was.

    Why the likelihood and not the MSE of the deterministic action: SAC and TQC act by sampling a tanh-squashed
    Gaussian, and fine-tuning starts from that stochastic policy. The likelihood fits the Gaussian's mean and
    its spread, so the cloned policy's exploration noise is the demonstrator's own variability (small where
    the demo is consistent) instead of the untrained log-std head's (a standard deviation of about 1 before
    the tanh: actions spread over most of the box); and it is SB3's own distribution
    (``actor.action_dist.log_prob``), so what is fitted is what SB3 samples. The deterministic action
    ``tanh(mean)`` is fitted along the way (its MSE is recorded as ``bc_action_mse``). Two guards keep the
    likelihood well posed on a deterministic demonstrator: demo actions at the box's bounds are pulled in by
    :data:`ACTION_MARGIN` (``atanh(±1)`` is infinite), and the log standard deviation is floored at
    ``min_log_std`` (the likelihood of a deterministic demo grows without bound as the spread shrinks, and
    its gradients with it).

    ``train.json`` (beside ``model.zip``) has the keys ``mobimanip train`` writes (``algo``, ``env_id``,
    ``obs_mode``, ``env_kwargs``, ``observation_wrapper``, ``hyperparameters``, ``policy``, ``seed``,
    ``timesteps`` 0, ``wall_seconds``, ``version``, ``commit``, ...) plus ``init`` (``"behaviour cloning"``),
    ``dataset_id``, ``dataset_path``, ``dataset_policy``, ``dataset_transitions``, ``epochs``, ``batch_size``,
    ``learning_rate``, ``min_log_std``, ``bc_loss`` (final negative log-likelihood, nats per transition),
    ``bc_loss_initial``, ``bc_losses`` (per epoch), ``bc_action_mse`` and ``bc_action_mse_initial`` (MSE of
    the deterministic action, scaled units squared).

    Args:
        dataset_path_or_id: a dataset from ``record`` (path, id under ``MINARI_DATASETS_PATH``, or ``MinariDataset``).
        algo: ``"sac"`` or ``"tqc"``.
        out_dir: the run folder; created when missing.
        epochs: passes over the dataset, >= 1.
        batch_size: transitions per gradient step, >= 1.
        seed: seeds the model's initialisation and the minibatch order.
        learning_rate: Adam's step size for the actor during cloning (the model's own ``learning_rate``, for
            fine-tuning, comes from ``hyperparameters``).
        hyperparameters: constructor arguments of the algorithm (``policy_kwargs``, ``gamma``, ``buffer_size``,
            ...; e.g. a ``mobimanip train`` config entry's, so that fine-tuning can continue from this model).
        policy: the SB3 policy alias.
        min_log_std: the floor of the fitted log standard deviation (before the tanh).
        device: the torch device (SB3's ``"auto"``: a GPU where there is one).
        overwrite: replace a ``model.zip`` / ``train.json`` already in ``out_dir``.
        progress: show a progress bar over the epochs.

    Returns:
        the path of ``model.zip``.

    Raises:
        ValueError: an unknown algo, ``epochs`` or ``batch_size`` < 1, ``learning_rate`` <= 0, a dataset that
            ``record`` did not write (or did not finish), a dataset whose env no longer has its recorded
            spaces, or a run already in ``out_dir`` (without ``overwrite``).
    """
    import torch

    cls = bc_algorithm_class(algo)
    for name, value in (("epochs", epochs), ("batch_size", batch_size)):
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
            raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    if not learning_rate > 0:
        raise ValueError(f"learning_rate must be > 0, got {learning_rate!r}")
    out_dir = Path(out_dir)
    existing = [p.name for p in (out_dir / "model.zip", out_dir / "train.json") if p.exists()]
    if existing and not overwrite:
        raise ValueError(f"{out_dir} already holds {' and '.join(existing)}; pick another out_dir or overwrite=True")
    dataset = _as_dataset(dataset_path_or_id)
    meta = recorded_metadata(dataset)
    env_id, env_kwargs = meta["env_id"], dict(meta["env_kwargs"])
    hyper = dict(hyperparameters or {})

    torch.set_num_threads(1)  # faster on small machines (and deterministic given the seed), as train does
    start = time.perf_counter()
    env = ScaledObservation(make_env(env_id, env_kwargs))
    try:
        _check_training_env(dataset, meta, env)
        model = cls(policy, env, seed=seed, verbose=0, device=device, **copy.deepcopy(hyper))  # SB3 edits policy_kwargs
        data = dataset_transitions(dataset)
        observations, _ = model.policy.obs_to_tensor(scale_observation(data["observations"], dataset.observation_space))
        scaled = torch.as_tensor(scale_action(data["actions"], dataset.action_space), device=model.device)
        targets = clip_for_likelihood(scaled)
        actor = model.actor
        optimizer = torch.optim.Adam(actor.parameters(), lr=learning_rate)
        generator = torch.Generator().manual_seed(int(seed))
        n = len(targets)
        model.policy.set_training_mode(False)
        loss_initial, mse_initial = _evaluate(actor, observations, targets, scaled, min_log_std, batch_size)
        losses = fit_actor(model, observations, targets, int(epochs), int(batch_size), optimizer, generator,
                           min_log_std, f"behaviour cloning {algo} on {env_id}", progress)
        loss_final, mse_final = _evaluate(actor, observations, targets, scaled, min_log_std, batch_size)
        elapsed = time.perf_counter() - start
        record = cloned_model_record(algo, env_id, observation_mode(env), env_kwargs, hyper, policy, seed, elapsed)
        record.update({
            "init": INIT, "dataset_id": dataset.spec.dataset_id, "dataset_path": str(dataset.spec.data_path),
            "dataset_policy": meta.get("policy"), "dataset_seeds": meta.get("seeds"),
            "dataset_transitions": n, "epochs": int(epochs), "batch_size": int(batch_size),
            "learning_rate": float(learning_rate), "bc_objective": "negative log-likelihood of the scaled demo actions",
            "min_log_std": float(min_log_std), "action_margin": ACTION_MARGIN,
            "bc_loss_initial": loss_initial, "bc_loss": loss_final, "bc_losses": losses,
            "bc_action_mse_initial": mse_initial, "bc_action_mse": mse_final,
        })
        out_dir.mkdir(parents=True, exist_ok=True)
        save_model_atomic(model, out_dir / "model.zip")
        write_json_atomic(jsonable(record), out_dir / "train.json")
    finally:
        env.close()
    return out_dir / "model.zip"
