"""Adapter that puts a saved Stable-Baselines3 model behind the :class:`~mobimanip.policies.base.Policy` API.

``mobimanip train`` writes a ``train.json`` beside the model zip; the adapter reads from it the algorithm,
the env id and observation mode the model was trained on (and refuses others), and the observation wrapper
to re-apply.
"""

from __future__ import annotations

import importlib
import json
import zipfile
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

#: The algorithms the adapter loads: stable-baselines3's, and TQC from sb3-contrib.
_ALGORITHMS = ("a2c", "ddpg", "dqn", "ppo", "sac", "td3", "tqc")

#: The algorithms of :data:`_ALGORITHMS` that sb3-contrib provides (the others are stable-baselines3's).
_CONTRIB_ALGORITHMS = ("tqc",)


def observation_mode(env: gym.Env) -> str | None:
    """The env's observation mode (its ``obs_mode`` kwarg), or None for an env that has only one."""
    return getattr(env.unwrapped, "obs_mode", None)


class _KeepKeys:
    """gymnasium's ``FilterObservation`` on observations: only ``keys`` of a Dict observation, in that order."""

    def __init__(self, space: gym.spaces.Dict, keys: Any) -> None:
        missing = [k for k in keys if k not in space.spaces]
        if missing:
            raise ValueError(f"FilterObservation keeps {missing}, which the observation lacks ({list(space.spaces)})")
        self.keys = list(keys)
        self.observation_space = gym.spaces.Dict({k: space[k] for k in self.keys})

    def start(self) -> None:
        """Nothing to forget."""

    def add(self, observation: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {k: observation[k] for k in self.keys}


class _Chain:
    """Observation transforms applied in training order (``start`` at an episode's beginning, ``add`` per step)."""

    def __init__(self, transforms: list[Any], space: gym.spaces.Dict) -> None:
        self.transforms, self.observation_space = transforms, space

    def start(self) -> None:
        for t in self.transforms:
            t.start()

    def add(self, observation: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        for t in self.transforms:
            observation = t.add(observation)
        return observation


def parse_env_wrapper(value: Any, where: str = "env_wrapper") -> list[tuple[str, dict[str, Any]]]:
    """The zoo's ``env_wrapper`` entry as ``(dotted class path, kwargs)`` pairs, outermost last (no imports).

    The zoo writes one dotted class path, or a list of paths and one-key mappings ``{path: {kwarg: value}}``,
    e.g. ``[{mobimanip.policies.LocalizerObservation: {localizer: reflector-amcl}}]``.

    Raises:
        ValueError: naming ``where`` for a malformed item.
    """
    if not value:
        return []
    pairs = []
    for item in value if isinstance(value, list) else [value]:
        if isinstance(item, str):
            pairs.append((item, {}))
        elif isinstance(item, dict) and len(item) == 1:
            path, kwargs = next(iter(item.items()))
            pairs.append((str(path), dict(kwargs or {})))
        else:
            raise ValueError(f"{where}: env_wrapper items must be 'module.Class' or {{'module.Class': {{kwargs}}}}, "
                             f"got {item!r}")
    return pairs


def read_training_record(path: Path) -> dict[str, Any]:
    """The ``train.json`` that ``mobimanip train`` writes beside a model zip, or ``{}`` when there is none."""
    record = Path(path).with_name("train.json")
    if not record.is_file():
        return {}
    try:
        doc = json.loads(record.read_text())
    except json.JSONDecodeError as err:
        raise ValueError(f"{record} is not valid JSON: {err}") from err
    return doc if isinstance(doc, dict) else {}


def trained_observation_mode(record: dict[str, Any]) -> str | None:
    """The observation mode a ``train.json`` records (older records: the ``obs_mode`` of its env kwargs)."""
    return record.get("obs_mode", (record.get("env_kwargs") or {}).get("obs_mode"))


def check_trained_env(path: str | Path, record: dict[str, Any], env_id: str | None,
                      obs_mode: str | None = None) -> None:
    """Refuse to run a model on an env id or observation mode that its ``train.json`` does not name.

    A value that either side does not know (no ``train.json``, an env with one observation mode) is not
    checked.

    Raises:
        ValueError: one line naming the model, what it was trained on and what it was given.
    """
    trained_id, trained_mode = record.get("env_id"), trained_observation_mode(record)
    if trained_id and env_id and trained_id != env_id:
        raise ValueError(f"{path} was trained on env id {trained_id!r}, not {env_id!r}; "
                         f"run it with --env {trained_id}")
    if trained_mode and obs_mode and trained_mode != obs_mode:
        raise ValueError(f"{path} was trained on observation mode obs_mode={trained_mode!r} of {trained_id}, "
                         f"not {obs_mode!r}")


def _model_shapes(space: Any) -> dict[str, tuple[int, ...]] | tuple[int, ...]:
    """Observation shapes as an SB3 model sees them: images channel-first, as SB3 transposes them."""
    from stable_baselines3.common.preprocessing import is_image_space, is_image_space_channels_first

    def shape(sub: Any) -> tuple[int, ...]:
        if is_image_space(sub, check_channels=False) and not is_image_space_channels_first(sub):
            return (sub.shape[2], sub.shape[0], sub.shape[1])
        return tuple(sub.shape)

    if isinstance(space, gym.spaces.Dict):
        return {key: shape(sub) for key, sub in space.spaces.items()}
    return shape(space)


def wrapper_specs(value: Any, where: str = "env_wrapper") -> list[tuple[type, dict[str, Any]]]:
    """The zoo's ``env_wrapper`` entry (:func:`~mobimanip.policies.sb3.parse_env_wrapper`) as ``(wrapper class,
    kwargs)`` pairs, outermost last.

    Raises:
        ValueError: naming ``where`` for a malformed entry, a path that does not import, or a class that is no
            ``gymnasium.Wrapper``.
    """
    specs = []
    for path, kwargs in parse_env_wrapper(value, where):
        module, _, name = path.rpartition(".")
        try:
            cls = getattr(importlib.import_module(module), name)
        except (ImportError, AttributeError, ValueError) as err:
            raise ValueError(f"{where}: env_wrapper {path!r} does not import ({err})") from err
        if not (isinstance(cls, type) and issubclass(cls, gym.Wrapper)):
            raise ValueError(f"{where}: env_wrapper {path!r} is not a gymnasium.Wrapper class")
        specs.append((cls, kwargs))
    return specs


class SB3Policy:
    """A saved SB3 model (``.zip``) with the same ``predict`` signature as the classical policies.

    When a ``train.json`` from ``mobimanip train`` lies beside the zip, it names the algorithm, the env id
    and observation mode the model was trained on (others are refused) and the observation wrapper, whose
    mapping is then applied to the raw env observations first (it needs ``observation_space``, the env's own).

    Args:
        path: the model zip.
        algo: ``"ppo"``, ``"sac"``, ``"tqc"`` (sb3-contrib), ... or None to read it from ``train.json``.
        device: torch device for inference.
        observation_space: the unwrapped env's observation space (for the observation wrapper).
        env_id: the env id it is to run on (checked against ``train.json``; None: not checked).
        obs_mode: the env's observation mode (checked likewise).
    """

    def __init__(self, path: str | Path, algo: str | None = None, device: str = "cpu",
                 observation_space: Any = None, env_id: str | None = None, obs_mode: str | None = None) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"model file not found: {self.path}")
        self.training = read_training_record(self.path)
        check_trained_env(self.path, self.training, env_id, obs_mode)
        self.wrapper = self.training.get("observation_wrapper")
        if self.wrapper not in (None, "ScaledObservation"):
            raise ValueError(f"{self.path}: unknown observation_wrapper {self.wrapper!r} in train.json")
        if self.wrapper and observation_space is None:
            raise ValueError(f"{self.path} was trained on {self.wrapper}; pass the env's observation_space")
        self.observation_space = observation_space
        self.algo = (algo or self.training.get("algo") or "").lower()
        if not self.algo:
            raise ValueError(f"{self.path}: no train.json beside it names the SB3 algorithm; pass algo= "
                             f"(one of {', '.join(_ALGORITHMS)}), e.g. in the policy kwargs")
        if self.algo not in _ALGORITHMS:
            raise ValueError(f"unknown SB3 algorithm {self.algo!r}; expected one of {_ALGORITHMS}")
        self.model = self._load(device)
        self._check_spaces()
        self.name = f"sb3:{self.algo}:{self.path.name}"
        self.transform: Any = None  # an observation transform re-applying a training wrapper (for_env)

    @classmethod
    def for_env(cls, path: str | Path, env: gym.Env, **kwargs: Any) -> SB3Policy:
        """The model at ``path`` for ``env``: its observation space, env id and observation mode filled in, and the
        env wrappers of its training (``env_wrapper`` in ``train.json``) re-applied to the raw observations.

        Only wrappers that act on observations alone can be re-applied: gymnasium's ``FilterObservation`` (it
        keeps the same keys) and the wrappers that say how (an ``observation_transform(env, space, **kwargs)``
        static method returning an object with ``observation_space``, ``start()`` and ``add(observation)``):
        ``LocalizerObservation`` (the adapter runs the same localizer on the raw observations,
        :class:`~mobimanip.policies.LocalizerEstimate`) and ``GoalInEstimatedFrame``; in the order of training.

        Raises:
            ValueError: for a model trained with another env wrapper.
        """
        transforms: list[Any] = []
        space = env.observation_space
        trained_inside = read_training_record(Path(path)).get("env_wrapper")
        for wrapper, wrapper_kwargs in wrapper_specs(trained_inside, str(path)):
            if wrapper is gym.wrappers.FilterObservation:
                transforms.append(_KeepKeys(space, wrapper_kwargs["filter_keys"]))
            elif hasattr(wrapper, "observation_transform"):
                transforms.append(wrapper.observation_transform(env, space, **wrapper_kwargs))
            else:
                raise ValueError(f"{path} was trained inside env wrapper {wrapper.__module__}.{wrapper.__name__}, "
                                 f"which the adapter cannot re-apply to observations; evaluate it in an env "
                                 f"wrapped the same way")
            space = transforms[-1].observation_space
        transform = _Chain(transforms, space) if transforms else None
        kwargs.setdefault("observation_space", env.observation_space if transform is None
                          else transform.observation_space)
        kwargs.setdefault("env_id", env.spec.id if env.spec is not None else None)
        kwargs.setdefault("obs_mode", observation_mode(env))
        policy = cls(path, **kwargs)
        policy.transform = transform
        return policy

    def _load(self, device: str) -> Any:
        if self.algo in _CONTRIB_ALGORITHMS:
            try:
                import sb3_contrib as library
            except ImportError as err:
                raise ValueError(f"{self.path} is a {self.algo.upper()} model: it needs sb3-contrib "
                                 f"(pip install sb3-contrib)") from err
        else:
            import stable_baselines3 as library

        # A HER model's buffer needs the env at load time; acting needs no buffer: load it with a plain one.
        inference_only = {"replay_buffer_class": None, "replay_buffer_kwargs": {}, "buffer_size": 1} \
            if self.training.get("her") else None
        try:
            return getattr(library, self.algo.upper()).load(str(self.path), device=device,
                                                            custom_objects=inference_only)
        except (zipfile.BadZipFile, KeyError, ValueError) as err:  # SB3 says ValueError for a non-zip
            raise ValueError(f"{self.path} is not a Stable-Baselines3 {self.algo.upper()} model zip: {err}") from err

    def _check_spaces(self) -> None:
        """The env's observations must have the keys and shapes the model was built for."""
        if self.observation_space is None:
            return
        expected, given = _model_shapes(self.model.observation_space), _model_shapes(self.observation_space)
        if expected != given:
            raise ValueError(f"{self.path} expects observations {expected}, the env gives {given}")

    def predict(self, observation: Any, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        if self.transform is not None:  # one env: the localizer keeps one episode's state
            if episode_start is not None and bool(np.asarray(episode_start).reshape(-1)[0]):
                self.transform.start()
            observation = self.transform.add(observation)
        if self.wrapper == "ScaledObservation":
            from mobimanip.envs.wrappers import scale_observation

            observation = scale_observation(observation, self.observation_space)
        return self.model.predict(observation, state=state, episode_start=episode_start,
                                  deterministic=deterministic)

    def reset(self) -> None:
        """SB3 feed-forward policies keep no state between calls; a re-applied localizer starts a new episode."""
        if self.transform is not None:
            self.transform.start()

    def pose_estimate(self, env_index: int = 0) -> None:
        return None
