"""``mobimanip leaderboard``: rebuilt exactly from results files, outside files checked before they are added, learned
rows aggregated across training seeds with rliable, and a real (tiny) evaluation of every row of one stage."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mobimanip.training.leaderboard import (
    STAGES,
    add_results,
    board_seeds,
    build_leaderboard,
    check_results,
    classical_rows,
    iqm_interval,
    learned_row,
)

ENV_ID = "mobimanip/TrackGrasp-v0"
COMMIT = "0123456789abcdef0123456789abcdef01234567"


def _doc(policy: str, successes: list[bool], env_id: str = ENV_ID, seeds: list[int] | None = None) -> dict:
    seeds = board_seeds(len(successes)) if seeds is None else seeds
    episodes = [{"seed": s, "is_success": ok, "tracking_error_px": 10.0 + i, "time": 5.0 + i, "return": 1.0}
                for i, (s, ok) in enumerate(zip(seeds, successes, strict=True))]
    return {"env_id": env_id, "env_kwargs": {}, "policy": policy, "policy_kwargs": {}, "seeds": seeds,
            "episodes": episodes, "summary": {}, "complete": True, "version": "0.1.0", "commit": COMMIT}


def _fixture(results: Path) -> None:
    folder = results / "TrackGrasp-v0"
    folder.mkdir(parents=True)
    for policy, wins in (("ibvs", [True, True, False]), ("ibvs-predictive", [True, True, True]),
                         ("random", [False, False, False])):
        doc = _doc(policy, wins)
        if policy.startswith("ibvs"):
            doc["env_kwargs"] = {"obs_mode": "detection"}  # as eval applies the policy's required env kwargs
        (folder / f"{policy}.json").write_text(json.dumps(doc))


def test_the_board_is_rebuilt_exactly_from_the_results_files(tmp_path) -> None:
    _fixture(tmp_path / "results")
    first = build_leaderboard(tmp_path / "a", tmp_path / "results", episodes=3, env_ids=[ENV_ID], run=False)
    second = build_leaderboard(tmp_path / "b", tmp_path / "results", episodes=3, env_ids=[ENV_ID], run=False)
    assert first == second == (tmp_path / "a" / "LEADERBOARD.md").read_text()
    rows = [line for line in first.splitlines() if line.startswith("| `")]
    assert [r.split("|")[1].strip() for r in rows] == ["`ibvs-predictive`", "`ibvs`", "`random`"]  # best first
    # 2 of 3: the Wilson interval [0.21, 0.94]; the mean time of 5, 6 and 7 s; seen through the detection.
    assert "| `ibvs` | classical | detection | 0.67 [0.21, 0.94] | 6.00 [5.00, 7.00] |" in first
    assert "| `random` | random | state | 0.00" in first  # the env's default observation
    assert "test seeds 100-102" in first
    assert (tmp_path / "a" / "docs" / "leaderboard" / "TrackGrasp-v0.png").is_file()


def test_a_results_file_is_refused_for_another_version_seed_list_or_episode_count(tmp_path) -> None:
    check_results(_doc("mine", [True] * 3), ENV_ID, 3)
    cases = {
        "version v1, the board has v0": _doc("mine", [True] * 4, env_id="mobimanip/TrackGrasp-v1"),
        "not the board's test seeds": _doc("mine", [True] * 4, seeds=[0, 1, 2, 3]),
        "3 episodes on 3 seeds; the board needs 4": _doc("mine", [True] * 3),
        "incomplete": {**_doc("mine", [True] * 4), "complete": False},
        "not a 40-digit git commit": {**_doc("mine", [True] * 4), "commit": "unknown"},
    }
    for message, doc in cases.items():
        path = tmp_path / "outside.json"
        path.write_text(json.dumps(doc))
        with pytest.raises(ValueError, match=message):
            add_results(path, tmp_path / "results", episodes=4)
    assert not (tmp_path / "results").exists()  # nothing filed
    path.write_text(json.dumps({**_doc("another-lab", [True, False, True, True])}))
    filed = add_results(path, tmp_path / "results", episodes=4)
    text = build_leaderboard(tmp_path, tmp_path / "results", episodes=4, env_ids=[ENV_ID], run=False)
    assert filed.is_file() and "| `another-lab` | added | state | 0.75" in text


def test_a_learned_row_is_the_iqm_across_training_seeds() -> None:
    docs = [_doc("sac", [True, True, False, False]), _doc("sac", [True, True, True, False]),
            _doc("sac", [True, True, True, True])]
    row = learned_row(STAGES[ENV_ID], "sac-state", docs, [{"timesteps": 1000, "wall_seconds": 120.0}] * 3)
    assert row["per_seed_success"] == [0.5, 0.75, 1.0]
    # rliable's IQM of three runs is the mean of the middle third (scipy's trim_mean at 25 %): 0.75.
    assert row["success"] == pytest.approx(0.75)
    low, high = row["success_ci"]
    assert 0.5 <= low <= 0.75 <= high <= 1.0
    assert row["episodes"] == 12 and row["training"] == "3 seeds, 1k steps and 2 min each"
    uneven = [{"timesteps": 59782, "wall_seconds": 2700.0}, {"timesteps": 37542, "wall_seconds": 2700.1}]
    assert learned_row(STAGES[ENV_ID], "sac", docs[:2], uneven)["training"] == "2 seeds, 38-60k steps and 45 min each"
    assert iqm_interval([0.5, 0.75, 1.0]) == iqm_interval([0.5, 0.75, 1.0])  # seeded bootstrap


def test_a_learned_rows_training_says_how_it_was_imitated() -> None:
    docs = [_doc("dagger", [True, False, True, True])] * 3
    dagger = {"init": "DAgger", "dataset_policy": "ibvs", "dagger_iterations": 6, "dataset_transitions": 41_000,
              "wall_seconds": 1800.0}
    cloned = {"init": "behaviour cloning", "dataset_policy": "ibvs", "epochs": 100, "dataset_transitions": 42855,
              "wall_seconds": 150.0}
    assert learned_row(STAGES[ENV_ID], "d", docs, [dagger] * 3)["training"] == \
        "3 seeds, DAgger from `ibvs`: the best on development seeds of 6 iterations, 41k labelled transitions and " \
        "30 min each"
    assert learned_row(STAGES[ENV_ID], "b", docs, [cloned] * 3)["training"] == \
        "3 seeds, behaviour cloning: 100 epochs on 42855 transitions of `ibvs`, 2.5 min each"
    docking = {**dagger, "dataset_policy": "reflector-amcl",
               "dataset_policy_kwargs": {"controller": {"memoryless": True}},
               "env_wrapper": [{"mobimanip.policies.LocalizerObservation": {"localizer": "reflector-amcl"}},
                               "mobimanip.policies.GoalInEstimatedFrame"]}
    training = learned_row(STAGES["mobimanip/Localization-v0"], "l", docs, [docking] * 3)["training"]
    assert training.startswith("3 seeds on `reflector-amcl`'s estimate, DAgger from `reflector-amcl` "
                               "(`{\"controller\": {\"memoryless\": true}}`):")


def test_every_stage_has_its_references_and_a_random_row() -> None:
    assert {"ibvs", "ibvs-predictive", "random"} <= set(classical_rows(ENV_ID))
    assert {"navigator", "navigator-static", "random"} <= set(classical_rows("mobimanip/Approach-v0"))
    assert {"reflector-amcl", "amcl", "random"} <= set(classical_rows("mobimanip/Localization-v0"))


def test_the_board_evaluates_what_has_no_valid_results_and_reuses_what_has(tmp_path) -> None:
    text = build_leaderboard(tmp_path, tmp_path / "results", episodes=1, env_ids=[ENV_ID], progress=False)
    files = sorted(p.name for p in (tmp_path / "results" / "TrackGrasp-v0").glob("*.json"))
    assert files == ["ibvs-predictive.json", "ibvs.json", "random.json", "state-servo.json"]
    stamp = {p: p.stat().st_mtime_ns for p in (tmp_path / "results" / "TrackGrasp-v0").glob("*.json")}
    again = build_leaderboard(tmp_path, tmp_path / "results", episodes=1, env_ids=[ENV_ID], progress=False)
    assert again == text and all(p.stat().st_mtime_ns == t for p, t in stamp.items())  # reused, not rerun


def test_results_of_a_saved_model_are_reused_only_for_the_same_file(tmp_path) -> None:
    """A model retrained at the same path (a resumed run) is evaluated again, not read from its old results."""
    from mobimanip.training.leaderboard import _same_model
    from mobimanip.training.results import file_sha256

    model = tmp_path / "model.zip"
    model.write_bytes(b"first training")
    doc = {**_doc(str(model), [True]), "model_sha256": file_sha256(model)}
    assert _same_model(doc, str(model))
    model.write_bytes(b"trained for longer")
    assert not _same_model(doc, str(model))
    assert not _same_model({k: v for k, v in doc.items() if k != "model_sha256"}, str(model))  # unknown: run it
    assert _same_model(_doc("ibvs", [True]), "ibvs")  # a registered policy is its code's, named by the commit


def test_learned_rows_are_rebuilt_from_their_results_files_alone(tmp_path) -> None:
    """A clone has the results files but none of the training runs: --no-run still shows the learned rows, with
    the training each results file keeps."""
    _fixture(tmp_path / "results")
    row = tmp_path / "results" / "TrackGrasp-v0" / "sac-state"
    row.mkdir()
    for k, wins in enumerate(([True, False, False], [True, True, False], [True, True, True])):
        doc = {**_doc("runs/sac/model.zip", wins), "training": {"timesteps": 2000 + 1000 * k, "wall_seconds": 600.0}}
        (row / f"seed{k}.json").write_text(json.dumps(doc))
    text = build_leaderboard(tmp_path / "a", tmp_path / "results", episodes=3, env_ids=[ENV_ID], run=False)
    line = next(line for line in text.splitlines() if line.startswith("| `sac-state`"))
    assert "0.67 [" in line and "(IQM)" in line and "3 seeds, 2-4k steps and 10 min each" in line
    (row / "seed1.json").write_text(json.dumps(_doc("runs/sac/model.zip", [True], seeds=[5])))
    with pytest.raises(ValueError, match="seed1"):
        build_leaderboard(tmp_path / "b", tmp_path / "results", episodes=3, env_ids=[ENV_ID], run=False)


def test_a_learned_row_of_the_goal_conditioned_variant_is_rebuilt_in_its_stage_table(tmp_path) -> None:
    """TQC+HER's seeds are evaluated on TrackGraspGoal-v0: --no-run files them in TrackGrasp-v0's table, and still
    refuses a row of an env that is no variant of the stage."""
    _fixture(tmp_path / "results")
    row = tmp_path / "results" / "TrackGrasp-v0" / "tqc-her-state"
    row.mkdir()
    for k in range(3):
        doc = {**_doc("runs/tqc/model.zip", [True, k > 0, False], env_id="mobimanip/TrackGraspGoal-v0"),
               "training": {"timesteps": 3000, "wall_seconds": 600.0}}
        (row / f"seed{k}.json").write_text(json.dumps(doc))
    text = build_leaderboard(tmp_path / "a", tmp_path / "results", episodes=3, env_ids=[ENV_ID], run=False)
    line = next(line for line in text.splitlines() if line.startswith("| `tqc-her-state`"))
    assert "(IQM)" in line and "3 seeds" in line
    (row / "seed1.json").write_text(json.dumps({**_doc("runs/tqc/model.zip", [True] * 3,
                                                       env_id="mobimanip/Approach-v0"), "training": {}}))
    with pytest.raises(ValueError, match="another env"):
        build_leaderboard(tmp_path / "b", tmp_path / "results", episodes=3, env_ids=[ENV_ID], run=False)


def test_a_board_of_one_stage_keeps_the_other_stages_sections(tmp_path) -> None:
    board = tmp_path / "LEADERBOARD.md"
    board.write_text("# mobimanip leaderboard\n\nold header\n\n## mobimanip/Localization-v0\n\n| `amcl` | kept |\n\n"
                     "## mobimanip/TrackGrasp-v0\n\n| `ibvs` | stale |\n\n## mobimanip/Other-v9\n\nits own\n")
    _fixture(tmp_path / "results")
    text = build_leaderboard(tmp_path, tmp_path / "results", episodes=3, env_ids=[ENV_ID], run=False)
    assert "old header" not in text and "| `amcl` | kept |" in text and "its own" in text
    assert "stale" not in text and "| `ibvs` | classical | detection | 0.67" in text
    headings = [line for line in text.splitlines() if line.startswith("## ")]
    assert headings == ["## mobimanip/Localization-v0", "## mobimanip/TrackGrasp-v0", "## mobimanip/Other-v9"]


def test_a_learned_row_without_results_files_is_archived_from_the_board_and_kept_marked(tmp_path) -> None:
    """A row whose per-seed results were lost: filed from the board's own table, cell by cell, and shown again as
    archived (with the board's commit) when the stage is rebuilt, never as if rebuilt."""
    from mobimanip.training.leaderboard import archive_board_rows

    _fixture(tmp_path / "results")
    row = tmp_path / "results" / "TrackGrasp-v0" / "dagger-state"
    row.mkdir()
    for k, wins in enumerate(([True, True, False], [True, True, True], [True, False, True])):
        (row / f"seed{k}.json").write_text(json.dumps({**_doc("runs/d/model.zip", wins),
                                                       "training": {"timesteps": 1000, "wall_seconds": 60.0}}))
    first = build_leaderboard(tmp_path, tmp_path / "results", episodes=3, env_ids=[ENV_ID], run=False)
    original = next(line for line in first.splitlines() if line.startswith("| `dagger-state`"))
    for path in row.iterdir():
        path.unlink()
    row.rmdir()  # the results files are lost
    [filed] = archive_board_rows(tmp_path / "LEADERBOARD.md", ENV_ID, ["dagger-state"], tmp_path / "results")
    from mobimanip.training.results import git_commit

    assert json.loads(filed.read_text())["archived_from"] == git_commit()[:7]  # the commit the board names
    text = build_leaderboard(tmp_path, tmp_path / "results", episodes=3, env_ids=[ENV_ID], run=False)
    kept = next(line for line in text.splitlines() if line.startswith("| `dagger-state`"))
    assert kept == original.replace("| learned |", "| learned (archived) |")
    assert "Archived rows (`dagger-state`)" in text
    with pytest.raises(ValueError, match="no row `nobody`"):
        archive_board_rows(tmp_path / "LEADERBOARD.md", ENV_ID, ["nobody"], tmp_path / "results")
