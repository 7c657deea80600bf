"""Run the scripted TAC solvers (:mod:`tac_maniskill.scripted`) on the variations of a split.

    python baselines/scripted_tac.py --env-id TAC-DoorOpen-v1 --split test --out door.json \\
        --video-dir videos --variations 0 1 2

Writes JSON with ``env_id``, ``success_rate`` and per-variation ``results`` (variation,
success, policy steps, control steps, last phase), and optionally one MP4 per variation.
``--controller-set manual`` sends the plans through TAC (Manual)'s sets, ``--max-levels`` cuts
them to fewer priority levels, ``--two-level-plan`` is the door's plan that fits two levels.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Optional

import tyro

from tac_maniskill.rl.runs import write_json
from tac_maniskill.scripted import ScriptConfig, solve


@dataclass
class Args(ScriptConfig):
    out: Path = Path("results/scripted_tac.json")
    video_dir: Optional[Path] = None
    """write one MP4 per variation here (rendered every policy step)"""
    variations: Optional[list[int]] = None
    """variation indices (default: the whole split)"""


def main(args: Args) -> dict:
    out = solve(args, args.variations, args.video_dir)
    out["args"] = {k: (str(x) if isinstance(x, Path) else x) for k, x in asdict(args).items()}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_json(args.out, out)
    print(f"{args.env_id} {args.split}: solved {out['solved']}/{out['num_variations']}")
    return out


if __name__ == "__main__":
    main(tyro.cli(Args))
