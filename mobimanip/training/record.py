"""Record a reference policy's episodes as a Minari dataset (demonstrations for imitation and offline RL).

``record(env_id, policy_name, episodes, seed, out_dir)`` runs a registered reference policy deterministically
on episodes seeded ``seed, seed + 1, ...`` exactly as ``mobimanip eval`` does (:func:`~mobimanip.training.
evaluate.run_episode`), and writes them with Minari's own API (``minari.create_dataset_from_buffers``) under
``out_dir``: the dataset ``mobimanip/trackgrasp-detection/ibvs-v0`` lies in ``out_dir/mobimanip/trackgrasp-
detection/ibvs-v0/`` and loads with ``minari.load_dataset(id)`` once ``MINARI_DATASETS_PATH=out_dir`` (or with
:func:`load_demonstrations` from its path).

What a dataset holds:

- per episode, the env's raw observations (the Dict of the env, ``T + 1`` of them: the reset observation and
  one per step), the actions sent to ``env.step`` clipped into the action box (the env clips them the same
  way, so replaying them reproduces the episode bitwise), rewards, terminations and truncations; the
  episode's ``seed`` and its metric record (``is_success``, ``return``, ...) as episode metadata;
- the env spec (``env_spec``, with the env kwargs and ``max_episode_steps``: ``dataset.recover_environment()``
  rebuilds the env, and the same spec as ``eval_env``);
- ``metadata["mobimanip"]``: ``env_id``, ``env_kwargs``, ``obs_mode``, ``policy``, ``policy_kwargs``, ``seeds``,
  ``episodes`` (each episode's metric record, as in a results file), ``success_rate``, ``complete``, ``version``
  and ``commit``.

Minari's ``DataCollector`` wrapper needs ``jax`` (``minari[create]``) to append step data; the episodes are
collected here by a small wrapper instead and handed to ``create_dataset_from_buffers`` as
``minari.data_collector.EpisodeBuffer`` objects, which needs only ``minari[hdf5]``.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import tempfile
import warnings
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

import mobimanip
from mobimanip import policies
from mobimanip.policies.sb3 import observation_mode
from mobimanip.training.evaluate import check_env_id, make_env, resolve_env_kwargs, run_episode
from mobimanip.training.progress import progress_bar
from mobimanip.training.results import Interrupted, git_commit, jsonable

#: The key of the dataset metadata that holds what mobimanip recorded (see the module docstring).
METADATA_KEY = "mobimanip"

#: The environment variable through which Minari finds its datasets (``minari.storage.get_dataset_path``).
DATASETS_PATH_VARIABLE = "MINARI_DATASETS_PATH"

#: Minari's warnings about optional metadata (author, e-mail, permalink) that a local recording does not have.
_OPTIONAL_METADATA_WARNINGS = r"`(author|author_email|code_permalink)` is set to None"


def default_dataset_id(env_id: str, policy_name: str, obs_mode: str | None = None, version: int = 0) -> str:
    """The Minari id of a policy's demonstrations on an env: ``mobimanip/<env>[-<obs_mode>]/<policy>-v<version>``.

    ``("mobimanip/TrackGrasp-v0", "ibvs", "detection")`` gives ``"mobimanip/trackgrasp-detection/ibvs-v0"``.
    The env's own version is not part of the id (Minari ids carry one version, the dataset's); other env kwargs
    than the observation mode are not either, so two recordings that differ only in them need ``dataset_id``.

    Args:
        env_id: a registered env id (``namespace/Name-vN``).
        policy_name: the registered policy that acts.
        obs_mode: the env's observation mode, or None for an env that has one.
        version: the dataset's version.
    """
    name = env_id.rsplit("/", 1)[-1]
    name = re.sub(r"-v\d+$", "", name).lower()
    env_part = f"{name}-{obs_mode}" if obs_mode else name
    return f"mobimanip/{env_part}/{policy_name}-v{version}"


@contextlib.contextmanager
def datasets_root(path: str | Path) -> Iterator[Path]:
    """Point Minari at ``path`` as its datasets folder (``MINARI_DATASETS_PATH``) for the ``with`` block.

    The variable is restored afterwards. It is process-wide: do not record from two threads at once.
    """
    path = Path(path)
    previous = os.environ.get(DATASETS_PATH_VARIABLE)
    os.environ[DATASETS_PATH_VARIABLE] = str(path)
    try:
        yield path
    finally:
        if previous is None:
            os.environ.pop(DATASETS_PATH_VARIABLE, None)
        else:
            os.environ[DATASETS_PATH_VARIABLE] = previous


def load_demonstrations(dataset: str | Path) -> Any:
    """A Minari dataset by path or id.

    Args:
        dataset: the folder :func:`record` returned (the one holding ``data/``), its ``data/`` folder, or a
            dataset id that ``minari.load_dataset`` finds under ``MINARI_DATASETS_PATH``.

    Returns:
        the ``minari.MinariDataset``.

    Raises:
        ValueError: a path that holds no Minari dataset.
        FileNotFoundError: an id that Minari does not find locally.
    """
    import minari

    path = Path(dataset)
    for candidate in (path, path / "data"):
        if (candidate / "metadata.json").is_file():
            return minari.MinariDataset(candidate)
    if path.exists():
        raise ValueError(f"{path} holds no Minari dataset (expected {path}/data/metadata.json)")
    return minari.load_dataset(str(dataset))


def recorded_metadata(dataset: Any) -> dict[str, Any]:
    """What :func:`record` stored about a dataset (``metadata["mobimanip"]``).

    Raises:
        ValueError: for a dataset that :func:`record` did not write, or one it did not finish.
    """
    meta = dataset.storage.metadata.get(METADATA_KEY)
    if not isinstance(meta, dict) or "env_id" not in meta:
        raise ValueError(f"dataset {dataset.spec.dataset_id!r} was not recorded by mobimanip record "
                         f"(no {METADATA_KEY!r} metadata with an env_id)")
    if not meta.get("complete", False):
        raise ValueError(f"dataset {dataset.spec.dataset_id!r} is incomplete (its recording was interrupted)")
    return meta


def _stack(values: list[Any]) -> Any:
    """A list of observations (arrays or Dicts of them) as one array per key, stacked on a leading time axis."""
    if isinstance(values[0], Mapping):
        return {key: _stack([v[key] for v in values]) for key in values[0]}
    return np.stack([np.asarray(v) for v in values])


class EpisodeRecorder(gym.Wrapper):
    """Keep one episode's observations, actions, rewards and end flags as Minari's ``EpisodeBuffer`` wants them.

    Actions are stored clipped into the action box, as the env applies them; observations as the env gives
    them. :meth:`episode_buffer` hands the finished episode over.
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self._seed: int | None = None
        self._observations: list[Any] = []
        self._actions: list[np.ndarray] = []
        self._rewards: list[float] = []
        self._terminations: list[bool] = []
        self._truncations: list[bool] = []

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        self._seed = seed
        self._observations, self._actions, self._rewards = [obs], [], []
        self._terminations, self._truncations = [], []
        return obs, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        space = self.env.action_space
        stored = np.asarray(action, dtype=space.dtype)
        if isinstance(space, gym.spaces.Box):
            stored = np.clip(stored, space.low, space.high).astype(space.dtype)
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._observations.append(obs)
        self._actions.append(stored)
        self._rewards.append(float(reward))
        self._terminations.append(bool(terminated))
        self._truncations.append(bool(truncated))
        return obs, reward, terminated, truncated, info

    def episode_buffer(self) -> Any:
        """The recorded episode as a ``minari.data_collector.EpisodeBuffer`` (its id is assigned on storage).

        Raises:
            RuntimeError: when no step was recorded since the last reset.
        """
        from minari.data_collector import EpisodeBuffer

        if not self._actions:
            raise RuntimeError("no step recorded since the last reset")
        truncations = list(self._truncations)
        if not (self._terminations[-1] or truncations[-1]):
            truncations[-1] = True  # an episode cut short by the caller ends truncated, as Minari's own collector does
        return EpisodeBuffer(id=None, seed=self._seed, observations=_stack(self._observations),
                             actions=_stack(self._actions), rewards=np.asarray(self._rewards, np.float64),
                             terminations=np.asarray(self._terminations, bool),
                             truncations=np.asarray(truncations, bool), infos={})


def _episode_attributes(episode: Mapping[str, Any]) -> dict[str, Any]:
    """An episode's metric record as HDF5 attributes: its numbers, flags and numeric lists (the seed is stored
    by Minari already; None, an undefined metric, has no HDF5 form and is left out)."""
    def storable(value: Any) -> bool:
        if isinstance(value, list):
            return bool(value) and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
        return isinstance(value, bool | int | float | str)

    return {key: value for key, value in episode.items() if key != "seed" and storable(value)}


def _check_request(env_id: str, policy_name: str, episodes: int) -> None:
    """Refuse an unknown env id or policy, a model zip, a policy for another env, or fewer than one episode."""
    if isinstance(episodes, bool) or not isinstance(episodes, int | np.integer) or episodes < 1:
        raise ValueError(f"episodes must be an integer >= 1, got {episodes!r}")
    check_env_id(env_id)
    if policies.registry.is_model_path(policy_name):
        raise ValueError(f"record runs a registered reference policy, not a model zip ({policy_name}); "
                         f"registered: {', '.join(s.name for s in policies.list_policies())}")
    try:
        policies.registry.check_fits(policy_name, env_id)
    except KeyError as err:
        raise ValueError(err.args[0]) from None


def _create_namespaces(dataset_id: str) -> None:
    """Create the dataset id's Minari namespaces (each with its metadata file) under the current datasets root."""
    from minari.dataset.minari_dataset import parse_dataset_id
    from minari.namespace import create_namespace, list_local_namespaces

    namespace = parse_dataset_id(dataset_id)[0]
    if namespace is not None and namespace not in list_local_namespaces():
        create_namespace(namespace)


def _move_into_place(staged: Path, target: Path, trash: Path) -> None:
    """Rename the finished dataset onto ``target``; an old one goes to ``trash`` first (and back on failure)."""
    target.parent.mkdir(parents=True, exist_ok=True)
    old = target.exists()
    if old:
        os.replace(target, trash)
    try:
        os.replace(staged, target)
    except BaseException:
        if old and not target.exists():
            os.replace(trash, target)
        raise


def record(env_id: str, policy_name: str, episodes: int, seed: int, out_dir: str | Path,
           env_kwargs: Mapping[str, Any] | None = None, dataset_id: str | None = None, progress: bool = True,
           overwrite: bool = False, policy_kwargs: Mapping[str, Any] | None = None) -> Path:
    """Run a registered reference policy for ``episodes`` episodes and write them as a Minari dataset.

    Episode ``i`` is ``env.reset(seed=seed + i)`` and the policy acts deterministically, as in ``mobimanip
    eval``: a dataset's episodes are those of the evaluation with the same arguments (same returns, same
    successes). The env kwargs are ``env_kwargs`` plus what the policy needs (``ibvs``: ``obs_mode="detection"``);
    ``max_episode_steps`` may stand among them to shorten the episodes.

    The episodes are written into a hidden folder under ``out_dir`` while they run and the finished dataset
    is renamed into place at the end, so that the target holds a whole dataset or none: Ctrl-C (or an error)
    discards the episodes recorded so far and raises :class:`~mobimanip.training.results.Interrupted`.

    Args:
        env_id: a registered env id.
        policy_name: a registered reference policy for ``env_id`` (``mobimanip policies``).
        episodes: how many episodes, >= 1.
        seed: the first episode's seed (use test seeds 100-999 only for reported numbers, docs/protocol.md).
        out_dir: the datasets folder (Minari's ``MINARI_DATASETS_PATH``); created when missing.
        env_kwargs: the env's keyword arguments.
        dataset_id: the Minari id; None for :func:`default_dataset_id`.
        progress: show a progress bar.
        overwrite: replace a dataset of the same id in ``out_dir`` (only once the new one is complete).
        policy_kwargs: keyword arguments of the policy's factory.

    Returns:
        the dataset's folder, ``out_dir/<dataset_id>`` (it holds ``data/``).

    Raises:
        ValueError: an unknown env id or policy, a policy that is not for ``env_id``, a model zip, ``episodes``
            < 1, a malformed dataset id, or a dataset already at the target (without ``overwrite``).
        Interrupted: on Ctrl-C; nothing is written.
    """
    import minari
    from minari.dataset.minari_dataset import parse_dataset_id

    _check_request(env_id, policy_name, episodes)
    env_kwargs, _ = resolve_env_kwargs(env_id, policy_name, env_kwargs)
    policy_kwargs = dict(policy_kwargs or {})
    out_dir = Path(out_dir)
    env = make_env(env_id, env_kwargs)
    try:
        obs_mode = observation_mode(env)
        dataset_id = dataset_id or default_dataset_id(env_id, policy_name, obs_mode)
        parse_dataset_id(dataset_id)  # ValueError for a malformed id, before any episode runs
        target = out_dir / dataset_id
        if target.exists() and not overwrite:
            raise ValueError(f"a dataset already exists at {target} (id {dataset_id!r}); pick another dataset_id "
                             f"or out_dir, or pass overwrite=True")
        policy = policies.make(policy_name, env, **policy_kwargs)
        out_dir.mkdir(parents=True, exist_ok=True)
        seeds = [int(seed) + i for i in range(int(episodes))]
        staging = Path(tempfile.mkdtemp(dir=out_dir, prefix=".record-"))  # hidden: Minari lists no hidden folder
        recorder = EpisodeRecorder(env)
        records: list[dict[str, Any]] = []
        bar = progress_bar(total=len(seeds), desc=f"record {policy_name} on {env_id}", unit="ep",
                           disable=not progress, mininterval=0.5)
        try:
            with datasets_root(staging), warnings.catch_warnings():
                warnings.filterwarnings("ignore", message=_OPTIONAL_METADATA_WARNINGS, category=UserWarning)
                dataset = minari.create_dataset_from_buffers(
                    dataset_id, [], env=env, eval_env=env.spec, algorithm_name=f"mobimanip:{policy_name}",
                    description=f"{policy_name} on {env_id} with env kwargs {jsonable(env_kwargs)}, seeds "
                                f"{seeds[0]}-{seeds[-1]}, deterministic, recorded by mobimanip record",
                    requirements=[f"mobimanip>={mobimanip.__version__}"], jpeg_encoding=False)
                for s in seeds:
                    episode = run_episode(recorder, policy, s)
                    dataset.update_dataset_from_buffer([recorder.episode_buffer()])
                    records.append(jsonable(episode))
                    bar.update(1)
                    bar.set_postfix(success=f"{np.mean([r['is_success'] for r in records]):.2f}", refresh=False)
                dataset.storage.update_episode_metadata([_episode_attributes(r) for r in records], range(len(records)))
                dataset.storage.update_metadata({METADATA_KEY: jsonable({
                    "env_id": env_id, "env_kwargs": env_kwargs, "obs_mode": obs_mode, "policy": policy_name,
                    "policy_kwargs": policy_kwargs, "seeds": seeds, "episodes": records,
                    "success_rate": float(np.mean([r["is_success"] for r in records])), "complete": True,
                    "version": mobimanip.__version__, "commit": git_commit()})})
            with datasets_root(out_dir):
                _create_namespaces(dataset_id)
            _move_into_place(staging / dataset_id, target, staging / ".replaced")
        except KeyboardInterrupt:
            raise Interrupted(f"{len(records)} of {len(seeds)} episodes recorded; nothing written to {target} "
                              f"(a dataset is written whole or not at all)") from None
        finally:
            bar.close()
            shutil.rmtree(staging, ignore_errors=True)
    finally:
        env.close()
    return target
