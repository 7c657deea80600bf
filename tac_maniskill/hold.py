"""One policy step held for ``hold_steps`` control steps: :func:`hold`, the one loop every method uses.

``TACWrapper`` holds its chosen controllers with it (re-evaluated in closed loop every control
step, targets refreshed in between), and :class:`HoldAction` holds a continuous
``pd_ee_delta_pose`` action with it (the ``ee_space`` baseline), over one env or a batch.

Semantics (ManiSkill's ``ActionRepeatWrapper`` convention): the reward is the sum over the
control steps of the hold; the hold ends early when the episode terminates or truncates. With
a batch of envs (torch tensors with a leading env dimension), an env that finishes inside a
hold keeps the observation, info, reward and flags of its last valid control step while the
others run to the end of the hold.

Why not ``mani_skill.utils.wrappers.ActionRepeatWrapper`` itself: it repeats one fixed
action, while TACWrapper computes a new action every control step from the current EE state
and refreshes its targets between control steps (``before_repeat``); it writes its sums and
masked updates into the tensors the env returned (in place), which may be the env's own
buffers; and it handles batched torch data only, while the ``ee_space`` policy env holds over
ManiSkill's unbatched ``CPUGymWrapper`` (NumPy scalars; its rewards summed as Python floats,
float64).
"""

from __future__ import annotations

from typing import Any, Callable, Optional

import gymnasium as gym
import torch

from tac_maniskill.batching import masked_update

__all__ = ["hold", "HoldAction", "BatchedHoldAction"]

StepResult = tuple[Any, Any, Any, Any, dict]


def hold(step: Callable[[], StepResult], hold_steps: int, before_repeat: Optional[Callable[[Any], None]] = None) -> StepResult:
    """Run ``step`` (one control step: ``() -> (obs, reward, terminated, truncated, info)``) up
    to ``hold_steps`` times and merge the results (module docstring).

    Args:
        step: one control step of the env. Batched: torch tensors with a leading env dimension
            (bool flags); unbatched: scalars (the rewards are summed as Python floats).
        hold_steps: control steps per policy step, >= 1.
        before_repeat: called with the latest (merged) observation before each control step
            after the first (TACWrapper refreshes its targets there).

    Returns:
        The merged ``(obs, reward, terminated, truncated, info)``.
    """
    obs, reward, terminated, truncated, info = step()
    if not isinstance(terminated, torch.Tensor):  # one unbatched env
        reward = float(reward)
        for _ in range(hold_steps - 1):
            if terminated or truncated:
                break
            if before_repeat is not None:
                before_repeat(obs)
            obs, new_reward, terminated, truncated, info = step()
            reward += float(new_reward)
        return obs, reward, terminated, truncated, info
    done = terminated | truncated
    for _ in range(hold_steps - 1):
        if done.all():
            break
        if before_repeat is not None:
            before_repeat(obs)
        new_obs, new_reward, new_term, new_trunc, new_info = step()
        live = ~done
        if live.all():
            obs, info, terminated, truncated = new_obs, new_info, new_term, new_trunc
            reward = reward + new_reward
        else:
            obs = masked_update(obs, new_obs, live)
            info = masked_update(info, new_info, live)
            reward = reward + torch.where(live, new_reward, torch.zeros_like(new_reward))
            terminated = torch.where(live, new_term, terminated)
            truncated = torch.where(live, new_trunc, truncated)
        done = terminated | truncated
    return obs, reward, terminated, truncated, info


class HoldAction(gym.Wrapper):
    """Each (continuous) action held for ``hold_steps`` env steps by :func:`hold`, rewards
    summed; one env (unbatched data) or a batch of them (torch tensors with a leading env
    dimension: an env whose episode ends during the hold keeps the observation, reward and flags
    of the step it ended on)."""

    def __init__(self, env: gym.Env, hold_steps: int):
        super().__init__(env)
        if hold_steps < 1:
            raise ValueError(f"hold_steps={hold_steps} must be >= 1")
        self.hold_steps = hold_steps

    def step(self, action):
        return hold(lambda: self.env.step(action), self.hold_steps)


BatchedHoldAction = HoldAction
"""Deprecated name (one release): :class:`HoldAction` holds batched envs too."""
