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

import functools
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import tyro

from tac_maniskill.training import (
    ENV_IDS,
    KEYPOINT_METHODS,
    METHODS,
    PRIORITY_LEVELS,
    check_env_id,
    check_keypoints,
    check_method,
    evaluate_policy,
    make_policy_env,
)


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


def metadata_files(checkpoint: Path) -> tuple[Path, ...]:
    """Where a checkpoint's run metadata is looked for, in order."""
    return checkpoint.with_suffix(".json"), checkpoint.parent / "config.json", checkpoint.parent.parent / "config.json"


def find_checkpoint_metadata(checkpoint: Path) -> dict | None:
    """The run config recorded with a checkpoint (env_id, method, seed, ...); None if there is none."""
    for candidate in metadata_files(checkpoint):
        if candidate.exists():
            try:
                meta = json.loads(candidate.read_text())
            except json.JSONDecodeError as e:
                raise ValueError(f"{candidate} (the metadata of checkpoint {checkpoint}) is not valid JSON: {e}") from None
            if isinstance(meta, dict) and "env_id" in meta and "method" in meta:
                return meta
    return None


def checkpoint_metadata(checkpoint: Path) -> dict:
    """The run config recorded with a checkpoint (env_id, method, seed, ...); FileNotFoundError if none."""
    meta = find_checkpoint_metadata(checkpoint)
    if meta is None:
        raise FileNotFoundError(f"no run metadata (config.json or {checkpoint.with_suffix('.json').name}) found for {checkpoint}")
    return meta


@functools.lru_cache(maxsize=None)
def _spaces(env_id: str, method: str, keypoints: str, priority_levels: int | None):
    """(observation space, action space) of a method's policy env on a task."""
    env = make_policy_env(env_id, method, split="test", variation=0, keypoints=keypoints, priority_levels=priority_levels)
    try:
        return env.observation_space, env.action_space
    finally:
        env.close()


def _levels(action_space, n: int) -> int | None:
    """The priority levels of a TAC action space over ``n`` controllers (None: not one)."""
    from gymnasium import spaces

    if isinstance(action_space, spaces.Discrete):
        return 1 if int(action_space.n) == n else None
    if isinstance(action_space, spaces.MultiDiscrete) and action_space.nvec.ndim == 1 and len(action_space.nvec) >= 2:
        return len(action_space.nvec) if list(action_space.nvec) == [n] + [n + 1] * (len(action_space.nvec) - 1) else None
    return None


def fitting_runs(observation_space, action_space) -> list[str]:
    """The tasks and methods whose policy env has these spaces ("<env id> <method>", with the
    priority levels of a TAC method). tac_manual and tac_keypoints share their spaces."""
    from gymnasium import spaces

    found = []
    for env_id in ENV_IDS:
        for method in ("ee_space", "tac_manual", "tac_keypoints_axes"):
            obs, act = _spaces(env_id, method, "ground_truth", None)
            if obs.shape != observation_space.shape:
                continue
            if method == "ee_space":
                if isinstance(action_space, spaces.Box) and action_space.shape == act.shape:
                    found.append(f"{env_id} ee_space")
                continue
            levels = _levels(action_space, int(act.n if isinstance(act, spaces.Discrete) else act.nvec[0]))
            if levels is not None:
                names = "tac_manual or tac_keypoints" if method == "tac_manual" else method
                found.append(f"{env_id} {names} with priority_levels={levels}")
    return found


def check_policy_spaces(model, checkpoint: Path, env_id: str, method: str, keypoints: str, priority_levels: int | None) -> None:
    """ValueError unless the SB3 ``model`` observes and acts in the spaces of the policy env it
    is to be evaluated in; the message names the tasks and methods the checkpoint fits."""
    obs, act = _spaces(env_id, method, keypoints, priority_levels)
    if model.observation_space.shape == obs.shape and model.action_space == act:
        return
    levels = "" if method == "ee_space" else f" (priority_levels={priority_levels or PRIORITY_LEVELS[env_id]})"
    fits = fitting_runs(model.observation_space, model.action_space)
    hint = f"it fits {' and '.join(fits)}" if fits else "it fits none of the tasks' methods"
    raise ValueError(
        f"checkpoint {checkpoint} does not fit {env_id} with method {method!r}{levels}: the policy observes "
        f"{model.observation_space.shape} and acts in {model.action_space}, the env gives {obs.shape} and takes {act}; {hint}"
    )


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
