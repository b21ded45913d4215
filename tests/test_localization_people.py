"""People in Localization-v0 (``num_people``; none by default): they walk, block the scan and occlude posts."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

import mobimanip  # noqa: F401  (registers the envs)


def standing_counts(num_people: int, seed: int, steps: int = 60) -> tuple[list[int], list[np.ndarray]]:
    env = gym.make("mobimanip/Localization-v0", num_people=num_people, reflector_range_noise=0.0,
                   reflector_bearing_noise=0.0, reflector_dropout=0.0, settle_steps=1000)  # standing never ends it
    obs, _ = env.reset(seed=seed)
    counts, scans = [int(obs["reflector_mask"].sum())], [obs["lidar"]]
    for _ in range(steps):
        obs, _, terminated, truncated, info = env.step(np.zeros(2, np.float32))
        assert not (terminated or truncated or info["collision"])  # people do not walk into a standing robot
        counts.append(int(obs["reflector_mask"].sum()))
        scans.append(obs["lidar"])
    env.close()
    return counts, scans


def test_people_walk_through_the_scan_and_hide_posts_from_a_standing_robot():
    hidden = changed = 0
    for seed in range(3):
        alone, alone_scans = standing_counts(0, seed)
        crowded, crowded_scans = standing_counts(3, seed)
        assert len(set(alone)) == 1  # nothing moves: the same posts in every scan
        hidden += sum(c < alone[0] for c in crowded)
        changed += sum(not np.allclose(a, c, atol=0.1) for a, c in zip(alone_scans, crowded_scans, strict=True))
    assert changed > 150  # of 183 scans: people are in view
    assert hidden > 30  # and often one is between the scanner and a post (86 of 183 scans here)


def test_episodes_with_people_are_reproducible_from_the_seed():
    runs = []
    for _ in range(2):
        env = gym.make("mobimanip/Localization-v0", num_people=3)
        obs, _ = env.reset(seed=11)
        trace = [obs["lidar"].copy()]
        for _ in range(20):
            obs, *_ = env.step(np.array([0.2, 0.1], np.float32))
            trace.append(obs["lidar"].copy())
        runs.append(np.array(trace))
        env.close()
    np.testing.assert_array_equal(runs[0], runs[1])
