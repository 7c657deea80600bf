"""How a door policy meets the latch: held-out episodes, counting the latch's "slips".

    python baselines/door_latch_slips.py --checkpoint runs/TAC-DoorOpen-v1/ee_space/seed0/final.zip --out F.json
    python baselines/door_latch_slips.py --checkpoint assets/policies/TAC-DoorOpen-v1_tac_keypoints_axes.zip --keypoints ground_truth --out F.json

A slip is a physics step after which the engaged latch (handle below ``LATCH_RELEASE``, the bolt
in) finds the door open by ``LATCH_ENGAGE`` or more: the step moved the door that far while the
latch held it, so a latch that only tested the door's angle would have let the door go. The
latch holds it (``tac_maniskill.envs.door_open``); a policy that pulls before it turns the handle
scores slips, one that turns first scores none. Writes JSON with the success rate, the number of
episodes with a slip and, per episode, ``variation``, ``success``, ``steps`` and ``slips``.
The checkpoint's run metadata names its method (``evaluate.py``'s rules).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np
import tyro

from tac_maniskill.envs import door_open
from tac_maniskill.rl.checkpoints import checkpoint_metadata
from tac_maniskill.rl.evaluation import evaluate_policy
from tac_maniskill.rl.runs import write_json


@dataclass
class Args:
    checkpoint: Path
    """a door policy: a train_ppo final.zip / checkpoint or a shipped policy (its metadata beside it)"""
    keypoints: Optional[str] = None
    """keypoint source for TAC methods (default: the checkpoint's)"""
    variations: int = 15
    """held-out test variations, one episode each"""
    deterministic: bool = True
    seed: int = 0
    out: Optional[Path] = None


class SlipCounter:
    """Counts slips on the CPU latch of every door env while installed (a context manager)."""

    def __init__(self):
        self.n = 0

    def __enter__(self):
        self._inner = door_open.DoorOpenEnv._hold_latch_cpu
        counter, inner = self, self._inner

        def hold(env):
            qpos = env.door._objs[0].qpos
            if not bool(env._latch_free[0]) and qpos[1] < door_open.LATCH_RELEASE and qpos[0] >= door_open.LATCH_ENGAGE:
                counter.n += 1
            inner(env)

        door_open.DoorOpenEnv._hold_latch_cpu = hold
        return self

    def __exit__(self, *exc):
        door_open.DoorOpenEnv._hold_latch_cpu = self._inner


def main(args: Args) -> dict:
    from stable_baselines3 import PPO

    if args.variations < 1:
        raise ValueError(f"variations={args.variations}: must be >= 1")
    meta = checkpoint_metadata(args.checkpoint)
    if meta["env_id"] != "TAC-DoorOpen-v1":
        raise ValueError(f"{args.checkpoint} was trained on {meta['env_id']}; the latch is TAC-DoorOpen-v1's")
    model = PPO.load(args.checkpoint, device="cpu")
    keypoints = args.keypoints or meta.get("keypoints") or "ground_truth"
    rows = []
    for v in range(args.variations):
        with SlipCounter() as slips:
            r = evaluate_policy(model, "TAC-DoorOpen-v1", meta["method"], [v], seed=args.seed, deterministic=args.deterministic,
                                keypoints=keypoints, priority_levels=meta.get("priority_levels"))["results"][0]
        rows.append({"variation": v, "success": r["success"], "steps": r["steps"], "slips": slips.n})
    out = {"checkpoint": str(args.checkpoint), "method": meta["method"], "keypoints": keypoints if meta["method"] != "ee_space" else None,
           "deterministic": args.deterministic, "success_rate": float(np.mean([r["success"] for r in rows])),
           "episodes_with_slips": sum(r["slips"] > 0 for r in rows), "results": rows}
    print(f"{args.checkpoint}: success {out['success_rate']:.3f}, {out['episodes_with_slips']} of {len(rows)} episodes with a slip")
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        write_json(args.out, out)
    return out


if __name__ == "__main__":
    main(tyro.cli(Args))
