"""The random-policy floor: a uniformly random policy on the held-out variations of every task
and action space, the line a learned policy has to clear.

    python baselines/evaluate_random.py --out results/ppo/random

For each task and method (``ee_space``: uniform ``pd_ee_delta_pose`` actions in [-1, 1]^7,
held ``HOLD_STEPS`` control steps like a policy's; the TAC methods: uniform over their
controller set at every priority level) the same 15 held-out test variations as
``train_ppo``'s evaluations, episodes seeded as there. Writes ``<out>/<env id>/<method>.json``
(``success_rate`` and per-episode results); ``report.py`` puts them in the table as
``random_<method>`` rows and as flat lines in the learning-curve PNGs.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import tyro

from tac_maniskill.cli import EnvId, Method, check_choices
from tac_maniskill.rl.envs import KEYPOINT_METHODS, METHODS, check_env_id, check_method
from tac_maniskill.rl.evaluation import evaluate_policy
from tac_maniskill.tasks import ENV_IDS


class UniformPolicy:
    """``predict`` as SB3's, sampling the action space uniformly from its own seeded stream
    (``deterministic`` is ignored: a uniform policy has no most likely action)."""

    def __init__(self, action_space, seed: int):
        self.action_space = action_space
        self.action_space.seed(seed)

    def predict(self, obs, deterministic: bool = True):
        return self.action_space.sample(), None


@dataclass
class Args:
    """Evaluate a uniformly random policy on the held-out variations of every task and method."""

    out: Path = Path("results/ppo/random")
    env_ids: list[EnvId] = field(default_factory=lambda: list(ENV_IDS))
    methods: list[Method] = field(default_factory=lambda: list(METHODS))
    variations: int = 15
    episodes_per_variation: int = 1
    seed: int = 0
    keypoints: str = "descriptor"
    """keypoint provider of tac_keypoints / tac_keypoints_axes (the trained runs' default)"""
    force: bool = False
    """re-evaluate pairs whose JSON exists (default: skip them, so an interrupted run resumes)"""


def evaluate_random(env_id: str, method: str, variations: int = 15, episodes_per_variation: int = 1, seed: int = 0,
                    keypoints: str = "descriptor") -> dict:
    from tac_maniskill.rl.envs import make_policy_env

    check_env_id(env_id)
    check_method(method)
    env = make_policy_env(env_id, method, split="test", variation=0, keypoints="ground_truth")
    policy = UniformPolicy(env.action_space, seed)
    env.close()
    kp = keypoints if method in KEYPOINT_METHODS else "ground_truth"
    res = evaluate_policy(policy, env_id, method, range(variations), episodes_per_variation, seed=seed, keypoints=kp, progress=True)
    return {"env_id": env_id, "method": method, "policy": "uniform random", "keypoints": kp, "seed": seed, **res}


def main(args: Args) -> dict:
    check_choices(args)
    if not 1 <= args.variations <= 15 or args.episodes_per_variation < 1:
        raise ValueError(f"variations={args.variations} must be in [1, 15] and episodes_per_variation={args.episodes_per_variation} >= 1")
    done = {}
    for env_id in args.env_ids:
        for method in args.methods:
            path = args.out / env_id / f"{method}.json"
            if path.exists() and not args.force:
                done[env_id, method] = json.loads(path.read_text())
                continue
            res = evaluate_random(env_id, method, args.variations, args.episodes_per_variation, args.seed, args.keypoints)
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(res, indent=2) + "\n")
            done[env_id, method] = res
            print(f"{env_id} random {method}: success {res['success_rate']:.3f} over {len(res['results'])} episodes")
    return {f"{e}/{m}": float(np.round(r["success_rate"], 4)) for (e, m), r in done.items()}


if __name__ == "__main__":
    print(json.dumps(main(tyro.cli(Args)), indent=2))
