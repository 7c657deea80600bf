"""A descriptor-keypoint policy evaluated with its family's full reference (the first reference
averaged with its ``more_views``) and with the first reference alone, greedy and sampled.

    python baselines/eval_reference_views.py --checkpoint assets/policies/TAC-BlockTumble-v1_tac_keypoints_axes.zip \
        --out results/ppo/experiments/block_policy_reference_views.json

Writes ``{"views=<bool> deterministic=<bool>": {"success_rate", "per_episode"}}`` under
``results`` (per_episode: 1/0 per episode, variations in order, ``--episodes-per-variation``
each; reset seeds as ``evaluate.py``; sampled actions seeded with ``torch.manual_seed(seed)``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import torch
import tyro

import tac_maniskill  # noqa: F401
from tac_maniskill.keypoints import DescriptorKeypoints
from tac_maniskill.rl.evaluation import evaluate_policy


@dataclass
class Args:
    checkpoint: Path
    out: Path
    env_id: str = "TAC-BlockTumble-v1"
    method: str = "tac_keypoints_axes"
    episodes_per_variation: int = 3
    seed: int = 0


def main(args: Args) -> dict:
    from stable_baselines3 import PPO

    torch.set_num_threads(1)
    model = PPO.load(args.checkpoint, device="cpu")
    results = {}
    for views in (True, False):
        for deterministic in (True, False):
            torch.manual_seed(args.seed)
            r = evaluate_policy(model, args.env_id, args.method, range(15), args.episodes_per_variation, seed=args.seed,
                                deterministic=deterministic, keypoints=DescriptorKeypoints(views=views), progress=True)
            results[f"views={views} deterministic={deterministic}"] = {
                "success_rate": round(r["success_rate"], 3), "per_episode": "".join("1" if e["success"] else "0" for e in r["results"])}
            print(f"views={views} deterministic={deterministic}: {r['success_rate']:.3f}")
    doc = {"checkpoint": str(args.checkpoint), "env_id": args.env_id, "method": args.method, "episodes_per_variation": args.episodes_per_variation,
           "seed": args.seed, "results": results}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=1) + "\n")
    return doc


if __name__ == "__main__":
    main(tyro.cli(Args))
