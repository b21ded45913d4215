"""Laser-reflector identification by triangle matching, and trilateration (paper Sec. 3.1.1-3.1.3).

The robot's reflector sensor reports ``(range, bearing)`` of each reflector post centre in the sensor
frame (x forward, bearings counter-clockwise positive; the sensor's 2-D origin is the robot's
``base_link``), without ids. This module turns such returns into landmark ids and a pose:

1. :func:`returns_to_points` converts the returns to Cartesian points in the sensor frame.
2. :class:`TriangleLibrary` is the template library ``M`` of Sec. 3.1.1 (Fig. 1b): every triangle of three
   map landmarks with its side lengths and vertex coordinates, sorted by the longest side.
   :meth:`TriangleLibrary.identify` matches the detected triangles against ``M`` (Sec. 3.1.2, Fig. 2) and
   grows the matches into one consistent assignment detection -> landmark id, or reports why it cannot.
3. :func:`trilaterate` estimates the robot pose ``mu_G = (x_G, y_G, theta_G)`` from the identified
   reflectors: Eq. 1 by linear least squares, refined by Gauss-Newton on the full range+bearing model,
   and ``theta_G`` by Eq. 2 (Sec. 3.1.3).
4. :func:`position_crlb` is the Cramer-Rao lower bound of that estimate, to judge its efficiency.

Frames: "map" is the landmark frame (metres); "sensor" is the robot's ``base_link`` (metres, radians).
The sensor frame is a proper rigid motion (rotation + translation, never a reflection) of the map
frame, so the orientation (sign of the signed area) of a detected triangle equals that of its landmark
triangle; identification uses this to reject mirror-image matches.

Pure numpy; no simulator imports.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from mobimanip.geometry import wrap_angle
from mobimanip.maps.io import Landmarks

#: The six vertex permutations of a triangle and their parities (+1 even, -1 odd = mirror).
_PERMS = np.array(list(itertools.permutations(range(3))), dtype=int)
_PERM_SIGN = np.array([1, -1, -1, 1, 1, -1], dtype=int)  # parity of each row of _PERMS, in order


@lru_cache(maxsize=64)
def _triples(k: int) -> np.ndarray:
    """All index triples ``i < j < l`` of ``range(k)``, shape ``(C(k, 3), 3)``."""
    return np.array(list(itertools.combinations(range(k), 3)), dtype=int).reshape(-1, 3)


def _check_finite(name: str, values: np.ndarray) -> None:
    """Raise ValueError naming the first row of ``values`` that holds a NaN or an infinity."""
    bad = ~np.isfinite(values)
    if bad.any():
        index = int(np.flatnonzero(bad.reshape(len(values), -1).any(axis=1))[0])
        raise ValueError(f"{name}[{index}] is not finite: {values[index]!r}")


def returns_to_points(ranges: np.ndarray, bearings: np.ndarray) -> np.ndarray:
    """Reflector returns in polar form to Cartesian points ``p_i = r_i (cos phi_i, sin phi_i)``.

    Args:
        ranges: ``(k,)`` ranges ``r_i`` to the post centres, metres.
        bearings: ``(k,)`` observation angles ``phi_i`` in the sensor frame, radians (CCW from x forward).

    Returns:
        ``(k, 2)`` points in the sensor frame, metres.

    Raises:
        ValueError: if the shapes differ or an entry is not finite (naming its index).
    """
    r = np.asarray(ranges, dtype=float).reshape(-1)
    phi = np.asarray(bearings, dtype=float).reshape(-1)
    if r.shape != phi.shape:
        raise ValueError(f"ranges {r.shape} and bearings {phi.shape} must have the same length")
    _check_finite("ranges", r)
    _check_finite("bearings", phi)
    return np.stack([r * np.cos(phi), r * np.sin(phi)], axis=-1)


def _cross(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Twice the signed area of triangles ``(a, b, c)`` (``(..., 2)`` each); > 0 when counter-clockwise."""
    u, v = b - a, c - a
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def _orientation_conflict(cross_det: np.ndarray, cross_lib: np.ndarray, longest_det: np.ndarray,
                          longest_lib: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """True where a detected and a landmark triangle have opposite orientations and neither is flat.

    A triangle is *flat* when its height over the longest side, ``|cross| / l_max``, is at most the
    matching tolerance ``tau``: its mirror image is then indistinguishable from it (within ``tau``), so its
    orientation carries no information and is not tested.
    """
    h_det = np.abs(cross_det) / np.maximum(longest_det, 1e-12)
    h_lib = np.abs(cross_lib) / np.maximum(longest_lib, 1e-12)
    return (np.sign(cross_det) != np.sign(cross_lib)) & (np.minimum(h_det, h_lib) > tau)


@dataclass(frozen=True)
class TriangleEntry:
    """One item of the template library ``M`` (Sec. 3.1.1): a triangle of three landmarks.

    Attributes:
        ids: ``(3,)`` landmark ids of the vertices, ordered so that ``ids[a]`` is opposite ``sides[a]``.
        sides: ``(3,)`` side lengths sorted in descending order (``sides[0]`` is the longest), metres.
        vertices: ``(3, 2)`` vertex coordinates in the map frame, in the order of ``ids``, metres.
    """

    ids: np.ndarray
    sides: np.ndarray
    vertices: np.ndarray


@dataclass(frozen=True)
class Identification:
    """Result of :meth:`TriangleLibrary.identify`.

    Attributes:
        ids: ``(k,)`` landmark id of each detection (in the order of the detections), ``-1`` where the
            detection is not identified.
        status: ``"ok"`` (a unique consistent assignment of >= 3 detections), ``"too_few"`` (< 3
            detections), ``"ambiguous"`` (several consistent assignments that contradict each other, as
            in a layout with rotational symmetry, or that share fewer than 3 detections; all ids -1),
            ``"no_match"`` (no detected triangle is in the library) or ``"inconsistent"`` (the largest
            distance-consistent assignments all contain a triple of mirrored orientation; all ids -1).
        num_identified: number of detections with an id (``ids >= 0``).
    """

    ids: np.ndarray
    status: str
    num_identified: int


class TriangleLibrary:
    """The triangle-matching template library ``M`` of Sec. 3.1.1 (Fig. 1b) and the identification of Sec. 3.1.2.

    ``M`` holds every triangle of three landmarks, ``C(n, 3)`` entries, sorted by the longest side in
    ASCENDING order (so that :func:`numpy.searchsorted` finds the entries whose longest side lies within
    the tolerance of a detected one).

    Matching gate: a detected distance ``d_ij`` matches a landmark distance ``l_ab`` when
    ``|d_ij - l_ab| <= tau_ij`` with ``tau_ij = tolerance + gate_sigma * sigma_ij``, where ``sigma_ij`` is the
    standard deviation of ``d_ij`` propagated from the sensor's range and bearing noise (a bearing error
    of 0.1 degree moves a post 12 m away by 21 mm sideways, comparable to a 50 mm tolerance; without this
    term far-away pairs would fail the gate now and then). ``tolerance`` covers the map's landmark
    position error. Set ``range_std = bearing_std = 0`` for a fixed gate.

    Args:
        landmarks: the map's reflector landmarks (``ids`` (n,), ``positions`` (n, 2) map frame, metres).
        tolerance: fixed part of the gate, metres; should stay well below :meth:`min_separation`.
        range_std: sensor range noise (1 sigma), metres.
        bearing_std: sensor bearing noise (1 sigma), radians.
        gate_sigma: number of noise standard deviations added to the gate.
        use_orientation: reject matches whose orientation is mirrored (see the module docstring). With
            ``False`` only side lengths are used, as the paper describes; mirror-image triangles and the two
            base vertices of an isosceles triangle are then indistinguishable.

    Raises:
        ValueError: for fewer than 3 landmarks, duplicate ids, non-finite positions or a bad parameter.
    """

    def __init__(self, landmarks: Landmarks, tolerance: float = 0.05, *, range_std: float = 0.004,
                 bearing_std: float = math.radians(0.1), gate_sigma: float = 3.0,
                 use_orientation: bool = True) -> None:
        ids = np.asarray(landmarks.ids).reshape(-1)
        positions = np.asarray(landmarks.positions, dtype=float)
        if positions.ndim != 2 or positions.shape[1] != 2 or len(positions) != len(ids):
            raise ValueError(f"landmark positions must be ({len(ids)}, 2), got {positions.shape}")
        if len(ids) < 3:
            raise ValueError(f"the triangle library needs at least 3 landmarks, got {len(ids)}")
        unique, counts = np.unique(ids, return_counts=True)
        if (counts > 1).any():
            raise ValueError(f"duplicate landmark ids {unique[counts > 1].tolist()}")
        _check_finite("landmark positions", positions)
        for name, value in (("tolerance", tolerance), ("range_std", range_std), ("bearing_std", bearing_std),
                            ("gate_sigma", gate_sigma)):
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
        if not tolerance > 0:
            raise ValueError(f"tolerance must be > 0, got {tolerance!r}")
        self.landmarks = landmarks
        self.tolerance = float(tolerance)
        self.range_std, self.bearing_std = float(range_std), float(bearing_std)
        self.gate_sigma = float(gate_sigma)
        self.use_orientation = bool(use_orientation)
        self._ids = ids.astype(int)
        self._xy = positions
        #: (n, n) landmark distances l_ab, metres.
        self._dist = np.linalg.norm(positions[:, None] - positions[None], axis=-1)

        tri = _triples(len(ids))  # (m, 3) landmark indices
        # Side opposite vertex a of (i, j, l) joins the other two vertices.
        opposite = np.stack([self._dist[tri[:, 1], tri[:, 2]], self._dist[tri[:, 0], tri[:, 2]],
                             self._dist[tri[:, 0], tri[:, 1]]], axis=1)
        order = np.argsort(-opposite, axis=1, kind="stable")
        vertex = np.take_along_axis(tri, order, axis=1)
        sides = np.take_along_axis(opposite, order, axis=1)
        by_longest = np.argsort(sides[:, 0], kind="stable")
        #: (m, 3) landmark INDICES of the vertices, opposite-to-sides, entries ascending by longest side.
        self.vertex_index = vertex[by_longest]
        #: (m, 3) side lengths, descending within an entry, metres.
        self.sides = sides[by_longest]
        xy = positions[self.vertex_index]
        #: (m,) twice the signed area of (v0, v1, v2), map frame, m^2.
        self.cross = _cross(xy[:, 0], xy[:, 1], xy[:, 2])
        self.entries: tuple[TriangleEntry, ...] = tuple(
            TriangleEntry(ids=self._ids[v], sides=s, vertices=positions[v])
            for v, s in zip(self.vertex_index, self.sides, strict=True))

    def __len__(self) -> int:
        return len(self.entries)

    def positions_of(self, ids: np.ndarray) -> np.ndarray:
        """Map-frame positions ``(k, 2)`` of the landmarks with these ids, metres."""
        index = {int(i): k for k, i in enumerate(self._ids)}
        return self._xy[[index[int(i)] for i in np.asarray(ids).reshape(-1)]]

    # ------------------------------------------------------------------ library look-up (Sec. 3.1.2)
    def _candidate_pairs(self, sides: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Vectorised :meth:`candidates` for ``(t, 3)`` descending sides with per-row tolerance ``tau`` (t,).

        Returns:
            ``(row, entry)`` index arrays of every match.
        """
        longest = self.sides[:, 0]
        lo = np.searchsorted(longest, sides[:, 0] - tau, side="left")
        hi = np.searchsorted(longest, sides[:, 0] + tau, side="right")
        counts = hi - lo
        row = np.repeat(np.arange(len(sides)), counts)
        start = np.repeat(np.cumsum(counts) - counts, counts)
        entry = lo[row] + np.arange(len(row)) - start
        keep = np.all(np.abs(self.sides[entry, 1:] - sides[row, 1:]) <= tau[row, None], axis=1)
        return row[keep], entry[keep]

    def candidates(self, sides: np.ndarray, tolerance: float | None = None) -> list[TriangleEntry]:
        """Library entries whose three sorted side lengths each match ``sides`` within the tolerance.

        As in Sec. 3.1.2, the longest side is searched first (binary search in ``M``), then the second and
        the third sides are compared. Comparing sorted sides is exact: if some vertex correspondence
        matches every side within ``tolerance``, the sorted sides do too.

        Args:
            sides: ``(3,)`` side lengths of a detected triangle (any order), metres.
            tolerance: metres; defaults to the library's fixed ``tolerance`` (no noise term).

        Returns:
            The matching entries, in library order (ascending longest side).
        """
        s = np.sort(np.asarray(sides, dtype=float).reshape(3))[::-1]
        tau = self.tolerance if tolerance is None else float(tolerance)
        _, entry = self._candidate_pairs(s[None], np.array([tau]))
        return [self.entries[e] for e in entry]

    def min_separation(self) -> float:
        """Smallest ``max_a |sides_a - sides'_a|`` over all pairs of library triangles (sorted sides), metres.

        Two triangles closer than twice the gate could be confused by side lengths alone; the tolerance
        should stay well below this. It ignores orientation (mirror images count as identical) and the
        self-symmetry of a single isosceles or equilateral triangle. ``inf`` for a single entry.
        """
        best = math.inf
        longest = self.sides[:, 0]
        for i in range(len(self.sides) - 1):
            hi = np.searchsorted(longest, longest[i] + best, side="right")  # only these can beat best
            if hi <= i + 1:
                continue
            diff = np.abs(self.sides[i + 1 : hi] - self.sides[i]).max(axis=1)
            best = min(best, float(diff.min()))
        return best

    # ------------------------------------------------------------------ identification (Sec. 3.1.2)
    def _gate(self, points: np.ndarray, dist: np.ndarray) -> np.ndarray:
        """``(k, k)`` gate ``tau_ij = tolerance + gate_sigma * sigma_ij`` for detected distances, metres."""
        tau = np.full(dist.shape, self.tolerance)
        if self.gate_sigma == 0 or (self.range_std == 0 and self.bearing_std == 0):
            return tau
        r = np.linalg.norm(points, axis=1)
        radial = points / np.maximum(r, 1e-12)[:, None]  # unit vector along the beam
        delta = points[:, None] - points[None]
        u = delta / np.maximum(dist, 1e-12)[..., None]  # (k, k, 2) unit vector i -> j
        along = np.einsum("ijc,ic->ij", u, radial)  # cosine between u and beam i
        # Var of u . p_i: radial part range_std^2 cos^2 + tangential (r bearing_std)^2 sin^2.
        var_i = self.range_std**2 * along**2 + (r[:, None] * self.bearing_std) ** 2 * (1 - along**2)
        sigma = np.sqrt(var_i + var_i.T)
        return tau + self.gate_sigma * sigma

    def identify(self, points: np.ndarray) -> Identification:
        """Identify detected reflectors by triangle matching (Sec. 3.1.2), rigorously.

        1. Every triple of detections is looked up in ``M`` (:meth:`candidates`); for each match every
           vertex correspondence whose three sides agree within the gate is kept (both for a
           near-isosceles triangle), minus those of mirrored orientation. Each such correspondence is a
           seed: a consistent assignment of three detections.
        2. Each seed is extended by backtracking to all the largest assignments containing it in which
           EVERY pair of assigned detections matches its landmark distance within the gate (hence every
           triple of them matches the library). All seeds are extended, so no consistent assignment is
           missed.
        3. The largest assignments over all seeds are verified: no non-flat triple of them may have
           mirrored orientation. If none survives: ``"inconsistent"``.
        4. One survivor: ``"ok"``. Several that contradict each other (a detection with two ids, or a
           landmark on two detections: a symmetric layout): ``"ambiguous"``, all ids -1, never a guess.
           Several that only differ in which detections they leave out (two detections whose distance
           misses the gate while each fits the rest): the detections common to all are reported if
           they are >= 3 (``"ok"``), else ``"ambiguous"``.

        Detections outside every largest assignment (a spurious reflector, e.g. a shiny object) get -1.

        Args:
            points: ``(k, 2)`` detected post centres in the sensor frame, metres (see
                :func:`returns_to_points`).

        Returns:
            The :class:`Identification`; ``ids`` are landmark ids (``landmarks.ids``), not indices.

        Raises:
            ValueError: if ``points`` is not ``(k, 2)`` or holds a non-finite value.
        """
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2:
            raise ValueError(f"points must have shape (k, 2), got {pts.shape}")
        _check_finite("points", pts)
        k = len(pts)
        unassigned = np.full(k, -1, dtype=int)
        if k < 3:
            return Identification(ids=unassigned, status="too_few", num_identified=0)

        dist = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
        tau = self._gate(pts, dist)
        seeds = self._seeds(pts, dist, tau)
        if len(seeds) == 0:
            return Identification(ids=unassigned, status="no_match", num_identified=0)

        # pair[i, a, j, b]: detection i -> landmark a and j -> b agree on their distance (i != j, a != b).
        n = len(self._ids)
        pair = np.abs(dist[:, None, :, None] - self._dist[None, :, None, :]) <= tau[:, None, :, None]
        pair[np.arange(k), :, np.arange(k), :] = False
        pair[:, np.arange(n), :, np.arange(n)] = False

        assignments = self._extend_all(seeds, pair)
        sizes = (assignments >= 0).sum(axis=1)
        found = {tuple(row) for row in assignments[sizes == sizes.max()].tolist()}
        maxima = [a for a in map(np.array, sorted(found)) if self._orientation_ok(pts, a, tau)]
        if not maxima:
            return Identification(ids=unassigned, status="inconsistent", num_identified=0)
        stack = np.stack(maxima)  # (s, k) landmark indices, -1 for unassigned
        if len(stack) > 1 and _contradict(stack):
            return Identification(ids=unassigned, status="ambiguous", num_identified=0)
        common = np.where((stack == stack[0]).all(axis=0), stack[0], -1)
        if (common >= 0).sum() < 3:
            return Identification(ids=unassigned, status="ambiguous", num_identified=0)
        ids = np.where(common >= 0, self._ids[np.maximum(common, 0)], -1)
        return Identification(ids=ids, status="ok", num_identified=int((common >= 0).sum()))

    def _seeds(self, pts: np.ndarray, dist: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Seed correspondences ``(s, 2, 3)``: detection indices and landmark indices, best match first."""
        tri = _triples(len(pts))
        opp = np.stack([dist[tri[:, 1], tri[:, 2]], dist[tri[:, 0], tri[:, 2]], dist[tri[:, 0], tri[:, 1]]], axis=1)
        opp_tau = np.stack([tau[tri[:, 1], tri[:, 2]], tau[tri[:, 0], tri[:, 2]], tau[tri[:, 0], tri[:, 1]]],
                           axis=1)
        order = np.argsort(-opp, axis=1, kind="stable")
        det = np.take_along_axis(tri, order, axis=1)  # detection vertices, opposite-to-sides
        sides = np.take_along_axis(opp, order, axis=1)
        side_tau = np.take_along_axis(opp_tau, order, axis=1)
        row, entry = self._candidate_pairs(sides, side_tau.max(axis=1))
        if len(row) == 0:
            return np.empty((0, 2, 3), dtype=int)
        # Vertex correspondence: detection vertex c -> library vertex perm[c]; the detected side opposite
        # c must match the library side opposite perm[c].
        lib_sides = self.sides[entry][:, _PERMS]  # (p, 6, 3)
        err = np.abs(lib_sides - sides[row][:, None, :])
        ok = np.all(err <= side_tau[row][:, None, :], axis=2)  # (p, 6)
        if self.use_orientation:
            p = pts[det[row]]
            cross_det = _cross(p[:, 0], p[:, 1], p[:, 2])
            conflict = _orientation_conflict(cross_det[:, None], _PERM_SIGN[None] * self.cross[entry][:, None],
                                             sides[row, :1], self.sides[entry, :1],
                                             side_tau[row].max(axis=1)[:, None])
            ok &= ~conflict
        pi, perm = np.nonzero(ok)
        score = err[pi, perm].max(axis=1)
        rank = np.argsort(score, kind="stable")
        pi, perm = pi[rank], perm[rank]
        det_idx = det[row[pi]]
        lm_idx = self.vertex_index[entry[pi][:, None], _PERMS[perm]]
        return np.stack([det_idx, lm_idx], axis=1)

    def _extend_all(self, seeds: np.ndarray, pair: np.ndarray) -> np.ndarray:
        """Largest pairwise-consistent assignments containing each seed, ``(a, k)`` landmark indices or -1.

        Fast path, vectorised over seeds: when every other detection agrees with the seed on at most one
        landmark and those choices agree with each other, the seed plus the choices is the only largest
        assignment containing the seed. Other seeds go to :meth:`_extend` (backtracking).
        """
        k = pair.shape[0]
        det, lm = seeds[:, 0], seeds[:, 1]  # (s, 3) each
        compat = pair[det[:, 0], lm[:, 0]] & pair[det[:, 1], lm[:, 1]] & pair[det[:, 2], lm[:, 2]]  # (s, k, n)
        rows = np.arange(len(seeds))[:, None]
        compat[rows, det] = False
        compat[rows, :, lm] = False
        counts = compat.sum(axis=2)
        assign = np.where(counts == 1, compat.argmax(axis=2), -1)
        assign[rows, det] = lm
        m = np.arange(k)
        agree = pair[m[None, :, None], np.maximum(assign, 0)[:, :, None], m[None, None, :],
                     np.maximum(assign, 0)[:, None, :]]  # (s, k, k); False on the diagonal
        both = (assign >= 0)[:, :, None] & (assign >= 0)[:, None, :] & ~np.eye(k, dtype=bool)
        simple = (counts <= 1).all(axis=1) & (agree | ~both).all(axis=(1, 2))
        out = [assign[simple]]
        lower = int((assign[simple] >= 0).sum(axis=1).max(initial=3))
        for seed in seeds[~simple]:
            extended = self._extend(seed, pair, lower)
            if extended:
                out.append(np.array(extended, dtype=int).reshape(-1, k))
                lower = max(lower, int((out[-1][0] >= 0).sum()))
        return np.concatenate(out)

    @staticmethod
    def _extend(seed: np.ndarray, pair: np.ndarray, lower: int) -> list[tuple[int, ...]]:
        """All largest assignments containing ``seed`` in which every assigned pair agrees (backtracking).

        Args:
            seed: ``(2, 3)`` detection and landmark indices.
            pair: ``(k, n, k, n)`` pairwise agreement.
            lower: size already achieved elsewhere; branches that cannot reach it are pruned.

        Returns:
            Tuples of length ``k``: the landmark index of each detection or -1.
        """
        k = pair.shape[0]
        det, lm = seed
        compat = pair[det[0], lm[0]] & pair[det[1], lm[1]] & pair[det[2], lm[2]]  # (k, n)
        compat[det] = False
        compat[:, lm] = False
        rows = [int(m) for m in np.flatnonzero(compat.any(axis=1))]
        options = [np.flatnonzero(compat[m]).tolist() for m in rows]
        base = [-1] * k
        for d, a in zip(det.tolist(), lm.tolist(), strict=True):
            base[d] = a
        results: list[tuple[int, ...]] = []
        best = [max(lower, 3)]
        chosen: list[tuple[int, int]] = []

        def search(pos: int) -> None:
            size = 3 + len(chosen)
            if size + len(rows) - pos < best[0]:
                return
            if pos == len(rows):
                if size > best[0]:
                    best[0] = size
                    results.clear()
                assignment = list(base)
                for m, b in chosen:
                    assignment[m] = b
                results.append(tuple(assignment))
                return
            m = rows[pos]
            for b in options[pos]:
                if all(b != c and pair[m, b, j, c] for j, c in chosen):
                    chosen.append((m, b))
                    search(pos + 1)
                    chosen.pop()
            search(pos + 1)  # leave detection m unassigned

        search(0)
        return results

    def _orientation_ok(self, pts: np.ndarray, assignment: np.ndarray, tau: np.ndarray) -> bool:
        """No non-flat triple of the assigned detections has the mirrored orientation of its landmarks."""
        if not self.use_orientation:
            return True
        det = np.flatnonzero(assignment >= 0)
        tri = det[_triples(len(det))]
        lm = assignment[tri]
        p, q = pts[tri], self._xy[lm]
        t = np.maximum(np.maximum(tau[tri[:, 0], tri[:, 1]], tau[tri[:, 0], tri[:, 2]]), tau[tri[:, 1], tri[:, 2]])
        conflict = _orientation_conflict(_cross(p[:, 0], p[:, 1], p[:, 2]), _cross(q[:, 0], q[:, 1], q[:, 2]),
                                         _longest_side(p), _longest_side(q), t)
        return not bool(conflict.any())


def _longest_side(vertices: np.ndarray) -> np.ndarray:
    """Longest side of triangles ``(t, 3, 2)``, metres."""
    edges = vertices[:, [1, 2, 0]] - vertices
    return np.sqrt((edges**2).sum(axis=2).max(axis=1))


def _contradict(stack: np.ndarray) -> bool:
    """Whether assignments ``(s, k)`` (landmark index or -1) give a detection or a landmark two partners."""
    for col in stack.T:  # detection -> several landmarks
        if len(np.unique(col[col >= 0])) > 1:
            return True
    pairs = {(int(a), int(d)) for row in stack for d, a in enumerate(row) if a >= 0}
    landmarks = [a for a, _ in pairs]
    return len(landmarks) != len(set(landmarks))  # landmark -> several detections


# ---------------------------------------------------------------------- trilateration (Sec. 3.1.3)
@dataclass(frozen=True)
class Trilateration:
    """Result of :func:`trilaterate`.

    Attributes:
        pose: ``mu_G = (x_G, y_G, theta_G)`` of the robot (sensor origin) in the map frame, metres/radians.
        cov: ``(3, 3)`` covariance of ``pose`` from the linearised measurement model, ``(J^T W J)^-1``.
        rms_residual: RMS distance between the landmark positions and the measured points mapped into
            the map frame by ``pose``, metres.
    """

    pose: np.ndarray
    cov: np.ndarray
    rms_residual: float


def _measurement_jacobian(landmarks_xy: np.ndarray, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Predicted ranges, bearings and the ``(k, 2, 3)`` Jacobian of ``(r_i, phi_i)`` w.r.t. ``(x, y, theta)``.

    Model: ``r_i = ||p_i - (x, y)||``, ``phi_i = atan2(y_i - y, x_i - x) - theta`` (map frame, metres/radians).
    """
    delta = landmarks_xy - pose[:2]
    r2 = np.sum(delta**2, axis=1)
    r = np.sqrt(r2)
    phi = wrap_angle(np.arctan2(delta[:, 1], delta[:, 0]) - pose[2])
    jac = np.zeros((len(delta), 2, 3))
    jac[:, 0, 0], jac[:, 0, 1] = -delta[:, 0] / r, -delta[:, 1] / r
    jac[:, 1, 0], jac[:, 1, 1], jac[:, 1, 2] = delta[:, 1] / r2, -delta[:, 0] / r2, -1.0
    return r, phi, jac


def _fisher(jac: np.ndarray, range_std: float | np.ndarray, bearing_std: float | np.ndarray) -> np.ndarray:
    """Fisher information ``J^T W J`` with ``W = diag(1/range_std^2, 1/bearing_std^2)`` per landmark (each std a
    number, or one per landmark)."""
    scale = np.stack(np.broadcast_arrays(1.0 / np.asarray(range_std, float), 1.0 / np.asarray(bearing_std, float)),
                     axis=-1).reshape(-1, 2)
    a = (jac * scale[:, :, None]).reshape(-1, 3)
    return a.T @ a


def _check_std(range_std: float, bearing_std: float) -> None:
    if not (math.isfinite(range_std) and range_std > 0 and math.isfinite(bearing_std) and bearing_std > 0):
        raise ValueError(f"range_std and bearing_std must be finite and > 0, got {range_std!r}, {bearing_std!r}")


def linear_trilateration(landmarks_xy: np.ndarray, ranges: np.ndarray) -> np.ndarray:
    """Eq. 1 by linear least squares: ``(x_G, y_G)`` from ``(x - x_i)^2 + (y - y_i)^2 = r_i^2``.

    Subtracting the last circle equation from the others gives the linear system
    ``2 (x_i - x_n) x + 2 (y_i - y_n) y = x_i^2 - x_n^2 + y_i^2 - y_n^2 - r_i^2 + r_n^2``, solved by least squares.

    Args:
        landmarks_xy: ``(k, 2)`` identified landmark positions, map frame, metres; ``k >= 3``, not collinear.
        ranges: ``(k,)`` measured ranges, metres.

    Returns:
        ``(2,)`` position in the map frame, metres.

    Raises:
        ValueError: if the landmarks are collinear (the system is rank deficient).
    """
    xy, r = landmarks_xy, ranges
    a = 2.0 * (xy[:-1] - xy[-1])
    b = np.sum(xy[:-1] ** 2, axis=1) - np.sum(xy[-1] ** 2) - r[:-1] ** 2 + r[-1] ** 2
    sol, _, rank, sv = np.linalg.lstsq(a, b, rcond=None)
    if rank < 2 or sv[-1] < 1e-9 * max(sv[0], 1.0):
        raise ValueError("the identified reflectors are collinear; trilateration (Eq. 1) is ill-posed")
    return sol


def heading_from_bearings(landmarks_xy: np.ndarray, bearings: np.ndarray, position: np.ndarray) -> float:
    """Eq. 2: ``theta_G`` = circular mean over detections of ``atan2(y_i - y_G, x_i - x_G) - phi_i``, radians."""
    diff = np.arctan2(landmarks_xy[:, 1] - position[1], landmarks_xy[:, 0] - position[0]) - bearings
    return float(np.arctan2(np.sin(diff).mean(), np.cos(diff).mean()))


def trilaterate(landmarks_xy: np.ndarray, ranges: np.ndarray, bearings: np.ndarray, range_std: float = 0.004,
                bearing_std: float = math.radians(0.1)) -> Trilateration:
    """Robot pose ``mu_G = (x_G, y_G, theta_G)`` from identified reflectors (Sec. 3.1.3, Eqs. 1-2).

    The paper solves Eq. 1 by least squares and takes ``theta_G`` from Eq. 2. Here the linear least
    squares (:func:`linear_trilateration`) and Eq. 2 only give the initial guess; a few Gauss-Newton
    iterations then minimise the weighted residuals of the full range+bearing model (weights
    ``1/range_std^2`` and ``1/bearing_std^2``). This goes beyond the paper on purpose: the linear system
    ignores the bearings, which are accurate (0.1 degree is 9 mm at 5 m) and carry information on the
    position, and its subtraction of equations weights the ranges unevenly. The refined estimate is the
    maximum-likelihood one for Gaussian noise and reaches the Cramer-Rao bound (:func:`position_crlb`).
    The reported ``theta_G`` is Eq. 2 evaluated at the refined position, which is the Gauss-Newton
    heading (the heading's normal equation is Eq. 2's mean) up to the wrapping of the mean.

    Args:
        landmarks_xy: ``(k, 2)`` map positions of the identified reflectors, metres, ``k >= 3``.
        ranges: ``(k,)`` measured ranges ``r_i`` to them, metres.
        bearings: ``(k,)`` observation angles ``phi_i`` in the sensor frame, radians.
        range_std: range noise (1 sigma), metres.
        bearing_std: bearing noise (1 sigma), radians.

    Returns:
        The :class:`Trilateration`.

    Raises:
        ValueError: for fewer than 3 reflectors (naming the count), mismatched shapes, a non-finite input
            (naming its index), a non-positive range, non-positive noise or collinear reflectors.
    """
    xy = np.asarray(landmarks_xy, dtype=float)
    r = np.asarray(ranges, dtype=float).reshape(-1)
    phi = np.asarray(bearings, dtype=float).reshape(-1)
    if xy.ndim != 2 or xy.shape[1] != 2 or len(xy) != len(r) or len(r) != len(phi):
        raise ValueError(f"landmarks_xy (k, 2), ranges (k,), bearings (k,) expected, got {xy.shape}, {r.shape}, "
                         f"{phi.shape}")
    if len(r) < 3:
        raise ValueError(f"trilateration needs at least 3 identified reflectors, got {len(r)}")
    _check_finite("landmarks_xy", xy)
    _check_finite("ranges", r)
    _check_finite("bearings", phi)
    if (r <= 0).any():
        index = int(np.flatnonzero(r <= 0)[0])
        raise ValueError(f"ranges[{index}] must be > 0, got {r[index]!r}")
    _check_std(range_std, bearing_std)

    position = linear_trilateration(xy, r)
    pose = np.array([*position, heading_from_bearings(xy, phi, position)])
    sqrt_w = np.array([1.0 / range_std, 1.0 / bearing_std])
    for _ in range(10):  # Gauss-Newton; converges in 2-4 iterations from the linear solution
        r_hat, phi_hat, jac = _measurement_jacobian(xy, pose)
        a = (jac * sqrt_w[None, :, None]).reshape(-1, 3)  # whitened Jacobian, W^(1/2) J
        e = (np.stack([r - r_hat, wrap_angle(phi - phi_hat)], axis=1) * sqrt_w).reshape(-1)
        step = np.linalg.solve(a.T @ a, a.T @ e)
        pose = pose + step
        if np.abs(step).max() < 1e-8:  # 10 nm / 10 nrad: far below the noise
            break
    pose[2] = heading_from_bearings(xy, phi, pose[:2])
    _, _, jac = _measurement_jacobian(xy, pose)
    cov = np.linalg.inv(_fisher(jac, range_std, bearing_std))
    c, s = math.cos(pose[2]), math.sin(pose[2])
    mapped = pose[:2] + np.stack([r * np.cos(phi), r * np.sin(phi)], axis=1) @ np.array([[c, s], [-s, c]])
    rms = float(np.sqrt(np.mean(np.sum((mapped - xy) ** 2, axis=1))))
    return Trilateration(pose=pose, cov=cov, rms_residual=rms)


@dataclass(frozen=True)
class ReflectorFix:
    """The identified reflectors of one scan and the pose they give.

    Attributes:
        trilateration: ``mu_G`` and its covariance (Eq. 1-2).
        landmarks_xy: ``(k, 2)`` map positions of the identified reflectors, metres.
        ranges: ``(k,)`` their measured ranges, metres.
        bearings: ``(k,)`` their observed bearings ``phi_i``, radians.
    """

    trilateration: Trilateration
    landmarks_xy: np.ndarray
    ranges: np.ndarray
    bearings: np.ndarray


def locate(library: TriangleLibrary, returns: np.ndarray, range_std: float = 0.004,
           bearing_std: float = math.radians(0.1)) -> ReflectorFix | None:
    """Sec. 3.1.2-3.1.3 end to end: identify the returns by triangle matching, then trilaterate them.

    Args:
        library: the template library M.
        returns: ``(k, 2)`` valid reflector returns ``(range m, bearing rad)`` in the sensor frame.
        range_std, bearing_std: the reflector noise, for the trilateration's weights.

    Returns:
        The fix, or None when fewer than three reflectors are identified.
    """
    returns = np.asarray(returns, dtype=float).reshape(-1, 2)
    if len(returns) < 3:
        return None
    ident = library.identify(returns_to_points(returns[:, 0], returns[:, 1]))
    if ident.num_identified < 3:
        return None
    known = ident.ids >= 0
    xy = library.positions_of(ident.ids[known])
    ranges, bearings = returns[known, 0], returns[known, 1]
    return ReflectorFix(trilaterate(xy, ranges, bearings, range_std, bearing_std), xy, ranges, bearings)


def position_crlb(landmarks_xy: np.ndarray, pose: np.ndarray, range_std: float = 0.004,
                  bearing_std: float = math.radians(0.1), survey_std: float = 0.0) -> np.ndarray:
    """Cramer-Rao lower bound of ``(x, y, theta)`` from one range and one bearing to each landmark.

    The inverse of the Fisher information ``sum_i J_i^T W J_i``, with ``J_i`` the Jacobian of
    ``(r_i, phi_i)`` (the model of Eqs. 1-2) at the true ``pose`` and ``W = diag(1/range_std^2,
    1/bearing_std^2)``: no unbiased estimator of the pose has a smaller covariance. A landmark surveyed with an
    isotropic position error of ``survey_std`` adds ``survey_std^2`` to its range's variance and
    ``survey_std^2 / r_i^2`` to its bearing's (a survey error does not average out over scans, as the noise does:
    for one scan it counts as noise).

    Args:
        landmarks_xy: ``(k, 2)`` landmark positions, map frame, metres.
        pose: ``(3,)`` true robot pose ``(x, y, theta)``, map frame, metres/radians.
        range_std: range noise (1 sigma), metres.
        bearing_std: bearing noise (1 sigma), radians.
        survey_std: the landmarks' survey error (1 sigma per axis), metres.

    Returns:
        ``(3, 3)`` covariance bound (m^2, m rad, rad^2).

    Raises:
        ValueError: on non-finite input, non-positive noise, or an unobservable pose (singular information).
    """
    xy = np.asarray(landmarks_xy, dtype=float).reshape(-1, 2)
    pose = np.asarray(pose, dtype=float).reshape(3)
    _check_finite("landmarks_xy", xy)
    _check_finite("pose", pose)
    _check_std(range_std, bearing_std)
    if not (math.isfinite(survey_std) and survey_std >= 0):
        raise ValueError(f"survey_std must be finite and >= 0, got {survey_std!r}")
    r, _, jac = _measurement_jacobian(xy, pose)
    info = _fisher(jac, np.sqrt(range_std**2 + survey_std**2), np.sqrt(bearing_std**2 + (survey_std / r) ** 2))
    if np.linalg.matrix_rank(info) < 3:
        raise ValueError(f"the pose is not observable from {len(xy)} landmark(s): singular Fisher information")
    return np.linalg.inv(info)


def crlb_position_rms(landmarks_xy: np.ndarray, pose: np.ndarray, range_std: float = 0.004,
                      bearing_std: float = math.radians(0.1), survey_std: float = 0.0) -> float:
    """``sqrt(trace)`` of the position block of :func:`position_crlb`: the smallest RMS position error, metres."""
    bound = position_crlb(landmarks_xy, pose, range_std, bearing_std, survey_std)
    return float(math.sqrt(bound[0, 0] + bound[1, 1]))
