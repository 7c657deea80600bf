"""EpisodeBest: the best of each progress measure over an episode, per env; every task's
progress measures are keys of its env's info."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import tac_maniskill  # noqa: F401
from tac_maniskill.rl.episode_measures import EpisodeBest, RecentEpisodes
from tac_maniskill.tasks import REGISTRY


def test_min_and_max_over_an_episode_per_env_then_start_over():
    best = EpisodeBest({"dist": "min", "angle": "max"}, num_envs=2)
    assert best.update([{"dist": 0.5, "angle": 0.1}, {"dist": np.float32(0.9), "angle": np.array([0.0])}], [False, False]) == []
    assert best.update([{"dist": 0.2, "angle": 0.05}, {"dist": 1.0, "angle": 0.3}], [False, False]) == []
    ended = best.update([{"dist": 0.4, "angle": 0.0}, {"dist": 0.95, "angle": 0.2}], [True, False])
    assert ended == [{"best_dist": 0.2, "best_angle": 0.1}]
    ended = best.update([{"dist": 0.7, "angle": 0.6}, {"dist": 0.3, "angle": 0.1}], [True, True])
    assert ended[0] == {"best_dist": 0.7, "best_angle": 0.6}  # env 0 started over after its episode ended
    assert ended[1] == {"best_dist": pytest.approx(0.3), "best_angle": pytest.approx(0.3)}
    assert best.update([{"other": 1.0}, {}], [True, True]) == []  # no measure seen: nothing to report


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="'min' or 'max'"):
        EpisodeBest({"dist": "lowest"}, 1)
    with pytest.raises(ValueError, match="num_envs=0"):
        EpisodeBest({}, 0)
    with pytest.raises(ValueError, match="1 infos and 1 dones for 2 envs"):
        EpisodeBest({"dist": "min"}, 2).update([{}], [False])


@pytest.mark.parametrize("env_id", list(REGISTRY))
def test_every_tasks_progress_measures_are_in_its_info(env_id):
    measures = REGISTRY[env_id].progress_measures
    assert measures, f"{env_id} names no progress measures"
    env = gym.make(env_id, obs_mode="state", control_mode="pd_ee_delta_pose", split="test", variation=0)
    env.reset(seed=0)
    *_, info = env.step(torch.zeros(7))
    assert set(measures) <= set(info), f"{sorted(set(measures) - set(info))} not in {env_id}'s info"
    env.close()


def test_evaluation_results_carry_each_episodes_best_measures():
    import evaluate_random

    res = evaluate_random.evaluate_random("TAC-ButtonPress-v1", "tac_manual", variations=1)
    best = res["results"][0]["best"]
    assert set(best) == {"tcp_to_button", "press_fraction"}
    assert 0.0 <= best["tcp_to_button"] < 1.0
    from tac_maniskill.envs.button_press import PRESS_FRACTION

    # a random TAC policy presses the button by chance (the random floor is 1.0 there): the press got past success
    assert res["results"][0]["success"] and best["press_fraction"] >= PRESS_FRACTION


def test_still_from_finds_the_fixed_point_that_ends_an_episode():
    from tac_maniskill.rl.episode_measures import still_from

    moving = [{"d": 0.1 - 0.01 * t} for t in range(5)]
    still = [{"d": 0.05 + 1e-4 * (t % 2)} for t in range(12)]
    acts = [(0, 1)] * 5 + [(1, 4)] * 12
    assert still_from(acts, moving + still) == 5  # from the first step of the unchanged action and measures
    assert still_from(acts, moving + still, min_steps=13) is None  # 12 still steps are too few for 13
    # the action changing inside the stretch, or a measure moving, ends it there
    assert still_from(acts[:-3] + [(0, 0)] * 3, moving + still) is None
    jump = moving + still[:6] + [{"d": 0.06}] + still[7:]  # a measure moves at step 11
    assert still_from(acts, jump) is None  # only 5 still steps after it
    assert still_from(acts, jump, min_steps=5) == 12
    assert still_from([], []) is None
    with pytest.raises(ValueError, match="2 actions and 1 measure rows"):
        still_from([(0,), (0,)], [{"d": 0.0}])


def test_a_failed_evaluation_episode_at_a_fixed_point_says_where_it_began():
    """The shipped single-keypoint block policy on test block 5, episode 2: its hand stops at the
    block's near face under force(x_obj) alone and nothing moves to the end."""
    from pathlib import Path

    from stable_baselines3 import PPO

    from tac_maniskill.rl.evaluation import evaluate_policy

    policy = PPO.load(Path(__file__).resolve().parents[1] / "assets/policies/TAC-BlockTumble-v1_tac_keypoints_axes_single_mixed.zip", device="cpu")
    traces = []
    res = evaluate_policy(policy, "TAC-BlockTumble-v1", "tac_keypoints_axes", [5], episodes_per_variation=3, keypoints="ground_truth:top_center_2",
                          priority_levels=2, traces=traces)
    ok, ok2, stuck = res["results"]
    assert ok["success"] and ok2["success"] and "still_from" not in ok and "still_from" not in ok2
    assert not stuck["success"] and stuck["steps"] == 120 and 5 <= stuck["still_from"] <= 20
    assert [(t["variation"], t["episode"], t["success"], len(t["steps"])) for t in traces] == [(5, e, r["success"], r["steps"]) for e, r in enumerate(res["results"])]
    tail = traces[2]["steps"][stuck["still_from"]:]
    assert tail[0]["step"] == stuck["still_from"] and {tuple(s["controllers"]) for s in tail} == {("force(x_obj)@kp0", "none")}
    assert max(s["tumble_angle"] for s in tail) - min(s["tumble_angle"] for s in tail) < 1e-3


def test_recent_episodes_keep_the_last_hundred_and_average_them():
    recent = RecentEpisodes(maxlen=3)
    assert recent.summary() == {}
    for ret, success, dist in ((-50.0, False, 0.2), (10.0, True, 0.05), (20.0, True, 0.03), (30.0, False, 0.01)):
        recent.add_episode(ret, success)
        recent.add_best({"best_tcp_to_handle": dist})
    recent.add_best({"best_tcp_to_handle": 0.01, "best_door_angle": 0.3})  # a measure only the latest episodes have
    summary = recent.summary()  # the first episode has left the window
    assert summary["train_episodes"] == 3 and summary["train_return"] == 20.0 and summary["train_success"] == round(2 / 3, 3)
    assert summary["train_best"] == {"best_tcp_to_handle": round((0.03 + 0.01 + 0.01) / 3, 4), "best_door_angle": 0.3}
    with pytest.raises(ValueError, match="maxlen=0"):
        RecentEpisodes(maxlen=0)
