"""Each action held for ``hold_steps`` control steps, rewards summed: one env, or a batch of them."""

from __future__ import annotations

import gymnasium as gym
import torch

from tac_maniskill.batching import masked_update

__all__ = ["HoldAction", "BatchedHoldAction"]


class HoldAction(gym.Wrapper):
    """Repeat each (continuous) action for ``hold_steps`` env steps, summing rewards."""

    def __init__(self, env: gym.Env, hold_steps: int):
        super().__init__(env)
        if hold_steps < 1:
            raise ValueError(f"hold_steps={hold_steps} must be >= 1")
        self.hold_steps = hold_steps

    def step(self, action):
        total = 0.0
        for _ in range(self.hold_steps):
            obs, reward, terminated, truncated, info = self.env.step(action)
            total += float(reward)
            if terminated or truncated:
                break
        return obs, total, terminated, truncated, info


class BatchedHoldAction(HoldAction):
    """Each (continuous, batched) action held for ``hold_steps`` control steps, rewards summed;
    an env whose episode ends during the hold keeps the observation, reward and flags of the
    step it ended on (the batched counterpart of :class:`HoldAction`)."""

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        done = terminated | truncated
        for _ in range(self.hold_steps - 1):
            if done.all():
                break
            new_obs, new_reward, new_term, new_trunc, new_info = self.env.step(action)
            live = ~done
            obs, info = masked_update(obs, new_obs, live), masked_update(info, new_info, live)
            reward = reward + torch.where(live, new_reward, torch.zeros_like(new_reward))
            terminated, truncated = torch.where(live, new_term, terminated), torch.where(live, new_trunc, truncated)
            done = terminated | truncated
        return obs, reward, terminated, truncated, info
