"""One class that owns a private PyBullet client and makes every pybullet call of the project.

Everything else asks it by body name; nobody else holds a pybullet handle (panda-gym's idea).
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import operator
import os
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pybullet
from pybullet_utils.bullet_client import BulletClient

#: Collision-filter groups. Sensor rays use ``RAY_GROUP`` as their mask, so they hit only bodies in that
#: group: the static triangle meshes built for fast ray casts; never the robot's own links. Physics pairs
#: collide when each one's group meets the other's mask.
RAY_GROUP = 0b0001
ROBOT_GROUP = 0b0010
STATIC_GROUP = 0b0100
OBJECT_GROUP = 0b1000
ALL_GROUPS = 0xFFFF

#: Contact slop, m: interpenetration below this depth is left alone instead of being pushed apart by a
#: velocity bias (Baumgarte stabilisation) every step. With pybullet's default (10 um) that bias fights
#: static friction wherever a loop of contacts closes: an object clamped by the fingers and standing on the
#: desk is pushed up by the desk's penetration recovery against the pads, which hold it, and the solver
#: pre-loads it with up to the friction limit (75 N measured at a 40 N grip). That pre-load tips the
#: object in the grasp and wedges it out. 1 mm (about the compliance of a rubber pad or of a felt or
#: cardboard base) covers the depth to which the clamp presses an object into the desk; 0.5 mm did not.
#: The price: every resting contact (objects on the desk, wheels on the floor, pads on an object) sits up
#: to 1 mm deeper than touching.
CONTACT_SLOP = 0.001

#: Constraint-solver iterations per step (pybullet's default is 50). A grasp closes a stiff loop (finger
#: motors, the finger coupling, the two pad contacts, the object, the desk) around an object as light as
#: 10 g; 50 iterations leave enough residual in it to tip the paper cup over in the grasp at 1 cm grasp
#: offsets (9 of 24 such grasps held, 24 of 24 with 100). The solver stops early once it has converged,
#: so a scene without such a loop costs no more.
SOLVER_ITERATIONS = 100

_HIT_FRACTION = operator.itemgetter(2)


class _BoundBulletClient(BulletClient):
    """pybullet_utils' ``BulletClient`` that binds each pybullet function to its client once. The original's
    ``__getattr__`` builds a new ``functools.partial`` at every call (about 2 us, and a TrackGrasp step makes some
    80 such calls); the calls themselves are the same."""

    def __getattr__(self, name: str) -> Any:
        attribute = super().__getattr__(name)
        if name != "disconnect" and isinstance(attribute, functools.partial):
            self.__dict__[name] = attribute
        return attribute


def _floats(values: Sequence[float]) -> list[float]:
    """``values`` as a list of Python floats: pybullet reads those faster than numpy scalars (``list(array)``
    holds ``np.float64``s), and the doubles are the same."""
    return values.tolist() if isinstance(values, np.ndarray) else [float(v) for v in values]


@contextlib.contextmanager
def _c_stdout_silenced() -> Iterator[None]:
    """Send file descriptor 1 to ``/dev/null`` for the block, so that prints of C code vanish as well.

    ``contextlib.redirect_stdout`` only swaps ``sys.stdout``; C ``printf`` writes to descriptor 1 through
    C stdio's buffer, which is flushed before the descriptor is put back.
    """
    sys.stdout.flush()
    _flush_c_stdio()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        _flush_c_stdio()
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


def _flush_c_stdio() -> None:
    """``fflush(NULL)``: write out what C code has buffered for every stdio stream (no-op where unavailable)."""
    with contextlib.suppress(OSError, AttributeError, TypeError):
        ctypes.CDLL(None).fflush(None)


class SimClient:
    """A private PyBullet physics client.

    Args:
        gui: open the PyBullet GUI (needs a display) instead of a headless DIRECT client.
        time_step: physics time step in seconds.

    Raises:
        RuntimeError: if ``gui=True`` and no GUI window can be opened.
    """

    def __init__(self, gui: bool = False, time_step: float = 1.0 / 240.0) -> None:
        if gui and sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or
                                                            os.environ.get("WAYLAND_DISPLAY")):
            # pybullet would abort the whole process; say why instead.
            raise RuntimeError("render_mode='human' opens the PyBullet GUI, which needs a display, and DISPLAY "
                               "is not set; use render_mode='rgb_array' on a headless machine (or run under "
                               "xvfb-run)")
        mode = pybullet.GUI if gui else pybullet.DIRECT
        with _c_stdout_silenced():  # pybullet's C code prints "argv[0]=" at every connect
            try:
                self._pb: BulletClient | None = _BoundBulletClient(connection_mode=mode)
            except pybullet.error as err:  # pragma: no cover - needs a display to hit the other branch
                raise RuntimeError(
                    "could not open the PyBullet GUI for render_mode='human' (is there a display?); "
                    "use render_mode='rgb_array' on a headless machine"
                ) from err
        self.gui = gui
        self.time_step = time_step
        self.bodies: dict[str, int] = {}
        self._pb.setTimeStep(time_step)
        self._pb.setGravity(0.0, 0.0, -9.81)
        # Contact pairs in a fixed order: a restored state then steps bit for bit like the first time.
        # collisionFilterMode=0: pairs collide when each body's group meets the other's mask (AND), as the
        # groups above assume; pybullet's default is OR, under which the desk's ray-cast twin ("collides with
        # nothing") carried the desk objects on its triangle mesh. See CONTACT_SLOP and SOLVER_ITERATIONS.
        self._pb.setPhysicsEngineParameter(deterministicOverlappingPairs=1, collisionFilterMode=0,
                                           contactSlop=CONTACT_SLOP, numSolverIterations=SOLVER_ITERATIONS)
        if gui:
            self._pb.configureDebugVisualizer(pybullet.COV_ENABLE_GUI, 0)

    # -- lifetime -----------------------------------------------------------------------------
    @property
    def pb(self) -> BulletClient:
        if self._pb is None:
            raise RuntimeError("the simulator client is closed")
        return self._pb

    def close(self) -> None:
        """Disconnect; safe to call more than once."""
        if self._pb is not None:
            with contextlib.suppress(pybullet.error):
                self._pb.disconnect()
            self._pb = None
            self.bodies.clear()

    @contextlib.contextmanager
    def no_rendering(self) -> Iterator[None]:
        """Pause GUI rendering while bodies are loaded (a no-op headless)."""
        if self.gui:
            self.pb.configureDebugVisualizer(pybullet.COV_ENABLE_RENDERING, 0)
        try:
            yield
        finally:
            if self.gui:
                self.pb.configureDebugVisualizer(pybullet.COV_ENABLE_RENDERING, 1)

    def save_state(self) -> int:
        """Snapshot the whole physics state in memory; returns its id for :meth:`restore_state`."""
        return self.pb.saveState()

    def restore_state(self, state_id: int) -> None:
        self.pb.restoreState(stateId=state_id)

    def remove_state(self, state_id: int) -> None:
        """Free a snapshot of :meth:`save_state`."""
        self.pb.removeState(state_id)

    def step(self, n: int = 1) -> None:
        """Advance the physics ``n`` time steps."""
        for _ in range(n):
            self.pb.stepSimulation()

    # -- bodies -------------------------------------------------------------------------------
    def _register(self, name: str, body: int) -> int:
        if name in self.bodies:
            raise ValueError(f"a body named {name!r} already exists")
        self.bodies[name] = body
        return body

    def load_urdf(self, name: str, path: str | Path, position: Sequence[float] = (0, 0, 0),
                  fixed_base: bool = False) -> int:
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"URDF not found: {path}")
        flags = pybullet.URDF_USE_INERTIA_FROM_FILE | pybullet.URDF_USE_SELF_COLLISION_EXCLUDE_PARENT
        body = self.pb.loadURDF(str(path), basePosition=list(position), useFixedBase=fixed_base, flags=flags)
        return self._register(name, body)

    def add_box(self, name: str, half_extents: Sequence[float], position: Sequence[float], yaw: float = 0.0,
                mass: float = 0.0, color: Sequence[float] = (0.7, 0.7, 0.7, 1.0), collide: bool = True) -> int:
        col = self.pb.createCollisionShape(pybullet.GEOM_BOX, halfExtents=list(half_extents)) if collide else -1
        vis = self.pb.createVisualShape(pybullet.GEOM_BOX, halfExtents=list(half_extents), rgbaColor=list(color))
        return self._multibody(name, mass, col, vis, position, yaw)

    def add_cylinder(self, name: str, radius: float, height: float, position: Sequence[float], mass: float = 0.0,
                     color: Sequence[float] = (0.7, 0.7, 0.7, 1.0), collide: bool = True) -> int:
        col = (self.pb.createCollisionShape(pybullet.GEOM_CYLINDER, radius=radius, height=height)
               if collide else -1)
        vis = self.pb.createVisualShape(pybullet.GEOM_CYLINDER, radius=radius, length=height, rgbaColor=list(color))
        return self._multibody(name, mass, col, vis, position, 0.0)

    def add_sphere(self, name: str, radius: float, position: Sequence[float], mass: float = 0.0,
                   color: Sequence[float] = (0.7, 0.7, 0.7, 1.0)) -> int:
        col = self.pb.createCollisionShape(pybullet.GEOM_SPHERE, radius=radius)
        vis = self.pb.createVisualShape(pybullet.GEOM_SPHERE, radius=radius, rgbaColor=list(color))
        return self._multibody(name, mass, col, vis, position, 0.0)

    def add_static_mesh(self, name: str, vertices: np.ndarray, triangles: np.ndarray) -> int:
        """A static, invisible triangle-mesh collider (rays against a BVH mesh are ~3x faster than boxes)."""
        col = self.pb.createCollisionShape(
            pybullet.GEOM_MESH, vertices=np.asarray(vertices, float).tolist(),
            indices=np.asarray(triangles, int).ravel().tolist())
        return self._multibody(name, 0.0, col, -1, (0.0, 0.0, 0.0), 0.0)

    def add_mesh(self, name: str, vertices: np.ndarray, triangles: np.ndarray, position: Sequence[float],
                 yaw: float = 0.0, color: Sequence[float] = (0.7, 0.7, 0.7, 1.0)) -> int:
        """A visible, massless triangle-mesh body that code moves with :meth:`set_base_pose` (kinematic, no physics).

        Args:
            name: body name.
            vertices: ``(m, 3)`` vertices in the body frame, metres.
            triangles: ``(k, 3)`` vertex indices.
            position: base position in the world frame, metres.
            yaw: base heading about world z, radians.
            color: RGBA in [0, 1].
        """
        verts = np.asarray(vertices, float).tolist()
        indices = np.asarray(triangles, int).ravel().tolist()
        col = self.pb.createCollisionShape(pybullet.GEOM_MESH, vertices=verts, indices=indices)
        vis = self.pb.createVisualShape(pybullet.GEOM_MESH, vertices=verts, indices=indices, rgbaColor=list(color))
        return self._multibody(name, 0.0, col, vis, position, yaw)

    def add_plane(self, name: str, color: Sequence[float] = (0.85, 0.85, 0.82, 1.0), size: float = 60.0) -> int:
        col = self.pb.createCollisionShape(pybullet.GEOM_PLANE)
        vis = self.pb.createVisualShape(pybullet.GEOM_BOX, halfExtents=[size / 2, size / 2, 0.001],
                                        rgbaColor=list(color), visualFramePosition=[0, 0, -0.001])
        return self._multibody(name, 0.0, col, vis, (0.0, 0.0, 0.0), 0.0)

    def _multibody(self, name: str, mass: float, col: int, vis: int, position: Sequence[float], yaw: float) -> int:
        body = self.pb.createMultiBody(
            baseMass=mass, baseCollisionShapeIndex=col, baseVisualShapeIndex=vis,
            basePosition=list(position), baseOrientation=self.pb.getQuaternionFromEuler([0.0, 0.0, yaw]))
        return self._register(name, body)

    def set_color(self, name: str, color: Sequence[float], link: int = -1) -> None:
        """Recolour a body's visual shape (RGBA in [0, 1])."""
        self.pb.changeVisualShape(self.bodies[name], link, rgbaColor=list(color))

    def load_texture(self, path: str | Path) -> int:
        """Load an image file as a texture; returns its id for :meth:`set_texture`."""
        if not Path(path).is_file():
            raise FileNotFoundError(f"texture image not found: {path}")
        return int(self.pb.loadTexture(str(path)))

    def set_texture(self, name: str, texture: int, link: int = -1) -> None:
        """Put a texture from :meth:`load_texture` on a body's visual shape (-1: none, the plain colour)."""
        self.pb.changeVisualShape(self.bodies[name], link, textureUniqueId=int(texture))

    def set_collision_group(self, name: str, group: int, mask: int) -> None:
        """Put every link of a body in a collision-filter group (see :data:`ROBOT_GROUP`)."""
        body = self.bodies[name]
        for link in range(-1, self.pb.getNumJoints(body)):
            self.pb.setCollisionFilterGroupMask(body, link, group, mask)

    def set_friction(self, name: str, link: int, lateral: float, rolling: float = 0.0, spinning: float = 0.0) -> None:
        self.pb.changeDynamics(self.bodies[name], link, lateralFriction=lateral, rollingFriction=rolling,
                               spinningFriction=spinning)

    def couple_joints(self, name: str, joint_a: int, joint_b: int, ratio: float, max_force: float,
                      erp: float) -> int:
        """Gear two 1-dof joints of one body so that ``q_a + ratio * q_b`` stays 0 (a linkage); returns the
        constraint id.

        Args:
            name: body name.
            joint_a, joint_b: joint indices (prismatic or revolute).
            ratio: gear ratio; -1 makes the joints move together.
            max_force: the most force (N, or N m) the coupling applies.
            erp: fraction of a coupling error corrected per step.
        """
        body = self.bodies[name]
        constraint = self.pb.createConstraint(body, joint_a, body, joint_b, pybullet.JOINT_GEAR, [0, 0, 1],
                                              [0, 0, 0], [0, 0, 0])
        self.pb.changeConstraint(constraint, gearRatio=ratio, maxForce=max_force, erp=erp)
        return constraint

    # -- state --------------------------------------------------------------------------------
    def base_pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """``(position (3,), quaternion (x, y, z, w))`` of a body's base in the world frame."""
        pos, quat = self.pb.getBasePositionAndOrientation(self.bodies[name])
        return np.asarray(pos), np.asarray(quat)

    def put_to_sleep(self, name: str) -> None:
        """Let a body sleep (Bullet's deactivation): the solver skips it until something touches it (a contact with
        an awake body wakes it; at rest again for Bullet's deactivation time, it falls asleep again). It changes how
        a resting body settles, so no v0 env uses it (TrackGrasp's ``sleep_idle_objects``)."""
        body = self.bodies[name]
        self.pb.changeDynamics(body, -1, activationState=pybullet.ACTIVATION_STATE_ENABLE_SLEEPING)
        self.pb.changeDynamics(body, -1, activationState=pybullet.ACTIVATION_STATE_SLEEP)

    def keep_awake(self, name: str) -> None:
        """Wake a body and keep it from sleeping (undoes :meth:`put_to_sleep`)."""
        self.pb.changeDynamics(self.bodies[name], -1, activationState=pybullet.ACTIVATION_STATE_DISABLE_SLEEPING
                               | pybullet.ACTIVATION_STATE_WAKE_UP)

    def set_collision_pair(self, name_a: str, link_a: int, name_b: str, link_b: int, enabled: bool) -> None:
        """Let two links of two bodies collide or not (-1: the base link), whatever their filter groups say."""
        self.pb.setCollisionFilterPair(self.bodies[name_a], self.bodies[name_b], link_a, link_b, int(enabled))

    def remove(self, name: str) -> None:
        """Remove a body from the world (and from :attr:`bodies`)."""
        self.pb.removeBody(self.bodies.pop(name))

    def set_base_pose(self, name: str, position: Sequence[float], quaternion: Sequence[float]) -> None:
        self.pb.resetBasePositionAndOrientation(self.bodies[name], position, quaternion)

    def set_base_velocity(self, name: str, linear: Sequence[float], angular: Sequence[float]) -> None:
        self.pb.resetBaseVelocity(self.bodies[name], list(linear), list(angular))

    def joint_indices(self, name: str) -> dict[str, int]:
        """Joint name -> pybullet joint index for a body."""
        body = self.bodies[name]
        return {self.pb.getJointInfo(body, j)[1].decode(): j for j in range(self.pb.getNumJoints(body))}

    def link_indices(self, name: str) -> dict[str, int]:
        """Link name -> pybullet link index (the child link of each joint) for a body."""
        body = self.bodies[name]
        return {self.pb.getJointInfo(body, j)[12].decode(): j for j in range(self.pb.getNumJoints(body))}

    def joint_limits(self, name: str, joints: Sequence[int]) -> np.ndarray:
        """``(n, 4)``: lower, upper (rad or m), max velocity, max effort of the given joints."""
        body = self.bodies[name]
        info = [self.pb.getJointInfo(body, j) for j in joints]
        return np.array([[i[8], i[9], i[11], i[10]] for i in info], dtype=float)

    def reset_joints(self, name: str, joints: Sequence[int], positions: Sequence[float],
                     velocities: Sequence[float] | None = None) -> None:
        body = self.bodies[name]
        velocities = np.zeros(len(joints)) if velocities is None else velocities
        for j, q, v in zip(joints, positions, velocities, strict=True):
            self.pb.resetJointState(body, j, float(q), float(v))

    def joint_states(self, name: str, joints: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
        states = self.pb.getJointStates(self.bodies[name], list(joints))
        return np.array([s[0] for s in states]), np.array([s[1] for s in states])

    def velocity_control(self, name: str, joints: Sequence[int], velocities: Sequence[float],
                         forces: Sequence[float]) -> None:
        self.pb.setJointMotorControlArray(self.bodies[name], list(joints), pybullet.VELOCITY_CONTROL,
                                          targetVelocities=_floats(velocities), forces=_floats(forces))

    def position_control(self, name: str, joints: Sequence[int], positions: Sequence[float],
                         forces: Sequence[float], max_velocity: float | None = None) -> None:
        body = self.bodies[name]
        for j, q, f in zip(joints, positions, forces, strict=True):
            kwargs = {} if max_velocity is None else {"maxVelocity": max_velocity}
            self.pb.setJointMotorControl2(body, j, pybullet.POSITION_CONTROL, targetPosition=float(q),
                                          force=float(f), **kwargs)

    def servo_control(self, name: str, joints: Sequence[int], positions: Sequence[float],
                      velocities: Sequence[float], forces: Sequence[float]) -> None:
        """Joint PD servos tracking a moving reference: target positions and velocities together."""
        self.pb.setJointMotorControlArray(self.bodies[name], list(joints), pybullet.POSITION_CONTROL,
                                          targetPositions=_floats(positions), targetVelocities=_floats(velocities),
                                          forces=_floats(forces))

    def link_pose(self, name: str, link: int) -> tuple[np.ndarray, np.ndarray]:
        """World pose of a link's URDF frame (not its centre of mass): ``(position, quaternion xyzw)``."""
        state = self.pb.getLinkState(self.bodies[name], link, computeForwardKinematics=True)
        return np.asarray(state[4]), np.asarray(state[5])

    def fix_base(self, name: str) -> int:
        """Weld a body's base to the world where it stands (a fixed constraint); returns the constraint id."""
        position, quaternion = self.pb.getBasePositionAndOrientation(self.bodies[name])
        return self.pb.createConstraint(self.bodies[name], -1, -1, -1, pybullet.JOINT_FIXED, [0, 0, 0], [0, 0, 0],
                                        list(position), childFrameOrientation=list(quaternion))

    def fixed_base_constraint(self, name: str) -> int:
        """Id of the fixed constraint that welds body ``name``'s base to the world (made by :meth:`fix_base`).

        Raises:
            LookupError: if the body's base is not welded to the world.
        """
        body = self.bodies[name]
        for index in range(self.pb.getNumConstraints()):
            constraint = self.pb.getConstraintUniqueId(index)
            info = self.pb.getConstraintInfo(constraint)
            if info[0] == body and info[1] == -1 and info[2] == -1 and info[4] == pybullet.JOINT_FIXED:
                return constraint
        raise LookupError(f"body {name!r} has no fixed base constraint; call fix_base({name!r}) first")

    def move_constraint(self, constraint_id: int, position: Sequence[float], quaternion: Sequence[float],
                        max_force: float | None = None) -> None:
        """Move the world-side frame of a constraint to ``position`` (m) and ``quaternion`` (x, y, z, w), world
        frame; the solver then pulls the constrained body there with at most ``max_force`` N (unchanged if None)."""
        kwargs = {} if max_force is None else {"maxForce": float(max_force)}
        self.pb.changeConstraint(constraint_id, jointChildPivot=list(position),
                                 jointChildFrameOrientation=list(quaternion), **kwargs)

    def link_contact_count(self, name_a: str, link_a: int, name_b: str) -> int:
        """Contact points between one link of body ``name_a`` and body ``name_b`` (after the last step)."""
        return len(self.pb.getContactPoints(bodyA=self.bodies[name_a], bodyB=self.bodies[name_b], linkIndexA=link_a))

    def jacobian(self, name: str, link: int, positions: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
        """``(linear (3, n), angular (3, n))`` Jacobian of a link frame's origin for all ``n`` movable joints'
        ``positions`` (pybullet order); for a floating base the first 6 columns are the base's, and the
        joint columns are expressed in the base's axes."""
        state = self.pb.getLinkState(self.bodies[name], link, computeForwardKinematics=True)
        com_to_frame = self.pb.multiplyTransforms(*self.pb.invertTransform(state[0], state[1]), state[4], state[5])
        zeros = [0.0] * len(positions)
        linear, angular = self.pb.calculateJacobian(self.bodies[name], link, list(com_to_frame[0]), list(positions),
                                                    zeros, zeros)
        return np.asarray(linear), np.asarray(angular)

    def contact_count(self, name_a: str, name_b: str | None = None) -> int:
        body_b = -1 if name_b is None else self.bodies[name_b]
        kwargs = {} if body_b < 0 else {"bodyB": body_b}
        return len(self.pb.getContactPoints(bodyA=self.bodies[name_a], **kwargs))

    # -- sensing ------------------------------------------------------------------------------
    def ray_test_batch(self, ray_from: np.ndarray, ray_to: np.ndarray, mask: int = RAY_GROUP,
                       num_threads: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """Cast rays ``(n, 3) -> (n, 3)`` in the world frame.

        Returns:
            ``(n,)`` fraction along each ray of its first hit (1 where nothing is hit).
        """
        results = self.pb.rayTestBatch(ray_from, ray_to, numThreads=num_threads, collisionFilterMask=mask)
        return np.fromiter(map(_HIT_FRACTION, results), dtype=float, count=len(results))

    def raw_ray_test(self, ray_from: np.ndarray, ray_to: np.ndarray, mask: int = RAY_GROUP,
                     num_threads: int = 0) -> object:
        """``rayTestBatch`` alone, results unparsed: the simulator's own cost, for benchmarks."""
        return self.pb.rayTestBatch(ray_from, ray_to, numThreads=num_threads, collisionFilterMask=mask)

    def camera_image(self, width: int, height: int, view: Sequence[float], projection: Sequence[float],
                     light: dict[str, object], segmentation: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Render with the CPU TinyRenderer.

        Returns:
            ``(rgba (h, w, 4) uint8, depth buffer (h, w) float32 in [0, 1], segmentation (h, w) int32)``.
        """
        flags = 0 if segmentation else pybullet.ER_NO_SEGMENTATION_MASK
        _, _, rgba, depth, seg = self.pb.getCameraImage(
            width, height, viewMatrix=view, projectionMatrix=projection, renderer=pybullet.ER_TINY_RENDERER,
            flags=flags, **light)
        rgba = np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)
        depth = np.asarray(depth, dtype=np.float32).reshape(height, width)
        seg = np.asarray(seg, dtype=np.int32).reshape(height, width) if segmentation else np.empty((0, 0), np.int32)
        return rgba, depth, seg

    def view_matrix(self, eye: Sequence[float], target: Sequence[float], up: Sequence[float]) -> tuple[float, ...]:
        return self.pb.computeViewMatrix(list(eye), list(target), list(up))

    def projection_matrix(self, left: float, right: float, bottom: float, top: float, near: float,
                          far: float) -> tuple[float, ...]:
        return self.pb.computeProjectionMatrix(left, right, bottom, top, near, far)

    def projection_matrix_fov(self, fov_deg: float, aspect: float, near: float, far: float) -> tuple[float, ...]:
        return self.pb.computeProjectionMatrixFOV(fov_deg, aspect, near, far)
