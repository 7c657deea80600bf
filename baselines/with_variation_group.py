"""Run another baseline script with a task's envs defaulting to another variation group, and
optionally with another descriptor model and reference for the task's family.

    python baselines/with_variation_group.py --env-id TAC-DoorOpen-v1 --group varied -- \\
        baselines/pretrain_bc.py --env-id TAC-DoorOpen-v1 --two-level-plan --episodes 40 --out runs/varied/bc/door_s0.zip
    python baselines/with_variation_group.py --env-id TAC-DoorOpen-v1 --group varied \\
        --descriptor-checkpoint assets/descriptors/door_varied.pt \\
        --descriptor-reference assets/door_varied -- baselines/train_ppo.py --env-id TAC-DoorOpen-v1 ...

For scripts that have no flag for the variation group (``pretrain_bc.py``, ``train_ppo.py``):
every ``gym.make(<env id>)`` in this process (and in forked env workers) then makes the group's
variations, train and test split alike, unless the caller names a group itself (the door's
``handle_family``, the others' ``variation_group``). ``--descriptor-checkpoint`` and
``--descriptor-reference`` point the ``"descriptor"`` keypoint provider of the family at that
model and reference folder: they build an assets folder of links (``--overlay``, default
``runs/assets_<checkpoint name>/``) that is the shipped one except for those two, and set
``$TAC_MANISKILL_ASSETS`` to it (which env worker processes inherit). Everything after ``--`` is
the script and its arguments, run as ``__main__``.
"""

from __future__ import annotations

import argparse
import os
import runpy
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def overlay_assets(checkpoint: Path, reference: Path, family: str, out: Path, assets: Path = ROOT / "assets") -> Path:
    """An assets folder at ``out`` whose ``descriptors/<family>.pt`` is ``checkpoint`` and whose
    ``<family>/`` is the ``reference`` folder; every other entry links to ``assets``."""
    ckpt, ref = Path(checkpoint), Path(reference)
    for path in (ckpt, ref / "reference_pixels.json"):
        if not path.exists():
            raise FileNotFoundError(f"{path} does not exist")
    out.mkdir(parents=True, exist_ok=True)

    def link(target: Path, at: Path) -> None:
        if at.is_symlink() or at.exists():
            if at.is_symlink() and at.resolve() == target.resolve():
                return
            raise FileExistsError(f"{at} exists and is not a link to {target}; remove it or pick another --overlay")
        at.symlink_to(target.resolve())

    for entry in sorted(assets.iterdir()):
        if entry.name == "descriptors":
            (out / "descriptors").mkdir(exist_ok=True)
            for pt in sorted(entry.iterdir()):
                if pt.name != f"{family}.pt":
                    link(pt, out / "descriptors" / pt.name)
            link(ckpt, out / "descriptors" / f"{family}.pt")
        elif entry.name == family:
            link(ref, out / family)
        else:
            link(entry, out / entry.name)
    return out


def set_group_default(env_id: str, group: str) -> dict:
    """Make ``gym.make(env_id)`` default to ``group``; returns the kwargs set."""
    import gymnasium as gym

    import tac_maniskill  # noqa: F401  (registers the tasks)
    from tac_maniskill.assets.variations import TASK_GROUPS
    from tac_maniskill.tasks import task

    t = task(env_id)
    if group not in TASK_GROUPS[t.task]:
        raise ValueError(f"--group {group!r} for {env_id}: allowed {list(TASK_GROUPS[t.task])}")
    kwargs = {"handle_family": group} if t.task == "door_open" else {"variation_group": group}
    gym.spec(env_id).kwargs.update(kwargs)
    return kwargs


def main(argv: list[str]) -> None:
    if "--" not in argv:
        raise SystemExit(__doc__)
    own, rest = argv[: argv.index("--")], argv[argv.index("--") + 1:]
    parser = argparse.ArgumentParser(description="run a baseline script with another variation group (see the module docstring)")
    parser.add_argument("--env-id", required=True)
    parser.add_argument("--group", required=True, help="the variation group, e.g. varied")
    parser.add_argument("--descriptor-checkpoint", type=Path, default=None, help="the family's descriptor model (.pt)")
    parser.add_argument("--descriptor-reference", type=Path, default=None, help="its reference folder (reference_pixels.json)")
    parser.add_argument("--overlay", type=Path, default=None, help="assets folder of links to build (default runs/assets_<checkpoint name>)")
    args = parser.parse_args(own)
    if not rest:
        raise SystemExit("name the script to run after --")
    descriptors = args.descriptor_checkpoint is not None
    if descriptors != (args.descriptor_reference is not None):
        raise SystemExit("--descriptor-checkpoint and --descriptor-reference go together")
    if descriptors:
        from tac_maniskill.tasks import task

        out = overlay_assets(args.descriptor_checkpoint, args.descriptor_reference, task(args.env_id).family,
                             args.overlay or ROOT / "runs" / f"assets_{args.descriptor_checkpoint.stem}")
        os.environ["TAC_MANISKILL_ASSETS"] = str(out)
    kwargs = set_group_default(args.env_id, args.group)
    print(f"with_variation_group: gym.make({args.env_id!r}) defaults to {kwargs}"
          + (f"; TAC_MANISKILL_ASSETS={os.environ['TAC_MANISKILL_ASSETS']}" if descriptors else ""), flush=True)
    script = Path(rest[0])
    sys.argv = [str(script), *rest[1:]]
    sys.path.insert(0, str(script.resolve().parent))
    runpy.run_path(str(script), run_name="__main__")


if __name__ == "__main__":
    main(sys.argv[1:])
