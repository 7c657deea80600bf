"""Pixelwise contrastive loss of Dense Object Nets and the sampling of its training pixels.

For an image pair (a, b) of the same scene:

* **matches**: object pixels of a and where the same surface point is seen in b (from depth and
  the camera poses, ``geometry.find_correspondences``); loss ``‖φ_a(p) − φ_b(q)‖²``;
* **masked non-matches**: a match pixel of a against a random *object* pixel of b that is not
  its match (farther than ``nonmatch_min_pixels`` from it); loss ``max(0, M − ‖φ_a − φ_b‖)²``;
* **background non-matches**: a match pixel of a against a random *background* pixel of b;
  same hinge;
* optionally **local non-matches** (``local_per_match`` > 0, off in the reference): a match
  pixel of a against an object pixel of b at ``local_radius`` pixels from its true match (a
  ring around it), which pushes apart nearby surface points and so sharpens the argmin; they
  are counted with the masked non-matches.

Each non-match term is averaged over its *hard* negatives only (those with a positive hinge),
as in the reference implementation ("scale by hard negatives"); the match term over all matches.
Margin ``M = 0.5`` by default (reference value).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from tac_maniskill.keypoints.geometry import find_correspondences

__all__ = ["PairSamples", "sample_pair_pixels", "pixelwise_contrastive_loss", "DEFAULT_MARGIN"]

DEFAULT_MARGIN = 0.5


@dataclass
class PairSamples:
    """Pixel pairs (u, v) for one image pair; each (N, 2) long."""

    match_a: torch.Tensor
    match_b: torch.Tensor
    masked_a: torch.Tensor
    masked_b: torch.Tensor
    background_a: torch.Tensor
    background_b: torch.Tensor

    @property
    def n_matches(self) -> int:
        return len(self.match_a)


def _nonzero_uv(mask: torch.Tensor) -> torch.Tensor:
    rows, cols = torch.nonzero(mask, as_tuple=True)
    return torch.stack([cols, rows], dim=1)


def sample_pair_pixels(
    depth_a: torch.Tensor,
    mask_a: torch.Tensor,
    K_a,
    E_a,
    depth_b: torch.Tensor,
    mask_b: torch.Tensor,
    K_b,
    E_b,
    n_matches: int = 1000,
    masked_per_match: int = 1,
    background_per_match: int = 1,
    nonmatch_min_pixels: float = 3.0,
    generator: torch.Generator | None = None,
    local_per_match: int = 0,
    local_radius: tuple[float, float] = (4.0, 16.0),
    focus_a: torch.Tensor | None = None,
    focus_fraction: float = 0.0,
) -> PairSamples:
    """Sample matches (object pixels of a seen in b), masked and background non-matches.
    ``depth_*`` (H, W) metres, ``mask_*`` (H, W) bool object masks. Fewer than ``n_matches``
    come back when fewer object pixels of a are visible in b (possibly none). With ``focus_a``
    (H, W) bool (a small part of the object, e.g. the door handle) about ``focus_fraction`` of
    the candidate matches are drawn from it (when it is visible), the rest from the object."""
    g = generator
    obj_a = _nonzero_uv(mask_a)
    empty = torch.zeros(0, 2, dtype=torch.long)
    if len(obj_a) == 0:
        return PairSamples(empty, empty, empty, empty, empty, empty)
    n_cand = min(3 * n_matches, 4 * len(obj_a))
    cand = obj_a[torch.randint(len(obj_a), (n_cand,), generator=g)]
    if focus_a is not None and focus_fraction > 0:
        foc = _nonzero_uv(focus_a & mask_a)
        n_f = int(round(focus_fraction * n_cand))
        if len(foc) and n_f:
            cand = torch.cat([foc[torch.randint(len(foc), (n_f,), generator=g)], cand[: n_cand - n_f]])
            cand = cand[torch.randperm(len(cand), generator=g)]
    corr = find_correspondences(cand, depth_a, K_a, E_a, depth_b, K_b, E_b)
    pa, pb = corr.matches()
    on_b = mask_b[pb[:, 1], pb[:, 0]]  # the match must land on the object in b too
    pa, pb = pa[on_b][:n_matches], pb[on_b][:n_matches]
    m = len(pa)
    if m == 0:
        return PairSamples(empty, empty, empty, empty, empty, empty)

    obj_b = _nonzero_uv(mask_b)
    masked_a = pa.repeat(masked_per_match, 1)
    true_b = pb.repeat(masked_per_match, 1)
    masked_b = obj_b[torch.randint(len(obj_b), (len(masked_a),), generator=g)]
    far = (masked_b - true_b).float().norm(dim=1) > nonmatch_min_pixels
    masked_a, masked_b = masked_a[far], masked_b[far]
    if local_per_match > 0:
        h, w = mask_b.shape
        la = pa.repeat(local_per_match, 1)
        lt = pb.repeat(local_per_match, 1)
        r = torch.empty(len(la)).uniform_(*local_radius, generator=g)
        phi = torch.empty(len(la)).uniform_(0.0, 2 * torch.pi, generator=g)
        lb = torch.stack([lt[:, 0] + (r * torch.cos(phi)).round().long(), lt[:, 1] + (r * torch.sin(phi)).round().long()], dim=1)
        inside = (lb[:, 0] >= 0) & (lb[:, 0] < w) & (lb[:, 1] >= 0) & (lb[:, 1] < h)
        la, lb = la[inside], lb[inside]
        on = mask_b[lb[:, 1], lb[:, 0]] & ((lb - lt[inside]).float().norm(dim=1) > nonmatch_min_pixels)
        masked_a, masked_b = torch.cat([masked_a, la[on]]), torch.cat([masked_b, lb[on]])

    bg_b_all = _nonzero_uv(~mask_b)
    if len(bg_b_all) and background_per_match > 0:
        background_a = pa.repeat(background_per_match, 1)
        background_b = bg_b_all[torch.randint(len(bg_b_all), (len(background_a),), generator=g)]
    else:
        background_a = background_b = empty
    return PairSamples(pa, pb, masked_a, masked_b, background_a, background_b)


def _gather(desc: torch.Tensor, uv: torch.Tensor) -> torch.Tensor:
    """desc (D, H, W), uv (N, 2) -> (N, D)."""
    d, h, w = desc.shape
    return desc.reshape(d, h * w)[:, uv[:, 1] * w + uv[:, 0]].T


def _hinge(da: torch.Tensor, db: torch.Tensor, margin: float, hard_negative_scaling: bool) -> tuple[torch.Tensor, int]:
    if len(da) == 0:
        return da.new_zeros(()), 0
    dist = (da - db).norm(dim=1)
    h = (margin - dist).clamp_min(0.0).square()
    n_hard = int((h > 0).sum())
    denom = max(n_hard, 1) if hard_negative_scaling else len(h)
    return h.sum() / denom, n_hard


def pixelwise_contrastive_loss(
    desc_a: torch.Tensor,
    desc_b: torch.Tensor,
    s: PairSamples,
    margin: float = DEFAULT_MARGIN,
    hard_negative_scaling: bool = True,
    background_weight: float = 1.0,
) -> tuple[torch.Tensor, dict[str, float]]:
    """Loss of one image pair (descriptors (D, H, W) each) and its parts (floats, for logging)."""
    if s.n_matches == 0:
        zero = desc_a.sum() * 0.0
        return zero, {"match": 0.0, "masked_nonmatch": 0.0, "background_nonmatch": 0.0, "n_matches": 0, "hard_masked": 0, "hard_background": 0}
    match = (_gather(desc_a, s.match_a) - _gather(desc_b, s.match_b)).square().sum(1).mean()
    masked, n_hm = _hinge(_gather(desc_a, s.masked_a), _gather(desc_b, s.masked_b), margin, hard_negative_scaling)
    background, n_hb = _hinge(_gather(desc_a, s.background_a), _gather(desc_b, s.background_b), margin, hard_negative_scaling)
    loss = match + masked + background_weight * background
    stats = {
        "match": float(match.detach()),
        "masked_nonmatch": float(masked.detach()),
        "background_nonmatch": float(background.detach()),
        "n_matches": s.n_matches,
        "hard_masked": n_hm / max(len(s.masked_a), 1),
        "hard_background": n_hb / max(len(s.background_a), 1),
    }
    return loss, stats
