"""Building the map: the grid mapper, Hector SLAM, the reflector survey, the rigid fit and the mapping run."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from test_scan_matching import ANGLES, ray_cast

from mobimanip.classical.mapping import HectorSLAM, OccupancyGridMapper, ReflectorSurvey
from mobimanip.geometry import compose, fit_rigid, inverse, wrap_angle
from mobimanip.maps.io import FREE, OCCUPIED, UNKNOWN, OccupancyMap, load_landmarks, load_occupancy_map
from mobimanip.training.mapping import MappingSettings, mapping_run, tour_points


def room(size: float = 6.0, resolution: float = 0.05) -> OccupancyMap:
    """A square room, ``size`` m inside, walls one cell thick, a pillar off centre (so scans are not symmetric)."""
    n = round(size / resolution) + 2
    grid = np.full((n, n), FREE, np.int8)
    grid[[0, -1], :] = OCCUPIED
    grid[:, [0, -1]] = OCCUPIED
    grid[20:30, 70:76] = OCCUPIED
    return OccupancyMap(grid, resolution, (-resolution, -resolution, 0.0))


def test_a_scan_marks_what_it_swept_free_and_where_it_ended_occupied():
    truth = room()
    pose = np.array([3.0, 3.0, 0.4])
    mapper = OccupancyGridMapper((-1.0, -1.0), (7.0, 7.0), 0.05)
    mapper.integrate(pose, ray_cast(truth, pose, ANGLES), ANGLES)
    built = mapper.occupancy_map()
    xy = np.array([[3.0, 3.0], [1.0, 5.0], [5.5, 1.0], [-0.5, 3.0], [6.7, 6.7]])
    cells = built.world_to_cell(xy)
    assert [int(built.grid[r, c]) for r, c in cells] == [FREE, FREE, FREE, UNKNOWN, UNKNOWN]
    # the walls' inner faces are occupied where the beams ended: the west wall at x = -0.025
    r, c = built.world_to_cell(np.array([[-0.02, 3.0]]))[0]
    assert built.grid[r, c] == OCCUPIED
    # behind the pillar (seen from the pose), nothing is known
    r, c = built.world_to_cell(np.array([[3.87, 0.4]]))[0]
    assert built.grid[r, c] == UNKNOWN


def test_slam_keeps_the_pose_that_drifting_odometry_loses():
    """Laps around the room with odometry that over-counts distance by 2 % and turns by 5 %: dead reckoning ends
    0.2 m and more off, SLAM within a few centimetres of the truth all the way, on a map it built itself."""
    truth_map = room()
    mapper = OccupancyGridMapper((-1.0, -1.0), (7.0, 7.0), 0.05)
    start = np.array([1.0, 1.0, 0.0])
    slam = HectorSLAM(mapper, start)
    truth, odometry = start.copy(), np.zeros(3)
    worst = worst_heading = 0.0
    for step in range(160):
        estimate = slam.update(odometry, ray_cast(truth_map, truth, ANGLES), ANGLES)  # the scan where it stands
        worst = max(worst, float(np.hypot(*(estimate[:2] - truth[:2]))))
        worst_heading = max(worst_heading, abs(float(wrap_angle(estimate[2] - truth[2]))))
        turning = step % 40 >= 30  # 30 steps straight (1.1 m), then a quarter turn in 10
        move = np.array([0.3 * 0.125, 0.0, math.pi / 20 if turning else 0.0])
        truth = compose(truth, move)
        odometry = compose(odometry, move * np.array([1.02, 1.0, 1.05]))
    dead_reckoned = compose(start, odometry)
    assert np.hypot(*(dead_reckoned[:2] - truth[:2])) > 0.2
    assert worst < 0.05 and worst_heading < 0.02  # (measured: 3.4 cm and under 0.02 rad)


def test_survey_averages_each_posts_returns_and_refuses_a_post_it_never_saw():
    rng = np.random.default_rng(0)
    posts = np.array([[2.0, 1.0], [4.0, 5.0], [1.0, 4.0]])
    survey = ReflectorSurvey()
    for _ in range(200):
        pose = np.r_[rng.uniform(1.5, 3.5, 2), rng.uniform(-np.pi, np.pi)]
        local = np.array([compose(inverse(pose), np.r_[p, 0.0])[:2] for p in posts])
        ranges = np.hypot(*local.T) + rng.normal(0, 0.004, 3)
        bearings = np.arctan2(local[:, 1], local[:, 0]) + rng.normal(0, math.radians(0.1), 3)
        survey.add(pose, ranges, bearings)
    positions, counts = survey.candidates()
    assert len(positions) == 3 and counts.sum() == 600
    landmarks = survey.landmarks(posts + 0.05, radius=0.04)  # the operator marks them roughly
    np.testing.assert_allclose(landmarks.positions, posts, atol=0.003)
    with pytest.raises(ValueError, match="did not see it"):
        survey.landmarks(np.array([[8.0, 8.0]]), radius=0.04)


def test_fit_rigid_recovers_a_rigid_motion():
    rng = np.random.default_rng(1)
    points = rng.uniform(-5, 5, (20, 2))
    motion = np.array([0.3, -1.2, 0.7])
    moved = np.array([compose(motion, np.r_[p, 0.0])[:2] for p in points])
    np.testing.assert_allclose(fit_rigid(points, moved), motion, atol=1e-12)
    with pytest.raises(ValueError, match="two or more"):
        fit_rigid(points[:1], moved[:1])


def test_tour_keeps_its_clearance_and_starts_nearest():
    def clearance(points: np.ndarray) -> np.ndarray:  # a 10 x 4 m room
        return np.minimum.reduce([points[:, 0], 10 - points[:, 0], points[:, 1], 4 - points[:, 1]])

    tour = tour_points(clearance, np.zeros(2), np.array([10.0, 4.0]), np.array([9.0, 1.0]), 1.0, 0.6)
    assert len(tour) == 8 * 2 and clearance(tour).min() >= 0.6  # of the 10 x 4 grid points, those 0.6 m in
    assert np.hypot(*(tour[0] - [9.0, 1.0])) <= math.hypot(0.5, 0.5) + 1e-9


V1_SENSORS = {"reflector_model": "beams", "reflector_spurious": True, "lidar_motion_distortion": True,
              "base_model": "wheels", "odometry_rate": 50.0, "settle_steps": 100_000, "start": (2.0, 5.0, 0.0)}


def test_a_short_mapping_run_writes_the_robots_files(tmp_path):
    record = mapping_run("mobimanip/Localization-v0", V1_SENSORS, 0, tmp_path, MappingSettings(max_steps=300))
    assert record["scans"] == 300
    built = load_occupancy_map(tmp_path / "map.yaml")
    assert built.resolution == 0.05 and (built.grid == OCCUPIED).sum() > 100
    landmarks = load_landmarks(tmp_path / "reflectors.yaml")
    assert len(landmarks.ids) == 9
    assert json.loads((tmp_path / "mapping.json").read_text())["seed"] == 0


@pytest.mark.slow
def test_the_survey_error_follows_from_the_mapping_runs_own_error(tmp_path):
    """The whole tour of the lobby (about 2000 scans): SLAM stays within centimetres, and once the map's rigid offset
    from the world is taken out, each marked post is as far off as the run's pose errors make it: a centimetre,
    not the survey's raw offset."""
    record = mapping_run("mobimanip/Localization-v0", V1_SENSORS, 0, tmp_path)
    assert record["pose_error_m"]["max"] < 0.2
    assert record["survey_error_aligned_m"]["mean"] < record["pose_error_m"]["mean"]
    assert 0.002 < record["survey_error_aligned_m"]["mean"] < 0.03


@pytest.mark.slow
def test_the_shipped_built_map_is_what_mobimanip_map_builds(tmp_path):
    """The lobby's built map in the package (mapping seed 0) is exactly what the mapping run makes today: a change to
    the run, its sensors or SLAM must rebuild it (``mobimanip map``) and bump ``MAPPING_VERSION``."""
    from mobimanip.maps import packaged_map_dir
    from mobimanip.training.mapping import build_map

    directory, _ = build_map(None, 0, tmp_path)
    shipped = packaged_map_dir("paper_lobby") / "built_seed0"
    for name in ("map.pgm", "map.yaml", "reflectors.yaml", "mapping.json"):
        assert (directory / name).read_bytes() == (shipped / name).read_bytes(), name
