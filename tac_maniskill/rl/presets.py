"""The paper's PPO settings (Table III) per task and the sizes of one PPO update.

The per-task presets are the ``ppo`` field of each :mod:`tac_maniskill.tasks` record;
:data:`PAPER_PPO` is the view by env id.
"""

from __future__ import annotations

from tac_maniskill.rl.ppo_settings import PPOSettings
from tac_maniskill.tasks import REGISTRY

__all__ = ["PPOSettings", "PAPER_PPO", "PAPER_ROLLOUT_ENVS", "rollout_n_steps", "ppo_update_sizes"]

#: the paper's PPO settings per task (Table III), by env id
PAPER_PPO = {env_id: t.ppo for env_id, t in REGISTRY.items()}

#: The paper ran ~20 environments in parallel: one PPO update saw n_steps x 20 samples.
PAPER_ROLLOUT_ENVS = 20


def rollout_n_steps(n_steps: int, rollout_envs: int, num_envs: int) -> int:
    """Steps each of ``num_envs`` env processes collects per PPO update so that an update sees
    ``n_steps * rollout_envs`` samples, as with ``rollout_envs`` parallel envs of ``n_steps``
    each (``rollout_envs`` 0: ``n_steps`` per process)."""
    if n_steps < 1 or num_envs < 1 or rollout_envs < 0:
        raise ValueError(f"n_steps={n_steps}, num_envs={num_envs} must be >= 1 and rollout_envs={rollout_envs} >= 0")
    return n_steps if rollout_envs == 0 else max(1, round(n_steps * rollout_envs / num_envs))


def ppo_update_sizes(n_steps: int, n_minibatches: int, num_envs: int, rollout_envs: int = PAPER_ROLLOUT_ENVS,
                     minibatch_size: int | None = None) -> dict[str, int]:
    """The sizes of one PPO update: ``n_steps_per_env`` (what each of ``num_envs`` env
    processes or batched scenes collects), ``samples`` (n_steps_per_env × num_envs, the
    rollout an update learns from) and ``minibatch`` (``minibatch_size``, default ``samples //
    n_minibatches``). With the defaults an update is the paper's: n_steps × 20 samples (2400;
    door 4800) in minibatches of 80 (door 120), whatever the number of processes."""
    per_env = rollout_n_steps(n_steps, rollout_envs, num_envs)
    samples = per_env * num_envs
    return {"n_steps_per_env": per_env, "samples": samples, "minibatch": minibatch_size or max(1, samples // n_minibatches)}
