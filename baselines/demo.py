"""The main job (``make demo``): generate held-out objects, roll out every task on them, and
write what a person would look at.

Until trained policies ship, the rollouts are the scripted TAC solvers (``scripted_tac.py``:
named Keypoints+Axes controllers, ground-truth keypoints, through TACWrapper).

Outputs under ``--out``:
- ``objects.png``: a contact sheet of the generated held-out objects with their semantic keypoints;
- ``<env id>.mp4``: one rollout video per task;
- ``summary.json`` / ``summary.md``: success per task and variation.

    python baselines/demo.py --out demo_output
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import tyro
from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parent))
import scripted_tac  # noqa: E402

import tac_maniskill  # noqa: F401,E402
from tac_maniskill import assets  # noqa: E402
from tac_maniskill.assets.preview import render_preview  # noqa: E402

TASKS = {"TAC-ButtonPress-v1": ("button_press", "default"), "TAC-BlockTumble-v1": ("block_tumble", "default"), "TAC-DoorOpen-v1": ("door_open", "simple")}


@dataclass
class Args:
    out: Path = Path("demo_output")
    variations: list[int] = field(default_factory=lambda: [0, 1, 2])
    """held-out test variations to roll out per task"""
    seed: int = 0


def rollout(env_id: str, variation: int, seed: int, video: Path | None) -> dict:
    sargs = scripted_tac.Args(env_id=env_id, split="test", seed=seed)
    env = scripted_tac.make_env(sargs, variation, render=video is not None)
    script = scripted_tac.SCRIPTS[scripted_tac.TASK_OF_ENV[env_id]]()
    result = scripted_tac.run_episode(env, script, seed=seed + variation, video=video)
    env.close()
    return {"variation": variation, **result}


def main(args: Args) -> dict:
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    specs = []
    for env_id, (task, group) in TASKS.items():
        for v in args.variations:
            specs.append((assets.load_variations(task, "test", group)[v], f"{env_id} test {v}"))
    render_preview([s for s, _ in specs], [t for _, t in specs], args.out / "objects.png", ncols=len(args.variations))
    summary = {}
    for env_id in tqdm(TASKS, desc="tasks"):
        results = [rollout(env_id, v, args.seed, args.out / f"{env_id}.mp4" if i == 0 else None) for i, v in enumerate(args.variations)]
        summary[env_id] = {"policy": "scripted TAC (keypoints+axes, ground-truth keypoints)",
                           "success_rate": float(np.mean([r["success"] for r in results])), "results": results}
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    lines = ["| env id | policy | success | variations |", "|---|---|---|---|"]
    for env_id, s in summary.items():
        lines.append(f"| {env_id} | {s['policy']} | {s['success_rate']:.2f} | {len(s['results'])} |")
    (args.out / "summary.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"wrote {args.out} in {time.time() - t0:.0f} s")
    return summary


if __name__ == "__main__":
    main(tyro.cli(Args))
