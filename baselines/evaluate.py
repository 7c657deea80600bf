"""Evaluate a trained policy on the 15 held-out test variations of its task.

    python baselines/evaluate.py --env-id TAC-DoorOpen-v1 --checkpoint runs/TAC-DoorOpen-v1/tac_manual/seed0/final.zip --out F.json

The checkpoint's run (its ``config.json`` beside it or one folder up, or the ``<zip>.json``
sidecar of a shipped policy) names the task and method it was trained for; evaluating it on
another task or with another method is an error. A checkpoint without such metadata (a bare
``.zip``) needs ``--method`` (and ``--keypoints`` for the keypoint methods; ``--priority-levels``
when not the task's default). Before any rollout the policy's observation and action spaces are
checked against the env's; a mismatch is an error naming the task and method the checkpoint
fits. Writes JSON with ``env_id``, ``method``, ``seed``, ``success_rate`` and per-variation
results (a failed episode that ended with the policy at a fixed point, choosing the same
controllers while nothing moved, has ``still_from``: the step that began); ``--video`` writes an
MP4 of the first episode, ``--trace F.jsonl`` every episode step by step. ``--split train --variation-ids 4 9``
runs chosen training variations instead (e.g. to see which of them a policy fails).

``--variation-group`` picks the task's group of held-out variations (button and block:
``default`` or ``varied``; the door: ``simple``, ``complex``, ``config_a``, ``config_b``,
``varied``, which ``--handle-family`` also names), e.g.::

    python baselines/evaluate.py --env-id TAC-BlockTumble-v1 --checkpoint C --variation-group varied --out F.json
"""

from __future__ import annotations

import contextlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Optional

import tyro

from tac_maniskill.rl.checkpoints import check_policy_spaces, find_checkpoint_metadata, metadata_files
from tac_maniskill.rl.envs import (KEYPOINT_METHODS, METHODS, check_env_id, check_keypoints, check_method, check_variation_indices,
                                   env_default_kwargs)
from tac_maniskill.rl.evaluation import evaluate_policy
from tac_maniskill.tasks import task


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
    """door only: the handle family, i.e. the door's variation group (simple, the default, complex,
    config_a, config_b, varied); the same as --variation-group"""
    variation_group: Optional[str] = None
    """the task's group of held-out variations: button and block default (the default) or varied;
    the door as --handle-family"""
    seed: int = 0
    split: Literal["test", "train"] = "test"
    """the held-out test variations (default) or, with train, training variations"""
    variation_ids: tuple[int, ...] = ()
    """evaluate these variation indices of the split instead of the first --variations"""
    video: Optional[Path] = None
    trace: Optional[Path] = None
    """write every episode's steps (action, TAC controllers, reward, progress measures) to this JSONL file, one episode a line"""
    deterministic: bool = True
    """the policy's most likely action (default) or, with --no-deterministic, actions sampled
    from it as in training"""
    ik_retry: bool = False
    """the arm sends a step its CPU IK cannot solve at 1/2, then 1/4 of its size instead of holding
    still (the tasks' ik_retry, tac_maniskill.envs.ik_retry); the policies here were trained without it"""


def variation_group(env_id: str, handle_family: Optional[str], group: Optional[str]) -> Optional[str]:
    """The variation group ``--handle-family`` / ``--variation-group`` name for ``env_id`` (None:
    the task's default); ValueError naming the allowed groups for an unknown one."""
    from tac_maniskill.assets.variations import TASK_GROUPS

    t = task(env_id)
    if handle_family is not None:
        if t.task != "door_open":
            raise ValueError(f"--handle-family {handle_family!r} is for TAC-DoorOpen-v1, not {env_id}: "
                             f"pass --variation-group (allowed {list(TASK_GROUPS[t.task])})")
        if group is not None and group != handle_family:
            raise ValueError(f"--handle-family {handle_family!r} and --variation-group {group!r} name different groups; give one")
        group = handle_family
    if group is not None and group not in TASK_GROUPS[t.task]:
        raise ValueError(f"variation group {group!r} for {env_id}: allowed {list(TASK_GROUPS[t.task])}")
    return group


def main(args: Args) -> dict:
    check_env_id(args.env_id)
    group = variation_group(args.env_id, args.handle_family, args.variation_group)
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
    variations = check_variation_indices(args.env_id, args.split, (group,) if group else (), args.variation_ids, "--variation-ids") \
        or range(args.variations)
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
    door = task(args.env_id).task == "door_open"
    groups = contextlib.nullcontext() if door or group is None else env_default_kwargs(args.env_id, variation_group=group)
    traces: list | None = [] if args.trace is not None else None
    with groups:
        res = evaluate_policy(model, args.env_id, method, variations, args.episodes_per_variation, seed=args.seed, split=args.split,
                              deterministic=args.deterministic, keypoints=keypoints, priority_levels=levels,
                              handle_family=group if door else None, video_path=args.video, progress=True, traces=traces,
                              ik_retry=args.ik_retry)
    out = {"env_id": args.env_id, "method": method, "seed": meta.get("seed"), "checkpoint": str(args.checkpoint),
           "handle_family": group if door else None, "variation_group": group or task(args.env_id).default_group, "split": args.split,
           "keypoints": keypoints, "deterministic": args.deterministic, "ik_retry": args.ik_retry, **res}
    print(f"{args.env_id} {method} ({'deterministic' if args.deterministic else 'sampled'} actions): "
          f"success {res['success_rate']:.3f} over {len(res['results'])} episodes")
    still = [r for r in res["results"] if "still_from" in r]
    if still:  # failures at a fixed point: the same controllers, nothing moving, to the end
        print(f"{len(still)} failed episodes ended at a fixed point: " +
              ", ".join(f"variation {r['variation']} episode {r['episode']} from step {r['still_from']}" for r in still))
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(out, indent=2) + "\n")
    if traces is not None:
        args.trace.parent.mkdir(parents=True, exist_ok=True)
        args.trace.write_text("".join(json.dumps(t) + "\n" for t in traces))
    return out


if __name__ == "__main__":
    main(tyro.cli(Args))
