"""Copy a finished run into ``assets/`` (what the package ships), with its metadata.

    python baselines/ship.py policy --run runs/TAC-ButtonPress-v1/tac_keypoints_axes/seed0
    python baselines/ship.py policy --run runs/TAC-BlockTumble-v1/tac_keypoints_axes_top_center_2/seed0 --name single
    python baselines/ship.py keypoint-net --run runs/reinforce/TAC-BlockTumble-v1/seed0 --policy assets/policies/TAC-BlockTumble-v1_tac_keypoints_axes_single.zip
    python baselines/ship.py clone --checkpoint runs/bc/TAC-DoorOpen-v1_single_jitter_abc600.zip --name single_jitter_abc

(``--kind policy`` / ``--kind keypoint-net`` before the other flags, the spelling before the
subcommands, still works.) ``policy``: ``final.zip`` of a finished ``train_ppo.py`` run → ``assets/policies/<env id>_<method>[_<name>].zip``
plus a ``.json`` beside it (the run's ``final.json`` with its held-out success and the
command that made it). ``clone``: a ``pretrain_bc.py`` behaviour clone (``<out>.zip`` and the
``<out>.json`` it writes beside it) → the same place, its JSON (held-out action accuracy,
demonstrations kept, arguments) as the sidecar. ``keypoint-net``: ``final.pt`` of a finished REINFORCE run →
``assets/reinforce/<env id>[-<family>].pt`` (fp16 weights; ``policy`` rewritten to the shipped
copy of the frozen policy, which must exist); ``--resume-point``: an unfinished run's latest
checkpoint instead, which is then evaluated as shipped (``<name>.eval.json`` beside it).
"""

from __future__ import annotations

import json
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Union

import torch
import tyro

from tac_maniskill.assets.variations import assets_dir


@dataclass
class Policy:
    """Ship a finished train_ppo run's final.zip as assets/policies/<env id>_<method>[_<name>].zip."""

    run: Path
    """a finished train_ppo run folder"""
    name: str = ""
    """a suffix for the file name (e.g. single for a single-keypoint policy)"""


@dataclass
class KeypointNet:
    """Ship a REINFORCE run's ψθ as assets/reinforce/<env id>[-<family>].pt: a finished run's final.pt, or with --resume-point its latest checkpoint."""

    run: Path
    """a train_keypoints_reinforce run folder (finished, or unfinished with --resume-point)"""
    policy: Path
    """the shipped frozen policy it was trained with"""
    resume_point: bool = False
    """ship the run's checkpoints/latest.pt (the run goes on), evaluated as shipped on the held-out variations (<name>.eval.json)"""
    episodes_per_variation: int = 3
    variations: int = 15
    """--resume-point: the held-out variations evaluated (the first N of the test split)"""


@dataclass
class Clone:
    """Ship a pretrain_bc behaviour clone (<out>.zip and its <out>.json) as assets/policies/<env id>_<method>[_<name>].zip."""

    checkpoint: Path
    """the clone's .zip (pretrain_bc --out)"""
    name: str = ""
    """a suffix for the file name (e.g. single_jitter_abc)"""


Args = Union[Annotated[Policy, tyro.conf.subcommand("policy")], Annotated[Clone, tyro.conf.subcommand("clone")],
             Annotated[KeypointNet, tyro.conf.subcommand("keypoint-net")]]


def cli(argv: list[str] | None = None) -> Policy | Clone | KeypointNet:
    """The command line's subcommand; ``--kind K`` (the flag before the subcommands) names it too."""
    argv = list(sys.argv[1:] if argv is None else argv)
    for k, arg in enumerate(argv):
        if arg == "--kind" and k + 1 < len(argv):
            argv = [argv[k + 1]] + argv[:k] + argv[k + 2:]
            break
        if arg.startswith("--kind="):
            argv = [arg.partition("=")[2]] + argv[:k] + argv[k + 1:]
            break
    return tyro.cli(Args, args=argv, description="Copy a finished run into assets/ with its metadata.")


def _finished(run: Path) -> dict:
    state_path = run / "state.json"
    if not state_path.exists() or not json.loads(state_path.read_text()).get("finished"):
        raise ValueError(f"{run} is not a finished run (no state.json with finished: true)")
    return json.loads(state_path.read_text())


TRAINED_ON = "2-core x86_64 CPU, physx_cpu"


def _ship_policy_zip(src: Path, meta: dict, name: str) -> Path:
    """Copy ``src`` to assets/policies/<env id>_<method>[_<name>].zip with ``meta`` as its .json sidecar."""
    dest = assets_dir() / "policies" / f"{meta['env_id']}_{meta['method']}{'_' + name if name else ''}.zip"
    dest.parent.mkdir(parents=True, exist_ok=True)
    shutil.copy(src, dest)
    dest.with_suffix(".json").write_text(json.dumps(meta, indent=2) + "\n")
    return dest


def ship_policy(run: Path, name: str = "") -> Path:
    state = _finished(run)
    meta = json.loads((run / "final.json").read_text())
    meta.update({"held_out_success": state["evals"][-1]["success_rate"],
                 "held_out_success_sampled": state["evals"][-1].get("success_rate_sampled"), "from_run": str(run),
                 "trained_on": TRAINED_ON, "config": state.get("config")})
    return _ship_policy_zip(run / "final.zip", meta, name)


def ship_clone(checkpoint: Path, name: str = "") -> Path:
    meta_path = checkpoint.with_suffix(".json")
    if checkpoint.suffix != ".zip" or not checkpoint.exists() or not meta_path.exists():
        raise FileNotFoundError(f"{checkpoint}: need a pretrain_bc clone, its .zip and the .json beside it")
    meta = json.loads(meta_path.read_text())
    if "demos_kept" not in meta or "env_id" not in meta or "method" not in meta:
        raise ValueError(f"{meta_path} is not a pretrain_bc clone's record (no env_id, method and demos_kept)")
    return _ship_policy_zip(checkpoint, {**meta, "from_clone": str(checkpoint), "trained_on": TRAINED_ON}, name)


def ship_keypoint_net(run: Path, policy: Path, resume_point: bool = False, episodes_per_variation: int = 3, variations: int = 15) -> Path:
    if not policy.exists() or not policy.with_suffix(".json").exists():
        raise FileNotFoundError(f"ship the frozen policy first: {policy} (and its .json) not found")
    if resume_point:
        state_path, latest = run / "state.json", run / "checkpoints" / "latest.pt"
        if not state_path.exists() or not latest.exists():
            raise FileNotFoundError(f"{run}: --resume-point needs a REINFORCE run's state.json and checkpoints/latest.pt")
        import evaluate_keypoints

        cfg = json.loads(state_path.read_text())["config"]
        # the settings a resume point is evaluated under, from its run's state.json; without the optimiser's state
        ck = {k: v for k, v in evaluate_keypoints.run_settings(latest, torch.load(latest, weights_only=False)).items()
              if k not in ("opt", "sched", "baseline", "iteration")}
        record = {"env_id": cfg["env_id"], "handle_family": cfg["handle_family"], "seed": cfg["seed"], "iterations": ck["iterations"],
                  "of_iterations": cfg["iterations"], "unfinished": True}
    else:
        _finished(run)
        ck = torch.load(run / "final.pt", weights_only=False)
        final = json.loads((run / "final.json").read_text())
        record = {k: final[k] for k in ("env_id", "handle_family", "seed", "iterations", "wall_s")} | {"held_out_success": final["eval"]["success_rate"]}
    ck["net"] = {k: v.half() for k, v in ck["net"].items()}
    ck["policy"] = str(policy)
    name = ck["env_id"] + (f"-{ck['handle_family']}" if ck.get("handle_family") else "")
    dest = assets_dir() / "reinforce" / f"{name}.pt"
    dest.parent.mkdir(parents=True, exist_ok=True)
    torch.save(ck, dest)
    if resume_point:  # the number that goes with the file is the shipped (fp16) copy's own
        ev = evaluate_keypoints.main(evaluate_keypoints.Args(env_id=ck["env_id"], handle_family=ck["handle_family"], keypoint_net=dest,
                                                             variations=variations, episodes_per_variation=episodes_per_variation,
                                                             out=dest.with_name(f"{name}.eval.json")))
        record |= {"held_out_success": ev["success_rate"], "held_out_episodes": len(ev["results"]), "evaluation": f"{name}.eval.json"}
    dest.with_suffix(".json").write_text(json.dumps(record | {"from_run": str(run), "policy": str(policy)}, indent=2) + "\n")
    return dest


def main(args: Policy | Clone | KeypointNet) -> Path:
    if isinstance(args, Policy):
        dest = ship_policy(args.run, args.name)
    elif isinstance(args, Clone):
        dest = ship_clone(args.checkpoint, args.name)
    else:
        dest = ship_keypoint_net(args.run, args.policy, args.resume_point, args.episodes_per_variation, args.variations)
    print(f"shipped {dest}")
    return dest


if __name__ == "__main__":
    main(cli())
