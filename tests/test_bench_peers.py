"""``mobimanip bench --peers``: TrackGrasp-v0, -v1 and panda-gym timed in one run, in simulated seconds per second."""

from __future__ import annotations

import sys

import pytest

from mobimanip.training.bench_peers import bench_peers, format_peers


def test_the_peers_are_compared_in_simulated_seconds_per_second():
    pytest.importorskip("panda_gym")  # installed by the "peers" extra, which .ci/run installs
    report = bench_peers(seconds=1.0, rounds=1)
    envs = report["envs"]
    v0, v1 = envs["mobimanip/TrackGrasp-v0 obs_mode=state"], envs["mobimanip/TrackGrasp-v1 obs_mode=state"]
    peer = envs["panda-gym PandaPickAndPlace-v3"]
    for ours in (v0, v1):
        assert (ours["step_s"], ours["substeps_per_step"]) == (pytest.approx(0.05), 12)
    assert (peer["step_s"], peer["substeps_per_step"]) == (pytest.approx(0.04), 20)
    for row in (v0, v1, peer):
        assert row["steps_per_s"] > 5  # a step takes milliseconds, not seconds
        assert row["sim_seconds_per_s"] == pytest.approx(row["steps_per_s"] * row["step_s"])
    ratios = report["ratios"]
    assert ratios["mobimanip/TrackGrasp-v1 obs_mode=state"] == pytest.approx(
        v1["sim_seconds_per_s"] / peer["sim_seconds_per_s"])
    assert report["best"] == max(ratios.values())
    assert set(report["substep_us"]) == {"v0 desk scene", "v1 desk scene", "v0 without idle objects",
                                         "panda-gym PandaPickAndPlace-v3"}
    text = format_peers(report)
    assert "TrackGrasp-v1 obs_mode=state / panda-gym" in text and "target >= 0.8" in text


def test_without_panda_gym_the_bench_says_how_to_install_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "panda_gym", None)  # import panda_gym now raises ImportError
    with pytest.raises(ValueError, match=r"pip install \"mobimanip\[peers\]\""):
        bench_peers(seconds=1.0)
