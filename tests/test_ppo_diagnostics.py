"""Gradient diagnostics of a PPO update (tac_maniskill.rl.ppo_diagnostics) on a toy task."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import DummyVecEnv

from tac_maniskill.rl.ppo_diagnostics import update_diagnostics


class _Nothing(BaseCallback):
    def _on_step(self):
        return True


def _rollout(reward_scale: float):
    venv = DummyVecEnv([lambda: gym.make("CartPole-v1")])
    venv.seed(0)
    model = PPO("MlpPolicy", venv, n_steps=256, batch_size=64, seed=0, device="cpu", vf_coef=0.5, max_grad_norm=0.5)
    model._setup_learn(256, None)
    cb = _Nothing()
    cb.init_callback(model)
    model.collect_rollouts(venv, cb, model.rollout_buffer, 256)
    buf = model.rollout_buffer
    buf.rewards = buf.rewards * reward_scale
    buf.compute_returns_and_advantage(last_values=torch.zeros(1), dones=np.zeros(1))
    return model


def test_large_returns_make_the_value_term_swamp_the_clipped_step():
    small, large = (update_diagnostics(_rollout(s), n_minibatches=4) for s in (0.1, 100.0))
    for d in (small, large):
        assert 0 < d["clip_scale"] <= 1 and d["policy_grad_norm"] > 0
    # the policy term does not see the reward scale (advantages are normalised per minibatch)...
    assert abs(np.log(large["policy_grad_norm"] / small["policy_grad_norm"])) < np.log(1.5)
    # ...the value term grows with it, and the clip then shrinks the whole step
    assert large["value_grad_norm"] > 100 * small["value_grad_norm"]
    assert large["clip_scale"] < 0.1 * small["clip_scale"]
    assert large["returns_std"] > 500 * small["returns_std"]
