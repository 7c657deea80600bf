"""Simulation speed of the three tasks next to ManiSkill's PushCube-v1, measured in one run.

State observations, ``pd_ee_delta_pose``, small random actions, CPU sim (one env each). The
envs are stepped in interleaved rounds so that machine noise hits all of them alike; the
reported rate is the median over rounds of control steps per second (resets excluded; reset
time is reported separately). ``ratio`` = task rate / PushCube-v1 rate. Each task is also
stepped, in the same rounds, with ManiSkill's own arm controller instead of the one the tasks
switch to (:mod:`tac_maniskill.envs.ee_pose_cache`, the same simulation bit for bit):
``maniskill_controller_steps_per_s`` gives that rate and ``cache_speedup`` the task's rate over it.
The door is stepped a third way, with its latch run through the batched tensor path instead of
the CPU one (the same simulation bit for bit, ``tests/test_tasks.py``): ``batched_latch_steps_per_s``
and ``latch_speedup``. And each task once more with its TCP and root link poses read from the
simulator at every read instead of once per physics state (:mod:`tac_maniskill.envs.link_pose_cache`,
bit for bit the same): ``uncached_links_steps_per_s`` and ``link_cache_speedup``.

    python baselines/bench_env.py --out results/bench_env.json
"""

from __future__ import annotations

import json
import statistics
import time
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import mani_skill.envs  # noqa: F401
import numpy as np
import torch
import tyro
from tqdm import tqdm

import tac_maniskill  # noqa: F401
from tac_maniskill.envs.ee_pose_cache import uncache_ee_pose_at_base
from tac_maniskill.envs.link_pose_cache import uncache_link_poses
from tac_maniskill.tasks import ENV_IDS as TASK_IDS
REFERENCE_ID = "PushCube-v1"
UNCACHED = ":maniskill_controller"  # suffix of the task envs stepped with ManiSkill's own arm controller
BATCHED_LATCH = "TAC-DoorOpen-v1:batched_latch"  # the door with its latch on the batched (GPU-sim) path
UNCACHED_LINKS = ":uncached_links"  # suffix of the task envs whose TCP and root poses are read at every read


def _undo_cache(env_id: str, env) -> None:
    """After every reset, take a comparison variant's env back to ManiSkill's way: its own arm
    controller, or TCP and root poses read at every read (a reset that rebuilds the scene builds a
    new agent, which the task caches again)."""
    agent = env.unwrapped.agent
    if env_id.endswith(UNCACHED):
        uncache_ee_pose_at_base(agent)
    elif env_id.endswith(UNCACHED_LINKS):
        uncache_link_poses((agent.tcp, agent.robot.root))


@dataclass
class Args:
    out: Path = Path("results/bench_env.json")
    rounds: int = 7
    steps_per_round: int = 120
    seed: int = 0


def main(args: Args) -> dict:
    if args.rounds < 1 or args.steps_per_round < 1:
        raise ValueError(f"rounds={args.rounds} and steps_per_round={args.steps_per_round} must be >= 1")
    envs = {i: gym.make(i, obs_mode="state", control_mode="pd_ee_delta_pose") for i in (REFERENCE_ID, *TASK_IDS)}
    envs |= {f"{i}{UNCACHED}": gym.make(i, obs_mode="state", control_mode="pd_ee_delta_pose") for i in TASK_IDS}
    envs |= {f"{i}{UNCACHED_LINKS}": gym.make(i, obs_mode="state", control_mode="pd_ee_delta_pose") for i in TASK_IDS}
    envs[BATCHED_LATCH] = gym.make("TAC-DoorOpen-v1", obs_mode="state", control_mode="pd_ee_delta_pose")
    door = envs[BATCHED_LATCH].unwrapped
    door._hold_latch_cpu = door._hold_latch_batched
    ids = tuple(envs)
    rng = np.random.default_rng(args.seed)
    rates: dict[str, list[float]] = {i: [] for i in ids}
    resets: dict[str, list[float]] = {i: [] for i in ids}
    for env_id, env in envs.items():
        env.reset(seed=args.seed)
        _undo_cache(env_id, env)
        env.step(torch.zeros(7))  # warm-up
    for _ in tqdm(range(args.rounds), desc="rounds"):
        for env_id, env in envs.items():
            t0 = time.perf_counter()
            env.reset()
            resets[env_id].append(time.perf_counter() - t0)
            _undo_cache(env_id, env)
            actions = torch.as_tensor(rng.uniform(-0.3, 0.3, size=(args.steps_per_round, 7)), dtype=torch.float32)
            t0 = time.perf_counter()
            for a in actions:
                env.step(a)
            rates[env_id].append(args.steps_per_round / (time.perf_counter() - t0))
    for env in envs.values():
        env.close()
    ref = statistics.median(rates[REFERENCE_ID])
    result = {}
    for env_id in (REFERENCE_ID, *TASK_IDS):
        rate = statistics.median(rates[env_id])
        result[env_id] = {
            "steps_per_s": round(rate, 1),
            "ratio": round(rate / ref, 3),
            "reset_s": round(statistics.median(resets[env_id]), 4),
        }
        if env_id in TASK_IDS:
            plain = statistics.median(rates[f"{env_id}{UNCACHED}"])
            result[env_id] |= {"maniskill_controller_steps_per_s": round(plain, 1), "cache_speedup": round(rate / plain, 3)}
            uncached = statistics.median(rates[f"{env_id}{UNCACHED_LINKS}"])
            result[env_id] |= {"uncached_links_steps_per_s": round(uncached, 1), "link_cache_speedup": round(rate / uncached, 3)}
        if env_id == BATCHED_LATCH.split(":")[0]:
            batched = statistics.median(rates[BATCHED_LATCH])
            result[env_id] |= {"batched_latch_steps_per_s": round(batched, 1), "latch_speedup": round(rate / batched, 3)}
    print(f"{'env id':24s} {'steps/s':>9s} {'ratio':>7s} {'reset s':>8s} {'ManiSkill arm':>14s} {'speedup':>8s}")
    for env_id, r in result.items():
        extra = f" {r['maniskill_controller_steps_per_s']:14.1f} {r['cache_speedup']:8.3f}" if "cache_speedup" in r else ""
        if "link_cache_speedup" in r:
            extra += f"   uncached links {r['uncached_links_steps_per_s']:.1f} ({r['link_cache_speedup']:.3f})"
        if "latch_speedup" in r:
            extra += f"   batched latch {r['batched_latch_steps_per_s']:.1f} steps/s (latch speedup {r['latch_speedup']:.3f})"
        print(f"{env_id:24s} {r['steps_per_s']:9.1f} {r['ratio']:7.3f} {r['reset_s']:8.4f}{extra}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    return result


if __name__ == "__main__":
    main(tyro.cli(Args))
