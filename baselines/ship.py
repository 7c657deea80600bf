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
checkpoint instead, and ``--iteration N`` the ψθ a run kept at its held-out evaluation of
iteration N (``eval_checkpoints/it<NNNN>.pt``, finished run or not); either is then evaluated as
shipped (``<name>.eval.json`` beside it).
"""

from __future__ import annotations

import json
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Optional, Union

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
    iteration: Optional[int] = None
    """ship the ψθ the run kept at its held-out evaluation of this iteration (eval_checkpoints/it<NNNN>.pt), evaluated as shipped"""
    episodes_per_variation: int = 3
    variations: int = 15
    """--resume-point: the held-out variations evaluated (the first N of the test split)"""
    ik_retry: bool = False
    """the shipped ψθ goes with the tasks' ik_retry (a failed IK step sent smaller), stored in it for evaluate_keypoints.py"""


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


def _keypoint_net_source(run: Path, resume_point: bool, iteration: int | None) -> tuple[dict, dict]:
    """The ψθ checkpoint to ship (with its settings) and the record that goes with it."""
    if resume_point and iteration is not None:
        raise ValueError(f"--resume-point and --iteration {iteration} name two checkpoints: give one")
    if not resume_point and iteration is None:
        _finished(run)
        ck = torch.load(run / "final.pt", weights_only=False)
        final = json.loads((run / "final.json").read_text())
        return ck, {k: final[k] for k in ("env_id", "handle_family", "seed", "iterations", "wall_s")} | {"held_out_success": final["eval"]["success_rate"]}
    import evaluate_keypoints
    from train_keypoints_reinforce import eval_checkpoint_path

    state_path = run / "state.json"
    path = run / "checkpoints" / "latest.pt" if resume_point else eval_checkpoint_path(run, iteration)
    if not state_path.exists() or not path.exists():
        kept = sorted(p.name for p in (run / "eval_checkpoints").glob("it*.pt")) if iteration is not None else []
        raise FileNotFoundError(f"{run}: {'--resume-point' if resume_point else f'--iteration {iteration}'} needs a REINFORCE run's "
                                f"state.json and {path.relative_to(run)}" + (f" (kept: {', '.join(kept) or 'none'})" if iteration is not None else ""))
    state = json.loads(state_path.read_text())
    cfg = state["config"]
    # the settings the checkpoint is evaluated under (a resume point's from its run's state.json), without the optimiser's state
    ck = {k: v for k, v in evaluate_keypoints.run_settings(path, torch.load(path, weights_only=False)).items()
          if k not in ("opt", "sched", "baseline", "iteration")}
    return ck, {"env_id": cfg["env_id"], "handle_family": cfg["handle_family"], "seed": cfg["seed"], "iterations": ck["iterations"],
                "of_iterations": cfg["iterations"], "unfinished": not state.get("finished", False)}


def ship_keypoint_net(run: Path, policy: Path, resume_point: bool = False, episodes_per_variation: int = 3, variations: int = 15,
                      iteration: int | None = None, ik_retry: bool = False) -> Path:
    if not policy.exists() or not policy.with_suffix(".json").exists():
        raise FileNotFoundError(f"ship the frozen policy first: {policy} (and its .json) not found")
    ck, record = _keypoint_net_source(run, resume_point, iteration)
    ck["net"] = {k: v.half() for k, v in ck["net"].items()}
    ck["policy"] = str(policy)
    ik_retry = ik_retry or bool(ck.get("ik_retry", False))  # a ψθ trained with the retry goes with it
    if ik_retry:
        ck["ik_retry"] = True
    name = ck["env_id"] + (f"-{ck['handle_family']}" if ck.get("handle_family") else "")
    dest = assets_dir() / "reinforce" / f"{name}.pt"
    dest.parent.mkdir(parents=True, exist_ok=True)
    torch.save(ck, dest)
    if resume_point or iteration is not None:  # the number that goes with the file is the shipped (fp16) copy's own
        import evaluate_keypoints

        ev = evaluate_keypoints.main(evaluate_keypoints.Args(env_id=ck["env_id"], handle_family=ck["handle_family"], keypoint_net=dest,
                                                             variations=variations, episodes_per_variation=episodes_per_variation,
                                                             ik_retry=ik_retry, out=dest.with_name(f"{name}.eval.json")))
        record |= {"held_out_success": ev["success_rate"], "held_out_episodes": len(ev["results"]), "evaluation": f"{name}.eval.json"}
    if ik_retry:
        record["ik_retry"] = True
    dest.with_suffix(".json").write_text(json.dumps(record | {"from_run": str(run), "policy": str(policy)}, indent=2) + "\n")
    return dest


def main(args: Policy | Clone | KeypointNet) -> Path:
    if isinstance(args, Policy):
        dest = ship_policy(args.run, args.name)
    elif isinstance(args, Clone):
        dest = ship_clone(args.checkpoint, args.name)
    else:
        dest = ship_keypoint_net(args.run, args.policy, args.resume_point, args.episodes_per_variation, args.variations, args.iteration,
                                 args.ik_retry)
    print(f"shipped {dest}")
    return dest


if __name__ == "__main__":
    main(cli())
