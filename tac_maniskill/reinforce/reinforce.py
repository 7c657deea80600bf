"""REINFORCE for ψθ with a frozen task policy (paper V-B, appendix C).

One iteration: for each of N episodes ψθ samples the keypoint cells c ~ πθ(· | image) at reset,
the frozen policy runs the episode with those targets, and the episode return R is recorded.
The loss is

    L(θ) = −(1/N) Σ_n (R_n − b) · Σ_k log πθ(c_{n,k} | image_n)

with the baseline b_n the mean return of the iteration's *other* episodes (``baseline="batch"``,
the default: leave-one-out, so b_n does not depend on c_n and the gradient stays unbiased) or an
exponential moving average of past iterations' mean returns (``"ema"``); either lowers the
gradient's variance. Adam, lr 1e-3, ×0.3 at iterations 200 and
1000 (:func:`make_optimizer`).
"""

from __future__ import annotations

import torch

from tac_maniskill.reinforce.keypoint_net import KeypointNet

BASELINES = ("batch", "ema", "none")
PAPER_LR = 1e-3
PAPER_MILESTONES = (200, 1000)
PAPER_LR_DECAY = 0.3
PAPER_EPISODES_PER_ITERATION = 24

__all__ = ["BASELINES", "reinforce_loss", "ReturnBaseline", "make_optimizer", "log_prob", "gradient_from_sums", "choice_spread",
           "reinforce_on_fixed_reward"]


def log_prob(logits: torch.Tensor, cells: torch.Tensor) -> torch.Tensor:
    """Σ_k log πθ(c_k | image): (B, K, 32, 32) or flat (B, K, 1024) logits (−inf for cells
    the choice was restricted from), (B, K) cells → (B,)."""
    return torch.log_softmax(logits.flatten(2), dim=-1).gather(-1, cells[..., None]).squeeze(-1).sum(-1)


def choice_spread(logits: torch.Tensor) -> dict[str, torch.Tensor]:
    """How spread the keypoint choice is, per image, summed over keypoints, from (B, K, 32, 32)
    or flat (B, K, 1024) logits (−inf for cells the choice was restricted from): ``entropy``
    (nats; 0 = one cell), ``max_entropy`` (log of the number of cells allowed: a uniform
    choice) and ``p_max`` (the most likely cell's probability, mean over keypoints). (B,) each."""
    flat = logits.detach().flatten(2)
    logp = torch.log_softmax(flat, dim=-1)
    p = logp.exp()
    entropy = -(p * logp.masked_fill(p == 0, 0.0)).sum(-1)
    allowed = torch.isfinite(flat).sum(-1).clamp_min(1)
    return {"entropy": entropy.sum(-1), "max_entropy": allowed.double().log().sum(-1).to(flat.dtype), "p_max": p.amax(-1).mean(-1)}


def reinforce_loss(logits: torch.Tensor, cells: torch.Tensor, returns: torch.Tensor, baseline: torch.Tensor | float) -> torch.Tensor:
    """The REINFORCE surrogate loss (module docstring); its gradient raises the probability of
    cells whose return beat the baseline. ``returns`` (B,), ``baseline`` a scalar or (B,)."""
    if returns.shape != cells.shape[:1]:
        raise ValueError(f"returns {tuple(returns.shape)} must be ({cells.shape[0]},), one per image")
    advantage = (returns - baseline).detach()
    return -(advantage * log_prob(logits, cells)).mean()


class ReturnBaseline:
    """The baseline b: ``"batch"`` (per episode, the mean return of the iteration's other
    episodes), ``"ema"`` (moving average of past iterations' means, decay ``beta``; the first
    iteration uses its own mean) or ``"none"``. Calling it with the iteration's returns (B,)
    gives the baseline (B,) for them."""

    def __init__(self, kind: str = "batch", beta: float = 0.9):
        if kind not in BASELINES:
            raise ValueError(f"baseline={kind!r}: allowed {list(BASELINES)}")
        if not 0.0 <= beta < 1.0:
            raise ValueError(f"beta={beta} must be in [0, 1)")
        self.kind, self.beta = kind, beta
        self.value: float | None = None

    def __call__(self, returns: torch.Tensor) -> torch.Tensor:
        a, c = self.affine(returns)
        return returns - (a * returns - c)

    def affine(self, returns: torch.Tensor) -> tuple[float, float]:
        """(a, c) with the advantages ``A_n = R_n − b_n = a R_n − c`` for the iteration's
        returns (B,) (every kind here is affine in them); advances the moving average like a
        call does. With per-episode gradients g_n of log πθ, Σ A_n g_n = a Σ R_n g_n − c Σ g_n."""
        n = returns.shape[0]
        mean = float(returns.mean())
        if self.kind == "none":
            return 1.0, 0.0
        if self.kind == "batch":  # b_n = (S − R_n) / (n − 1)
            if n < 2:
                raise ValueError("the batch baseline needs at least 2 episodes per iteration")
            return n / (n - 1), float(returns.sum()) / (n - 1)
        b = mean if self.value is None else self.value
        self.value = mean if self.value is None else self.beta * self.value + (1 - self.beta) * mean
        return 1.0, b

    def state_dict(self) -> dict:
        return {"kind": self.kind, "beta": self.beta, "value": self.value}

    def load_state_dict(self, state: dict) -> None:
        self.kind, self.beta, self.value = state["kind"], state["beta"], state["value"]


def make_optimizer(net: KeypointNet, lr: float = PAPER_LR, milestones=PAPER_MILESTONES, decay: float = PAPER_LR_DECAY):
    """Adam with the paper's step schedule (stepped once per iteration)."""
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    sched = torch.optim.lr_scheduler.MultiStepLR(opt, milestones=list(milestones), gamma=decay)
    return opt, sched


def gradient_from_sums(sum_rg: torch.Tensor, sum_g: torch.Tensor, n: int, a: float, c: float) -> torch.Tensor:
    """∇θ of :func:`reinforce_loss` from the sums Σ R_n g_n and Σ g_n of N episodes' gradients
    g_n = ∇θ log πθ(c_n | image_n), for advantages ``a R_n − c`` (:meth:`ReturnBaseline.affine`)."""
    return -(a * sum_rg - c * sum_g) / n


def reinforce_on_fixed_reward(net: KeypointNet, images: torch.Tensor, allowed: torch.Tensor, rewarded: torch.Tensor, updates: int,
                              draws: int, generator: torch.Generator, lr: float = PAPER_LR) -> list[dict]:
    """REINFORCE on fixed images against a known reward, without a simulator: can ψθ learn
    where the reward is? ``images`` (N, 3, 128, 128) in [0, 1]; the choice is restricted to
    ``allowed`` (N, 1024) cells, and a drawn cell earns 1 when it is in ``rewarded`` (N, 1024),
    else 0. Each update draws ``draws`` cells per image (the trainer's batch: N × draws
    episodes), uses the leave-one-out baseline and takes one Adam step (``lr``; ψθ's first
    output). One row per update, measured on that update's forward pass, before its step:
    ``reward`` (mean of the draws), ``p_rewarded`` (the rewarded cells' probability, mean over
    images), ``entropy`` / ``max_entropy`` (nats, mean), ``grad_norm`` (of the step) and
    ``last_block_active`` (the share of the last up-block's units > 0 on the allowed cells)."""
    from tac_maniskill.reinforce.learned_provider import masked_logits

    opt = torch.optim.Adam(net.parameters(), lr=lr)
    seen: dict[str, torch.Tensor] = {}
    hook = net.up2.register_forward_hook(lambda m, i, o: seen.__setitem__("up2", o))
    img = torch.arange(len(images)).repeat_interleave(draws)
    rows = []
    try:
        for _ in range(updates):
            logits = masked_logits(net(images), allowed)[:, :1]
            probs = logits.detach().softmax(-1)[:, 0]
            cells = torch.multinomial(probs[img], 1, generator=generator)
            reward = rewarded[img, cells[:, 0]].float()
            opt.zero_grad()
            reinforce_loss(logits[img], cells, reward, ReturnBaseline("batch")(reward)).backward()
            grad_norm = float(torch.cat([p.grad.flatten() for p in net.parameters() if p.grad is not None]).norm())
            opt.step()
            spread = choice_spread(logits)
            rows.append({"reward": float(reward.mean()), "p_rewarded": float((probs * rewarded).sum(-1).mean()),
                         "entropy": float(spread["entropy"].mean()), "max_entropy": float(spread["max_entropy"].mean()),
                         "grad_norm": grad_norm,
                         "last_block_active": float((seen["up2"].detach().flatten(2) > 0).float().mean(1)[allowed].mean())})
    finally:
        hook.remove()
    return rows
