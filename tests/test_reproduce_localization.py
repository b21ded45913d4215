"""``mobimanip reproduce localization``: Ctrl-C keeps what was finished."""

from __future__ import annotations

import json

import pytest

from mobimanip.training import reproduce_localization as rl
from mobimanip.training.results import Interrupted


def test_ctrl_c_keeps_the_finished_methods_and_runs(tmp_path, monkeypatch) -> None:
    calls = {"n": 0}

    def fake_trace(method, seed, env_kwargs=None):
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
