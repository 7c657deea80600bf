"""Evaluate a trained policy on the 15 held-out test variations of its task.

    python baselines/evaluate.py --env-id TAC-DoorOpen-v1 --checkpoint runs/TAC-DoorOpen-v1/tac_manual/seed0/final.zip --out F.json

The checkpoint's run (its ``config.json`` beside it or one folder up, or the ``<zip>.json``
sidecar of a shipped policy) names the task and method it was trained for; evaluating it on
another task or with another method is an error. A checkpoint without such metadata (a bare
``.zip``) needs ``--method`` (and ``--keypoints`` for the keypoint methods; ``--priority-levels``
when not the task's default). Before any rollout the policy's observation and action spaces are
checked against the env's; a mismatch is an error naming the task and method the checkpoint
fits. Writes JSON with ``env_id``, ``method``, ``seed``, ``success_rate`` and per-variation
results; ``--video`` writes an MP4 of the first episode.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import tyro

from tac_maniskill.rl.checkpoints import check_policy_spaces, find_checkpoint_metadata, metadata_files
from tac_maniskill.rl.envs import KEYPOINT_METHODS, METHODS, check_env_id, check_keypoints, check_method
from tac_maniskill.rl.evaluation import evaluate_policy


@dataclass
class Args:
    env_id: str
    checkpoint: Path
    out: Optional[Path] = None
    method: Optional[str] = None
    """defaults to the method recorded with the checkpoint"""
    episodes_per_variation: int = 3
    variations: int = 15
    keypoints: Optional[str] = None
    """keypoint provider (descriptor / ground_truth); defaults to the one the checkpoint was trained
    with (needed for tac_keypoints / tac_keypoints_axes when the checkpoint has no metadata)"""
    priority_levels: Optional[int] = None
    """TAC priority levels the policy composes; defaults to the checkpoint's (else the task's default)"""
    handle_family: Optional[str] = None
    seed: int = 0
    video: Optional[Path] = None
    deterministic: bool = True
    """the policy's most likely action (default) or, with --no-deterministic, actions sampled
    from it as in training"""


def main(args: Args) -> dict:
    check_env_id(args.env_id)
    if not args.checkpoint.exists():
        raise FileNotFoundError(f"checkpoint {args.checkpoint} does not exist")
    if args.method is not None:
        check_method(args.method)
    if args.keypoints is not None:
        check_keypoints(args.keypoints, "--keypoints")
    if args.priority_levels is not None and (args.priority_levels < 1 or args.method == "ee_space"):
        raise ValueError(f"--priority-levels {args.priority_levels}: allowed an int >= 1, for a TAC method only")
    meta = find_checkpoint_metadata(args.checkpoint)
    if meta is None:
        where = ", ".join(str(p) for p in metadata_files(args.checkpoint))
        if args.method is None:
            raise ValueError(f"checkpoint {args.checkpoint} has no run metadata (looked for {where}): "
                             f"pass --method (one of {list(METHODS)})")
        if args.method in KEYPOINT_METHODS and args.keypoints is None:
            raise ValueError(f"checkpoint {args.checkpoint} has no run metadata (looked for {where}): "
                             f"--method {args.method} also needs --keypoints (descriptor or ground_truth)")
        meta = {"env_id": args.env_id, "method": args.method}
    method = args.method or meta["method"]
    check_method(method)
    if meta["env_id"] != args.env_id:
        raise ValueError(f"checkpoint {args.checkpoint} was trained on {meta['env_id']}, not {args.env_id}")
    if meta["method"] != method:
        raise ValueError(f"checkpoint {args.checkpoint} was trained with method {meta['method']!r}, not {method!r}")
    if args.episodes_per_variation < 1 or not 1 <= args.variations <= 15:
        raise ValueError("episodes_per_variation must be >= 1 and variations in [1, 15]")
    keypoints = args.keypoints or meta.get("keypoints") or "ground_truth"  # runs before the field was recorded used ground truth
    levels = meta.get("priority_levels")
    if args.priority_levels is not None:
        if levels is not None and levels != args.priority_levels:
            raise ValueError(f"checkpoint {args.checkpoint} was trained with priority_levels={levels}, not {args.priority_levels}")
        levels = args.priority_levels
    from stable_baselines3 import PPO

    model = PPO.load(args.checkpoint, device="cpu")
    check_policy_spaces(model, args.checkpoint, args.env_id, method, keypoints, levels)
    if not args.deterministic:
        import torch

        torch.manual_seed(args.seed)  # sampled actions: the same seed gives the same episodes
    res = evaluate_policy(model, args.env_id, method, range(args.variations), args.episodes_per_variation, seed=args.seed,
                          deterministic=args.deterministic, keypoints=keypoints, priority_levels=levels,
                          handle_family=args.handle_family, video_path=args.video, progress=True)
    out = {"env_id": args.env_id, "method": method, "seed": meta.get("seed"), "checkpoint": str(args.checkpoint),
           "handle_family": args.handle_family, "keypoints": keypoints, "deterministic": args.deterministic, **res}
    print(f"{args.env_id} {method} ({'deterministic' if args.deterministic else 'sampled'} actions): "
          f"success {res['success_rate']:.3f} over {len(res['results'])} episodes")
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(out, indent=2) + "\n")
    return out


if __name__ == "__main__":
    main(tyro.cli(Args))
