"""``mobimanip sweep``: the grid of a sweep file, trials that resume and reuse, here and on a local Ray instance."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from mobimanip.training.sweep import learned_rows, load_sweep, run_sweep, run_trial


def _sweep(tmp_path: Path, **extra: object) -> Path:
    config = tmp_path / "tiny.yml"
    config.write_text(yaml.safe_dump({"mobimanip/TrackGrasp-v0": {"state": {
        "env_kwargs": {"obs_mode": "state", "max_episode_steps": 30}, "policy": "MultiInputPolicy",
        "learning_starts": 20, "buffer_size": 500, "batch_size": 16, "eval_freq": 0,
        "policy_kwargs": {"net_arch": [16]}}}}))
    path = tmp_path / "sweep.yml"
    path.write_text(yaml.safe_dump({"out": str(tmp_path / "runs"), "results": str(tmp_path / "results"),
                                    "envs": [{"env": "mobimanip/TrackGrasp-v0", "variant": "state"}], "algos": ["sac"],
                                    "seeds": [0, 1], "timesteps": 40, "episodes": 1, "config": str(config),
                                    **extra}))
    return path


def test_the_grid_and_its_leaderboard_layout(tmp_path) -> None:
    trials = load_sweep(_sweep(tmp_path, algos=["sac", "td3"]))
    assert [(t.algo, t.seed) for t in trials] == [("sac", 0), ("sac", 1), ("td3", 0), ("td3", 1)]
    assert trials[0].run_dir.endswith("runs/TrackGrasp-v0-state/sac/seed0")
    assert trials[0].results_file.endswith("results/TrackGrasp-v0/sac-state/seed0.json")
    assert learned_rows(trials) == {"sac-state": [trials[0].run_dir, trials[1].run_dir],
                                    "td3-state": [trials[2].run_dir, trials[3].run_dir]}
    bad = tmp_path / "bad.yml"
    bad.write_text(yaml.safe_dump({"envs": ["mobimanip/TrackGrasp-v0"], "algos": ["sac"], "seeds": [0],
                                   "epochs": 3}))
    with pytest.raises(ValueError, match="unknown key 'epochs'"):
        load_sweep(bad)
    bad.write_text(yaml.safe_dump({"envs": ["mobimanip/Nope-v0"], "algos": ["sac"], "seeds": [0]}))
    with pytest.raises(ValueError, match="unknown env id"):
        load_sweep(bad)


def test_a_trial_trains_evaluates_and_then_reuses_both(tmp_path) -> None:
    trial = load_sweep(_sweep(tmp_path))[0]
    first = run_trial(trial)
    doc = json.loads(Path(trial.results_file).read_text())
    assert first["timesteps"] == 40 and doc["seeds"] == [100] and doc["complete"]
    stamp = Path(trial.results_file).stat().st_mtime_ns, (Path(trial.run_dir) / "model.zip").stat().st_mtime_ns
    assert run_trial(trial) == first  # finished: neither trained nor evaluated again
    assert (Path(trial.results_file).stat().st_mtime_ns, (Path(trial.run_dir) / "model.zip").stat().st_mtime_ns) \
        == stamp


def test_the_sweep_runs_on_a_local_ray_instance(tmp_path) -> None:
    pytest.importorskip("ray.tune")
    rows = run_sweep(_sweep(tmp_path), ray="local", num_cpus=2)
    assert sorted((r["row"], r["seed"]) for r in rows) == [("sac-state", 0), ("sac-state", 1)]
    for r in rows:
        assert Path(r["results_file"]).is_file() and r["timesteps"] == 40
