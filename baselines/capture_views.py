"""Capture multi-view RGB-D training data for the dense descriptors of one or all families.

    python baselines/capture_views.py --family door            # -> data/multiview/door/
    python baselines/capture_views.py --family all --seed 0

Each family: ``--n-objects`` training variations x ``--poses-per-object`` resets x
``--views-per-pose`` camera poses (view 0 is the task's policy camera). Deterministic given
``--seed``. See ``tac_maniskill.keypoints.capture`` for the file format.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import tyro

from tac_maniskill.keypoints.capture import FAMILIES, capture_family


@dataclass
class Args:
    family: str = "all"  #: button | block | door | all
    out: Path = Path("data/multiview")
    n_objects: int = 10
    poses_per_object: int = 4
    views_per_pose: int = 12
    robot_visible_fraction: float = 0.5
    seed: int = 0


def main(args: Args) -> None:
    families = list(FAMILIES) if args.family == "all" else [args.family]
    for family in families:
        t0 = time.time()
        meta = capture_family(family, args.out / family, args.n_objects, args.poses_per_object, args.views_per_pose,
                              args.robot_visible_fraction, args.seed)
        n = sum(s["views"] for s in meta["scenes"])
        print(f"{family}: {len(meta['scenes'])} scenes, {n} views -> {args.out / family} ({time.time() - t0:.0f} s)")


if __name__ == "__main__":
    main(tyro.cli(Args))
