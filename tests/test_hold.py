"""tac_maniskill.hold: the one hold loop (unbatched and batched) and HoldAction over it."""

import gymnasium as gym
import numpy as np
import pytest
import torch

from tac_maniskill.hold import BatchedHoldAction, HoldAction, hold


class _Steps:
    """Unbatched control steps: reward 0.25 * k as float32, terminated at ``end``."""

    def __init__(self, end=None):
        self.k, self.end = 0, end

    def __call__(self):
        self.k += 1
        return np.array([self.k]), np.float32(0.25 * self.k), self.k == self.end, False, {"k": self.k}


def test_unbatched_hold_sums_python_floats_and_calls_before_repeat_between_steps():
    seen = []
    obs, reward, terminated, truncated, info = hold(_Steps(), 3, before_repeat=lambda o: seen.append(int(o[0])))
    assert type(reward) is float and reward == 0.25 + 0.5 + 0.75
    assert obs.tolist() == [3] and info == {"k": 3} and not terminated and not truncated
    assert seen == [1, 2]  # before the 2nd and the 3rd control step, with the latest observation


def test_unbatched_hold_ends_with_the_episode():
    step = _Steps(end=2)
    obs, reward, terminated, _, _ = hold(step, 5)
    assert step.k == 2 and terminated and reward == 0.75 and obs.tolist() == [2]
    assert hold(_Steps(), 1)[1] == 0.25


def test_batched_hold_freezes_finished_envs_and_keeps_the_fast_path_equal():
    k = [0]

    def step():
        k[0] += 1
        t = torch.full((3,), float(k[0]))
        term = torch.tensor([k[0] >= 2, False, False])
        return t[:, None], torch.ones(3), term, torch.zeros(3, dtype=torch.bool), {"t": t, "scalar": k[0]}

    obs, reward, terminated, truncated, info = hold(step, 3)
    assert obs[:, 0].tolist() == [2.0, 3.0, 3.0] and reward.tolist() == [2.0, 3.0, 3.0]
    assert terminated.tolist() == [True, False, False] and info["t"].tolist() == [2.0, 3.0, 3.0] and info["scalar"] == 3


class _Unbatched(gym.Env):
    observation_space = gym.spaces.Box(-np.inf, np.inf, (1,), np.float32)
    action_space = gym.spaces.Box(-1, 1, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        self.t = 0
        return np.zeros(1, np.float32), {}

    def step(self, action):
        self.t += 1
        return np.full(1, self.t, np.float32), np.float32(action[0]), self.t >= 3, False, {}


def test_hold_action_wraps_one_env_or_a_batch():
    env = HoldAction(_Unbatched(), hold_steps=2)
    env.reset()
    obs, reward, terminated, _, _ = env.step(np.array([0.5], np.float32))
    assert obs.tolist() == [2.0] and reward == 1.0 and not terminated
    obs, reward, terminated, _, _ = env.step(np.array([0.5], np.float32))
    assert obs.tolist() == [3.0] and reward == 0.5 and terminated  # ended inside the hold
    assert BatchedHoldAction is HoldAction
    with pytest.raises(ValueError, match="hold_steps"):
        HoldAction(_Unbatched(), hold_steps=0)
