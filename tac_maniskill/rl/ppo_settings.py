"""The PPO hyper-parameters of one task (the paper's Table III), as a frozen record.

A module of its own, importing nothing, so that the task registry (:mod:`tac_maniskill.tasks`)
can hold each task's preset; :mod:`tac_maniskill.rl.presets` has the presets and update sizes.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class PPOSettings:
    """The paper's Table III, per task."""

    n_steps: int = 120
    gamma: float = 0.995
    ent_coef: float = 0.01
    learning_rate: float = 2.5e-4
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    gae_lambda: float = 0.95
    n_minibatches: int = 30
    n_epochs: int = 4
    clip_range: float = 0.2
