"""Capture multi-view RGB-D training data for the dense descriptors of one or all families.

    python baselines/capture_views.py --family door            # -> data/multiview/door/
    python baselines/capture_views.py --family all --seed 0
    python baselines/capture_views.py --family door --handle-family varied --n-objects 40 --out data/multiview_varied

Each family: ``--n-objects`` training variations x ``--poses-per-object`` resets x
``--views-per-pose`` camera poses (view 0 is the task's policy camera). Deterministic given
``--seed``. ``--handle-family`` (door) / ``--variation-group`` (button, block) capture the
training variations of another variation group (default: the family's own, the door's
``simple`` handles and the others' ``default`` sizes). See ``tac_maniskill.keypoints.capture`` for the file format.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import tyro

from tac_maniskill.keypoints.capture import FAMILIES, capture_family, group_env_kwargs


@dataclass
class Args:
    family: str = "all"  #: button | block | door | all
    out: Path = Path("data/multiview")
    n_objects: int = 10
    poses_per_object: int = 4
    views_per_pose: int = 12
    robot_visible_fraction: float = 0.5
    seed: int = 0
    handle_family: str | None = None
    """door only: the variation group to capture (simple, the default, complex, config_a, config_b, varied)"""
    variation_group: str | None = None
    """button / block only: the variation group to capture (default, the default, or varied)"""


def main(args: Args) -> None:
    families = list(FAMILIES) if args.family == "all" else [args.family]
    kwargs = {f: group_env_kwargs(f, args.handle_family, args.variation_group) for f in families}  # check all before capturing any
    for family in families:
        t0 = time.time()
        meta = capture_family(family, args.out / family, args.n_objects, args.poses_per_object, args.views_per_pose,
                              args.robot_visible_fraction, args.seed, env_kwargs=kwargs[family])
        n = sum(s["views"] for s in meta["scenes"])
        print(f"{family}: {len(meta['scenes'])} scenes, {n} views -> {args.out / family} ({time.time() - t0:.0f} s)")


if __name__ == "__main__":
    main(tyro.cli(Args))
