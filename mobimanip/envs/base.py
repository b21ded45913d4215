"""A small base for every stage env: seeding, the simulator, the world, the robot, render modes, close."""

from __future__ import annotations

import math
import shutil
import tempfile
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from mobimanip.envs.config import BaseConfig, MapConfig, RenderConfig
from mobimanip.geometry import compose
from mobimanip.maps import Landmarks, packaged_map_dir, save_landmarks
from mobimanip.maps.built import built_map_dir, require_built_map
from mobimanip.robot_model import ROBOT_URDF
from mobimanip.sim import SimClient
from mobimanip.sim.robot import MobileManipulator
from mobimanip.sim.scenario import DEFAULT_SCENARIO, Scenario, load_scenario
from mobimanip.sim.world import World, export_map_files

#: Resolution of the exported occupancy map (metres per cell), as Gmapping's default.
MAP_RESOLUTION = 0.05

#: Clipping planes of ``render()``'s camera, m.
RENDER_NEAR, RENDER_FAR = 0.1, 30.0


def validate_action(action: Any, space: gym.spaces.Box) -> np.ndarray:
    """Check an action against a Box and clip it into the box.

    Raises:
        ValueError: if the shape is wrong or an element is NaN or infinite (naming its index); such an
            action never reaches the physics.
    """
    arr = np.asarray(action, dtype=np.float64)
    if arr.shape != space.shape:
        raise ValueError(f"action has shape {arr.shape}, expected {space.shape}")
    finite = np.isfinite(arr)
    if not finite.all():
        index = int(np.flatnonzero(~finite.ravel())[0])
        raise ValueError(f"action contains {arr.ravel()[index]} at index {index}; expected finite values")
    return np.minimum(np.maximum(arr, space.low), space.high)  # np.clip's result, without its Python wrapper


class MobimanipEnv(gym.Env):
    """Shared machinery: one private simulator with the world and the robot, restored (not rebuilt) on reset.

    Subclasses build their spaces, call :meth:`_snapshot` once their bodies exist, and implement
    ``reset``/``step``. All randomness comes from ``self.np_random``, seeded only through ``reset(seed=...)``.
    Subclasses take their settings as config dataclasses (:mod:`mobimanip.envs.config`).

    Args:
        render_mode: ``"rgb_array"`` (an offscreen view, see :class:`~mobimanip.envs.config.RenderConfig`),
            ``"human"`` (the PyBullet GUI) or None.
        scenario: path of a scenario YAML; None for the paper's lobby.
        base: the mobile base.
        render: the size and camera of ``render()``.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array", "human"], "render_fps": 8}
    #: Whether the action is the base's twist ``(v m/s, omega rad/s)`` (the base stages), which the base's
    #: acceleration limits bound in rate (:meth:`command_rate_limits`).
    drives_base: ClassVar[bool] = False

    def command_rate_limits(self) -> tuple[float, ...]:
        """How fast each action component may change, in its unit per second, where a robot backend enforces it
        (:func:`~mobimanip.robot_io.sim.stage_limits`): the base's accelerations for a base twist, no limit (inf)
        otherwise (an arm's TCP twist or joint velocities are limited by the arm's own controller)."""
        if self.drives_base:
            return float(self.robot.max_linear_accel), float(self.robot.max_angular_accel)
        return (math.inf,) * int(np.prod(self.action_space.shape))

    def __init__(self, render_mode: str | None, scenario: str | Path | None, base: BaseConfig,
                 render: RenderConfig, fixed_base: bool = False) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, "
                             f"got {render_mode!r}")
        self.render_mode = render_mode
        self.render_config = render
        self.scenario: Scenario = load_scenario(scenario)
        self._map_tmp: Path | None = None
        self.sim = SimClient(gui=render_mode == "human")
        try:
            self.world = World(self.sim, self.scenario)
            self.robot = MobileManipulator(self.sim, **base.robot_kwargs(), fixed_base=fixed_base)
        except BaseException:
            self.sim.close()
            raise
        self._state_id: int | None = None
        self._configure_map(MapConfig())

    # -- the map and its frame --------------------------------------------------------------------
    def _configure_map(self, config: MapConfig) -> None:
        """Take the robot's map from ``config``: with a built one, its frame's offsets from the world.

        Raises:
            FileNotFoundError: for a built map that is not there (naming the command that builds it).
        """
        self.map_config = config
        self.built_map = None
        #: World poses into the map frame: fitted to the whole mapping run, and around the work area (the identity
        #: for the exact map, whose frame is the world's).
        self.world_to_map = np.zeros(3)
        self.work_area_to_map = np.zeros(3)
        if config.source == "built":
            directory = built_map_dir(self.scenario.source, self.scenario.name, config.seed, DEFAULT_SCENARIO)
            self.built_map = require_built_map(directory, self.scenario.source, config.seed)
            self.world_to_map = np.array(self.built_map.world_to_map, float)
            self.work_area_to_map = np.array(self.built_map.work_area_to_map, float)

    def to_map(self, pose: np.ndarray, taught: bool = False) -> np.ndarray:
        """A world pose ``(x, y, theta)`` in the robot's map frame; ``taught``: a place in the work area, taught to
        the robot there (the local fit of the mapping run)."""
        return compose(self.work_area_to_map if taught else self.world_to_map, np.asarray(pose, float))

    # -- prior knowledge --------------------------------------------------------------------------
    def prior_knowledge(self) -> dict[str, Path]:
        """Paths of the files a real robot would load: ``map_yaml``, ``landmarks``, ``robot_urdf``.

        The paper's lobby ships its files (the exact map, and the built map of mapping seed 0); any other scenario
        gets its exact map exported to a temporary directory that lives as long as the env, and its built map from
        the cache. A ``landmark_survey_std`` study writes its own landmark file there.
        """
        if self.built_map is not None:
            directory = self.built_map.directory
        elif Path(self.scenario.source) == DEFAULT_SCENARIO:
            directory = packaged_map_dir(self.scenario.name)
        else:
            directory = self._files_dir()
            if not (directory / "map.yaml").is_file():
                export_map_files(self.scenario, directory, MAP_RESOLUTION, float(self.robot.lidar_offset[2]))
        landmarks = directory / "reflectors.yaml"
        if self.map_config.landmark_survey_std is not None:
            landmarks = self._files_dir() / "reflectors_survey.yaml"
            if not landmarks.is_file():
                save_landmarks(self._surveyed_landmarks(self.map_config.landmark_survey_std), landmarks)
        return {"map_yaml": directory / "map.yaml", "landmarks": landmarks, "robot_urdf": ROBOT_URDF}

    def _surveyed_landmarks(self, std: float) -> Landmarks:
        """The true posts in the map frame, each moved by ``N(0, std)`` per axis (drawn from the map seed)."""
        rng = np.random.default_rng(self.map_config.seed)
        posts = np.array([self.to_map(np.r_[p, 0.0])[:2] for p in self.scenario.reflector_positions])
        return Landmarks(np.arange(len(posts)), posts + rng.normal(0.0, std, posts.shape),
                         self.scenario.reflector_radius)

    def _files_dir(self) -> Path:
        """A temporary directory for the files this env writes for its policies; removed by :meth:`close`."""
        if self._map_tmp is None:
            self._map_tmp = Path(tempfile.mkdtemp(prefix="mobimanip_map_"))
        return self._map_tmp

    # -- state ----------------------------------------------------------------------------------
    def _snapshot(self) -> None:
        """Remember the freshly built scene; every reset restores it instead of reloading URDFs (a second call
        replaces the first snapshot)."""
        previous = self._state_id
        self._state_id = self.sim.save_state()
        if previous is not None:
            self.sim.remove_state(previous)

    def _restore(self) -> None:
        if self._state_id is None:
            raise RuntimeError("subclass must call _snapshot() after building its bodies")
        self.sim.restore_state(self._state_id)

    # -- rendering and lifetime ---------------------------------------------------------------------
    def render(self) -> np.ndarray | None:
        """``rgb_array``: a ``(height, width, 3)`` uint8 frame of ``render_config`` (size and camera); else None."""
        if self.render_mode != "rgb_array":
            return None
        width, height = self.render_config.size
        view, projection = self.render_matrices()
        rgba, _, _ = self.sim.camera_image(width, height, view, projection,
                                           {"lightAmbientCoeff": 0.6, "lightDiffuseCoeff": 0.5}, segmentation=False)
        return rgba[..., :3].copy()

    def render_matrices(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """The OpenGL ``(view, projection)`` matrices (16 floats each, column-major) of ``render()``'s camera now."""
        camera = self.render_config.camera
        width, height = self.render_config.size
        eye, target = camera.eye_and_target(self.robot.pose)
        view = self.sim.view_matrix(eye, target, (0, 0, 1))
        return view, self.sim.projection_matrix_fov(camera.fov, width / height, RENDER_NEAR, RENDER_FAR)

    def close(self) -> None:
        """Release the simulator and temporary map files; safe to call twice."""
        sim = getattr(self, "sim", None)
        if sim is not None:
            sim.close()
        if getattr(self, "_map_tmp", None) is not None:
            shutil.rmtree(self._map_tmp, ignore_errors=True)
            self._map_tmp = None
        super().close()
