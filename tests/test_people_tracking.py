"""People tracking from synthetic lidar scans: a walled room as an OccupancyMap, rays cast analytically in the test."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mobimanip.classical.people_tracking import (
    Cluster,
    MapExplainer,
    PeoplePerception,
    PeopleTracker,
    cluster,
    predict,
    scan_points,
    unexplained,
)
from mobimanip.geometry import compose
from mobimanip.lidar_info import LidarInfo
from mobimanip.maps.io import FREE, OCCUPIED, UNKNOWN, OccupancyMap

RES = 0.05
ROOM = (12.0, 10.0)  # x, y extent of the room [m]; walls one cell thick on its border
MARGIN = 0.5  # unknown cells around the room [m], as a real map has: a wall point seen 5 cm off stays on the map
PILLAR = (6.0, 8.0, 7.0, 9.0)  # mapped column, x0, y0, x1, y1 [m]
DT = 0.125
RADIUS = 0.25
LIDAR = LidarInfo(num_beams=1440, angle_min=-math.pi, angle_increment=2 * math.pi / 1440, range_min=0.05,
                  range_max=30.0, scan_time=DT, mount_xyz=(0.2, 0.05, 0.3), mount_yaw=0.4)
ROBOT = np.array([2.0, 5.0, 0.3])  # base_link in the map


def _room_map() -> OccupancyMap:
    rows, cols, m = round(ROOM[1] / RES), round(ROOM[0] / RES), round(MARGIN / RES)
    grid = np.full((rows + 2 * m, cols + 2 * m), UNKNOWN, dtype=np.int8)
    room = grid[m:m + rows, m:m + cols]  # a view: cell (0, 0) of the room is at the map-frame origin
    room[:] = FREE
    room[[0, -1], :] = OCCUPIED
    room[:, [0, -1]] = OCCUPIED
    x0, y0, x1, y1 = (round(v / RES) for v in PILLAR)
    room[y0:y1, x0:x1] = OCCUPIED
    return OccupancyMap(grid, RES, (-MARGIN, -MARGIN, 0.0))


def _box_segments(x0: float, y0: float, x1: float, y1: float) -> list[tuple[float, float, float, float]]:
    return [(x0, y0, x1, y0), (x1, y0, x1, y1), (x1, y1, x0, y1), (x0, y1, x0, y0)]


#: The analytic walls: the inner faces of the border cells, and the pillar's faces.
WALLS = np.array(_box_segments(RES, RES, ROOM[0] - RES, ROOM[1] - RES) + _box_segments(*PILLAR))


def _cast(origin: np.ndarray, bearings: np.ndarray, segments: np.ndarray, circles: np.ndarray,
          range_max: float) -> np.ndarray:
    """Ranges from ``origin`` along map-frame ``bearings`` to the nearest segment or circle ``(x, y, r)``."""
    d = np.stack([np.cos(bearings), np.sin(bearings)], axis=-1)  # (B, 2)
    best = np.full(len(bearings), range_max)
    if len(segments):
        a, e = segments[:, :2], segments[:, 2:] - segments[:, :2]  # (S, 2)
        denom = d[:, None, 0] * e[None, :, 1] - d[:, None, 1] * e[None, :, 0]  # cross(d, e)
        w = a[None] - origin  # (1, S, 2)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (w[..., 0] * e[None, :, 1] - w[..., 1] * e[None, :, 0]) / denom
            u = (w[..., 0] * d[:, None, 1] - w[..., 1] * d[:, None, 0]) / denom
        t = np.where((np.abs(denom) > 1e-12) & (t > 0) & (u >= 0) & (u <= 1), t, np.inf)
        best = np.minimum(best, t.min(axis=1))
    if len(circles):
        c = circles[None, :, :2] - origin  # (1, C, 2)
        along = (d[:, None, :] * c).sum(-1)  # (B, C)
        perp2 = (c**2).sum(-1) - along**2
        disc = circles[None, :, 2] ** 2 - perp2
        with np.errstate(invalid="ignore"):
            t = np.where((disc >= 0) & (along > 0), along - np.sqrt(disc), np.inf)
        best = np.minimum(best, t.min(axis=1))
    return best


def _scan(circles: np.ndarray, boxes: tuple = (), noise: float = 0.0, rng: np.random.Generator | None = None,
          robot: np.ndarray = ROBOT) -> np.ndarray:
    """The ranges LIDAR measures from ``robot`` among the walls, round bodies and unmapped boxes."""
    laser = compose(robot, np.array(LIDAR.laser_pose))
    segments = np.vstack([WALLS, *[np.array(_box_segments(*b)) for b in boxes]])
    ranges = _cast(laser[:2], laser[2] + LIDAR.angles(), segments, np.asarray(circles, float).reshape(-1, 3),
                   LIDAR.range_max)
    if noise:
        hit = ranges < LIDAR.range_max
        ranges[hit] += noise * rng.standard_normal(hit.sum())
    return ranges


@pytest.fixture(scope="module")
def room() -> OccupancyMap:
    return _room_map()


def test_scan_points_are_the_true_hits() -> None:
    """Endpoints land on the cast surfaces (mounting offset and yaw included); no-return beams are dropped."""
    person = np.array([[5.0, 6.0, RADIUS]])
    ranges = _scan(person)
    ranges[::7] = LIDAR.range_max  # no return
    ranges[3] = np.nan
    pts = scan_points(ranges, LIDAR.angles(), ROBOT, LIDAR.laser_pose, LIDAR.range_max, LIDAR.range_min)
    valid = np.isfinite(ranges) & (ranges < LIDAR.range_max)
    assert len(pts) == valid.sum()
    on_person = np.abs(np.hypot(*(pts - person[0, :2]).T) - RADIUS) < 1e-9
    x, y = pts.T
    x0, y0, x1, y1, eps = *PILLAR, 1e-9
    on_border = np.isclose(x, RES) | np.isclose(x, ROOM[0] - RES) | np.isclose(y, RES) | np.isclose(y, ROOM[1] - RES)
    on_pillar = ((np.isclose(x, x0) | np.isclose(x, x1)) & (y >= y0 - eps) & (y <= y1 + eps)
                 | (np.isclose(y, y0) | np.isclose(y, y1)) & (x >= x0 - eps) & (x <= x1 + eps))
    on_wall = on_border | on_pillar
    assert (on_person | on_wall).all() and on_person.sum() > 20
    with pytest.raises(ValueError, match="same length"):
        scan_points(ranges[:-1], LIDAR.angles(), ROBOT, LIDAR.laser_pose, LIDAR.range_max)
    with pytest.raises(ValueError, match="pose_map"):
        scan_points(ranges, LIDAR.angles(), (1.0, 2.0), LIDAR.laser_pose, LIDAR.range_max)


def test_map_explains_walls_not_people(room: OccupancyMap) -> None:
    """Wall and pillar points are explained even with a 5 cm / 0.5 deg pose error; person and box points are not."""
    explainer = MapExplainer(room)
    person, box = np.array([[5.0, 3.0, RADIUS]]), (8.5, 2.0, 9.0, 2.5)
    pts = scan_points(_scan(person, boxes=(box,)), LIDAR.angles(), ROBOT, LIDAR.laser_pose, LIDAR.range_max)
    d_person = np.abs(np.hypot(*(pts - person[0, :2]).T) - RADIUS)
    x, y = pts.T
    is_person = d_person < 1e-6
    is_box = (x > box[0] - 1e-6) & (x < box[2] + 1e-6) & (y > box[1] - 1e-6) & (y < box[3] + 1e-6)
    is_map = ~(is_person | is_box)
    assert is_person.sum() > 20 and is_box.sum() > 5 and is_map.sum() > 1000
    mask = explainer.unexplained_mask(pts)
    np.testing.assert_array_equal(mask, ~is_map)
    # The robot believes it is 5 cm and 0.5 deg off: the walls (<= 11 m away) are still explained.
    wrong = ROBOT + np.array([0.04, -0.03, math.radians(0.5)])
    pts_wrong = scan_points(_scan(person, boxes=(box,)), LIDAR.angles(), wrong, LIDAR.laser_pose, LIDAR.range_max)
    assert not explainer.unexplained_mask(pts_wrong[is_map]).any()
    assert explainer.unexplained_mask(pts_wrong[is_person]).all()
    # The threshold means what it says: a point 0.15 m from the wall is explained, 0.3 m is not; off-map is not.
    probes = np.array([[RES + 0.15, 5.0], [RES + 0.3, 5.0], [-3.0, 5.0]])
    np.testing.assert_array_equal(explainer.unexplained_mask(probes, 0.2), [False, True, True])
    np.testing.assert_array_equal(unexplained(probes, room, 0.2), probes[1:])
    with pytest.raises(ValueError, match="max_dist"):
        explainer.unexplained_mask(probes, 1.0)


def test_two_people_one_metre_apart_are_two_clusters(room: OccupancyMap) -> None:
    """Two bodies 1 m apart (0.5 m between surfaces) give two person-sized clusters at their centres."""
    people = np.array([[6.0, 4.0, RADIUS], [6.0, 5.0, RADIUS]])
    pts = unexplained(scan_points(_scan(people), LIDAR.angles(), ROBOT, LIDAR.laser_pose, LIDAR.range_max), room)
    clusters = cluster(pts)
    assert len(clusters) == 2
    laser_xy = compose(ROBOT, np.array(LIDAR.laser_pose))[:2]
    centres = sorted((c.center(laser_xy, RADIUS) for c in clusters), key=lambda c: c[1])
    for c, truth in zip(centres, people[:, :2], strict=True):
        assert np.linalg.norm(c - truth) < 0.02  # the visible-arc correction; the raw centroid is 0.2 m off
    for c in clusters:
        assert 0.3 < c.diameter < 2 * RADIUS + 1e-9 and c.count >= 10
        assert np.linalg.norm(c.centroid - c.points.mean(axis=0)) < 1e-12


def test_cluster_size_filter() -> None:
    """Components are split at the gap; long walls, single returns and two-point stubs are dropped."""
    line = np.stack([np.linspace(0.0, 3.0, 61), np.zeros(61)], axis=-1)  # 0.05 m spacing, 3 m long
    blob = np.array([[5.0, 0.0], [5.1, 0.0], [5.2, 0.05]])
    stub = np.array([[7.0, 0.0], [7.1, 0.0]])
    lone = np.array([[9.0, 0.0]])
    pts = np.vstack([line, blob, stub, lone])
    kept = cluster(pts, gap=0.15)
    assert len(kept) == 1 and kept[0].count == 3
    assert kept[0].diameter == pytest.approx(math.hypot(0.2, 0.05))
    everything = cluster(pts, gap=0.15, min_points=1, max_diameter=math.inf)
    assert [c.count for c in everything] == [61, 3, 2, 1]
    assert len(cluster(pts, gap=0.04, min_points=1, max_diameter=math.inf)) == 61 + 3 + 2 + 1
    assert cluster(np.zeros((0, 2))) == []
    with pytest.raises(ValueError, match="gap"):
        cluster(pts, gap=0.0)


def _walk(perception: PeoplePerception, paths, duration: float, noise: float = 0.015, boxes=(),
          robot: np.ndarray = ROBOT):
    """Run ``perception`` on scans of bodies moving along ``paths`` (functions of t -> (n, 2)) for ``duration``."""
    rng = np.random.default_rng(7)
    history = []
    for k in range(1, round(duration / DT) + 1):
        t = k * DT
        centres = paths(t)
        circles = np.column_stack([centres, np.full(len(centres), RADIUS)]) if len(centres) else np.zeros((0, 3))
        tracks = perception.update(_scan(circles, boxes=boxes, noise=noise, rng=rng, robot=robot), robot, DT)
        history.append((t, centres, tracks))
    return history


def test_walker_velocity_and_prediction(room: OccupancyMap) -> None:
    """A person at 1.2 m/s: velocity within 0.1 m/s after 2 s, position within 5 cm, 1 s prediction within 0.15 m.

    (The achieved errors are about 0.02 m/s, 0.01 m and 0.03 m; tracking the raw centroid instead of the
    visible-arc corrected centre puts the position 0.2 m off and fails.)
    """
    start, velocity = np.array([4.0, 2.0]), 1.2 * np.array([math.cos(0.5), math.sin(0.5)])
    perception = PeoplePerception(room, LIDAR)
    history = _walk(perception, lambda t: (start + velocity * t)[None], 2.0)
    # Confirmed after 3 hits (3 scans), one id throughout.
    confirmed_at = next(t for t, _, tracks in history if tracks and tracks[0].confirmed)
    assert confirmed_at == pytest.approx(3 * DT)
    assert {tr.id for _, _, tracks in history for tr in tracks} == {1}
    t, truth, (track,) = history[-1]
    assert np.linalg.norm(track.velocity - velocity) < 0.1
    assert np.linalg.norm(track.position - truth[0]) < 0.05
    assert track.speed == pytest.approx(1.2, abs=0.15) and track.age == pytest.approx(t - DT)
    future = start + velocity * (t + 1.0)
    assert np.linalg.norm(predict(track, 1.0) - future) < 0.15
    horizon = np.array([0.0, 0.5, 1.0])
    pred = perception.predicted_positions(horizon)
    assert pred.shape == (1, 3, 2)
    np.testing.assert_allclose(pred[0], predict(track, horizon))
    # Averaged over the last second the velocity is much tighter than the bound.
    errors = [np.linalg.norm(tr[0].velocity - velocity) for _, _, tr in history[-8:]]
    assert np.mean(errors) < 0.05
    cov = perception.tracker.predicted_covariances(horizon)
    assert cov.shape == (1, 3, 2, 2) and (np.diff(np.trace(cov[0], axis1=1, axis2=2)) > 0).all()


def test_static_box_track_has_no_speed(room: OccupancyMap) -> None:
    """An unmapped chair becomes a confirmed track of about zero speed beside the walker's."""
    start, velocity = np.array([4.0, 2.0]), np.array([1.0, 0.6])
    chair = (8.5, 6.0, 9.0, 6.5)
    history = _walk(PeoplePerception(room, LIDAR), lambda t: (start + velocity * t)[None], 2.0, boxes=(chair,))
    tracks = history[-1][2]
    assert len(tracks) == 2 and all(tr.confirmed for tr in tracks)
    slow = min(tracks, key=lambda tr: tr.speed)
    assert slow.speed < 0.05
    assert np.linalg.norm(slow.position - np.array([8.75, 6.25])) < 0.15
    assert max(tr.speed for tr in tracks) == pytest.approx(np.linalg.norm(velocity), abs=0.15)


def test_crossing_people_keep_their_ids(room: OccupancyMap) -> None:
    """Two people cross at 90 deg, 0.8 m apart at the closest approach: each keeps its id to the end.

    Clean: seen from beside the crossing, neither ever hides the other (their bearings stay 15 deg more apart than
    their angular radii). A partly hidden body's centroid moves towards its visible side and can leave the gate.
    """
    centre, speed, lag = np.array([7.0, 4.0]), 1.2, 0.95  # B reaches the crossing point 0.95 s after A
    robot = np.array([8.5, 4.0, 0.3])
    va, vb = speed * np.array([1.0, 1.0]) / math.sqrt(2), speed * np.array([-1.0, 1.0]) / math.sqrt(2)
    t_cross = 2.0

    def paths(t: float) -> np.ndarray:
        return np.stack([centre + va * (t - t_cross), centre + vb * (t - t_cross - lag)])

    gaps = [np.linalg.norm(np.subtract(*paths(t))) for t in np.arange(0, 4.5, 0.01)]
    assert 0.75 < min(gaps) < 0.85
    history = _walk(PeoplePerception(room, LIDAR), paths, 4.5, robot=robot)
    owner = {}
    for t, truth, tracks in history:
        confirmed = [tr for tr in tracks if tr.confirmed]
        if t < 0.5:
            continue
        assert len(confirmed) == 2, f"at t = {t:.3f} s: {confirmed}"
        for tr in confirmed:
            person = int(np.argmin(np.linalg.norm(truth - tr.position, axis=1)))
            assert np.linalg.norm(truth[person] - tr.position) < (0.1 if t > 1.0 else 0.2)
            assert owner.setdefault(tr.id, person) == person, f"track {tr.id} swapped at t = {t:.3f} s"
    assert sorted(owner.values()) == [0, 1]


def test_track_is_deleted_after_its_person_leaves(room: OccupancyMap) -> None:
    """The track coasts (predicted) for ``delete_after`` once its person is gone, then it is deleted."""
    start, velocity, t_leave = np.array([4.0, 7.0]), np.array([1.2, 0.0]), 1.5

    def paths(t: float) -> np.ndarray:
        return (start + velocity * t)[None] if t < t_leave + 1e-9 else np.zeros((0, 2))

    perception = PeoplePerception(room, LIDAR)
    history = _walk(perception, paths, t_leave + 2.0)
    alive = {round(t / DT): [tr.id for tr in tracks] for t, _, tracks in history}
    leave = round(t_leave / DT)
    coast_scans = round(perception.tracker.delete_after / DT)
    assert all(alive[k] == [1] for k in range(leave, leave + coast_scans + 1))
    assert all(alive[k] == [] for k in range(leave + coast_scans + 1, max(alive) + 1))
    coasting = [tracks[0] for t, _, tracks in history if leave < round(t / DT) <= leave + coast_scans]
    assert coasting[-1].time_since_update == pytest.approx(perception.tracker.delete_after)
    # While coasting it follows the constant-velocity prediction.
    last = history[leave - 1][2][0]
    np.testing.assert_allclose(coasting[-1].position, predict(last, perception.tracker.delete_after), atol=1e-9)


def test_clutter_is_not_confirmed() -> None:
    """A measurement seen once, or twice in four scans, never confirms (3-of-4 logic) and disappears."""
    tracker = PeopleTracker()
    flashes = [np.array([[1.0, 1.0]]), np.zeros((0, 2)), np.zeros((0, 2)), np.array([[1.0, 1.0]]),
               np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2))]
    seen = [tracker.update(z) for z in flashes]
    assert not any(tr.confirmed for tracks in seen for tr in tracks)
    assert seen[-1] == []
    with pytest.raises(ValueError, match="dt"):
        tracker.update(np.zeros((0, 2)), dt=0.0)
    with pytest.raises(ValueError, match="measurements"):
        tracker.update(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="confirm_hits"):
        PeopleTracker(confirm_hits=5, confirm_window=4)


def test_tracks_are_deterministic(room: OccupancyMap) -> None:
    """The same scans give bit-identical tracks and ids: the tracker draws no random numbers."""
    def run() -> list:
        tracker = PeopleTracker(dt=DT)
        rng = np.random.default_rng(3)
        out = []
        for k in range(16):
            z = np.array([[3.0 + 0.15 * k, 4.0], [8.0, 2.0 + 0.1 * k]]) + 0.02 * rng.standard_normal((2, 2))
            out.append([(tr.id, tr.position.tobytes(), tr.velocity.tobytes(), tr.covariance.tobytes(), tr.confirmed)
                        for tr in tracker.update(list(map(_point_cluster, z)))])
        return out

    first, second = run(), run()
    assert first == second and [tr[0] for tr in first[-1]] == [1, 2]


def _point_cluster(xy: np.ndarray) -> Cluster:
    return Cluster(xy[None], xy, 0.0, 1)
