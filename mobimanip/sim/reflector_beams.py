"""Reflector returns built from the scanner beams that hit each post (the v1 worlds' ``reflectors.model="beams"``).

The ideal model (:class:`~mobimanip.sim.sensors.ReflectorSensor` with ``model="centre"``) reports each post's exact
centre plus unbiased noise. A NAV350 does not see a centre: it sees the beams of its 0.25 degree grid whose light
spot falls on the reflective tape, and reports the reflector at their intensity-weighted centre, the measured
surface range plus the post radius (it is told the reflector size). This module computes that, per scan:

* each beam's spot has the width ``w(r) = r * divergence + exit_width`` across the beam at range ``r`` (NAV350
  operating instructions: 5 mrad and 20 mm);
* its intensity is the share of the spot on the post's silhouette (a band ``2 * radius`` wide, seen side-on):
  :func:`spot_on_post`; a beam counts when the share reaches ``min_spot_fraction`` (the remission threshold);
* a beam is occluded when the contour scan (same beam grid) hits something in front of the post;
* bearing: the intensity-weighted mean of the counted beams' angles; range: their weighted mean distance to the
  post surface along each beam, plus the radius.

What follows from it, with no number typed to produce it: a bearing that depends on where the post falls on the
beam grid, a range biased long where the spot is wide against the post (the flanks are deeper than the front),
and, under partial occlusion, a centroid pulled towards the visible side (:func:`beam_centroids`).

All angles in the scanner frame (x forward, counter-clockwise), radians; lengths in metres.
"""

from __future__ import annotations

import math

import numpy as np

from mobimanip.geometry import wrap_angle


def spot_width(ranges: np.ndarray | float, divergence: float, exit_width: float) -> np.ndarray:
    """The beam's spot width across the beam at ``ranges`` (m): ``ranges * divergence + exit_width``."""
    return np.asarray(ranges, float) * divergence + exit_width


def spot_on_post(offsets: np.ndarray, widths: np.ndarray, radius: float) -> np.ndarray:
    """The share of a beam's spot that falls on a post, in [0, 1].

    The spot is a uniform band ``widths`` wide centred ``offsets`` from the post's centre line (both across the
    beam, m); the post a band ``2 * radius`` wide. The share is their overlap over the spot's width.
    """
    offsets, widths = np.asarray(offsets, float), np.asarray(widths, float)
    low = np.maximum(offsets - widths / 2, -radius)
    high = np.minimum(offsets + widths / 2, radius)
    return np.clip(high - low, 0.0, None) / widths


def surface_depth(offsets: np.ndarray, radius: float) -> np.ndarray:
    """How far behind the post's front point (m) a beam whose axis passes ``offsets`` from its centre line meets
    the surface; a beam that only grazes the post with the edge of its spot meets the silhouette's edge
    (``radius`` deep)."""
    e = np.minimum(np.abs(np.asarray(offsets, float)), radius)
    return radius - np.sqrt(radius * radius - e * e)


def beam_centroids(post_ranges: np.ndarray, post_bearings: np.ndarray, radius: float, beam_angle_min: float,
                   beam_increment: float, contour_ranges: np.ndarray, divergence: float, exit_width: float,
                   min_spot_fraction: float, occlusion_margin: float = 0.05
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each post's return as the scanner's counted beams make it.

    Args:
        post_ranges: ``(n,)`` distances from the scanner to the posts' centres, m (all > ``radius``).
        post_bearings: ``(n,)`` their bearings in the scanner frame, rad.
        radius: post radius, m.
        beam_angle_min: the angle of beam 0, rad; beam ``k`` points at ``beam_angle_min + k * beam_increment``.
        beam_increment: rad (0.25 degree for the NAV350).
        contour_ranges: ``(num_beams,)`` each beam's noiseless distance to the first thing it hits (m; the
            scanner's maximum range for none): a beam that hits something ``occlusion_margin`` in front of the
            post's surface is occluded.
        divergence, exit_width: the spot model of :func:`spot_width`.
        min_spot_fraction: the least share of the spot on the post for the beam to count, in (0, 1].
        occlusion_margin: m.

    Returns:
        ``(ranges (n,), bearings (n,), seen (n,) bool)``: the reported centre (range m, bearing rad) of each post
        that at least one beam counts; ``seen`` is false (and range and bearing 0) for the others.
    """
    post_ranges = np.asarray(post_ranges, float)
    post_bearings = np.asarray(post_bearings, float)
    contour_ranges = np.asarray(contour_ranges, float)
    n, num_beams = len(post_ranges), len(contour_ranges)
    ranges, bearings, seen = np.zeros(n), np.zeros(n), np.zeros(n, bool)
    if n == 0:
        return ranges, bearings, seen
    # The widest angular reach of any counted beam: the post's half-width plus half the spot, seen from the post
    # nearest the scanner; one window of beams around every post keeps the arithmetic vectorised.
    nearest = float(post_ranges.min())
    reach = math.asin(min(1.0, (radius + float(spot_width(nearest, divergence, exit_width)) / 2) / nearest))
    half = math.ceil(reach / beam_increment) + 1
    centre_beam = np.rint((post_bearings - beam_angle_min) / beam_increment).astype(int)
    beams = centre_beam[:, None] + np.arange(-half, half + 1)[None, :]  # (n, window)
    angles = beam_angle_min + beams * beam_increment
    delta = wrap_angle(angles - post_bearings[:, None])
    along = post_ranges[:, None] * np.cos(delta)
    offsets = post_ranges[:, None] * np.sin(delta)
    widths = spot_width(along, divergence, exit_width)
    share = np.where(np.abs(delta) < math.pi / 2, spot_on_post(offsets, widths, radius), 0.0)
    surface = along - radius + surface_depth(offsets, radius)  # where each beam meets the post, m
    occluded = contour_ranges[beams % num_beams] < surface - occlusion_margin
    weight = np.where((share >= min_spot_fraction) & ~occluded, share, 0.0)
    total = weight.sum(axis=1)
    seen = total > 0
    if seen.any():
        w = weight[seen] / total[seen, None]
        ranges[seen] = (w * surface[seen]).sum(axis=1) + radius
        bearings[seen] = wrap_angle(post_bearings[seen] + (w * delta[seen]).sum(axis=1))
    return ranges, bearings, seen


#: Beams that meet a glossy face more than this many lobe widths off normal are not drawn: each would come back with
#: a chance below exp(-6.5^2 / 2), under 1e-9.
DARK_BEYOND_LOBES = 6.5


def _least_incidence(origin: list[float], start: tuple[float, float], tangent: tuple[float, float],
                     length: float) -> float:
    """The smallest incidence (rad) at which a ray from ``origin`` can meet the segment from ``start`` along the unit
    ``tangent`` for ``length`` m: 0 where the foot of the perpendicular lies on it, else that at its nearer end."""
    rel_x, rel_y = float(origin[0] - start[0]), float(origin[1] - start[1])
    foot = rel_x * tangent[0] + rel_y * tangent[1]
    off = abs(-rel_x * tangent[1] + rel_y * tangent[0])
    if 0.0 <= foot <= length:
        return 0.0
    beyond = -foot if foot < 0.0 else foot - length
    return math.atan2(beyond, off)


def glossy_returns(beam_angles: np.ndarray, contour_ranges: np.ndarray, origin_xy: np.ndarray, yaw: float,
                   segments: np.ndarray, lobe_widths: np.ndarray, radius: float, rng: np.random.Generator,
                   on_face: float = 0.02) -> tuple[np.ndarray, np.ndarray]:
    """Spurious reflector returns from glossy faces (glass, polished steel) in one scan.

    A glossy face sends a beam back to the scanner when the face's local normal points back along the beam. The
    local normals spread about the face's normal with the material's lobe width ``sigma``, so a beam meeting the
    face at incidence ``theta`` comes back bright enough to pass for reflective film with probability
    ``exp(-theta^2 / (2 sigma^2))`` (drawn per beam and scan). Bright beams at most one dark beam apart make one
    return (the scanner's grouping of a reflector's beams), reported as the scanner reports a reflector: at their
    mean bearing, their mean range plus the reflector ``radius`` it is told.

    Args:
        beam_angles: ``(num_beams,)`` beam angles in the scanner frame, rad.
        contour_ranges: ``(num_beams,)`` each beam's noiseless distance to its first hit, m.
        origin_xy: the scanner's position, map frame, m.
        yaw: its heading, rad.
        segments: ``(m, 4)`` the glossy faces' traces ``(x0, y0, x1, y1)``, map frame, m.
        lobe_widths: ``(m,)`` their materials' lobe widths, rad.
        radius: the reflector radius the scanner adds to a return's range, m.
        rng: draws which beams come back.
        on_face: a beam's hit within this distance of a face's trace is on the face, m.

    Returns:
        ``(ranges, bearings)`` of the spurious returns (m; rad in the scanner frame), in no particular order.
    """
    segments = np.asarray(segments, float).reshape(-1, 4)
    ranges: list[float] = []
    bearings: list[float] = []
    origin = [float(v) for v in origin_xy]
    num_beams = len(beam_angles)
    increment = float(beam_angles[1] - beam_angles[0]) if num_beams > 1 else 2 * math.pi
    for (x0, y0, x1, y1), sigma in zip(segments.tolist(), np.asarray(lobe_widths, float).tolist(), strict=True):
        length = math.hypot(x1 - x0, y1 - y0)
        tx, ty = (x1 - x0) / length, (y1 - y0) / length  # along the face; its normal is (-ty, tx)
        if _least_incidence(origin, (x0, y0), (tx, ty), length) > DARK_BEYOND_LOBES * sigma:
            continue  # no beam meets the face near enough to normal: each would come back with a chance < 1e-9
        # only the beams between the bearings of the face's two ends can hit it
        end_a = math.atan2(y0 - origin[1], x0 - origin[0]) - yaw
        span = float(wrap_angle(math.atan2(y1 - origin[1], x1 - origin[0]) - yaw - end_a))
        first = math.floor((min(end_a, end_a + span) - float(beam_angles[0])) / increment) - 1
        candidates = np.arange(first, first + math.ceil(abs(span) / increment) + 3) % num_beams
        angles = beam_angles[candidates] + yaw
        cos, sin = np.cos(angles), np.sin(angles)
        reach = contour_ranges[candidates]
        hit_x, hit_y = origin[0] - x0 + reach * cos, origin[1] - y0 + reach * sin  # from the face's first end
        along = hit_x * tx + hit_y * ty
        on = (np.abs(hit_y * tx - hit_x * ty) <= on_face) & (along >= 0) & (along <= length)
        if not on.any():
            continue
        incidence = np.arccos(np.minimum(np.abs(sin[on] * tx - cos[on] * ty), 1.0))
        bright = candidates[on][rng.random(int(on.sum())) < np.exp(-0.5 * (incidence / sigma) ** 2)].tolist()
        # bright beams at most one dark beam apart are one return; a wider gap starts the next
        bright.sort()
        group: list[int] = []
        for k in [*bright, None]:
            if group and (k is None or k - group[-1] > 2):
                ranges.append(float(contour_ranges[group].mean()) + radius)
                bearings.append(math.atan2(float(np.sin(beam_angles[group]).sum()),
                                           float(np.cos(beam_angles[group]).sum())))
                group = []
            if k is not None:
                group.append(k)
    return np.array(ranges), np.array(bearings)


__all__ = ["beam_centroids", "glossy_returns", "spot_on_post", "spot_width", "surface_depth"]
