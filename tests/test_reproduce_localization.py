"""``mobimanip reproduce localization``: Ctrl-C keeps what was finished."""

from __future__ import annotations

import json
import math

import pytest

from mobimanip.training import reproduce_localization as rl
from mobimanip.training.results import Interrupted


def test_ctrl_c_keeps_the_finished_methods_and_runs(tmp_path, monkeypatch) -> None:
    calls = {"n": 0}

    def fake_trace(method, seed, env_kwargs=None, env_id=rl.ENV_ID):
        calls["n"] += 1
        if calls["n"] == 5:  # the second run of the second method
            raise KeyboardInterrupt
        trace = rl.Trace(method, seed)
        trace.final = {"is_success": True, "position_error": 0.01, "heading_error": 0.001, "x_error": 0.006,
                       "y_error": 0.008, "time": 10.0, "collision": False, "truncated": False}
        return trace

    monkeypatch.setattr(rl, "run_trace", fake_trace)
    with pytest.raises(Interrupted, match="parts done: none"):
        rl.reproduce_localization(runs=3, seed=0, out=tmp_path, methods=("amcl", "reflector-amcl"))
    rows = json.loads((tmp_path / "table2.json").read_text())
    assert len(rows["amcl"]["runs"]) == 3 and "complete" not in rows["amcl"]
    assert len(rows["reflector-amcl"]["runs"]) == 1 and rows["reflector-amcl"]["complete"] is False
    assert "| Ours |" in (tmp_path / "table2.md").read_text()
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["complete"] is False and summary["parts_done"] == []


def test_outages_are_the_stretches_with_too_few_reflectors() -> None:
    trace = rl.Trace("x", 0)
    trace.time = [0.125 * k for k in range(20)]
    trace.visible = [5] * 4 + [2] * 6 + [4] * 3 + [1] * 2 + [3] * 5  # 0.75 s out, then 0.25 s (too short)
    assert rl.outages(trace) == [(0.5, 1.25)]
    assert rl.outages(trace, at_least=0.2) == [(0.5, 1.25), (1.625, 1.875)]


def test_in_the_papers_world_a_trace_measures_the_estimate_in_the_built_maps_frame() -> None:
    """On a built map the estimate lives in the map's frame, which is off the world's by centimetres: the trace
    compares it with the truth carried into that frame, not with the world pose."""
    import gymnasium as gym
    import numpy as np

    from mobimanip.geometry import compose

    trace = rl.run_trace("dead-reckoning", 1, env_id="mobimanip/Localization-v1")
    env = gym.make("mobimanip/Localization-v1")
    world_to_map = env.unwrapped.world_to_map
    env.close()
    assert len(trace.true_pose_map) == len(trace.true_pose) > 10
    for world, in_map in zip(trace.true_pose, trace.true_pose_map, strict=True):
        np.testing.assert_allclose(in_map, compose(world_to_map, np.asarray(world)), atol=1e-12)
    assert np.hypot(*world_to_map[:2]) > 0.01  # the frames differ, so the choice matters


def test_table2_counts_collisions_apart_and_as_failures() -> None:
    from mobimanip.training.reproduce_localization import table2_markdown, table2_row

    def final(error: float, collision: bool) -> dict:
        return {"is_success": error < 0.011 and not collision, "position_error": error, "heading_error": 0.01,
                "x_error": error, "y_error": 0.0, "time": 10.0, "collision": collision, "truncated": False}

    row = table2_row([final(0.005, False), final(0.009, False), final(3.0, True), final(0.002, True)])
    assert row["collisions"] == 2
    assert row["position_cm"] == pytest.approx(0.7)  # the two runs without a collision
    assert row["success_rate"] == 0.5  # a collision fails, however close it stood
    assert "| 0.50 | 2 of 4 |" in table2_markdown({"amcl": row})
    everyone_collided = table2_row([final(0.5, True)])
    assert math.isnan(everyone_collided["position_cm"]) and everyone_collided["success_rate"] == 0.0
