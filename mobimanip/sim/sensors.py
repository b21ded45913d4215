"""Sensors with explicit noise models; every random draw comes from the RNG the env hands in.

* :class:`Lidar` — SICK NAV350-like contour scan by batched ray casts (the robot's own body excluded).
* :class:`ReflectorSensor` — the NAV350's reflector returns: ``(range, bearing)`` of each visible post,
  no ids (identifying them is the localizer's job, Sec. 3.1.2), with dropouts and blackouts.
* :class:`WheelOdometry` — the four-parameter differential-drive odometry noise (alpha1..alpha4) that
  AMCL's motion model assumes (Thrun et al., Probabilistic Robotics, Table 5.6).
* :class:`WristCamera` — RealSense D435i-like eye-in-hand RGB-D camera with lighting presets.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mobimanip.geometry import interpolate_pose, wrap_angle
from mobimanip.sim.client import RAY_GROUP, SimClient
from mobimanip.sim.reflector_beams import beam_centroids, glossy_returns
from mobimanip.sim.scenario import GlossySurface


class Lidar:
    """Planar 2-D laser scanner (NAV350 defaults: 360 deg, 0.25 deg steps, 8 Hz, 0.5 m minimum range).

    Beam ``k`` points at bearing ``angle_min + k * angle_increment`` in the sensor frame (x forward,
    counter-clockwise positive). Readings with no return, or closer than ``range_min``, are reported as
    ``range_max`` (as ROS's ``LaserScan`` users filter them).

    Args:
        sim: simulator client; rays ignore the robot's own links (collision-filter mask).
        num_beams: beams per revolution (1440 = 0.25 deg).
        fov: field of view, radians.
        range_min: minimum measurable range, metres.
        range_max: maximum range, metres.
        range_noise_std: Gaussian range noise, metres (NAV350 contour: about 2 cm).
        rate_hz: scan rate; informational, the env steps at it.
        num_threads: pybullet ray-cast threads (0 = all cores).
    """

    def __init__(self, sim: SimClient, num_beams: int = 1440, fov: float = 2 * math.pi, range_min: float = 0.5,
                 range_max: float = 30.0, range_noise_std: float = 0.02, rate_hz: float = 8.0,
                 num_threads: int = 0) -> None:
        if num_beams < 1:
            raise ValueError(f"num_beams must be >= 1, got {num_beams}")
        if not 0 < range_min < range_max:
            raise ValueError(f"need 0 < range_min < range_max, got {range_min}, {range_max}")
        if range_noise_std < 0:
            raise ValueError(f"range_noise_std must be >= 0, got {range_noise_std}")
        self.sim = sim
        self.num_beams = num_beams
        self.range_min, self.range_max = float(range_min), float(range_max)
        self.range_noise_std = float(range_noise_std)
        self.rate_hz = float(rate_hz)
        self.num_threads = num_threads
        full_circle = math.isclose(fov, 2 * math.pi)
        self.angle_increment = fov / num_beams if full_circle else fov / max(num_beams - 1, 1)
        self.angle_min = -math.pi if full_circle else -fov / 2
        self.angles = self.angle_min + self.angle_increment * np.arange(num_beams)
        self._unit = np.stack([np.cos(self.angles), np.sin(self.angles)], axis=1)
        self._reach = self.range_max * self._unit  # beam end points in the sensor frame
        self._to_xy = np.empty_like(self._reach)
        self.set_extra_targets(np.zeros((0, 3)))

    def set_extra_targets(self, targets: np.ndarray) -> None:
        """World points ``(m, 3)`` that every scan also casts a ray to (reflector line-of-sight checks)."""
        targets = np.asarray(targets, dtype=float).reshape(-1, 3)
        self._extra = targets
        self._from = np.zeros((self.num_beams + len(targets), 3))
        self._to = np.zeros_like(self._from)
        self._to[self.num_beams:] = targets

    def rays(self, origin_xyz: np.ndarray, yaw: float, start: tuple[np.ndarray, float] | None = None
             ) -> tuple[np.ndarray, np.ndarray]:
        """World-frame ray endpoints ``(from, to)``, shape ``(num_beams + m, 3)``, for a sensor at
        ``origin_xyz`` with heading ``yaw``: the beams, then the rays to the extra targets.

        With ``start`` (the sensor's origin and heading when the scan began) the beams are cast over the scan's
        rotation while the sensor moves: beam ``k`` from the pose ``k / num_beams`` of the way from ``start`` to the
        end pose (motion distortion; :meth:`beam_poses`).
        """
        n = self.num_beams
        if start is not None:
            origins, yaws = self.beam_poses(start, origin_xyz, yaw)
            self._from[:n] = origins
            self._from[n:] = origin_xyz
            angles = yaws + self.angles
            self._to[:n, 0] = origins[:, 0] + self.range_max * np.cos(angles)
            self._to[:n, 1] = origins[:, 1] + self.range_max * np.sin(angles)
            self._to[:n, 2] = origins[:, 2]
            return self._from, self._to
        c, s = math.cos(yaw), math.sin(yaw)
        self._from[:] = origin_xyz
        np.matmul(self._reach, np.array([[c, s], [-s, c]]), out=self._to_xy)
        self._to_xy += origin_xyz[:2]
        self._to[:n, :2] = self._to_xy
        self._to[:n, 2] = origin_xyz[2]
        return self._from, self._to

    def beam_poses(self, start: tuple[np.ndarray, float], origin_xyz: np.ndarray, yaw: float
                   ) -> tuple[np.ndarray, np.ndarray]:
        """Where each beam of a scan is cast from while the sensor moves from ``start`` (origin, heading) to
        ``(origin_xyz, yaw)`` over the scan: ``(origins (num_beams, 3) m, headings (num_beams,) rad)``, beam ``k``
        at ``k / num_beams`` of the way (the rotation's beams are evenly spread over the scan period)."""
        start_origin = np.asarray(start[0], float)
        fraction = np.arange(self.num_beams) / self.num_beams
        poses = interpolate_pose(np.r_[start_origin[:2], start[1]], np.r_[origin_xyz[:2], yaw], fraction)
        heights = start_origin[2] + fraction * (float(origin_xyz[2]) - start_origin[2])
        return np.c_[poses[:, :2], heights], poses[:, 2]

    def scan(self, origin_xyz: np.ndarray, yaw: float, rng: np.random.Generator,
             start: tuple[np.ndarray, float] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """One scan, ending at ``(origin_xyz, yaw)``; with ``start``, cast while the sensor moved from there
        (:meth:`rays`).

        Returns:
            ``(ranges (num_beams,) float32 metres, extra_distances (m,) metres)``: the noisy contour
            ranges, and the noiseless distance to the first hit along each extra ray (``inf`` if none).
        """
        ray_from, ray_to = self.rays(origin_xyz, yaw, start)
        fraction = self.sim.ray_test_batch(ray_from, ray_to, RAY_GROUP, self.num_threads)
        n = self.num_beams
        true_ranges = fraction[:n] * self.range_max
        invalid = (fraction[:n] >= 1.0) | (true_ranges < self.range_min)
        #: Each beam's noiseless distance to the first hit of the latest scan (m; ``range_max`` for none), whatever
        #: ``range_min``: what occludes the reflector posts (:class:`ReflectorSensor`'s ``model="beams"``).
        # (the noisy ranges are a new array, clipped in place below; without noise they are a copy)
        self.true_ranges = true_ranges
        ranges = (true_ranges + self.range_noise_std * rng.standard_normal(n) if self.range_noise_std
                  else true_ranges.copy())
        # np.clip's result by its two ufuncs, without its Python wrapper (a scan is on every step's path).
        np.minimum(np.maximum(ranges, self.range_min, out=ranges), self.range_max, out=ranges)
        ranges[invalid] = self.range_max
        extra = np.empty(0)
        if len(self._extra):
            offset = self._extra - origin_xyz
            lengths = np.sqrt(np.add.reduce(offset * offset, axis=1))  # what np.linalg.norm(axis=1) computes
            extra = np.where(fraction[n:] < 1.0, fraction[n:] * lengths, np.inf)
        return ranges.astype(np.float32), extra


#: The reflector models of :class:`ReflectorSensor`.
REFLECTOR_MODELS = ("centre", "beams")


@dataclass(frozen=True)
class BeamGrid:
    """The scanner's beams as the ``"beams"`` reflector model sees them.

    Attributes:
        angle_min: the angle of beam 0 in the scanner frame, rad (:attr:`Lidar.angle_min`).
        increment: between beams, rad (:attr:`Lidar.angle_increment`; 0.25 degree for the NAV350).
        spot_divergence: the spot's growth with range, rad (NAV350: 5 mrad).
        spot_exit_width: its width at the exit window, m (NAV350: 20 mm).
        min_spot_fraction: the least share of a spot on the reflector for its beam to count (the remission
            threshold).
    """

    angle_min: float
    increment: float
    spot_divergence: float = 0.005
    spot_exit_width: float = 0.02
    min_spot_fraction: float = 0.1


@dataclass(frozen=True)
class Blackout:
    """An interval ``[start, end)`` of episode time (seconds) in which at most ``max_visible`` reflectors
    are reported (people walking past the posts)."""

    start: float
    end: float
    max_visible: int = 0


class ReflectorSensor:
    """NAV350 reflector returns: ``(range, bearing)`` of each reflector post in line of sight.

    The sensor reports the centre of each cylindrical post (as the NAV350 does once told the reflector
    size), sorted by bearing, without ids. Accuracy from the data sheet: about 4 mm in range and
    0.1 degree in bearing. Two models of that centre:

    * ``"centre"`` (the v0 worlds): the post's exact centre, if the ray to it reaches the post;
    * ``"beams"`` (the v1 worlds): the centroid of the scanner's beams whose spot falls on the post and that
      nothing occludes (:func:`~mobimanip.sim.reflector_beams.beam_centroids`), with the bias that the beam grid,
      the spot's width and partial occlusion give it.

    The data sheet's noise is added to either.

    Args:
        positions: ``(n, 2)`` true post centres in the map frame, metres.
        radius: post radius, metres.
        height: post height, metres (posts lower than the scan plane are not seen).
        range_min: minimum range, metres.
        range_max: maximum reflector range, metres.
        range_std: range noise, metres.
        bearing_std: bearing noise, radians.
        dropout_prob: probability that a visible reflector is missed in a scan (occlusion by passers-by).
        blackouts: intervals in which at most ``max_visible`` reflectors are reported.
        max_returns: size of the padded observation array.
        model: ``"centre"`` or ``"beams"`` (above).
        beams: the beam model's settings (``model="beams"``, or ``glossy`` given): the scanner's beam grid, spot
            and threshold.
        glossy: faces that give spurious returns (:func:`~mobimanip.sim.reflector_beams.glossy_returns`), as the
            scenario lists them; empty for none. Their returns come with the others, as a scanner cannot tell them
            apart; beyond ``max_returns`` in all, the nearest are kept.
    """

    def __init__(self, positions: np.ndarray, radius: float, height: float, range_min: float = 0.5,
                 range_max: float = 30.0, range_std: float = 0.004, bearing_std: float = math.radians(0.1),
                 dropout_prob: float = 0.0, blackouts: Sequence[Blackout | Sequence[float]] = (),
                 max_returns: int = 16, model: str = "centre", beams: BeamGrid | None = None,
                 glossy: Sequence[GlossySurface] = ()) -> None:
        if model not in REFLECTOR_MODELS:
            raise ValueError(f"model must be one of {REFLECTOR_MODELS}, got {model!r}")
        if (model == "beams" or glossy) and beams is None:
            raise ValueError("model='beams' and glossy faces need the scanner's beam grid (beams=BeamGrid(...))")
        self.model, self.beams = model, beams
        self.glossy = tuple(glossy)
        self._glossy_segments = np.array([g.segment for g in self.glossy], float).reshape(-1, 4)
        self._glossy_lobes = np.array([g.lobe_width for g in self.glossy], float)
        self._beam_angles: np.ndarray | None = None  # the grid's angles, once the first scan gives its size
        if not 0.0 <= dropout_prob <= 1.0:
            raise ValueError(f"dropout_prob must lie in [0, 1], got {dropout_prob}")
        if range_std < 0 or bearing_std < 0:
            raise ValueError(f"noise must be >= 0, got range_std={range_std}, bearing_std={bearing_std}")
        self.positions = np.asarray(positions, dtype=float)
        self.radius, self.height = float(radius), float(height)
        self.range_min, self.range_max = float(range_min), float(range_max)
        self.range_std, self.bearing_std = float(range_std), float(bearing_std)
        self.dropout_prob = float(dropout_prob)
        self.blackouts = tuple(b if isinstance(b, Blackout) else Blackout(*b) for b in blackouts)
        for b in self.blackouts:
            if not (b.end > b.start and b.max_visible >= 0):
                raise ValueError(f"blackout needs end > start and max_visible >= 0, got {b}")
        self.max_returns = int(max_returns)
        if len(self.positions) > self.max_returns:
            raise ValueError(f"{len(self.positions)} reflectors exceed max_returns={self.max_returns}")

    def targets(self, scan_height: float) -> np.ndarray:
        """World points ``(n, 3)`` that the line-of-sight rays aim at (post centres at scan height)."""
        return np.c_[self.positions, np.full(len(self.positions), scan_height)]

    def _sweep_poses(self, start: tuple[np.ndarray, float], origin_xy: np.ndarray, yaw: float, bearing: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
        """The sensor's ``(origins (n, 2), headings (n,))`` when a scan that ran from ``start`` to ``(origin_xy,
        yaw)`` swept each post, from the posts' ``bearing`` (rad, scanner frame) at the end; as
        :meth:`Lidar.beam_poses` places the beams."""
        if self.beams is None:
            raise ValueError("a scan taken while moving needs the scanner's beam grid (beams=BeamGrid(...))")
        fraction = np.mod(bearing - self.beams.angle_min, 2 * math.pi) / (2 * math.pi)
        poses = interpolate_pose(np.r_[np.asarray(start[0], float)[:2], start[1]], np.r_[origin_xy[:2], yaw], fraction)
        return poses[:, :2], poses[:, 2]

    def measure(self, origin_xy: np.ndarray, yaw: float, scan_height: float, los_distances: np.ndarray,
                time: float, rng: np.random.Generator, contour_ranges: np.ndarray | None = None,
                start: tuple[np.ndarray, float] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Reflector returns for a sensor at ``origin_xy`` (map frame) with heading ``yaw``.

        Args:
            los_distances: ``(n,)`` distance to the first hit along the ray to each post centre (from
                :meth:`Lidar.scan`); a post is in line of sight if that hit is on the post itself (``"centre"``).
            time: episode time in seconds (for blackouts).
            contour_ranges: ``(num_beams,)`` the scan's noiseless ranges (:attr:`Lidar.true_ranges`), which
                occlude the posts' beams (``"beams"``; required there).
            start: the sensor's ``(origin_xy, yaw)`` when the scan began, for a scan taken while it moved: each
                post is then seen from where the sensor was when its beams swept it (needs ``beams``' grid).

        Returns:
            ``(returns (max_returns, 2) float32 [range m, bearing rad], mask (max_returns,) int8)``.
        """
        delta = self.positions - origin_xy
        dx, dy = delta[:, 0], delta[:, 1]
        bearing = np.arctan2(dy, dx) - yaw
        dist = np.hypot(dx, dy)
        if self.model == "centre":  # the rays to the post centres are cast from the end pose
            in_sight = los_distances >= dist - self.radius - 0.01
        if start is not None:  # seen from the pose at the time the rotation passed each post
            for _ in range(2):  # the time from the bearing, the bearing from the pose then: twice is within 0.3 mrad
                origins, yaws = self._sweep_poses(start, origin_xy, yaw, bearing)
                delta = self.positions - origins
                bearing = np.arctan2(delta[:, 1], delta[:, 0]) - yaws
            dist = np.hypot(delta[:, 0], delta[:, 1])
        visible = (dist >= self.range_min) & (dist <= self.range_max)
        if not scan_height <= self.height:  # posts lower than the scan plane are not seen
            visible[:] = False
        if self.model == "centre":
            visible &= in_sight
        else:
            if contour_ranges is None:
                raise ValueError("model='beams' measures from the scan's ranges: pass contour_ranges")
            grid = self.beams
            candidates = np.flatnonzero(visible & (dist > self.radius))
            seen_range, seen_bearing, seen = beam_centroids(
                dist[candidates], bearing[candidates], self.radius, grid.angle_min, grid.increment, contour_ranges,
                grid.spot_divergence, grid.spot_exit_width, grid.min_spot_fraction)
            visible[:] = False
            visible[candidates[seen]] = True
            dist, bearing = dist.copy(), bearing.copy()
            dist[candidates], bearing[candidates] = seen_range, seen_bearing
        idx = np.flatnonzero(visible)
        if self.dropout_prob > 0 and len(idx):
            idx = idx[rng.random(len(idx)) >= self.dropout_prob]
        for b in self.blackouts:
            if b.start <= time < b.end and len(idx) > b.max_visible:
                idx = np.sort(rng.choice(idx, size=b.max_visible, replace=False))
        ranges, bearings = dist[idx], bearing[idx]
        if self.glossy:
            if contour_ranges is None:
                raise ValueError("glossy faces are seen in the scan's ranges: pass contour_ranges")
            grid = self.beams
            if self._beam_angles is None or len(self._beam_angles) != len(contour_ranges):
                self._beam_angles = grid.angle_min + grid.increment * np.arange(len(contour_ranges))
            angles = self._beam_angles
            spurious_ranges, spurious_bearings = glossy_returns(
                angles, contour_ranges, origin_xy, yaw, self._glossy_segments, self._glossy_lobes, self.radius, rng)
            keep = (spurious_ranges >= self.range_min) & (spurious_ranges <= self.range_max)
            ranges = np.r_[ranges, spurious_ranges[keep]]
            bearings = np.r_[bearings, spurious_bearings[keep]]
            if len(ranges) > self.max_returns:
                nearest = np.argsort(ranges, kind="stable")[: self.max_returns]
                ranges, bearings = ranges[nearest], bearings[nearest]
        ranges = ranges + rng.normal(0.0, self.range_std, len(ranges))
        bearings = wrap_angle(bearings + rng.normal(0.0, self.bearing_std, len(bearings)))
        order = np.argsort(bearings)
        returns = np.zeros((self.max_returns, 2), np.float32)
        mask = np.zeros(self.max_returns, np.int8)
        returns[: len(ranges), 0] = ranges[order]
        returns[: len(ranges), 1] = bearings[order]
        mask[: len(ranges)] = 1
        return returns, mask


class WheelOdometry:
    """Wheel odometry with the odometry motion model's noise (Probabilistic Robotics, Table 5.6).

    Each step the true motion is split into ``rot1, trans, rot2``; the reported motion perturbs them
    with zero-mean Gaussians of standard deviation ``sqrt(a1 rot1^2 + a2 trans^2)`` (rotations) and
    ``sqrt(a3 trans^2 + a4 (rot1^2 + rot2^2))`` (translation) — the ``alpha1..alpha4`` of AMCL/nav2.
    The odometry pose starts at ``(0, 0, 0)`` in the odom frame at reset.

    Args:
        alphas: ``(alpha1, alpha2, alpha3, alpha4)``, dimensionless. Defaults are those of a well-calibrated
            differential drive (about 3 % translation and 3-4 % rotation error), much smaller than nav2's
            deliberately pessimistic filter defaults of 0.2.
    """

    def __init__(self, alphas: Sequence[float] = (0.001, 0.0005, 0.001, 0.0005)) -> None:
        self.alphas = tuple(float(a) for a in alphas)
        if len(self.alphas) != 4 or min(self.alphas) < 0:
            raise ValueError(f"alphas must be 4 non-negative numbers, got {alphas!r}")
        self.pose = np.zeros(3)

    def reset(self) -> None:
        self.pose = np.zeros(3)

    def update(self, true_before: np.ndarray, true_after: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Integrate one step of true motion (map-frame poses ``(x, y, theta)``); returns the odom pose."""
        a1, a2, a3, a4 = self.alphas
        dx, dy = true_after[0] - true_before[0], true_after[1] - true_before[1]
        trans = math.hypot(dx, dy)
        rot1 = wrap_angle(math.atan2(dy, dx) - true_before[2]) if trans > 1e-6 else 0.0
        backwards = abs(rot1) > math.pi / 2
        if backwards:  # driving backwards: measure the angle to the reversed direction of travel
            rot1 = wrap_angle(rot1 + math.pi)
            trans = -trans
        rot2 = wrap_angle(true_after[2] - true_before[2] - rot1)
        if any(self.alphas):  # the standard deviations and the noise in plain floats (numpy's IEEE operations)
            n1, n2, n3 = (float(z) for z in rng.normal(0.0, 1.0, 3))
            rot1, trans, rot2 = (rot1 + n1 * math.sqrt(a1 * rot1**2 + a2 * trans**2),
                                 trans + n2 * math.sqrt(a3 * trans**2 + a4 * (rot1**2 + rot2**2)),
                                 rot2 + n3 * math.sqrt(a1 * rot2**2 + a2 * trans**2))
        x, y, th = self.pose
        self.pose = np.array([x + trans * math.cos(th + rot1), y + trans * math.sin(th + rot1),
                              wrap_angle(th + rot1 + rot2)])
        return self.pose.copy()


#: TinyRenderer lighting presets (Table 3's three light conditions) and the extra sensor noise of each.
LIGHTING = {
    "high": {"light": {"lightAmbientCoeff": 0.75, "lightDiffuseCoeff": 0.65, "lightSpecularCoeff": 0.25},
             "noise_std": 1.0, "gain": 1.0},
    "normal": {"light": {"lightAmbientCoeff": 0.55, "lightDiffuseCoeff": 0.45, "lightSpecularCoeff": 0.1},
               "noise_std": 2.0, "gain": 1.0},
    "dark": {"light": {"lightAmbientCoeff": 0.18, "lightDiffuseCoeff": 0.22, "lightSpecularCoeff": 0.02},
             "noise_std": 6.0, "gain": 1.0},
}


@dataclass(frozen=True)
class CameraFrame:
    """One RGB-D frame.

    Attributes:
        rgb: ``(h, w, 3)`` uint8.
        depth: ``(h, w)`` float32, metres along the optical axis (``far`` where nothing is seen).
        segmentation: ``(h, w)`` int32 body ids (-1 background) — ground-truth labels, not for policies.
        K: ``(3, 3)`` intrinsics matrix (pixels).
    """

    rgb: np.ndarray
    depth: np.ndarray
    segmentation: np.ndarray
    K: np.ndarray


class WristCamera:
    """Eye-in-hand RGB-D camera with RealSense D435i colour-stream intrinsics, scaled to the resolution.

    At 640 x 480 the D435i colour stream has ``fx = fy ~ 615`` px (69 x 42 deg FOV at 16:9; 4:3 crops
    it); here ``fx = fy = focal_640 * width / 640`` and the principal point is the image centre. The optical
    frame follows REP-103: z forward, x right, y down.

    Args:
        sim: simulator client.
        width, height: resolution, pixels.
        focal_640: focal length at 640 px width, pixels.
        near, far: clipping planes, metres (D435i minimum depth ~0.1 m at low resolution).
        lighting: ``"high"``, ``"normal"`` or ``"dark"``.
        depth_noise_std: Gaussian depth noise, metres per metre of depth (D435i: < 2 % at 2 m).
    """

    def __init__(self, sim: SimClient, width: int = 128, height: int = 128, focal_640: float = 615.0,
                 near: float = 0.07, far: float = 5.0, lighting: str = "normal",
                 depth_noise_std: float = 0.002) -> None:
        if lighting not in LIGHTING:
            raise ValueError(f"lighting must be one of {sorted(LIGHTING)}, got {lighting!r}")
        if width < 8 or height < 8:
            raise ValueError(f"camera resolution must be at least 8x8, got {width}x{height}")
        self.sim = sim
        self.width, self.height = int(width), int(height)
        self.near, self.far = float(near), float(far)
        self.lighting = lighting
        self.depth_noise_std = float(depth_noise_std)
        f = focal_640 * width / 640.0
        self.K = np.array([[f, 0.0, width / 2.0], [0.0, f, height / 2.0], [0.0, 0.0, 1.0]])
        # Frustum from the intrinsics (OpenGL: image top is +y of the camera's up vector). TinyRenderer's
        # row flip puts what the symmetric frustum projects at row v + 1 into row v, so the frustum is
        # raised by one pixel for the image to obey K (measured: exactly one row at any resolution).
        n = self.near
        shift = 1.0
        self._projection = sim.projection_matrix(-width / 2 * n / f, width / 2 * n / f,
                                                 (-height / 2 + shift) * n / f, (height / 2 + shift) * n / f,
                                                 n, self.far)

    def capture(self, position: np.ndarray, rotation: np.ndarray, rng: np.random.Generator,
                segmentation: bool = True) -> CameraFrame:
        """Render from an optical frame at ``position`` (3,) with rotation matrix ``rotation`` (3, 3), world frame."""
        z_axis, y_axis = rotation[:, 2], rotation[:, 1]
        view = self.sim.view_matrix(position, position + z_axis, -y_axis)
        preset = LIGHTING[self.lighting]
        rgba, buffer, seg = self.sim.camera_image(self.width, self.height, view, self._projection,
                                                  preset["light"], segmentation)
        depth = self.far * self.near / (self.far - (self.far - self.near) * buffer)
        if self.depth_noise_std:
            depth = depth * (1.0 + self.depth_noise_std * rng.standard_normal(depth.shape, dtype=np.float32))
        rgb = rgba[..., :3]
        if preset["noise_std"]:
            noise = rng.standard_normal(rgb.shape, dtype=np.float32)
            rgb = np.clip(np.rint(rgb + preset["noise_std"] * noise), 0, 255).astype(np.uint8)
        if segmentation:
            seg = np.where(seg < 0, -1, seg & ((1 << 24) - 1))
        return CameraFrame(rgb=rgb, depth=depth.astype(np.float32), segmentation=seg, K=self.K.copy())


def contrast_to_noise(frame: CameraFrame, rows: np.ndarray, cols: np.ndarray, noise_std: float,
                      ring_px: int = 3) -> float:
    """Colour contrast of a body against its surroundings in units of the image noise (a CNR).

    The mean RGB of the body's pixels against that of the pixels in a ``ring_px`` band around its box that
    belong to other bodies; the Euclidean distance of the two means over ``noise_std`` (grey levels). The
    ``rgb`` of the frame must have been rendered (it is, whatever the observation mode).
    """
    height, width = frame.segmentation.shape
    r0, r1 = max(rows.min() - ring_px, 0), min(rows.max() + ring_px + 1, height)
    c0, c1 = max(cols.min() - ring_px, 0), min(cols.max() + ring_px + 1, width)
    window = frame.segmentation[r0:r1, c0:c1]
    body = frame.segmentation[rows[0], cols[0]]
    outside = window != body
    if not outside.any():
        return float("inf")  # the body fills the view: nothing to lose it against
    rgb = frame.rgb.astype(np.float64)
    inside_mean = rgb[rows, cols].mean(axis=0)
    outside_mean = rgb[r0:r1, c0:c1][outside].mean(axis=0)
    return float(np.linalg.norm(inside_mean - outside_mean) / max(noise_std, 1.0))


def detect_from_mask(frame: CameraFrame, body: int, rng: np.random.Generator, jitter_px: float = 1.5,
                     miss_prob: float = 0.05, min_pixels: int = 4, contrast_scale: float = 0.0,
                     noise_std: float = 2.0) -> np.ndarray:
    """A detector's output for one body, made from the ground-truth segmentation mask plus detector noise.

    The format the learned detector fills later: ``[u, v, w, h, depth, valid]`` with the bounding-box
    centre ``(u, v)`` and size ``(w, h)`` in pixels, the depth (m) at the centre (the median depth of the
    body's pixels in the central third of the box, as a depth lookup at a detection centre does) and 1 for
    a valid detection. The box corners jitter with ``jitter_px`` (Gaussian, px); a body with fewer than
    ``min_pixels`` pixels, or missed with probability ``miss_prob``, gives all zeros.

    With ``contrast_scale > 0`` the detector also misses faint targets: a visible body is detected with
    probability ``(1 - miss_prob) * (1 - exp(-CNR / contrast_scale))``, where CNR is its colour contrast
    against its surroundings over the image noise ``noise_std`` (:func:`contrast_to_noise`). A blue stick on
    the brown desk in the dark preset is then missed far more often than in high light, as Table 3 reports of
    the real detector. This is a model of a detector's recall, not a measured one.
    """
    if frame.segmentation.size == 0:
        raise ValueError("the frame has no segmentation mask: capture it with segmentation=True")
    rows, cols = np.nonzero(frame.segmentation == body)
    detection = np.zeros(6)
    if len(rows) < min_pixels or rng.random() < miss_prob:
        return detection
    if contrast_scale > 0.0:
        cnr = contrast_to_noise(frame, rows, cols, noise_std)
        if rng.random() < math.exp(-cnr / contrast_scale):
            return detection
    corners = np.array([cols.min(), rows.min(), cols.max() + 1.0, rows.max() + 1.0])
    corners = corners + jitter_px * rng.standard_normal(4)
    height, width = frame.segmentation.shape
    x0, y0, x1, y1 = np.clip(corners, 0.0, [width, height, width, height])
    if x1 - x0 < 1.0 or y1 - y0 < 1.0:
        return detection
    u, v, w, h = (x0 + x1) / 2, (y0 + y1) / 2, x1 - x0, y1 - y0
    central = (np.abs(cols + 0.5 - u) <= w / 6 + 0.5) & (np.abs(rows + 0.5 - v) <= h / 6 + 0.5)
    depths = frame.depth[rows[central], cols[central]] if central.any() else frame.depth[rows, cols]
    detection[:] = (u, v, w, h, float(np.median(depths)), 1.0)
    return detection
