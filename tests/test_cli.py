"""The ``mobimanip`` console script, end to end, as the README tells users to run it."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from PIL import Image


def _run(*args: str, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mobimanip.cli", *args], capture_output=True, text=True,
                          timeout=600, cwd=cwd)


def test_policies_lists_the_reference_navigator() -> None:
    out = _run("policies")
    assert out.returncode == 0 and "dead-reckoning" in out.stdout and "mobimanip/Localization-v0" in out.stdout


def test_demo_is_the_whole_task_with_a_picture_per_stage_the_map_a_video_and_results(tmp_path) -> None:
    out = _run("demo", "--out", str(tmp_path / "demo"), "--video", "pick.gif", "--target", "paper_cup")
    assert out.returncode == 0, out.stderr
    for name in ("stages.png", "top_down.png", "pick.gif", "results.json"):
        path = tmp_path / "demo" / name
        assert path.is_file() and str(path) in out.stdout
    video = Image.open(tmp_path / "demo" / "pick.gif")
    assert video.n_frames > 100  # a frame every 0.25 s of a 40-60 s episode
    assert Image.open(tmp_path / "demo" / "stages.png").size[0] > 1500  # five pictures side by side
    doc = json.loads((tmp_path / "demo" / "results.json").read_text())
    assert doc["env_id"] == "mobimanip/MobilePick-v0" and doc["policy"] == "mobile-pick"
    episode = doc["episodes"][0]
    assert episode["target"] == "paper_cup" and all(episode[s] for s in ("navigation", "localization", "detection"))
    assert "paper_cup: navigation yes" in out.stdout


def test_demo_video_needs_the_whole_task_and_a_known_format(tmp_path) -> None:
    out = _run("demo", "--env", "mobimanip/Localization-v0", "--video", "--out", str(tmp_path / "d"))
    assert out.returncode == 2 and "--video and --target are for mobimanip/MobilePick" in out.stderr
    out = _run("demo", "--video", "clip.avi", "--out", str(tmp_path / "d"))
    assert out.returncode == 2 and "--video must end in .mp4 or .gif" in out.stderr


def test_demo_writes_map_picture_camera_frame_and_results(tmp_path) -> None:
    out = _run("demo", "--env", "mobimanip/Localization-v0", "--out", str(tmp_path / "demo"))
    assert out.returncode == 0, out.stderr
    for name in ("top_down.png", "camera.png", "results.json"):
        path = tmp_path / "demo" / name
        assert path.is_file() and str(path) in out.stdout  # it ends by saying where the files are
    assert Image.open(tmp_path / "demo" / "top_down.png").size[0] > 800
    doc = json.loads((tmp_path / "demo" / "results.json").read_text())
    assert doc["env_id"] == "mobimanip/Localization-v0" and doc["policy"] == "reflector-amcl"
    assert len(doc["episodes"]) == 1 and "position_error" in doc["summary"]


def test_grasp_demo_writes_its_picture_and_results(tmp_path) -> None:
    out = _run("demo", "--env", "mobimanip/TrackGrasp-v0", "--out", str(tmp_path / "grasp"))
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "grasp" / "grasp.png").is_file()
    doc = json.loads((tmp_path / "grasp" / "results.json").read_text())
    assert doc["policy"] == "ibvs-predictive" and doc["env_kwargs"]["obs_mode"] == "detection"
    assert "tracking_error_m" in doc["episodes"][0]


def test_reproduce_pick_rejects_bad_runs_and_other_envs(tmp_path) -> None:
    out = _run("reproduce", "pick", "--runs", "0", "--out", str(tmp_path / "p"))
    assert out.returncode == 2 and "runs must be >= 1" in out.stderr
    out = _run("reproduce", "pick", "--env", "mobimanip/Approach-v0", "--out", str(tmp_path / "p"))
    assert out.returncode == 2 and "--env must be mobimanip/MobilePick-v0 or -v1 for pick" in out.stderr


def test_reproduce_tracking_rejects_bad_trials(tmp_path) -> None:
    out = _run("reproduce", "tracking", "--trials", "0", "--out", str(tmp_path / "t"))
    assert out.returncode == 2 and "trials must be >= 1" in out.stderr


def test_eval_writes_results_and_bad_input_exits_2(tmp_path) -> None:
    kwargs = tmp_path / "kwargs.yaml"
    kwargs.write_text("initial_pose_std: [0, 0, 0]\nodometry_alphas: [0, 0, 0, 0]\nslip_std: [0, 0]\n")
    out = _run("eval", "--env", "mobimanip/Localization-v0", "--policy", "dead-reckoning", "--episodes", "2",
               "--seed", "3", "--env-kwargs", str(kwargs), "--out", str(tmp_path / "r.json"), "--quiet")
    assert out.returncode == 0, out.stderr
    doc = json.loads((tmp_path / "r.json").read_text())
    assert doc["seeds"] == [3, 4] and doc["env_kwargs"]["slip_std"] == [0, 0]
    assert doc["summary"]["success_rate"] == 1.0
    bad = _run("eval", "--env", "mobimanip/Localization-v0", "--policy", "nope", "--episodes", "1")
    assert bad.returncode == 2 and "unknown policy 'nope'" in bad.stderr
    missing = _run("eval", "--env", "mobimanip/Localization-v0", "--policy", "dead-reckoning",
                   "--env-kwargs", str(tmp_path / "absent.yaml"))
    assert missing.returncode == 2 and "absent.yaml" in missing.stderr


@pytest.mark.parametrize("seconds", ["0.2"])
def test_bench_writes_the_documented_json(tmp_path, seconds: str) -> None:
    out = _run("bench", "--env", "mobimanip/Localization-v0", "--seconds", seconds, "--out", str(tmp_path / "b.json"),
               "--quiet")  # one env: the JSON layout is the same for every id
    assert out.returncode == 0, out.stderr
    doc = json.loads((tmp_path / "b.json").read_text())
    entry = doc["envs"]["mobimanip/Localization-v0"]
    assert entry["steps_per_s"] > 0 and entry["limit_steps_per_s"] > 0 and entry["reset_ms"] > 0
    raw = doc["raw"]
    assert {"step_simulation_per_s", "lidar_scans_per_s", "camera_frames_per_s"} <= raw.keys()
    assert "desk" in raw["camera_bodies_in_view"]  # the camera frames are of the desk scene
    assert "steps/s" in out.stdout  # the printed table


def test_eval_takes_policy_kwargs_from_a_configs_file(tmp_path) -> None:
    # a shipped config by name (mobimanip/configs/reflector-amcl.yml); a path works as well
    out = _run("eval", "--env", "mobimanip/Localization-v0", "--policy", "reflector-amcl", "--episodes", "1",
               "--policy-kwargs", "reflector-amcl", "--out", str(tmp_path / "r.json"), "--quiet")
    assert out.returncode == 0, out.stderr
    doc = json.loads((tmp_path / "r.json").read_text())
    assert doc["policy_kwargs"]["reflector"]["alpha"] == 154.0
    assert doc["summary"]["success_rate"] == 1.0
    bad = tmp_path / "bad.yml"
    bad.write_text("mobimanip/Other-v0: {}\n")
    out = _run("eval", "--env", "mobimanip/Localization-v0", "--policy", "amcl", "--policy-kwargs", str(bad))
    assert out.returncode == 2 and "Localization-v0" in out.stderr


#: Cheap Localization-v0 episodes for the command-line tests (about a second each).
CHEAP_KWARGS = ["--env-kwarg", "distance_range=[1.5, 2.0]", "--env-kwarg", "lidar_beams=90"]


def test_ctrl_c_keeps_the_finished_episodes_and_resume_matches_an_uninterrupted_run(tmp_path) -> None:
    import signal
    import time

    from mobimanip.training.evaluate import evaluate

    out = tmp_path / "r.json"
    args = [sys.executable, "-m", "mobimanip.cli", "eval", "--env", "mobimanip/Localization-v0", "--policy",
            "dead-reckoning", "--episodes", "6", "--seed", "20", "--out", str(out), "--quiet", *CHEAP_KWARGS]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and proc.poll() is None:
        if out.is_file() and len(json.loads(out.read_text())["episodes"]) >= 2:
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the run ended before it could be interrupted"
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130
    lines = [line for line in stderr.splitlines() if not line.startswith("pybullet build time")]
    assert len(lines) == 1 and "interrupted" in lines[0] and "--resume" in lines[0], stderr
    partial = json.loads(out.read_text())
    done = [e["seed"] for e in partial["episodes"]]
    assert partial["complete"] is False and partial["seeds"] == list(range(20, 26)) and 2 <= len(done) < 6
    assert done == list(range(20, 20 + len(done)))

    resumed = _run(*args[3:], "--resume")
    assert resumed.returncode == 0, resumed.stderr
    doc = json.loads(out.read_text())
    assert doc["complete"] is True and doc["episodes"][: len(done)] == partial["episodes"]
    fresh = evaluate("mobimanip/Localization-v0", "dead-reckoning", 6, 20,
                     {"distance_range": [1.5, 2.0], "lidar_beams": 90}, progress=False)
    assert doc["episodes"] == fresh["episodes"]  # resuming gives what one uninterrupted run gives


def test_logs_get_a_few_progress_lines_and_no_pybullet_chatter(tmp_path) -> None:
    out = _run("eval", "--env", "mobimanip/Localization-v0", "--policy", "dead-reckoning", "--episodes", "4",
               *CHEAP_KWARGS)
    assert out.returncode == 0, out.stderr
    renders = [r for r in out.stderr.replace("\r", "\n").splitlines() if r.startswith("eval dead-reckoning")]
    assert 1 <= len(renders) <= 3 and "4/4" in renders[-1], renders  # not one per episode and postfix
    assert "argv[0]" not in out.stdout
    assert "seeds 0-3 (4 episodes)" in out.stdout
