"""The main job (``make demo``): generate held-out objects, roll out every task on them, and
write what a person would look at.

Outputs under ``--out``:
- ``objects.png``: a contact sheet of the generated held-out objects with their semantic keypoints;
- ``<env id>.mp4``: one rollout video per task;
- ``summary.json`` / ``summary.md``: success per task and variation.

    python baselines/demo.py --out demo_output
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import gymnasium as gym
import imageio
import numpy as np
import torch
import tyro
from tqdm import tqdm

import tac_maniskill  # noqa: F401
from tac_maniskill import assets
from tac_maniskill.assets.preview import render_preview

TASKS = {"TAC-ButtonPress-v1": ("button_press", "default"), "TAC-BlockTumble-v1": ("block_tumble", "default"), "TAC-DoorOpen-v1": ("door_open", "simple")}


@dataclass
class Args:
    out: Path = Path("demo_output")
    variations: list[int] = field(default_factory=lambda: [0, 1, 2])
    """held-out test variations to roll out per task"""
    seed: int = 0


def random_policy(env, obs):
    return torch.as_tensor(env.action_space.sample(), dtype=torch.float32) * 0.3


def rollout(env_id: str, variation: int, seed: int, frames: list | None) -> dict:
    env = gym.make(env_id, obs_mode="state", split="test", variation=variation, render_mode="rgb_array")
    env.action_space.seed(seed)
    obs, info = env.reset(seed=seed)
    success, steps = False, 0
    while True:
        steps += 1
        obs, reward, terminated, truncated, info = env.step(random_policy(env, obs))
        if frames is not None and steps % 2 == 0:
            frames.append(env.render()[0].cpu().numpy())
        success = success or bool(info["success"].item())
        if terminated.item() or truncated.item():
            break
    env.close()
    return {"variation": variation, "success": success, "steps": steps}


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
        frames: list = []
        results = [rollout(env_id, v, args.seed, frames if i == 0 else None) for i, v in enumerate(args.variations)]
        imageio.mimsave(args.out / f"{env_id}.mp4", frames, fps=10)
        summary[env_id] = {"policy": "random", "success_rate": float(np.mean([r["success"] for r in results])), "results": results}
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
