"""Helpers for batched data: tensors whose leading dimension is the parallel env."""

from __future__ import annotations

from typing import Any

import torch

__all__ = ["masked_update"]


def masked_update(old: Any, new: Any, live: torch.Tensor) -> Any:
    """``new`` where ``live`` (per env, leading dimension) else ``old``, recursively through dicts."""
    if isinstance(new, dict):
        return {k: masked_update(old[k], v, live) if k in old else v for k, v in new.items()}
    if isinstance(new, torch.Tensor) and new.dim() >= 1 and new.shape[0] == live.shape[0]:
        mask = live.view(-1, *([1] * (new.dim() - 1)))
        return torch.where(mask, new, old)
    return new
