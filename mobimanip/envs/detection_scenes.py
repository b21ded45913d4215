"""Randomised wrist-camera views of TrackGrasp's desk scene, labelled from the segmentation mask (detector data).

:class:`DeskScenes` takes a TrackGrasp env (its simulator, world, robot and wrist camera) and, per sample, draws a
random subset of the scenario's objects, standing or fallen, at random places on the desk, a few distractor shapes
that are no object of the task, the desk's colour or texture, one of the three light presets, and the arm at one
of the configurations handed to it (those the grasp stage passes through, from the approach height to the grasp),
then renders the frame the env's camera would and labels each object's box from the mask.
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from mobimanip import robot_model
from mobimanip.sim.sensors import LIGHTING

#: The light presets of Table 3, in the order datasets cycle through them.
LIGHT_PRESETS = ("normal", "high", "dark")

#: Distractors: things on a desk that are none of the seven objects (name, shape, dimensions in m: a box's
#: size, a cylinder's radius and height, a sphere's radius).
DISTRACTORS = (
    ("book", "box", (0.15, 0.10, 0.025)),
    ("eraser", "box", (0.06, 0.025, 0.015)),
    ("block", "box", (0.03, 0.09, 0.03)),
    ("coaster", "cylinder", (0.045, 0.008)),
    ("tape_roll", "cylinder", (0.028, 0.02)),
    ("marble", "sphere", (0.012,)),
)

#: Where an object not in a sample's subset waits: under the floor, out of every view.
HIDDEN = (0.0, 0.0, -5.0)

#: Smallest visible mask (px) that is labelled; a sliver under it is no detectable object.
MIN_LABEL_PIXELS = 12


@dataclass(frozen=True)
class Annotation:
    """One labelled object of a frame.

    Attributes:
        name: object name (a class of the detector).
        box: ``(x0, y0, x1, y1)`` px of the input image, the visible mask's extent.
        area: visible mask pixels.
        fallen: lying on its side.
    """

    name: str
    box: tuple[float, float, float, float]
    area: int
    fallen: bool


@dataclass(frozen=True)
class DeskSample:
    """One rendered frame and its labels."""

    rgb: np.ndarray
    depth: np.ndarray
    light: str
    annotations: tuple[Annotation, ...]


def _wood_texture(rng: np.random.Generator, size: int = 128) -> np.ndarray:
    """A procedural wood-grain texture (RGB uint8): sinusoidal rings distorted by smooth noise."""
    y, x = np.mgrid[0:size, 0:size] / size
    noise = cv2.GaussianBlur(rng.standard_normal((size, size)).astype(np.float32), (0, 0), 6) * 8
    rings = 0.5 + 0.5 * np.sin(2 * math.pi * (rng.uniform(6, 20) * y + noise + rng.uniform(0, 3) * x))
    base = rng.uniform([0.35, 0.22, 0.10], [0.75, 0.55, 0.35])
    dark = base * rng.uniform(0.55, 0.8)
    image = dark + (base - dark) * rings[..., None]
    return np.clip(image * 255, 0, 255).astype(np.uint8)


class DeskScenes:
    """Random labelled views of a TrackGrasp env's desk.

    Args:
        env: an (unwrapped) TrackGrasp env, reset once; the scenes move its bodies, so it serves nothing else.
        textures: procedural desk textures to draw from (besides plain colours).
        seed: seed of the textures and the distractors' sizes.
    """

    def __init__(self, env: object, textures: int = 6, seed: int = 0) -> None:
        self.env = env
        self.sim, self.world, self.robot, self.camera = env.sim, env.world, env.robot, env.camera
        scenario = env.scenario
        self.objects = {o.name: o for o in scenario.objects}
        desk = scenario.desk
        self.desk_top = desk.size[2]
        self.desk_lo = np.array(desk.center) - np.array(desk.size[:2]) / 2
        self.desk_hi = np.array(desk.center) + np.array(desk.size[:2]) / 2
        self.desk_color = tuple(desk.color)
        rng = np.random.default_rng(seed)
        self.distractors: list[tuple[str, str, tuple[float, ...]]] = []
        for name, shape, dims in DISTRACTORS:
            body = f"distractor_{name}"
            if shape == "box":
                self.sim.add_box(body, [d / 2 for d in dims], HIDDEN, collide=False)
            elif shape == "cylinder":
                self.sim.add_cylinder(body, dims[0], dims[1], HIDDEN, collide=False)
            else:
                self.sim.add_sphere(body, dims[0], HIDDEN)
            self.distractors.append((body, shape, dims))
        self._texture_dir = tempfile.TemporaryDirectory(prefix="mobimanip_textures_")
        self.textures = []
        for k in range(textures):
            path = Path(self._texture_dir.name) / f"wood_{k}.png"
            cv2.imwrite(str(path), cv2.cvtColor(_wood_texture(rng), cv2.COLOR_RGB2BGR))
            self.textures.append(self.sim.load_texture(path))

    def close(self) -> None:
        self._texture_dir.cleanup()

    # -- one sample -----------------------------------------------------------------------------
    def _view_centre(self) -> np.ndarray:
        """Where the camera's optical axis meets the desk plane (map frame, m)."""
        position, rotation = self.robot.camera_pose()
        along = (position[2] - self.desk_top) / max(-rotation[2, 2], 1e-3)
        return position[:2] + rotation[:2, 2] * along

    @staticmethod
    def _footprint_radius(shape: str, dims: Sequence[float], fallen: bool) -> float:
        """Radius (m) of the circle that the thing covers on the desk."""
        if shape == "sphere":
            return dims[0]
        if shape == "box":
            return 0.5 * math.hypot(dims[0], dims[1] if not fallen else max(dims[1], dims[2]))
        return dims[0] if not fallen else 0.5 * math.hypot(dims[1], 2 * dims[0])

    def _place(self, body: str, shape: str, dims: Sequence[float], fallen: bool, xy: np.ndarray,
               yaw: float) -> None:
        if shape == "sphere":
            z, rotation = dims[0], Rotation.identity()
        elif shape == "box":
            if fallen:  # on one of its long sides
                z, rotation = dims[1] / 2, Rotation.from_euler("zx", [yaw, math.pi / 2])
            else:
                z, rotation = dims[2] / 2, Rotation.from_euler("z", yaw)
        else:  # a cylinder's axis is its z: lying, the axis turns horizontal
            height = dims[1]
            if fallen:
                z, rotation = dims[0], Rotation.from_euler("zx", [yaw, math.pi / 2])
            else:
                z, rotation = height / 2, Rotation.identity()
        self.sim.set_base_pose(body, (xy[0], xy[1], self.desk_top + z), tuple(rotation.as_quat()))

    def sample(self, rng: np.random.Generator, arm_q: Sequence[float], light: str | None = None,
               fallen_prob: float = 0.3, max_distractors: int = 3, view_window: tuple[float, float] = (0.22, 0.3),
               joint_noise: float = 0.04, objects: Sequence[str] | None = None, centred_prob: float = 0.5,
               centred_window: float = 0.08) -> DeskSample:
        """Draw a scene and render it from the wrist camera.

        Args:
            rng: the generator of every draw.
            arm_q: arm joints (rad) to render from, jittered by ``joint_noise`` rad per joint.
            light: light preset (None: drawn uniformly from :data:`LIGHT_PRESETS`).
            fallen_prob: chance that an object (not the ball) lies on its side.
            max_distractors: most distractors in view.
            view_window: half sizes (m, x and y) of the desk window around the view centre the things are put in.
            joint_noise: standard deviation of the arm joints' jitter, rad.
            objects: the objects to put on the desk (default: a random subset of one or more).
            centred_prob: chance that the first object is put within ``centred_window`` (m, each axis) of where
                the camera looks, as the grasp stage's target is once the servo has centred it (seen from
                straight above, a standing bottle is a disc: views that a uniform placement seldom makes).
            centred_window: half size (m) of that window.
        """
        light = light if light is not None else LIGHT_PRESETS[int(rng.integers(len(LIGHT_PRESETS)))]
        if light not in LIGHTING:
            raise ValueError(f"light must be one of {list(LIGHTING)}, got {light!r}")
        self.robot.set_arm(np.asarray(arm_q, float) + joint_noise * rng.standard_normal(6))
        self.robot.set_gripper(rng.uniform(0.5, 1.0) * 2 * robot_model.FINGER_STROKE)
        if rng.random() < 0.5 and self.textures:
            self.sim.set_color("desk", (1.0, 1.0, 1.0, 1.0))
            self.sim.set_texture("desk", self.textures[int(rng.integers(len(self.textures)))])
        else:
            self.sim.set_texture("desk", -1)
            hue_shift = rng.uniform(-0.15, 0.15, 3)
            base = np.array(self.desk_color[:3]) if rng.random() < 0.5 else rng.uniform(0.15, 0.9, 3)
            self.sim.set_color("desk", (*np.clip(base + hue_shift, 0.0, 1.0), 1.0))
        centre = self._view_centre()
        lo = np.maximum(centre - view_window, self.desk_lo + 0.04)
        hi = np.minimum(centre + view_window, self.desk_hi - 0.04)
        lo, hi = np.minimum(lo, hi), np.maximum(lo, hi)
        names = list(self.objects)
        if objects is not None:
            unknown = sorted(set(objects) - set(names))
            if unknown:
                raise ValueError(f"objects must be among {names}, got {unknown}")
            chosen = list(objects)
        else:
            chosen = rng.permutation(names)[: int(rng.integers(1, len(names) + 1))]
        n_distractors = int(rng.integers(0, max_distractors + 1))
        distractors = [self.distractors[i] for i in rng.permutation(len(self.distractors))[:n_distractors]]
        things = [(n, self.objects[n].shape, self._dims(n)) for n in chosen] + distractors
        placed: list[tuple[np.ndarray, float]] = []
        fallen_of: dict[str, bool] = {}
        centred = rng.random() < centred_prob
        for k, (body, shape, dims) in enumerate(things):
            fallen = shape != "sphere" and rng.random() < fallen_prob
            radius = self._footprint_radius(shape, dims, fallen)
            for _ in range(30):
                if k == 0 and centred:
                    xy = np.clip(centre + rng.uniform(-centred_window, centred_window, 2), lo, hi)
                else:
                    xy = rng.uniform(lo, hi)
                if all(np.hypot(*(xy - other)) > radius + r + 0.01 for other, r in placed):
                    break
            else:  # no room: it waits out of view
                self.sim.set_base_pose(body, HIDDEN, (0.0, 0.0, 0.0, 1.0))
                continue
            placed.append((xy, radius))
            fallen_of[body] = fallen
            self._place(body, shape, dims, fallen, xy, rng.uniform(-math.pi, math.pi))
            if body.startswith("distractor_"):
                self.sim.set_color(body, (*rng.uniform(0.05, 0.95, 3), 1.0))
        for name in set(names) - set(fallen_of):
            self.sim.set_base_pose(name, HIDDEN, (0.0, 0.0, 0.0, 1.0))
        for body, _, _ in self.distractors:
            if body not in fallen_of:
                self.sim.set_base_pose(body, HIDDEN, (0.0, 0.0, 0.0, 1.0))
        self.camera.lighting = light
        frame = self.camera.capture(*self.robot.camera_pose(), rng, segmentation=True)
        annotations = []
        for name in names:
            if name not in fallen_of:
                continue
            rows, cols = np.nonzero(frame.segmentation == self.sim.bodies[name])
            if len(rows) < MIN_LABEL_PIXELS:
                continue
            box = (float(cols.min()), float(rows.min()), float(cols.max() + 1), float(rows.max() + 1))
            annotations.append(Annotation(name, box, len(rows), fallen_of[name]))
        return DeskSample(frame.rgb, frame.depth, light, tuple(annotations))

    def _dims(self, name: str) -> tuple[float, ...]:
        o = self.objects[name]
        if o.shape == "box":
            return tuple(o.size)
        if o.shape == "cylinder":
            return (o.radius, o.height)
        return (o.radius,)
