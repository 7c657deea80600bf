"""EpisodeBest: the best of each progress measure over an episode, per env; every task's
progress measures are keys of its env's info."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import tac_maniskill  # noqa: F401
from tac_maniskill.rl.episode_measures import EpisodeBest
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
