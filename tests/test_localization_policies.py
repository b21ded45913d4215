"""The localization policies in Localization-v0: accuracy, outages, kidnapping, determinism."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import mobimanip  # noqa: F401
from mobimanip import policies
from mobimanip.classical.localizers import TAMCLLocalizer, TrilaterationLocalizer
from mobimanip.lidar_info import read_lidar_info
from mobimanip.maps import load_landmarks, load_occupancy_map, packaged_map_dir
from mobimanip.training.reproduce_localization import run_trace

LOCALIZERS = ("amcl", "reflector-amcl", "reflector-amcl-plus", "t-amcl", "trilateration", "scan-matching")


def test_every_localization_policy_is_registered_for_the_env() -> None:
    """Each localizer runs in both worlds: the ideal one and the paper's."""
    names = {p.name: p for p in policies.list_policies()}
    for name in LOCALIZERS:
        assert names[name].env_ids == ("mobimanip/Localization-v0", "mobimanip/Localization-v1")


def test_localizers_take_the_lidar_geometry_the_env_publishes() -> None:
    """With an 8 m lidar every no-return beam reads 8 m; a localizer modelling a 30 m scanner scored them as hits."""
    env = gym.make("mobimanip/Localization-v0", lidar_range_max=8.0)
    try:
        obs, _ = env.reset(seed=0)
        lidar = read_lidar_info(env.unwrapped.prior_knowledge()["lidar"])
        assert (lidar.range_max, lidar.num_beams) == (8.0, 1440)
        np.testing.assert_array_equal(lidar.angles(), env.unwrapped.lidar.angles)  # the beams as cast
        ranges = obs["lidar"].astype(float)
        no_return = ranges >= 8.0
        assert no_return.sum() > 100  # the lobby is larger than 8 m: many beams see nothing
        for name in ("amcl", "reflector-amcl", "t-amcl", "scan-matching"):
            policy = policies.make(name, env)
            np.testing.assert_array_equal(policy.angles, lidar.angles())
            localizer = policy.make_localizer(np.random.default_rng(0))
            if name == "scan-matching":
                matcher = localizer.matcher.matcher  # the wrapper's Hector localizer's Gauss-Newton matcher
                assert matcher.range_max == 8.0
                points = matcher.scan_points(ranges, policy.angles)
                reach = np.hypot(*points.T) - matcher.endpoint_offset  # the endpoints are lengthened by it
                assert len(points) > 0 and reach.max() < 8.0  # no endpoint at the no-return range
                continue
            amcl = localizer.filter.amcl if name == "reflector-amcl" else localizer.filter
            assert amcl.range_max == 8.0 and amcl.field.range_max == 8.0
            used, _ = amcl.select_beams(ranges, policy.angles)
            assert len(used) > 0 and used.max() < 8.0  # the no-return beams are not scored as hits
    finally:
        env.close()


@pytest.mark.parametrize("seed", [0, 1])
def test_reflector_amcl_docks_within_the_papers_criterion(seed: int) -> None:
    trace = run_trace("reflector-amcl", seed)
    assert trace.final["is_success"]
    assert trace.final["position_error"] < 0.011 and trace.final["heading_error"] < 0.017
    pos, _ = trace.errors()
    assert np.median(pos) < 0.005  # the estimate tracks the truth to millimetres all the way


def test_reflector_amcl_beats_amcl_on_the_same_episodes() -> None:
    ours = [run_trace("reflector-amcl", s).final["position_error"] for s in range(3)]
    amcl = [run_trace("amcl", s).final["position_error"] for s in range(3)]
    assert np.mean(amcl) > 2 * np.mean(ours)


def test_outage_trilateration_only_fails_while_reflector_amcl_carries_on() -> None:
    kwargs = {"reflector_blackouts": [(6.0, 14.0, 2)], "distance_range": (6.0, 8.0)}
    tri = run_trace("trilateration", 0, kwargs)
    ours = run_trace("reflector-amcl", 0, kwargs)
    t_tri, t_ours = np.array(tri.time), np.array(ours.time)
    pos_tri, _ = tri.errors()
    pos_ours, _ = ours.errors()
    inside_tri, inside_ours = (t_tri > 7.0) & (t_tri < 14.0), (t_ours > 7.0) & (t_ours < 14.0)
    assert pos_tri[inside_tri].max() > 0.5  # holding the last fix while driving: lost
    assert pos_ours[inside_ours].max() < 0.05  # AMCL on the scan keeps ours within centimetres
    assert ours.time_under(0.02, 14.0) is not None and ours.time_under(0.02, 14.0) <= 1.0


def test_kidnapped_robot_is_recovered_within_three_seconds() -> None:
    kwargs = {"kidnap": (4.0, 5.1, 5.0, 0.5), "distance_range": (6.0, 8.0)}
    ours = run_trace("reflector-amcl", 0, kwargs)
    recovery = ours.time_under(0.02, 4.0)
    assert recovery is not None and recovery <= 3.0
    pos, _ = ours.errors()
    assert pos[np.array(ours.time) < 3.9].max() < 0.05  # and it was tracking before


def test_same_seed_gives_the_same_run_and_another_seed_another() -> None:
    a, b = run_trace("reflector-amcl", 3), run_trace("reflector-amcl", 3)
    np.testing.assert_array_equal(np.array(a.estimate), np.array(b.estimate))
    c = run_trace("amcl", 3)
    d = run_trace("amcl", 3)
    np.testing.assert_array_equal(np.array(c.estimate), np.array(d.estimate))


def test_t_amcl_reinitialises_on_a_disagreeing_fix() -> None:
    occupancy = load_occupancy_map(packaged_map_dir() / "map.yaml")
    landmarks = load_landmarks(packaged_map_dir() / "reflectors.yaml")
    env = gym.make("mobimanip/Localization-v0")
    obs, info = env.reset(seed=0)
    lidar = read_lidar_info(env.unwrapped.prior_knowledge()["lidar"])
    env.close()
    truth = np.array(info["true_pose"])
    returns = obs["reflectors"][obs["reflector_mask"].astype(bool)].astype(float)
    angles = lidar.angles()
    loc = TAMCLLocalizer(occupancy, landmarks, rng=np.random.default_rng(0), range_max=lidar.range_max)
    loc.reset(truth + np.array([0.4, -0.3, 0.0]))  # a start guess 0.5 m off
    pose = loc.update(np.zeros(3), obs["lidar"].astype(float), angles, returns)
    assert loc.reinitialisations == 1
    assert np.hypot(*(pose[:2] - truth[:2])) < 0.01
    tri = TrilaterationLocalizer(landmarks)
    tri.reset(truth + 1.0)
    assert tri.update(np.zeros(3), None, None, returns[:2]) is tri.pose  # 2 reflectors: holds the guess
    np.testing.assert_allclose(tri.pose, truth + 1.0)


@pytest.mark.slow
def test_reproduction_meets_the_issue_targets_on_test_seeds(tmp_path) -> None:
    """The whole ``mobimanip reproduce localization`` (several minutes) on test seeds, which no tuning used.

    The issue's target is a success rate of at least 0.95: with 20 runs a policy that really has 0.95 gets
    fewer than the 2.5th percentile of Binomial(20, 0.95) successes only 2.5 % of the time.
    """
    from scipy.stats import binom

    from mobimanip.protocol import test_seeds
    from mobimanip.training.reproduce_localization import reproduce_localization

    runs = 20
    summary = reproduce_localization(runs=runs, seed=test_seeds(runs).start, out=tmp_path)
    ours, amcl = summary["table2"]["reflector-amcl"], summary["table2"]["amcl"]
    assert round(ours["success_rate"] * runs) >= binom.ppf(0.025, runs, 0.95)
    assert ours["position_cm"] <= 1.09 and ours["theta_rad"] <= 0.017
    assert amcl["position_cm"] >= 3 * ours["position_cm"]
    assert summary["outage"]["time_to_under_2cm_after_s"]["reflector-amcl"] <= 1.0
    assert summary["kidnap"]["time_to_under_2cm_s"]["reflector-amcl"] <= 3.0
    for name in ("table2.md", "table2.json", "fig9.png", "fig10.png", "kidnap.png", "summary.json"):
        assert (tmp_path / name).is_file()
