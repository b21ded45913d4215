"""``mobimanip reproduce tracking``: one trial through the same code path, and the table layouts."""

from __future__ import annotations

import pytest

from mobimanip.training.reproduce_tracking import (
    PAPER_TABLE3,
    plot_sweep,
    plot_table3,
    reproduce_tracking,
    sweep_markdown,
    table3_markdown,
    velocity_sweep,
    wilson_interval,
)


def test_one_trial_of_the_sweep_writes_tables_and_plot(tmp_path) -> None:
    rows = velocity_sweep(1, 1, speeds=(0.0,), names=("ibvs",), progress=False)
    assert len(rows) == 1 and rows[0]["trials"] == 1 and 0.0 <= rows[0]["success_rate"] <= 1.0
    assert rows[0]["mean_tracking_error_m"] > 0.0  # the TCP starts 0.4-0.6 m above the target
    text = sweep_markdown(rows)
    assert "| ibvs | 0.00 |" in text
    assert plot_sweep(rows, tmp_path / "s.png").is_file()


def test_table3_markdown_puts_the_paper_beside_ours(tmp_path) -> None:
    rows = [{"policy": policy, "env_kwargs": {"target": "cube", "lighting": light, "detector": "learned"},
             "success_rate": rate, "trials": 20}
            for policy in ("ibvs", "ibvs-predictive")
            for light, rate in (("high", 1.0), ("normal", 0.5), ("dark", 0.25))]
    text = table3_markdown(rows)
    # 20/20, 10/20, 5/20 with their Wilson intervals, one table per policy
    assert "| cube | 1.00 [0.84, 1.00] | 0.50 [0.30, 0.70] | 0.25 [0.11, 0.47] | 0.85 / 0.90 / 0.75 |" in text
    assert "ibvs (detector: learned):" in text and "ibvs-predictive (detector: learned):" in text
    # 35 of 60 pooled; the paper's cube row averages (0.85 + 0.90 + 0.75) / 3
    assert ("Pooled over its 3 cells: 0.58 [0.46, 0.70] (35 of 60); "
            "the paper's IBVS over the same objects: 0.83.") in text
    assert plot_table3(rows, tmp_path / "t.png").stat().st_size > 1000
    assert set(PAPER_TABLE3) == {"yida_bottle", "yellow_glue", "tennis_ball", "cube", "water_bottle", "stick",
                                 "paper_cup"}


def test_unknown_parts_are_named(tmp_path) -> None:
    with pytest.raises(ValueError, match="parts"):
        reproduce_tracking(1, 0, tmp_path, parts=("sweep", "fig12"), progress=False)


def test_wilson_interval_matches_the_closed_form_and_stays_in_0_1() -> None:
    low, high = wilson_interval(38, 40)  # 0.95: the textbook interval is [0.835, 0.986]
    assert low == pytest.approx(0.8350, abs=5e-4) and high == pytest.approx(0.9862, abs=5e-4)
    assert wilson_interval(0, 40)[0] == 0.0 and wilson_interval(40, 40)[1] == 1.0
    assert wilson_interval(40, 40)[0] == pytest.approx(0.9124, abs=5e-4)
    with pytest.raises(ValueError, match="41 of 40"):
        wilson_interval(41, 40)


def _fake_row(policy_name, env_kwargs, trials, seed, bar=None, env_id="mobimanip/TrackGrasp-v0"):
    return {"policy": policy_name, "env_id": env_id, "env_kwargs": env_kwargs, "trials": trials, "success_rate": 0.5,
            "mean_tracking_error_px": 3.0, "mean_tracking_error_m": 0.01, "mean_time_s": 4.0, "episodes": []}


def test_sweep_plot_legend_stays_off_the_curves_and_counts_trials_right() -> None:
    import matplotlib.pyplot as plt

    from mobimanip.training.reproduce_tracking import sweep_figure

    rows = [{**_fake_row(name, {"object_speed": v}, 1, 0), "success_rate": rate}
            for name, rate in (("ibvs", 1.0), ("ibvs-predictive", 0.0)) for v in (0.0, 0.1, 0.3)]
    fig = sweep_figure(rows)
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    (legend,) = fig.legends
    box = legend.get_window_extent(renderer)
    for ax in fig.axes:
        assert not box.overlaps(ax.get_window_extent(renderer))
    assert "(1 trial per point)" in fig._suptitle.get_text()
    plt.close(fig)
    rows[0]["trials"] = 40
    fig = sweep_figure([{**r, "trials": 40} for r in rows])
    assert "(40 trials per point)" in fig._suptitle.get_text()
    plt.close(fig)


def test_mean_time_uses_the_envs_own_control_rate() -> None:
    from mobimanip.training.reproduce_tracking import run_trials

    row = run_trials("ibvs", {"control_hz": 40.0, "object_speed": 0.0}, 1, 100)
    episode = row["episodes"][0]
    assert row["mean_time_s"] == pytest.approx(episode["length"] / 40.0)
    assert row["mean_time_s"] == pytest.approx(episode["time"], abs=0.03)


def test_ctrl_c_keeps_the_finished_rows(tmp_path, monkeypatch) -> None:
    import json

    from mobimanip.training import reproduce_tracking as rt
    from mobimanip.training.results import Interrupted

    calls = {"n": 0}

    def interrupted_on_the_third(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return _fake_row(*args, **kwargs)

    monkeypatch.setattr(rt, "run_trials", interrupted_on_the_third)
    with pytest.raises(Interrupted, match="sweep 2 rows"):
        rt.reproduce_tracking(1, 0, tmp_path, parts=("sweep",), progress=False)
    rows = json.loads((tmp_path / "velocity_sweep.json").read_text())
    assert [r["env_kwargs"]["object_speed"] for r in rows] == [0.0, 0.05]
    assert (tmp_path / "velocity_sweep.md").read_text().count("| ibvs |") == 2
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["complete"] is False and len(summary["sweep"]) == 2
    assert len(summary["commit"]) == 40 or summary["commit"] == "unknown"  # which code made them
    assert "uncommitted_changes" in summary


def test_the_sweep_runs_in_the_papers_world_and_says_so(tmp_path) -> None:
    rows = velocity_sweep(1, 1, speeds=(0.0,), names=("ibvs-predictive",), progress=False,
                          env_id="mobimanip/TrackGrasp-v1")
    assert rows[0]["env_id"] == "mobimanip/TrackGrasp-v1"
    assert rows[0]["episodes"][0]["length"] > 0
    with pytest.raises(ValueError, match="env_id"):
        reproduce_tracking(1, 0, tmp_path, parts=("sweep",), progress=False, env_id="mobimanip/Approach-v1")
