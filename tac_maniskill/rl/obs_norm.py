"""Observation normalisation that lives inside an SB3 policy.

The state observations mix scales: joint angles (~1 rad), keypoints relative to the TCP
(~0.01-0.1 m, std ~0.02), block sizes (std ~0.03 m) and the EE contact force (tens of N,
spikes to ~70 N). :class:`RunningObsNorm` is the policy's features extractor: it standardises
each feature with running statistics and clips to ``±clip``, like gymnasium's
``NormalizeObservation``, but its statistics are buffers of the policy, so they are saved in
the SB3 ``.zip`` and every loaded policy (``evaluate.py``, the demo, the frozen policy of the
REINFORCE trainer) normalises exactly as in training, with no separate statistics file.
``train_ppo --obs-norm running`` (the default) updates them between PPO updates (:meth:`RunningObsNorm.update`).
"""

from __future__ import annotations

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

__all__ = ["RunningObsNorm", "obs_normalizers"]


class RunningObsNorm(BaseFeaturesExtractor):
    """Flatten, then ``clamp((obs − mean) / sqrt(var + eps), −clip, clip)`` per feature.

    Args:
        observation_space: a Box.
        clip: bound of the normalised features (gymnasium's and SB3's default 10).
        eps: added to the variance.
    """

    def __init__(self, observation_space: spaces.Box, clip: float = 10.0, eps: float = 1e-8):
        if not isinstance(observation_space, spaces.Box):
            raise ValueError(f"RunningObsNorm needs a Box observation space, got {type(observation_space).__name__}")
        n = int(np.prod(observation_space.shape))
        super().__init__(observation_space, features_dim=n)
        if clip <= 0:
            raise ValueError(f"clip={clip} must be positive")
        self.clip, self.eps = float(clip), float(eps)
        self.register_buffer("mean", torch.zeros(n))
        self.register_buffer("var", torch.ones(n))
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        x = observations.flatten(1).float()
        return ((x - self.mean) / torch.sqrt(self.var + self.eps)).clamp(-self.clip, self.clip)

    @torch.no_grad()
    def update(self, batch: np.ndarray | torch.Tensor) -> None:
        """Fold a batch (N, *obs_shape) of raw observations into the running mean and variance
        (parallel algorithm of Chan et al.; the first batch replaces the initial identity)."""
        x = torch.as_tensor(np.asarray(batch), dtype=torch.float64).reshape(len(batch), -1)
        if x.shape[1] != self.mean.numel():
            raise ValueError(f"batch has {x.shape[1]} features per observation, the normaliser {self.mean.numel()}")
        if len(x) == 0:
            return
        b_mean, b_var, b_n = x.mean(0), x.var(0, unbiased=False), float(len(x))
        n = float(self.count)
        if n == 0:
            mean, var = b_mean, b_var
        else:
            mean0, var0 = self.mean.double(), self.var.double()
            tot = n + b_n
            delta = b_mean - mean0
            mean = mean0 + delta * b_n / tot
            var = (var0 * n + b_var * b_n + delta**2 * n * b_n / tot) / tot
        self.mean.copy_(mean.float())
        self.var.copy_(var.float())
        self.count.fill_(n + b_n)


def obs_normalizers(policy: torch.nn.Module) -> list[RunningObsNorm]:
    """The policy's :class:`RunningObsNorm` modules (one when actor and critic share their
    features extractor, two otherwise)."""
    return [m for m in policy.modules() if isinstance(m, RunningObsNorm)]
