"""Seconds per REINFORCE iteration, and where they go; and what the stall stop changes.

    python baselines/bench_reinforce.py --out results/bench_reinforce.json
    python baselines/bench_reinforce.py --check-stall --out results/reinforce/stall_check.json

Times ``train_keypoints_reinforce.train_iteration`` itself (a fresh ψθ, as at the start of a
run; after one untimed warm-up iteration, with the workers' envs built) for each case below, in two settings in the same run so that their ratio holds on a busy
machine: ``baseline`` (one process, episodes to the end) and ``fast`` (``--workers`` processes,
the task's stall stops or ``--stall-patience``; the trainer's defaults). Prints and writes, per case and setting, seconds per
iteration, policy steps per episode, the share of the workers' time spent in rollouts (policy +
simulation), ψθ (rendering the camera and the forward pass at reset), its backward pass, scene
rebuilds and plain resets, and the trainer's own share (update, bookkeeping). For the fast
setting also the simulator's floor: its workers log the actions they send to the simulator, the
bare task replays them afterwards (resets and rebuilds included), and
``floor_seconds_per_iteration`` is the iteration's policy steps at that replay rate spread
evenly over the workers; ``floor_ratio`` = floor / measured (1: nothing but simulation). The
``cpu_*`` twins count CPU seconds instead (the workers' and the replay's own), which other jobs
on the cores do not inflate: ``cpu_seconds_per_iteration`` is the workers' CPU time spread over
them, i.e. an iteration on free cores. ``policy_steps_per_episode_at_goal``: the episode length
the iteration goal (:data:`GOAL_SECONDS`) would allow at the replay's CPU rate.

``--check-stall`` instead runs the episodes to the end with the rule in shadow mode and reports
how often it would stop one, how often that episode still succeeded later (an episode the rule
would have cost), the mean change of the return, and the cosine between the REINFORCE gradient
from the stopped returns and from the full ones.
"""

from __future__ import annotations

import json
import platform
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, Optional

import numpy as np
import torch
import tyro

import train_keypoints_reinforce as T
from tac_maniskill.reinforce.keypoint_net import KeypointNet
from tac_maniskill.reinforce.reinforce import ReturnBaseline, gradient_from_sums, make_optimizer
from tac_maniskill.reinforce.rollouts import RolloutPool
from tac_maniskill.rl.envs import replay_action_log

#: the issue's goal for seconds per iteration, per task (24 episodes, two workers)
GOAL_SECONDS = {"TAC-DoorOpen-v1": 15.0, "TAC-BlockTumble-v1": 5.0}

#: case -> the trainer arguments it runs with (the frozen policies the shipped ψθ were learned for)
CASES = {
    "door_config_a": dict(env_id="TAC-DoorOpen-v1", handle_family="config_a", object_cells=True, sampled_actions=True,
                          policy=Path("assets/policies/TAC-DoorOpen-v1_tac_keypoints_axes_single_jitter_abc_robust2L.zip")),
    "block": dict(env_id="TAC-BlockTumble-v1", object_cells=True,
                  policy=Path("assets/policies/TAC-BlockTumble-v1_tac_keypoints_axes_single_finetuned.zip")),
}


@dataclass
class Args:
    cases: tuple[Literal["door_config_a", "block"], ...] = ("door_config_a", "block")
    iterations: int = 1
    """timed iterations per case and setting"""
    workers: int = 2
    episodes_per_iteration: int = 24
    check_stall: bool = False
    """run episodes to the end with the stall rule in shadow mode and measure what it changes"""
    check_episodes: int = 48
    stall_patience: Optional[int] = None
    """the stall rule of the fast setting and of the check (default: the task's preset; the check uses 40 where that is off)"""
    stall_far: Optional[float] = None
    """... stopping only while the TCP is farther than this from the object (m; default: the task's preset)"""
    policy: dict[str, Path] = field(default_factory=dict)
    """per case, another frozen policy, as pairs: --policy door_config_a runs/…/final.zip"""
    out: Optional[Path] = None


def trainer_args(args: Args, case: str, **over) -> T.Args:
    kw = {**CASES[case], "episodes_per_iteration": args.episodes_per_iteration, **over}
    if case in args.policy:
        kw["policy"] = args.policy[case]
    return T.Args(**kw)


def time_setting(targs: T.Args, iterations: int, floor: bool = False) -> dict:
    """One setting's timings; ``floor``: also replay the simulator-level actions of its training
    episodes on the bare task (:func:`floor_of`)."""
    torch.manual_seed(0)
    net = KeypointNet(1)
    opt, sched = make_optimizer(net)
    baseline = ReturnBaseline(targs.baseline)
    with tempfile.TemporaryDirectory() as work:
        pool = RolloutPool(targs.workers, threads=targs.threads, **T.pool_kwargs(targs), **({"action_log": f"{work}/actions.npz"} if floor else {}))
        with pool:  # the workers build their envs before the first iteration
            T.train_iteration(targs, pool, net, opt, sched, baseline, 0)  # warm-up, not timed
            entries = [T.train_iteration(targs, pool, net, opt, sched, baseline, it) for it in range(1, 1 + iterations)]
        replays = [replay_action_log(targs.env_id, "tac_keypoints_axes", log, targs.handle_family) for log in pool.action_logs]
    out = summarise(targs, entries, iterations)
    if floor:
        out.update(floor_of(targs, out, replays))
    return out


def floor_of(targs: T.Args, timed: dict, replays: list[tuple[float, float, int]]) -> dict:
    """What the simulator alone needs for the iteration: the bare task's rate replaying the
    setting's own actions (its resets and rebuilds included; no policy, wrapper, ψθ or
    gradient), spread evenly over the workers, beside the measured seconds per iteration; and
    the policy steps per episode that the iteration goal would allow at that rate."""
    wall = sum(r[0] for r in replays)
    cpu = sum(r[1] for r in replays)
    steps = sum(r[2] for r in replays)
    rate, cpu_rate = steps / wall, steps / cpu  # policy steps per (wall, CPU) second of one process
    workers = max(1, targs.workers)
    steps_per_iteration = timed["policy_steps_per_episode"] * targs.episodes_per_iteration
    floor_s = steps_per_iteration / workers / rate
    cpu_floor_s = steps_per_iteration / workers / cpu_rate
    goal = GOAL_SECONDS[targs.env_id]
    return {"replay_policy_steps_per_s": round(rate, 1), "replay_cpu_policy_steps_per_s": round(cpu_rate, 1), "replayed_policy_steps": steps,
            "floor_seconds_per_iteration": round(floor_s, 2), "floor_ratio": round(floor_s / timed["seconds_per_iteration"], 3),
            # the same in CPU seconds, which the other jobs on the cores do not inflate: an iteration on free cores
            "cpu_seconds_per_iteration": round(timed["worker_cpu_seconds_per_iteration"] / workers, 2),
            "cpu_floor_seconds_per_iteration": round(cpu_floor_s, 2),
            "cpu_floor_ratio": round(cpu_floor_s * workers / timed["worker_cpu_seconds_per_iteration"], 3),
            "goal_seconds_per_iteration": goal,
            "policy_steps_per_episode_at_goal": round(goal * workers * cpu_rate / targs.episodes_per_iteration, 1)}


def summarise(targs: T.Args, entries: list[dict], iterations: int) -> dict:
    seconds = float(np.mean([e["seconds"] for e in entries]))
    worker = {k: float(np.sum([e["worker_s"].get(k, 0.0) for e in entries])) for k in entries[0]["worker_s"]}
    busy = sum(worker.values())
    n_ep = targs.episodes_per_iteration * iterations
    trainer_s = float(np.sum([e["seconds"] - e["rollout_wall_s"] for e in entries]))
    return {"seconds_per_iteration": round(seconds, 2), "workers": targs.workers, "stall_patience": targs.stall_patience,
            "stall_far": targs.stall_far,
            "policy_steps_per_episode": round(sum(e["steps"] for e in entries) / n_ep, 1),
            "stopped_episodes": int(sum(e.get("stopped", 0) for e in entries)), "success": float(np.mean([e["success"] for e in entries])),
            "worker_share": {k: round(v / busy, 3) for k, v in worker.items()} if busy else {},
            "worker_seconds": {k: round(v / iterations, 2) for k, v in worker.items()},
            "worker_cpu_seconds_per_iteration": round(float(np.mean([e["worker_cpu_s"] for e in entries])), 2),
            "trainer_share": round(trainer_s / float(np.sum([e["seconds"] for e in entries])), 3)}


def check_stall(args: Args, case: str) -> dict:
    targs = trainer_args(args, case)
    targs.stall_patience = args.stall_patience or targs.stall_patience or 40
    if args.stall_far is not None:
        targs.stall_far = args.stall_far
    kw = {**T.pool_kwargs(targs), "shadow_stall": True}
    torch.manual_seed(0)
    net = KeypointNet(1)
    specs = [s for it in range(-(-args.check_episodes // targs.episodes_per_iteration)) for s in T.iteration_specs(targs, it)][:args.check_episodes]
    with RolloutPool(args.workers, threads=targs.threads, **kw) as pool:
        res = pool.run(net, specs)
    eps = res.episodes
    stopped = [e for e in eps if e["stopped_at"] is not None]
    r_stop = torch.tensor([e["return"] for e in eps], dtype=torch.float64)
    r_full = torch.tensor([e["return_full"] for e in eps], dtype=torch.float64)
    n = len(eps)
    a1, c1 = ReturnBaseline(targs.baseline).affine(r_stop)
    a2, c2 = ReturnBaseline(targs.baseline).affine(r_full)
    g_stop = gradient_from_sums(torch.as_tensor(res.sum_rg), torch.as_tensor(res.sum_g), n, a1, c1)
    g_full = gradient_from_sums(torch.as_tensor(res.sum_rg_full), torch.as_tensor(res.sum_g), n, a2, c2)
    cos = float(torch.nn.functional.cosine_similarity(g_stop.double(), g_full.double(), dim=0))
    return {"episodes": n, "stall_patience": targs.stall_patience, "stall_min_gain": targs.stall_min_gain, "stall_far": targs.stall_far,
            "success": float(np.mean([e["success"] for e in eps])),
            "stopped": len(stopped), "stopped_but_succeeded": int(sum(e["success"] for e in stopped)),
            "policy_steps_per_episode_full": round(float(np.mean([e["steps"] for e in eps])), 1),
            "policy_steps_per_episode_stopped": round(float(np.mean([e["stopped_at"] or e["steps"] for e in eps])), 1),
            "mean_abs_return_change": round(float((r_stop - r_full).abs().mean()), 3),
            "return_std": round(float(r_full.std()), 3), "gradient_cosine": round(cos, 4)}


def main(args: Args) -> dict:
    out: dict = {"machine": f"{platform.machine()} CPU, {torch.get_num_threads()} torch threads", "load_average_1min": None}
    try:
        import os

        out["load_average_1min"] = round(os.getloadavg()[0], 2)
    except OSError:
        pass
    for case in args.cases:
        t0 = time.time()
        if args.check_stall:
            out[case] = check_stall(args, case)
        else:
            base = time_setting(trainer_args(args, case, workers=0, stall_patience=0), args.iterations)
            over = {} if args.stall_patience is None else {"stall_patience": args.stall_patience}
            if args.stall_far is not None:
                over["stall_far"] = args.stall_far
            fast = time_setting(trainer_args(args, case, workers=args.workers, **over), args.iterations, floor=True)
            out[case] = {"baseline": base, "fast": fast, "ratio": round(base["seconds_per_iteration"] / fast["seconds_per_iteration"], 2)}
        out[case]["bench_wall_s"] = round(time.time() - t0, 1)
        print(case, json.dumps(out[case], indent=1))
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(out, indent=1) + "\n")
    return out


if __name__ == "__main__":
    main(tyro.cli(Args))
