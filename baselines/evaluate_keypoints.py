"""Success of a frozen single-keypoint policy with learned (ψθ) or descriptor keypoints.

    python baselines/evaluate_keypoints.py --env-id TAC-DoorOpen-v1 --handle-family config_a \\
        --keypoint-net assets/reinforce/TAC-DoorOpen-v1-config_a.pt --out F.json
    python baselines/evaluate_keypoints.py --env-id TAC-DoorOpen-v1 --handle-family config_a \\
        --source descriptor --policy <single-keypoint policy .zip> --out F.json

``--source learned`` (default): ψθ's most likely superpixel at reset (a checkpoint written by
``train_keypoints_reinforce.py``: a run's ``final.pt``, which names its policy, or its resume
point ``checkpoints/latest.pt``, whose run's ``state.json`` does); ``--source descriptor``: the dense
descriptor provider's keypoint of the same name (no learning), the paper's comparison;
``--source ground_truth``: the generator's semantic point (the policy's training condition).
``--episodes-per-variation`` episodes (default one) on each of the ``--variations`` held-out test
variations; writes JSON with ``env_id``, ``handle_family``, ``source``, ``success_rate`` and
per-episode results (``variation``, ``episode``; learned keypoints also ``distance_m``, the
chosen point's distance from the ground-truth keypoint at reset). ``--overlay F.png`` (learned
keypoints) draws every evaluated image with ψθ's chosen cell, the ground-truth keypoint projected
into it and their distance, over ψθ's heat map.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Optional

import numpy as np
import torch
import tyro
from tqdm import tqdm

import train_keypoints_reinforce as T

from tac_maniskill.keypoints.provider import GroundTruthKeypoints, resolve_provider
from tac_maniskill.reinforce.keypoint_net import KeypointNet


@dataclass
class Args:
    env_id: str = "TAC-DoorOpen-v1"
    handle_family: Optional[str] = None
    source: Literal["learned", "descriptor", "ground_truth"] = "learned"
    keypoint_net: Optional[Path] = None
    """ψθ checkpoint (final.pt of a REINFORCE run, or a shipped copy); needed for --source learned"""
    policy: Optional[Path] = None
    """the frozen single-keypoint policy; default: the one the ψθ checkpoint was trained with"""
    variations: int = 15
    episodes_per_variation: int = 1
    """episodes per held-out variation; episode k of variation v has seed seed + 1000 k + v"""
    sampled_actions: Optional[bool] = None
    """the frozen policy samples its actions (seeded per episode); default: as the ψθ checkpoint
    was trained (learned), else greedy"""
    seed: int = 0
    ik_retry: Optional[bool] = None
    """the arm sends a step its CPU IK cannot solve at 1/2, then 1/4 of its size instead of holding
    still (the tasks' ik_retry, tac_maniskill.envs.ik_retry; the frozen policies and ψθ were trained
    without it); default: as the ψθ checkpoint was shipped (ship.py keypoint-net --ik-retry), else off"""
    out: Optional[Path] = None
    overlay: Optional[Path] = None
    """--source learned: a PNG of the evaluated images, ψθ's chosen cell against the ground-truth keypoint"""


class SelectKeypoint:
    """One named keypoint of another provider (in the env's ``keypoint_names`` order)."""

    def __init__(self, provider, name: str):
        self.provider, self.name = resolve_provider(provider), name
        self.refresh = getattr(self.provider, "refresh", "reset")

    def __call__(self, env, obs=None) -> torch.Tensor:
        names = list(env.keypoint_names)
        if self.name not in names:
            raise ValueError(f"unknown keypoint {self.name!r}; this env has {names}")
        return self.provider(env, obs)[:, [names.index(self.name)]]


def run_settings(path: Path, ck: dict) -> dict:
    """A ψθ checkpoint with the settings it was trained under: a ``final.pt`` (or shipped copy)
    carries them; a run's resume point (``<run>/checkpoints/latest.pt``) takes them from its
    run's ``state.json``."""
    if "policy" in ck:
        return ck
    state_path = path.parent.parent / "state.json"
    if not state_path.exists():
        raise ValueError(f"{path} names no frozen policy and has no run state.json beside it ({state_path}): "
                         "give a final.pt, a shipped ψθ or a run's checkpoints/latest.pt")
    config = json.loads(state_path.read_text())["config"]
    keys = ("env_id", "handle_family", "object_cells", "sampled_actions", "policy")
    return {**ck, **{k: config[k] for k in keys}, "iterations": ck.get("iteration")} | ({"ik_retry": True} if config.get("ik_retry") else {})


def main(args: Args) -> dict:
    for name in ("variations", "episodes_per_variation"):
        if getattr(args, name) < 1:
            raise ValueError(f"{name}={getattr(args, name)}: must be >= 1")
    if args.source == "learned":
        if args.keypoint_net is None or not args.keypoint_net.exists():
            raise FileNotFoundError(f"--source learned needs --keypoint-net (a ψθ checkpoint); got {args.keypoint_net}")
        ck = run_settings(args.keypoint_net, torch.load(args.keypoint_net, weights_only=False))
        for key in ("env_id", "handle_family"):
            if key in ck and ck[key] != getattr(args, key):
                raise ValueError(f"{args.keypoint_net} was trained for {key}={ck[key]!r}, not {getattr(args, key)!r}")
        policy_path = args.policy or Path(ck["policy"])
    else:
        if args.policy is None:
            raise ValueError(f"--source {args.source} needs --policy (the frozen single-keypoint policy)")
        if args.overlay is not None:
            raise ValueError(f"--overlay draws ψθ's choices: it needs --source learned, not {args.source}")
        policy_path = args.policy
    learned = args.source == "learned"
    sampled = args.sampled_actions
    ik_retry = bool(ck.get("ik_retry", False)) if args.ik_retry is None and learned else bool(args.ik_retry)
    if sampled is None:  # as the ψθ checkpoint was trained; greedy for the other sources
        sampled = bool(ck.get("sampled_actions", False)) if learned else False
    targs = T.Args(env_id=args.env_id, policy=policy_path, handle_family=args.handle_family,
                   object_cells=bool(ck.get("object_cells", False)) if learned else False, sampled_actions=sampled,
                   ik_retry=ik_retry)
    T._validate(targs)
    policy, meta = T.load_frozen_policy(targs)
    name = T.policy_keypoint(meta)
    if args.source == "learned":
        net = KeypointNet.from_state_dict(ck["net"])
        net.eval()
    results, samples = [], []
    runs = [(v, k) for v in range(args.variations) for k in range(args.episodes_per_variation)]
    for v, k in tqdm(runs, desc=f"{args.env_id} {args.handle_family or ''} {args.source}"):
        seed = args.seed + 1000 * k
        if args.source == "learned":
            ev = T.evaluate_greedy(targs, net, policy, [v], seed=seed, keep_samples=args.overlay is not None, truth=name)
            res = ev["results"][0]
            samples += ev.get("samples", [])
        else:
            provider = GroundTruthKeypoints([name]) if args.source == "ground_truth" else SelectKeypoint("descriptor", name)
            env = T.make_policy_env(args.env_id, "tac_keypoints_axes", split="test", variation=v, keypoints=provider,
                                    handle_family=args.handle_family, ik_retry=ik_retry)
            r = T.policy_episode(env, policy, seed + v, sampled)
            env.close()
            res = {"variation": v, "success": r["success"], "return": round(r["return"], 3), "steps": r["steps"]}
        results.append({**res, "episode": k})
    out = {"env_id": args.env_id, "handle_family": args.handle_family, "source": args.source, "keypoint": name, "sampled_actions": sampled,
           "ik_retry": ik_retry, "policy": str(policy_path), "keypoint_net": str(args.keypoint_net) if args.keypoint_net else None,
           "success_rate": float(np.mean([r["success"] for r in results])), "results": results}
    print(f"{args.env_id} {args.handle_family or ''} {args.source}: success {out['success_rate']:.3f} over {len(results)} episodes "
          f"({args.episodes_per_variation} per held-out variation)")
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(out, indent=1) + "\n")
    if args.overlay is not None:
        args.overlay.parent.mkdir(parents=True, exist_ok=True)
        T.plot_keypoints(net, samples, results, args.overlay, f"{args.env_id} {args.handle_family or ''}\n{args.keypoint_net}\n"
                         f"held-out success {out['success_rate']:.2f}, mean distance from {name} "
                         f"{100 * np.mean([r['distance_m'] for r in results]):.1f} cm", n=len(samples), per_row=5)
    return out


if __name__ == "__main__":
    main(tyro.cli(Args))
