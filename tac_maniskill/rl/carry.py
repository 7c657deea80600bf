"""Compact copies of torch resume points, small enough to commit with the repository.

A REINFORCE resume point (``train_keypoints_reinforce``'s ``checkpoints/latest.pt``: ψθ's
weights, its Adam moments, the learning-rate schedule and the return baseline) is ~19 MB in
float32, two thirds of it Adam's two moments. :func:`compact_checkpoint` keeps everything but
the floating-point tensors of :data:`MIN_NARROWED` elements or more as it is and stores those at
half width (~9.3 MB for ψθ): the network's weights
(top-level ``net``) in float16 (11 significand bits: a rounding of ~5e-4 of a weight, far below
one Adam step at the paper's learning rates), everything else (the optimiser's moments, whose
second moment can sit below float16's range) in bfloat16. :func:`expand_checkpoint` gives the
checkpoint back in its original dtypes, ready for ``load_state_dict``; a run resumed from it
continues from weights and moments within that rounding of the ones it was saved with.
"""

from __future__ import annotations

import io
import os
from pathlib import Path

import torch

__all__ = ["CARRY_SUFFIX", "compact_checkpoint", "expand_checkpoint", "write_compact", "read_compact"]

#: the compact copy of ``<name>.pt`` is ``<name>.carry.pt``
CARRY_SUFFIX = ".carry.pt"
_FORMAT = 1
_TAG = "__carried_tensor__"
_FLOAT16_MAX = torch.finfo(torch.float16).max
#: tensors with fewer elements are kept at full width
MIN_NARROWED = 64


def _narrow(t: torch.Tensor, weights: bool):
    # small tensors stay exact: they weigh nothing, and Adam's ``step`` is a float tensor whose
    # count bfloat16 would round past 256
    if not t.is_floating_point() or t.dtype in (torch.float16, torch.bfloat16) or t.numel() < MIN_NARROWED:
        return t
    use_fp16 = weights and bool(torch.isfinite(t).all()) and float(t.abs().max()) <= _FLOAT16_MAX
    return {_TAG: t.to(torch.float16 if use_fp16 else torch.bfloat16), "dtype": str(t.dtype).removeprefix("torch.")}


def _walk(obj, fn):
    if isinstance(obj, dict):
        if _TAG in obj:
            return fn(obj)
        out = obj.__class__()  # OrderedDict state dicts, the scheduler's Counter of milestones
        for k, v in obj.items():
            out[k] = _walk(v, fn)
        return out
    if isinstance(obj, (list, tuple)):
        return type(obj)(_walk(v, fn) for v in obj)
    return fn(obj)


def compact_checkpoint(ckpt: dict) -> dict:
    """``ckpt`` with its float tensors at half width (``net`` float16, the rest bfloat16)."""
    if not isinstance(ckpt, dict):
        raise TypeError(f"a checkpoint to compact is a dict (net, opt, ...), not {type(ckpt).__name__}")
    body = {k: _walk(v, lambda x, weights=(k == "net"): _narrow(x, weights) if torch.is_tensor(x) else x) for k, v in ckpt.items()}
    return {"carry_format": _FORMAT, "checkpoint": body}


def expand_checkpoint(compact: dict) -> dict:
    """The checkpoint :func:`compact_checkpoint` was given, its tensors back in their dtypes."""
    if not isinstance(compact, dict) or compact.get("carry_format") != _FORMAT:
        got = compact.get("carry_format") if isinstance(compact, dict) else type(compact).__name__
        raise ValueError(f"not a compact checkpoint of format {_FORMAT} (carry_format {got!r})")

    def widen(x):
        if isinstance(x, dict) and _TAG in x:
            return x[_TAG].to(getattr(torch, x["dtype"]))
        return x

    return {k: _walk(v, widen) for k, v in compact["checkpoint"].items()}


def _save_atomically(obj, dest: Path) -> None:
    # through a buffer: torch.save names the archive inside a file after the file, so writing to a
    # per-process temp file would give the same checkpoint different bytes (a new blob in git on
    # every save); in a buffer the archive is always "archive"
    buffer = io.BytesIO()
    torch.save(obj, buffer)
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = dest.with_name(f".{dest.name}.{os.getpid()}.tmp")  # two lanes restoring at once write apart
    tmp.write_bytes(buffer.getvalue())
    tmp.replace(dest)


def write_compact(src: Path, dest: Path) -> None:
    """Write the compact copy of the checkpoint file ``src`` to ``dest`` (atomically; the same
    checkpoint gives the same bytes)."""
    _save_atomically(compact_checkpoint(torch.load(src, map_location="cpu", weights_only=False)), Path(dest))


def read_compact(src: Path, dest: Path) -> None:
    """Write the full checkpoint of the compact file ``src`` to ``dest`` (atomically)."""
    _save_atomically(expand_checkpoint(torch.load(src, map_location="cpu", weights_only=False)), Path(dest))
