"""Copy a finished run into ``assets/`` (what the package ships), with its metadata.

    python baselines/ship.py --kind policy --run runs/TAC-ButtonPress-v1/tac_keypoints_axes/seed0
    python baselines/ship.py --kind policy --run "runs/TAC-BlockTumble-v1/tac_keypoints_axes-ground_truth:top_center_2/seed0" --name single
    python baselines/ship.py --kind keypoint-net --run runs/reinforce/TAC-BlockTumble-v1/seed0 --policy assets/policies/TAC-BlockTumble-v1_tac_keypoints_axes_single.zip

``policy``: ``final.zip`` of a finished ``train_ppo.py`` run → ``assets/policies/<env id>_<method>[_<name>].zip``
plus a ``.json`` beside it (the run's ``final.json`` with its held-out success and the
command that made it). ``keypoint-net``: ``final.pt`` of a finished REINFORCE run →
``assets/reinforce/<env id>[-<family>].pt`` (fp16 weights; ``policy`` rewritten to the shipped
copy of the frozen policy, which must exist).
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import torch
import tyro

from tac_maniskill.assets.variations import assets_dir


@dataclass
class Args:
    kind: Literal["policy", "keypoint-net"]
    run: Path
    """a finished run directory"""
    name: str = ""
    """policy: a suffix for the file name (e.g. single for a single-keypoint policy)"""
    policy: Path | None = None
    """keypoint-net: the shipped frozen policy it was trained with"""


def _finished(run: Path) -> dict:
    state_path = run / "state.json"
    if not state_path.exists() or not json.loads(state_path.read_text()).get("finished"):
        raise ValueError(f"{run} is not a finished run (no state.json with finished: true)")
    return json.loads(state_path.read_text())


def ship_policy(run: Path, name: str = "") -> Path:
    state = _finished(run)
    meta = json.loads((run / "final.json").read_text())
    dest = assets_dir() / "policies" / f"{meta['env_id']}_{meta['method']}{'_' + name if name else ''}.zip"
    dest.parent.mkdir(parents=True, exist_ok=True)
    shutil.copy(run / "final.zip", dest)
    meta.update({"held_out_success": state["evals"][-1]["success_rate"],
                 "held_out_success_sampled": state["evals"][-1].get("success_rate_sampled"), "from_run": str(run),
                 "trained_on": "2-core x86_64 CPU, physx_cpu", "config": state.get("config")})
    dest.with_suffix(".json").write_text(json.dumps(meta, indent=2) + "\n")
    return dest


def ship_keypoint_net(run: Path, policy: Path) -> Path:
    _finished(run)
    if not policy.exists() or not policy.with_suffix(".json").exists():
        raise FileNotFoundError(f"ship the frozen policy first: {policy} (and its .json) not found")
    ck = torch.load(run / "final.pt", weights_only=False)
    ck["net"] = {k: v.half() for k, v in ck["net"].items()}
    ck["policy"] = str(policy)
    name = ck["env_id"] + (f"-{ck['handle_family']}" if ck.get("handle_family") else "")
    dest = assets_dir() / "reinforce" / f"{name}.pt"
    dest.parent.mkdir(parents=True, exist_ok=True)
    torch.save(ck, dest)
    final = json.loads((run / "final.json").read_text())
    dest.with_suffix(".json").write_text(json.dumps({k: final[k] for k in ("env_id", "handle_family", "seed", "iterations", "wall_s")}
                                                    | {"held_out_success": final["eval"]["success_rate"], "from_run": str(run),
                                                       "policy": str(policy)}, indent=2) + "\n")
    return dest


def main(args: Args) -> Path:
    if args.kind == "policy":
        dest = ship_policy(args.run, args.name)
    else:
        if args.policy is None:
            raise ValueError("keypoint-net needs --policy (the shipped frozen policy)")
        dest = ship_keypoint_net(args.run, args.policy)
    print(f"shipped {dest}")
    return dest


if __name__ == "__main__":
    main(tyro.cli(Args))
