"""``mobimanip reproduce approach``: its table and the paired comparison of prediction on and off."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from mobimanip.training.reproduce_approach import (
    CLOSE_PASS,
    prediction_effect,
    prediction_markdown,
    reproduce_approach,
    table_row,
)


def episode(seed: int, success: bool = True, collision: str = "none", distance: float = 0.3,
            time_to_goal: float = 40.0) -> dict:
    return {"seed": seed, "is_success": success, "collision": collision, "min_person_distance": distance,
            "time_to_goal": time_to_goal, "spl": 0.9 if success else 0.0, "path_length": 11.0,
            "shortest_path_length": 10.0, "truncated": False}


def test_table_row_counts_collisions_and_close_passes() -> None:
    episodes = [episode(0), episode(1, False, "person", 0.0), episode(2, False, "static"),
                episode(3, distance=CLOSE_PASS / 2)]
    row = table_row("navigator", episodes)
    assert row["success"] == 0.5
    assert (row["static_collisions"], row["person_collisions"], row["close_passes"]) == (1, 1, 2)
    assert row["success_ci"][0] < 0.5 < row["success_ci"][1]


def test_prediction_effect_pairs_by_seed() -> None:
    rng = np.random.default_rng(0)
    far = rng.uniform(0.2, 0.6, 60)
    static = [episode(s, distance=float(d)) for s, d in enumerate(far)]
    # Prediction keeps 0.1 m more from everyone, and turns 12 close passes into wide ones; the same successes.
    close = set(range(12))
    static = [episode(s, distance=0.02) if s in close else e for s, e in enumerate(static)]
    predicted = [episode(s, distance=e["min_person_distance"] + 0.1, time_to_goal=42.0)
                 for s, e in reversed(list(enumerate(static)))]  # any order: paired by seed
    report = prediction_effect(predicted, static)
    assert report["episodes"] == 60
    assert report["success"] == {"predicted": 60, "static": 60, "only_predicted": 0, "only_static": 0,
                                 "mcnemar_p": 1.0}
    passes = report["close_pass"]
    assert (passes["predicted"], passes["static"], passes["only_static"]) == (0, 12, 12)
    assert passes["mcnemar_p"] == pytest.approx(2 * 0.5**12)
    d = report["min_person_distance"]
    assert d["mean_difference"] == pytest.approx(0.1)
    assert d["mean_difference_ci"][0] == pytest.approx(0.1) and d["mean_difference_ci"][1] == pytest.approx(0.1)
    assert d["percentile_difference"] == pytest.approx(0.1)
    assert report["time_to_goal"]["mean"] == [42.0, 40.0]
    text = prediction_markdown(report)
    assert "| success | 60 | 60 | 0 / 0 |" in text and f"passes < {CLOSE_PASS:g} m | 0 | 12 | 0 / 12" in text


def test_prediction_effect_interval_straddles_zero_without_an_effect() -> None:
    rng = np.random.default_rng(1)
    static = [episode(s, distance=float(d)) for s, d in enumerate(rng.uniform(0.0, 0.6, 80))]
    predicted = [episode(s, distance=float(d)) for s, d in enumerate(rng.uniform(0.0, 0.6, 80))]
    d = prediction_effect(predicted, static)["min_person_distance"]
    assert d["mean_difference_ci"][0] < 0.0 < d["mean_difference_ci"][1]
    assert d["percentile_difference_ci"][0] < 0.0 < d["percentile_difference_ci"][1]


def test_prediction_effect_refuses_different_seeds() -> None:
    with pytest.raises(ValueError, match="same seeds"):
        prediction_effect([episode(0), episode(1)], [episode(0), episode(2)])
    with pytest.raises(ValueError, match="same seeds"):
        prediction_effect([], [])


@pytest.mark.slow
def test_reproduce_approach_writes_the_table_and_the_comparison(tmp_path) -> None:
    text = reproduce_approach(episodes=2, seed=100, out=tmp_path, names=("navigator", "navigator-static"),
                              path_seeds=1, progress=False)
    assert "navigator (people predicted)" in text and "Prediction on against off" in text
    assert (tmp_path / "approach.md").read_text() == text
    assert (tmp_path / "approach_paths.png").stat().st_size > 0
    on, off = (json.loads((tmp_path / f"{name}.json").read_text())["episodes"]
               for name in ("navigator", "navigator-static"))
    assert math.isfinite(prediction_effect(on, off)["min_person_distance"]["mean_difference"])
