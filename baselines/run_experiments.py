"""Run the comparison grid (tasks × methods × seeds) one run after another, resumably.

    python baselines/run_experiments.py --env-ids TAC-ButtonPress-v1 --methods ee_space tac_manual --seeds 0 1 2 --total-steps 30000

Each run is ``train_ppo.py`` with ``--resume`` and the task's presets: re-running the same
command after a crash or a kill continues the unfinished run from its last checkpoint and skips
finished ones. Then ``report.py`` gathers the results.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import tyro

import train_ppo

from tac_maniskill.cli import EnvId, Method
from tac_maniskill.rl.envs import METHODS
from tac_maniskill.tasks import ENV_IDS


@dataclass
class Args:
    """Train every task x method x seed with train_ppo, resuming unfinished runs."""

    env_ids: list[EnvId] = field(default_factory=lambda: list(ENV_IDS))
    methods: list[Method] = field(default_factory=lambda: list(METHODS))
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])
    total_steps: Optional[int] = None
    """policy steps per run, shared by every method of a task (default: each task's budget)"""
    num_envs: int = 1
    """env processes per run (the update is the paper's whatever this is)"""
    run_dir: Path = Path("runs")
    keypoints: str = "descriptor"
    """keypoint provider of tac_keypoints / tac_keypoints_axes (descriptor or ground_truth)"""
    eval_every: Optional[int] = None
    """policy steps between evaluations (default: train_ppo's, the budget / 10)"""
    checkpoint_every: int = 10_000


def main(args: Args) -> None:
    for env_id in args.env_ids:
        budget = {} if args.total_steps is None else {"total_steps": args.total_steps}
        for seed in args.seeds:
            for method in args.methods:
                train_ppo.main(train_ppo.Args.for_task(
                    env_id, method=method, seed=seed, num_envs=args.num_envs, run_dir=args.run_dir, keypoints=args.keypoints,
                    eval_every=args.eval_every, checkpoint_every=args.checkpoint_every, resume=True, **budget,
                ))


if __name__ == "__main__":
    main(tyro.cli(Args))
