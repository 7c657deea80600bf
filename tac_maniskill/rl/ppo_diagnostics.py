"""What a PPO update can do with the rollout it was given: gradient diagnostics per update.

SB3 logs ``train/approx_kl``, ``train/clip_fraction``, ``train/entropy_loss`` and
``train/explained_variance`` after an update. What it does not log is *why* an update moves the
policy little: SB3 clips the global gradient norm of ``policy_loss + ent_coef * entropy_loss +
vf_coef * value_loss`` to ``max_grad_norm``, so when the value term's gradient is large (raw
returns with std ~20 and +100 success bonuses) the whole step, the policy's share included, is
scaled down. :func:`update_diagnostics` measures, on minibatches of the freshly collected
rollout (before the update, at ratio 1), the norms of the three gradient terms and the scale
the clip applies; :class:`UpdateDiagnostics` logs them under ``diag/`` every update.
"""

from __future__ import annotations

import numpy as np
import torch
from gymnasium import spaces

__all__ = ["update_diagnostics", "UpdateDiagnostics"]


def _grad_norm(loss: torch.Tensor, params: list[torch.nn.Parameter]) -> float:
    grads = torch.autograd.grad(loss, params, retain_graph=True, allow_unused=True)
    return float(torch.sqrt(sum((g.detach() ** 2).sum() for g in grads if g is not None)))


def update_diagnostics(model, n_minibatches: int = 4) -> dict[str, float]:
    """Mean over ``n_minibatches`` minibatches (of the model's ``batch_size``) of its rollout
    buffer of: ``policy_grad_norm`` (clipped-surrogate term, advantages normalised per
    minibatch as SB3 does), ``value_grad_norm`` (``vf_coef`` × value loss), ``entropy_grad_norm``
    (``ent_coef`` × entropy term), ``total_grad_norm`` and ``clip_scale`` = min(1,
    max_grad_norm / total) — the factor SB3's clip multiplies the step by; plus the returns'
    and advantages' std over the whole buffer. Call it after a rollout, before the update."""
    buf = model.rollout_buffer
    policy = model.policy
    params = [p for p in policy.parameters() if p.requires_grad]
    out: dict[str, list[float]] = {k: [] for k in ("policy_grad_norm", "value_grad_norm", "entropy_grad_norm", "total_grad_norm", "clip_scale")}
    policy.set_training_mode(True)
    for k, data in enumerate(buf.get(model.batch_size)):
        if k >= n_minibatches:
            break
        actions = data.actions.long().flatten() if isinstance(model.action_space, spaces.Discrete) else data.actions
        values, log_prob, entropy = policy.evaluate_actions(data.observations, actions)
        adv = data.advantages
        if model.normalize_advantage and len(adv) > 1:
            adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        ratio = torch.exp(log_prob - data.old_log_prob)
        policy_loss = -(adv * ratio).mean()  # at ratio 1 the clip is inactive
        value_loss = model.vf_coef * torch.nn.functional.mse_loss(data.returns, values.flatten())
        ent = model.ent_coef * -(entropy.mean() if entropy is not None else -log_prob.mean())
        pg, vg, eg = (_grad_norm(x, params) for x in (policy_loss, value_loss, ent))
        total = _grad_norm(policy_loss + value_loss + ent, params)
        for key, v in zip(out, (pg, vg, eg, total, min(1.0, model.max_grad_norm / max(total, 1e-12)))):
            out[key].append(v)
    policy.zero_grad(set_to_none=True)
    res = {k: float(np.mean(v)) for k, v in out.items() if v}
    res["returns_std"] = float(np.std(buf.returns))
    res["advantages_std"] = float(np.std(buf.advantages))
    return res


class UpdateDiagnostics:
    """Mixin-free helper a training callback calls at the end of each rollout: logs
    :func:`update_diagnostics` under ``diag/`` and keeps the last values (``last``)."""

    def __init__(self, n_minibatches: int = 4):
        self.n_minibatches = n_minibatches
        self.last: dict[str, float] = {}

    def __call__(self, model, logger) -> dict[str, float]:
        self.last = update_diagnostics(model, self.n_minibatches)
        for k, v in self.last.items():
            logger.record(f"diag/{k}", v)
        return self.last
