"""The results file: its summary statistics (Wilson and bootstrap intervals), the printed summary, safe writes."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy import stats

from mobimanip.training import reproduce_tracking, results
from mobimanip.training.evaluate import format_summary, seed_ranges
from mobimanip.training.results import bootstrap_ci, results_document, summarize, wilson_interval, write_json_atomic


def _episodes(errors_m: list[float], headings_rad: list[float], successes: list[bool], first_seed: int = 3):
    return [{"seed": first_seed + i, "is_success": s, "return": 1.0 + i, "length": 50 + i, "position_error": e,
             "heading_error": h, "collision": False}
            for i, (e, h, s) in enumerate(zip(errors_m, headings_rad, successes, strict=True))]


def test_summary_has_the_wilson_interval_and_a_seeded_bootstrap_interval_per_metric() -> None:
    rng = np.random.default_rng(1)
    errors = list(rng.gamma(2.0, 0.005, size=30))
    episodes = _episodes(errors, list(rng.uniform(0, 0.02, 30)), [e < 0.011 for e in errors])
    summary = summarize(episodes)
    k = sum(e < 0.011 for e in errors)
    wilson = stats.binomtest(k, 30).proportion_ci(0.95, method="wilson")
    assert summary["success_rate"] == pytest.approx(k / 30)
    assert summary["success_ci"] == pytest.approx([wilson.low, wilson.high])
    assert "seed" not in summary  # the seed numbers are not a metric
    assert "collision" not in summary  # booleans other than success are not averaged
    stats_pe = summary["position_error"]
    low, high = stats_pe["ci"]
    assert stats_pe["mean"] == pytest.approx(np.mean(errors)) and low < stats_pe["mean"] < high
    # The interval of a mean shrinks like 1/sqrt(n): it is a few standard errors wide, not the data's spread.
    sem = np.std(errors, ddof=1) / math.sqrt(30)
    assert 2.5 * sem < high - low < 5.5 * sem
    assert summarize(episodes) == summary  # seeded: the same file every time


def test_bootstrap_interval_is_undefined_for_one_value_and_degenerate_for_equal_values() -> None:
    assert bootstrap_ci([0.3]) is None
    assert bootstrap_ci([0.3, float("nan"), 0.2]) is None
    assert bootstrap_ci([0.25] * 5) == [0.25, 0.25]
    summary = summarize(_episodes([0.01], [0.0], [True]))
    assert summary["position_error"]["ci"] is None and summary["success_ci"][1] == 1.0


def test_wilson_interval_has_one_home_and_it_is_scipy() -> None:
    assert reproduce_tracking.wilson_interval is results.wilson_interval
    for k, n in ((0, 10), (7, 10), (40, 40), (1, 1)):
        ci = stats.binomtest(k, n).proportion_ci(0.95, method="wilson")
        assert wilson_interval(k, n) == pytest.approx((ci.low, ci.high))


def test_results_document_says_whether_every_seed_has_its_episode() -> None:
    episodes = _episodes([0.01, 0.02], [0.0, 0.0], [True, False])
    assert results_document("e", {}, "p", {}, [3, 4], episodes)["complete"] is True
    partial = results_document("e", {}, "p", {}, [3, 4, 5], episodes)
    assert partial["complete"] is False and partial["seeds"] == [3, 4, 5] and len(partial["episodes"]) == 2


def test_printed_summary_shows_the_seed_range_intervals_and_the_criterion_units() -> None:
    episodes = _episodes([0.01, 0.02, 0.015], [math.radians(0.5), math.radians(1.5), math.radians(1.0)],
                         [True, False, False])
    text = format_summary(results_document("mobimanip/Localization-v0", {}, "amcl", {}, [3, 4, 5], episodes))
    assert "seeds 3-5 (3 episodes)" in text
    assert "mean 4" not in text and "seed " not in text.split("\n", 1)[1]  # no averaged seed numbers
    wilson = wilson_interval(1, 3)
    assert f"0.33  95 % CI [{wilson[0]:.2f}, {wilson[1]:.2f}] (Wilson)" in text
    position = next(line for line in text.splitlines() if line.strip().startswith("position_error"))
    heading = next(line for line in text.splitlines() if line.strip().startswith("heading_error"))
    assert position.split()[1] == "1.5" and position.endswith("cm")  # 0.015 m shown in cm
    assert heading.split()[1] == "1" and heading.endswith("deg")  # 1 degree, not 0.01745 rad
    assert "[" in position  # its bootstrap interval


def test_seed_ranges() -> None:
    assert seed_ranges([0, 1, 2, 5, 7, 8]) == "0-2, 5, 7-8"
    assert seed_ranges([4]) == "4"


def test_atomic_write_replaces_the_file_and_leaves_no_temporary(tmp_path) -> None:
    path = tmp_path / "sub" / "r.json"
    write_json_atomic({"a": 1}, path)
    write_json_atomic({"a": 2}, path)
    assert json.loads(path.read_text()) == {"a": 2}
    assert [p.name for p in path.parent.iterdir()] == ["r.json"]
    with pytest.raises(TypeError):
        write_json_atomic({"a": object()}, path)  # fails while writing the temporary: the old file stays
    assert json.loads(path.read_text()) == {"a": 2} and [p.name for p in path.parent.iterdir()] == ["r.json"]


def test_uncommitted_changes_sees_edits_to_tracked_files_only(tmp_path) -> None:
    import subprocess

    from mobimanip.training.results import uncommitted_changes

    assert uncommitted_changes(tmp_path) is None  # not a checkout
    git = ["git", "-C", str(tmp_path), "-c", "user.name=t", "-c", "user.email=t@t"]
    subprocess.run([*git, "init", "-q"], check=True)
    (tmp_path / "a.py").write_text("x = 1\n")
    subprocess.run([*git, "add", "a.py"], check=True)
    subprocess.run([*git, "commit", "-qm", "a"], check=True)
    assert uncommitted_changes(tmp_path) is False
    (tmp_path / "notes.txt").write_text("untracked\n")  # a run's output folder, say: not the code
    assert uncommitted_changes(tmp_path) is False
    (tmp_path / "a.py").write_text("x = 2\n")
    assert uncommitted_changes(tmp_path) is True
